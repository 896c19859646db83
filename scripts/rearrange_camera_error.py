"""The rearrangement camera state against the true state, over the expert's episodes in a
simulator: every frame the controller takes (the reset's and one per macro step), each cube's
estimate beside the simulator's pose.

    python scripts/rearrange_camera_error.py [--backend maniskill] [--num-cubes 8] [--seed 1200]
        [--episodes 20] [--json OUT]

Prints (as JSON): how many cube-frames are hidden, split into covered cubes (another cube rests on
them), the held cube and clear cubes; the position (mm) and yaw (degrees) error of seen cubes not
held (the held one swings in the hand), median / 95th percentile / max; the share of seen cubes
not held whose support kind the camera reads as the truth has it (and, on a place, the place);
the expert's episodes over the optimum. docs/rearrange.md, section "ManiSkill from the camera",
quotes its figures.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import policies  # noqa: F401 (registers the ids)
import policies.primitives.rearrange_waypoints as rearrange_waypoints
from policies.core.rearrange_expert import run_rearrange_episode
from policies.core.rearrange_observation import SUPPORT_KINDS, read_observation

PLACE = SUPPORT_KINDS.index("place")


def spread(values) -> dict:
    """Median, 95th percentile and max of ``values``."""
    values = np.asarray(values, np.float64)
    return {name: float(np.percentile(values, p)) for name, p in (("median", 50), ("p95", 95), ("max", 100))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="maniskill", choices=("maniskill", "robosuite"))
    parser.add_argument("--num-cubes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=1200)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    n = args.num_cubes

    env = gym.make("DTHRL-Rearrange-v0", backend=args.backend, num_cubes=n, disable_env_checker=True)
    controller = env.unwrapped.controller
    frames: list[dict] = []  # per frame: the estimates and the simulator's scene when it was taken
    estimate = rearrange_waypoints.estimate_cube_poses

    def recording(images, num_cubes, depth_std=0.0, **kwargs):
        pos, yaw, seen = estimate(images, num_cubes, depth_std, **kwargs)
        s = controller._scene()
        frames.append(dict(pos=pos, yaw=yaw, seen=seen, true_pos=s["pos"].copy(), true_yaw=s["yaw"].copy(),
                           supports=np.asarray(s["supports"]), held=s["held"]))
        return pos, yaw, seen

    rearrange_waypoints.estimate_cube_poses = recording  # the controller's frames, recorded as it takes them
    supports_read: list[tuple[np.ndarray, np.ndarray]] = []  # per macro step: (seen and not held, kind right)
    step = env.step

    def checked_step(action):
        out = step(action)
        o, t = read_observation(out[0]), read_observation(controller.true_state())
        right = (o.support_kind == t.support_kind) & ((t.support_kind != PLACE) | (o.support_at == t.support_at))
        supports_read.append((o.seen & (np.arange(n) != t.held), right))  # the camera names no cube below
        return out

    env.step = checked_step
    start = time.perf_counter()
    records = [run_rearrange_episode(env, seed) for seed in range(args.seed, args.seed + args.episodes)]
    wall = time.perf_counter() - start
    env.close()

    seen = np.array([f["seen"] for f in frames])
    error = np.array([f["pos"] - f["true_pos"] for f in frames])  # (frames, N, 3) m
    held = np.array([np.arange(n) == f["held"] for f in frames])
    covered = np.zeros_like(seen)
    for k, f in enumerate(frames):
        below = f["supports"] - 1  # a support code 1..N is "on cube code - 1"
        covered[k, below[(below >= 0) & (below < n)]] = True
    clear = ~covered & ~held
    still = seen & ~held
    yaw_error = np.array([f["yaw"] - f["true_yaw"] for f in frames])
    yaw_error = np.abs((yaw_error + np.pi / 4) % (np.pi / 2) - np.pi / 4)  # modulo 90 degrees
    read_seen = np.concatenate([s for s, _ in supports_read])
    read_right = np.concatenate([r for _, r in supports_read])
    figures = dict(
        backend=args.backend, num_cubes=n, seeds=f"{args.seed}-{args.seed + args.episodes - 1}",
        frames=len(frames), cube_frames=int(seen.size), successes=sum(r.success for r in records),
        hidden_share=float(1 - seen.mean()), covered_share=float(covered.mean()),
        covered_hidden_share=float((~seen[covered]).mean()), seen_though_covered=int((seen & covered).sum()),
        clear_cube_frames=int(clear.sum()), clear_hidden=int((~seen[clear]).sum()),
        held_frames=int(held.sum()), held_hidden_share=float((~seen[held]).mean()) if held.any() else None,
        seen_not_held=int(still.sum()),
        position_error_mm=spread(1000 * np.linalg.norm(error, axis=-1)[still]),
        z_error_mm=spread(1000 * np.abs(error[..., 2])[still]),
        yaw_error_deg=spread(np.degrees(yaw_error[still])),
        held_position_error_mm=spread(1000 * np.linalg.norm(error, axis=-1)[seen & held]) if (seen & held).any() else None,
        support_kind_right_share=float(read_right[read_seen].mean()),
        over_optimal={r.seed: [r.macro_steps, r.optimal_steps] for r in records if r.macro_steps != r.optimal_steps},
        failures={r.seed: r.failure for r in records if not r.success}, wall_seconds=wall)
    text = json.dumps(figures, indent=1)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
