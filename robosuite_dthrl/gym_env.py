"""A thin low-level ``gymnasium.Env`` over a robosuite task (robosuite's own ``GymWrapper`` fails
gymnasium's ``make()`` checks).

    import gymnasium as gym, robosuite_dthrl
    env = gym.make("RobosuiteSpatialSort-v0")                  # OSC_POSE deltas, object + proprio obs
    env = gym.make("RobosuiteStackCubeSequence-v0", reward_shaping=True, render_mode="rgb_array")

Observation: robosuite's ``object-state`` and ``robot0_proprio-state`` concatenated (float32).
Action: robosuite's action (arm controller inputs + gripper), bounds from ``env.action_spec``.
``terminated`` on success, ``truncated`` at the horizon. ``reset(seed=...)`` reseeds robosuite's
RNG, so the same seed gives the same episode; ``options={"episode_config": ...}`` sets the scene.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import robosuite

from robosuite_dthrl import tasks as _tasks  # noqa: F401  (registers the robosuite envs)

OBS_KEYS = ("object-state", "robot0_proprio-state")


class RobosuiteGymEnv(gym.Env):
    """Gymnasium view of ``robosuite.make(env_name, robots="Panda", ...)``.

    Args:
        env_name: "StackCubeSequence" or "SpatialSort" (any robosuite env with object obs works).
        render_mode: None or "rgb_array" (offscreen, ``camera``).
        horizon: control steps before truncation.
        camera: camera used by ``render()``.
        **robosuite_kwargs: passed to ``robosuite.make`` (e.g. ``controller_configs``, ``reward_shaping``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        env_name: str = "StackCubeSequence",
        render_mode: Optional[str] = None,
        horizon: int = 500,
        camera: str = "frontview",
        render_size: int = 256,
        **robosuite_kwargs: Any,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.camera = camera
        self.render_size = render_size
        options = dict(
            robots="Panda", has_renderer=False, has_offscreen_renderer=render_mode is not None,
            use_camera_obs=False, hard_reset=False, horizon=horizon, ignore_done=False, control_freq=20,
        )
        options.update(robosuite_kwargs)
        self.env = robosuite.make(env_name, **options)
        low, high = self.env.action_spec
        self.action_space = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        obs = self._flatten(self.env.reset())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=obs.shape, dtype=np.float32)

    @staticmethod
    def _flatten(obs: dict) -> np.ndarray:
        return np.concatenate([np.asarray(obs[k], dtype=np.float32).ravel() for k in OBS_KEYS])

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        # Draw robosuite's RNG from ours: reproducible with a seed, fresh without one.
        self.env.rng = np.random.default_rng(int(self.np_random.integers(2**63 - 1)))
        if hasattr(self.env, "set_episode_config"):
            self.env.set_episode_config((options or {}).get("episode_config"))
        obs = self._flatten(self.env.reset())
        return obs, {}

    def step(self, action):
        obs, reward, done, info = self.env.step(np.asarray(action, dtype=np.float64))
        success = bool(self.env._check_success())
        info = dict(info, success=success)
        return self._flatten(obs), float(reward), success, bool(done and not success), info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'")
            return None
        frame = self.env.sim.render(camera_name=self.camera, width=self.render_size, height=self.render_size)
        return np.ascontiguousarray(frame[::-1])

    def close(self):
        self.env.close()
