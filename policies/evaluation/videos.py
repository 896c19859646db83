"""MP4 videos of a checkpoint's evaluation episodes (``dthrl eval --video DIR``)."""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from policies.evaluation.runner import load_macro_policy, run_policy_episode

VIDEO_FPS = 10
FRAME_EVERY = 2
"""One frame every FRAME_EVERY control steps (20 Hz control: 10 frames per second of simulated time)."""


def record_videos(checkpoint: str, task: str, backend: str, seeds: list[int], out_dir: str,
                  controller_kwargs: Optional[dict] = None) -> list[str]:
    """Play ``checkpoint`` on each simulator seed in ``seeds`` with rendering on and write one MP4
    per episode, ``out_dir/<task>_<backend>_seed<S>_<success|failure>.mp4`` (real time). The
    episodes are the evaluation's own: rendering does not change the physics and every episode
    is a function of its seed."""
    import gymnasium as gym

    from policies.core.tasks import get_task

    policy = load_macro_policy(checkpoint)
    env = gym.make(get_task(task).gym_id, backend=backend, render_mode="rgb_array", disable_env_checker=True,
                   **(controller_kwargs or {}))
    try:
        return [write_episode_video(env, lambda seed: run_policy_episode(env, policy, seed).success, seed,
                                    os.path.join(out_dir, f"{task}_{backend}_seed{seed}"))
                for seed in seeds]
    finally:
        env.close()


def write_episode_video(env, run_episode, seed: int, stem: str, speed: int = 1) -> str:
    """Run ``run_episode(seed)`` (True on success) in ``env`` (made with ``render_mode="rgb_array"``),
    grabbing a frame every ``FRAME_EVERY * speed`` control steps, and write
    ``<stem>_<success|failure>.mp4`` at ``VIDEO_FPS``: ``speed`` times real time. Returns the path."""
    import imageio.v2 as imageio

    controller = env.unwrapped.controller
    frames: list[np.ndarray] = []
    count = [0]

    def grab():
        count[0] += 1
        if count[0] % (FRAME_EVERY * speed) == 0:
            frames.append(controller.render())

    controller.on_control_step = grab
    try:
        success = run_episode(seed)
    finally:
        controller.on_control_step = None
    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    path = f"{stem}_{'success' if success else 'failure'}.mp4"
    imageio.mimwrite(path, frames or [controller.render()], fps=VIDEO_FPS, macro_block_size=8)
    return path
