"""A check of the DT-HRL ManiSkill tasks in the batched GPU simulation (``physx_cuda``), and its CPU
dry run. ``scripts/gpu_check.sh`` runs it, then ManiSkill's own ``gpu_sim`` benchmark on our ids.

    python -m maniskill_dthrl.gpu_check                  # 1024 sub-scenes on physx_cuda
    python -m maniskill_dthrl.gpu_check --cpu            # dry run: 1 sub-scene on physx_cpu

The tasks are made with ``cpu_shortcuts=False``: the dry run runs the batched code path that the
GPU simulation runs, on the CPU simulation's tensors.

Per task and scene size (3 cubes, and the largest: stacking 6, sorting 5):

1. **build** the task with ``--num-envs`` sub-scenes, reset with one seed per sub-scene;
2. **seeds -> scenes**: a few sub-scenes against what their seed alone gives (the CPU simulation
   and the symbolic backend draw from ``RandomState(seed)`` the robot's joint noise, then the
   episode): the same cubes, bins and goal, and the robot's initial joints;
3. **random actions**: ``--steps`` steps; reward (num_envs,) finite float32, evaluate's keys and
   shapes, ``terminated == success | fail``; steps per second;
4. **partial reset**: ``reset(options={"env_idx": ...})`` of some sub-scenes only: their step
   counters restart and they get new episodes; every other sub-scene keeps its state;
5. **known scenes**: finished goals in half the sub-scenes, a cube beyond the robot's reach in a
   quarter; after the arm holds still for a few steps ``success`` and ``fail`` say exactly that;
6. **camera**: ``obs_mode="rgb"`` with a few sub-scenes renders one 128 x 128 ``base_camera``.

Exit status 0 when every check holds; a JSON summary goes to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import maniskill_dthrl  # noqa: F401  (registers the ids)
from policies.core import geometry as g
from policies.core.tasks import EpisodeConfig, get_task

TASK_IDS = {"stack": "StackCubeSequence-v1", "sort": "SpatialSort-v1"}
LARGEST = {"stack": 6, "sort": 5}
HOLD_STEPS = 10  # control steps the arm holds still before the known scenes are evaluated
EVAL_KEYS = {"success": 1, "fail": 1, "cube_pos": 3, "cube_satisfied": 2, "cube_grasped": 2, "cube_lost": 2,
             "cubes_static": 1, "goals_satisfied": 1}
"""evaluate()'s keys and their number of dimensions."""


class CheckFailed(AssertionError):
    pass


def expect(condition: bool, what: str) -> None:
    if not condition:
        raise CheckFailed(what)


def make(task: str, num_cubes: int, num_envs: int, sim_backend: str, **kwargs) -> gym.Env:
    """The task on ``sim_backend``; on the CPU without its NumPy shortcuts, so that the dry run
    runs the code the GPU runs."""
    kwargs.setdefault("obs_mode", "state")
    kwargs.setdefault("render_backend", "none")
    kwargs.setdefault("cpu_shortcuts", False)
    return gym.make(TASK_IDS[task], num_envs=num_envs, sim_backend=sim_backend, control_mode="pd_joint_delta_pos",
                    num_cubes=num_cubes, initial_towers=False, disable_env_checker=True, **kwargs)


def hold_still(env: gym.Env, steps: int) -> dict:
    """Zero joint deltas, gripper open, for ``steps`` steps; the last step's info."""
    action = torch.zeros(env.action_space.shape, device=env.unwrapped.device)
    action[..., -1] = 1.0
    for _ in range(steps):
        _, _, _, _, info = env.step(action)
    return info


def finished_config(config: EpisodeConfig) -> EpisodeConfig:
    """``config`` with its goal already met: the tower built at the spawn region's centre, or each
    cube whose bin is present on that bin's floor (the others where they were)."""
    task = get_task(config.task, config.num_cubes)
    xyz = np.array(config.cube_xyz, dtype=np.float64)
    if config.task == "stack":
        (x_lo, x_hi), (y_lo, y_hi) = g.spawn_region(config.num_cubes)
        for level, cube in enumerate(config.stack_order):
            xyz[cube] = [(x_lo + x_hi) / 2, (y_lo + y_hi) / 2, g.CUBE_HALF_SIZE * (1 + 2 * level)]
    else:
        slot_xy = g.slots_xy(task.scene.num_slots)
        for cube, code in enumerate(task.goal_supports(config)):
            if code != task.scene.any:
                xyz[cube, :2] = slot_xy[code - task.scene.in_slot(0)]
                xyz[cube, 2] = g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE
    return EpisodeConfig(config.task, xyz, np.zeros(config.num_cubes), config.slot_containers, config.stack_order)


