"""The cost of one frame of the rearrangement camera state in ManiSkill (both perception cameras):
the controller's ``capture_rgbd`` against the same frame read through ManiSkill's camera API alone
(``Camera.get_obs`` / ``get_params`` per camera, as ``capture_rgbd`` read it up to commit 28588cb),
and the estimate from it. Both reads are checked to give the same frames, bitwise.

    python scripts/rearrange_camera_cost.py [--num-cubes 10] [--seed 1200] [--scenes 3] [--repeats 10]
        [--camera-size W H] [--hide-robot]

Prints (as JSON) per part the median wall time (ms) over scenes x repeats frames, and the process
CPU time per frame of each read. docs/rearrange.md, section "ManiSkill from the camera", paragraph
"Camera cost", quotes its figures.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import sapien

import policies  # noqa: F401 (registers the ids)
from maniskill_dthrl.tasks.common import PERCEPTION_CAMERA_UIDS
from policies.core import geometry as g
from policies.primitives.perception import RGBDFrame, estimate_cube_poses, sense


def camera_api_frames(controller) -> list[RGBDFrame]:
    """Both perception cameras' frames through ManiSkill's camera API, one camera after the other."""
    sim = controller.sim
    sim.scene.update_render(update_sensors=True, update_human_render_cameras=False)
    cube_ids = tuple(int(cube.per_scene_id[0]) for cube in sim.cubes)
    frames = []
    for camera in (sim._sensors[uid] for uid in PERCEPTION_CAMERA_UIDS):
        camera.capture()
        images = camera.get_obs(rgb=False, depth=True, position=False, segmentation=True)
        params = camera.get_params()
        world_to_camera = np.eye(4)
        world_to_camera[:3] = params["extrinsic_cv"][0].cpu().numpy()
        frames.append(RGBDFrame(
            depth=(images["depth"][0, ..., 0].cpu().numpy().astype(np.float64) + 0.5) / 1000.0,
            segmentation=images["segmentation"][0, ..., 0].cpu().numpy().astype(np.int64),
            cube_ids=cube_ids, intrinsic=params["intrinsic_cv"][0].cpu().numpy().astype(np.float64),
            cam_to_table=np.linalg.inv(world_to_camera)))
    return frames


def same_frames(a: list[RGBDFrame], b: list[RGBDFrame]) -> bool:
    fields = ("depth", "segmentation", "intrinsic", "cam_to_table")
    return all(x.cube_ids == y.cube_ids and all(getattr(x, f).tobytes() == getattr(y, f).tobytes() for f in fields)
               for x, y in zip(a, b))


def hide_robot(controller) -> None:
    """Turn off the render bodies of the robot's links (one sub-scene: the CPU simulation's)."""
    links = {link.name for link in controller.sim.agent.robot.get_links()}
    for entity in controller.sim.scene.sub_scenes[0].entities:
        body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is not None and entity.name in links:
            body.disable()


def timed(times: dict, name: str, call):
    wall, cpu = time.perf_counter(), time.process_time()
    out = call()
    times.setdefault(name, []).append((time.perf_counter() - wall, time.process_time() - cpu))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-cubes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1200)
    parser.add_argument("--scenes", type=int, default=3, help="start scenes of seeds seed, seed + 1, ...")
    parser.add_argument("--repeats", type=int, default=10, help="frames of each read per scene")
    parser.add_argument("--camera-size", type=int, nargs=2, metavar=("W", "H"),
                        help="a diagnostic: render the perception cameras at this size instead of "
                             "geometry.PERCEPTION_CAMERA_SIZE (the estimates change; not a setting of the env)")
    parser.add_argument("--hide-robot", action="store_true",
                        help="a diagnostic: the robot's render bodies off after each reset, to see its "
                             "share of the render (the frames change; not a setting of the env)")
    args = parser.parse_args()
    if args.camera_size:
        g.PERCEPTION_CAMERA_SIZE = tuple(args.camera_size)  # read when the task builds its cameras

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=args.num_cubes, disable_env_checker=True)
    controller = env.unwrapped.controller
    times: dict[str, list] = {}
    identical = True
    for seed in range(args.seed, args.seed + args.scenes):
        env.reset(seed=seed)  # the reset's own frame is the first after a reset: not timed
        if args.hide_robot:
            hide_robot(controller)
        for _ in range(args.repeats):  # alternated, so that both reads see the same load
            before = timed(times, "camera_api_frames", lambda: camera_api_frames(controller))
            after = timed(times, "capture_rgbd", controller.capture_rgbd)
            identical &= same_frames(before, after)
            frames, depth_std = sense(after, controller.observation_noise, controller._sensor_rng)
            timed(times, "estimate_cube_poses", lambda: estimate_cube_poses(frames, args.num_cubes, depth_std))
            timed(times, "whole _frame (capture_rgbd, sense, estimate, observe)", controller._frame)
    env.close()
    print(json.dumps({
        "num_cubes": args.num_cubes, "camera_size": list(g.PERCEPTION_CAMERA_SIZE), "robot_hidden": args.hide_robot,
        "frames_per_part": args.scenes * args.repeats, "identical_frames": bool(identical),
        "median_wall_ms": {k: round(1000 * float(np.median([w for w, _ in v])), 1) for k, v in times.items()},
        "mean_cpu_ms": {k: round(1000 * float(np.mean([c for _, c in v])), 1) for k, v in times.items()},
    }, indent=1))


if __name__ == "__main__":
    main()
