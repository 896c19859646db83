"""Control-step cost of the DT-HRL ManiSkill tasks beside ManiSkill's native ``StackCube-v1``, in one
observation mode, on this machine's CPU simulation.

    python -m maniskill_dthrl.step_cost                 # obs_mode rgb, 5 rounds of 100 steps
    python -m maniskill_dthrl.step_cost --obs-mode state --rounds 3 --steps 200

Each env is made once (``physx_cpu``, ``pd_joint_delta_pos``, a CPU renderer for camera modes),
steps a few times to warm up, then all envs take turns: per round, a reset (not timed) and
``--steps`` seeded random actions (timed). The row of each env is the median over the rounds of
its control steps per second, and the pixels its cameras render per step. Interleaving the envs
spreads whatever else the machine does over all of them alike.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

import maniskill_dthrl  # noqa: F401  (registers our ids)

ENVS = (
    ("StackCube-v1", {}),  # ManiSkill's defaults: panda_wristcam, so a hand camera beside base_camera
    ("StackCube-v1", {"robot_uids": "panda"}),  # one camera, as our tasks by default
    ("StackCubeSequence-v1", {}),
    ("SpatialSort-v1", {}),
    ("StackCubeSequence-v1", {"perception_cameras": True}),  # the perception primitive's cameras on
)


def camera_pixels(env: gym.Env) -> int:
    """Pixels the env's sensors render per step (0 in state modes: nothing is rendered)."""
    base = env.unwrapped
    if base.obs_mode in ("state", "state_dict", "none"):
        return 0
    return sum(s.config.width * s.config.height for s in base._sensors.values())


def label(env_id: str, kwargs: dict) -> str:
    return env_id + "".join(f" {k}={v}" for k, v in kwargs.items())


def measure(obs_mode: str = "rgb", rounds: int = 5, steps: int = 100, seed: int = 0) -> list[dict]:
    """One row per entry of ``ENVS``: ``{"env", "pixels", "steps_per_s", "rounds"}``."""
    render_backend = "none" if obs_mode in ("state", "state_dict") else "cpu"
    envs = []
    for env_id, kwargs in ENVS:
        env = gym.make(env_id, obs_mode=obs_mode, sim_backend="physx_cpu", render_backend=render_backend,
                       control_mode="pd_joint_delta_pos", **kwargs)
        env.reset(seed=seed)
        for _ in range(5):  # warm-up: first renders and first steps are slower
            env.step(env.action_space.sample())
        envs.append(env)
    rng = np.random.default_rng(seed)
    rates: list[list[float]] = [[] for _ in envs]
    with torch.inference_mode():
        for r in range(rounds):
            for k, env in enumerate(envs):
                env.reset(seed=seed + r)
                actions = rng.uniform(-1, 1, size=(steps, *env.action_space.shape)).astype(np.float32)
                start = time.perf_counter()
                for a in actions:
                    env.step(a)
                rates[k].append(steps / (time.perf_counter() - start))
    rows = [
        {"env": label(env_id, kwargs), "pixels": camera_pixels(env), "steps_per_s": statistics.median(rate),
         "rounds": rate}
        for (env_id, kwargs), env, rate in zip(ENVS, envs, rates)
    ]
    for env in envs:
        env.close()
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--obs-mode", default="rgb")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rows = measure(args.obs_mode, args.rounds, args.steps, args.seed)
    native = rows[0]["steps_per_s"]
    print(f"obs_mode={args.obs_mode}, physx_cpu, pd_joint_delta_pos, median of {args.rounds} x {args.steps} steps")
    print(f"{'env':<45} {'pixels/step':>11} {'steps/s':>8} {'vs StackCube-v1':>16}")
    for row in rows:
        print(f"{row['env']:<45} {row['pixels']:>11} {row['steps_per_s']:>8.1f} {row['steps_per_s'] / native:>15.2f}x")


if __name__ == "__main__":
    main()
