"""SHA-256 digests (first 16 hex digits) of expert episodes' final cube poses and macro-step
durations in ManiSkill: 3-cube stacking seeds 0-1, 5-cube stacking from towers seed 0, sorting
seed 0, rearrangement N = 3 seeds 0-3 and N = 6 seeds 1000-1001. Run it on two versions of the
code to check that a change leaves these episodes bitwise the same:

    PYTHONPATH=. python scripts/final_pose_digests.py
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np

import maniskill_dthrl  # noqa: F401
import policies  # noqa: F401
from policies.core.expert import run_expert_episode
from policies.core.rearrange_expert import run_rearrange_episode


def digest(env: gym.Env, durations: list) -> str:
    poses = env.unwrapped.controller.sim.cube_poses()[0].numpy()
    return hashlib.sha256(poses.tobytes() + np.asarray(durations, np.int64).tobytes()).hexdigest()[:16]


def main() -> None:
    for gym_id, kwargs, seeds in [("DTHRL-Stack-v0", {}, [0, 1]),
                                  ("DTHRL-Stack-v0", dict(num_cubes=5, initial_towers=True), [0]),
                                  ("DTHRL-Sort-v0", {}, [0])]:
        env = gym.make(gym_id, backend="maniskill", disable_env_checker=True, **kwargs)
        for seed in seeds:
            record = run_expert_episode(env, seed)
            print(gym_id, kwargs, seed, record.success, record.macro_steps, digest(env, record.durations))
        env.close()
    for n, seeds in [(3, [0, 1, 2, 3]), (6, [1000, 1001])]:
        env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=n, state="true", disable_env_checker=True)
        for seed in seeds:
            record = run_rearrange_episode(env, seed)
            print("DTHRL-Rearrange-v0", {"num_cubes": n}, seed, record.success, record.macro_steps,
                  digest(env, record.durations))
        env.close()


if __name__ == "__main__":
    main()