def out_of_reach_config(config: EpisodeConfig) -> EpisodeConfig:
    """``config`` with its first cube on the table but beyond ``geometry.ROBOT_REACH``."""
    xyz = np.array(config.cube_xyz, dtype=np.float64)
    xyz[0] = [0.30, 0.50, g.CUBE_HALF_SIZE]  # 1.04 m from the robot base
    return EpisodeConfig(config.task, xyz, config.cube_yaw, config.slot_containers, config.stack_order)


def check_task(task: str, num_cubes: int, num_envs: int, sim_backend: str, steps: int, seed: int) -> dict[str, Any]:
    """Checks 1-5 of the module docstring for one task and size; a summary of what was measured."""
    report: dict[str, Any] = {"task": task, "num_cubes": num_cubes, "num_envs": num_envs, "sim_backend": sim_backend}
    start = time.perf_counter()
    env = make(task, num_cubes, num_envs, sim_backend, reward_mode="dense")
    sim = env.unwrapped
    seeds = list(range(seed, seed + num_envs))
    env.reset(seed=seeds)
    report["build_and_reset_s"] = round(time.perf_counter() - start, 2)
    expect(sim.gpu_sim_enabled == (sim_backend != "physx_cpu"), f"gpu_sim_enabled is {sim.gpu_sim_enabled}")

    # 2. seeds -> scenes: sub-scene i drew, from RandomState(seed i), the robot's 9 joint-noise
    # numbers and then its episode, as the CPU simulation and the symbolic backend do for seed i
    spec = sim.task_spec
    probes = sorted({0, 1, num_envs // 2, num_envs - 1} & set(range(num_envs)))
    qpos = sim.agent.robot.get_qpos().cpu().numpy().astype(np.float64)
    rest_pose = None
    for i in probes:
        rng = np.random.RandomState(seeds[i])
        noise = rng.normal(0, sim.robot_init_qpos_noise, qpos.shape[1])
        expected = spec.sample_config(rng).to_dict()
        expect(sim.episode_configs[i].to_dict() == expected,
               f"sub-scene {i} (seed {seeds[i]}) has another episode than seed {seeds[i]} alone: {sim.episode_configs[i]}")
        arm = qpos[i, :-2] - noise[:-2]  # the rest pose, if the sub-scene drew its own noise (fingers are set, not drawn)
        rest_pose = arm if rest_pose is None else rest_pose
        expect(np.allclose(arm, rest_pose, atol=1e-5), f"sub-scene {i}: robot joints {qpos[i]} are not its seed's")
    report["seeds_to_scenes_checked"] = probes

    # 3. random actions
    generator = torch.Generator(device=sim.device).manual_seed(seed)
    successes = fails = 0
    start = time.perf_counter()
    for _ in range(steps):
        action = 2 * torch.rand(env.action_space.shape, device=sim.device, generator=generator) - 1
        obs, reward, terminated, truncated, info = env.step(action)
        expect(reward.shape == (num_envs,) and reward.dtype == torch.float32, f"reward {reward.shape} {reward.dtype}")
        expect(bool(torch.isfinite(reward).all()), "a reward is not finite")
        for key, ndim in EVAL_KEYS.items():
            expect(key in info and info[key].shape[0] == num_envs and info[key].ndim == ndim,
                   f"evaluate()[{key!r}]: {getattr(info.get(key), 'shape', None)}")
        expect(bool((terminated == (info["success"] | info["fail"])).all()), "terminated != success | fail")
        successes += int(info["success"].sum())
        fails += int(info["fail"].sum())
    if sim.gpu_sim_enabled:
        torch.cuda.synchronize()
    elapsed = time.perf_counter() - start
    report["random_steps"] = steps
    report["env_steps_per_s"] = round(steps * num_envs / elapsed, 1)
    report["random_success_fail_counts"] = [successes, fails]

    # 4. partial reset
    chosen = torch.tensor(sorted({0, num_envs // 3, num_envs - 1}), device=sim.device)
    others = torch.ones(num_envs, dtype=torch.bool, device=sim.device)
    others[chosen] = False
    poses_before, steps_before = sim.cube_poses().clone(), sim.elapsed_steps.clone()
    configs_before = [c.to_dict() for c in sim.episode_configs]
    env.reset(options={"env_idx": chosen})
    poses_after = sim.cube_poses()
    expect(bool((sim.elapsed_steps[chosen] == 0).all()), "the reset sub-scenes' step counters did not restart")
    expect(bool((sim.elapsed_steps[others] == steps_before[others]).all()), "a sub-scene not reset lost its step count")
    expect(torch.equal(poses_after[others], poses_before[others]), "a sub-scene not reset moved its cubes")
    for i in chosen.tolist():
        expect(sim.episode_configs[i].to_dict() != configs_before[i], f"sub-scene {i} was reset to the same episode")
        expect(np.allclose(poses_after[i, :, :3].cpu().numpy(), sim.episode_configs[i].cube_xyz, atol=1e-5),
               f"sub-scene {i}'s cubes are not where its new episode puts them")
    hold_still(env, 2)
    report["partial_reset"] = chosen.tolist()

    # 5. known scenes: finished in every second episode, a cube out of reach in every fourth
    # (with fewer than 4 sub-scenes, over several resets)
    rng = np.random.RandomState(seed)
    counts = {"finished": 0, "out_of_reach": 0}
    for round_ in range(-(-4 // num_envs)):
        configs, finished, lost = [], np.zeros(num_envs, bool), np.zeros(num_envs, bool)
        for i in range(num_envs):
            k, config = round_ * num_envs + i, spec.sample_config(rng)
            if k % 2 == 0:
                config, finished[i] = finished_config(config), True
            elif k % 4 == 1:
                config, lost[i] = out_of_reach_config(config), True
            configs.append(config.to_dict())
        env.reset(options={"episode_config": configs})
        info = hold_still(env, HOLD_STEPS)
        success, fail = info["success"].cpu().numpy(), info["fail"].cpu().numpy()
        expect(np.array_equal(success, finished), f"success in {success.sum()} sub-scenes, {finished.sum()} finished")
        expect(np.array_equal(fail, lost), f"fail in {fail.sum()} sub-scenes, {lost.sum()} with a cube out of reach")
        counts["finished"] += int(finished.sum())
        counts["out_of_reach"] += int(lost.sum())
    report["known_scenes"] = counts
    env.close()
    return report


def check_camera(task: str, num_envs: int, sim_backend: str) -> dict[str, Any]:
    """Check 6: one default camera in ``obs_mode="rgb"``."""
    env = make(task, 3, num_envs, sim_backend, obs_mode="rgb",
               render_backend="cpu" if sim_backend == "physx_cpu" else "gpu")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(torch.zeros(env.action_space.shape, device=env.unwrapped.device))
    cameras = sorted(obs["sensor_data"])
    expect(cameras == ["base_camera"], f"cameras {cameras}")
    rgb = obs["sensor_data"]["base_camera"]["rgb"]
    expect(tuple(rgb.shape) == (num_envs, 128, 128, 3) and float(rgb.float().std()) > 1.0, f"rgb {tuple(rgb.shape)}")
    env.close()
    return {"task": task, "num_envs": num_envs, "cameras": cameras}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cpu", action="store_true", help="dry run: physx_cpu, 1 sub-scene, few steps")
    parser.add_argument("--num-envs", type=int, default=None, help="sub-scenes (1024 on the GPU, 1 with --cpu)")
    parser.add_argument("--steps", type=int, default=None, help="random steps per task (200 on the GPU, 20 with --cpu)")
    parser.add_argument("--tasks", default="stack,sort")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, help="write the JSON summary here")
    args = parser.parse_args(argv)
    sim_backend = "physx_cpu" if args.cpu else "physx_cuda"
    num_envs = args.num_envs or (1 if args.cpu else 1024)
    steps = args.steps or (20 if args.cpu else 200)
    if not args.cpu and not torch.cuda.is_available():
        print("no CUDA device here: run with --cpu for the dry run", file=sys.stderr)
        return 2
    summary: dict[str, Any] = {"device": torch.cuda.get_device_name() if not args.cpu else "cpu", "checks": [], "failed": []}
    cases = [(task, n) for task in args.tasks.split(",") for n in (3, LARGEST[task])]
    for task, num_cubes in cases:
        name = f"{TASK_IDS[task]} num_cubes={num_cubes}"
        try:
            # the largest scenes take a quarter of the steps: they are there for GPU memory, not speed
            row = check_task(task, num_cubes, num_envs, sim_backend, steps if num_cubes == 3 else max(steps // 4, 5),
                             args.seed)
            summary["checks"].append(row)
            print(f"ok   {name}: {json.dumps(row)}", flush=True)
        except CheckFailed as failure:
            summary["failed"].append(f"{name}: {failure}")
            print(f"FAIL {name}: {failure}", flush=True)
    for task in args.tasks.split(","):
        try:
            row = check_camera(task, 1 if args.cpu else 16, sim_backend)
            summary["checks"].append(row)
            print(f"ok   {TASK_IDS[task]} rgb: {json.dumps(row)}", flush=True)
        except CheckFailed as failure:
            summary["failed"].append(f"{TASK_IDS[task]} rgb: {failure}")
            print(f"FAIL {TASK_IDS[task]} rgb: {failure}", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(summary, f, indent=1)
    print("all checks passed" if not summary["failed"] else f"{len(summary['failed'])} check(s) failed", flush=True)
    return 0 if not summary["failed"] else 1


if __name__ == "__main__":
    sys.exit(main())
