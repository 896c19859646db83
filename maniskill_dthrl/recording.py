"""Low-level recording in ManiSkill's own trajectory format.

ManiSkill stores trajectories as ``NAME.h5`` plus ``NAME.json`` (what ``RecordEpisode`` writes and
``mani_skill.trajectory.replay_trajectory`` / ``ManiSkillTrajectoryDataset`` read):

    NAME.h5  traj_<id>/actions     (T, 8) float32  pd_joint_pos actions (7 arm joint targets, gripper);
                                                   (T, 7) pd_ee_pose actions on the old path
             traj_<id>/terminated  (T,) bool, traj_<id>/truncated (T,) bool
             traj_<id>/success     (T,) bool       the task's evaluate() after each step
             traj_<id>/fail        (T,) bool       ... and its fail (a cube lost: episode over)
             traj_<id>/rewards     (T,) float32    sparse reward
             traj_<id>/obs         (T+1, D) float32  "state" observations
             traj_<id>/env_states/{actors,articulations}/<name>  (T+1, d) float32
    NAME.json {"env_info": {"env_id", "env_kwargs", "max_episode_steps"}, "episodes": [
               {"episode_id", "episode_seed", "reset_kwargs", "control_mode", "elapsed_steps",
                "success", "fail", "info"}, ...]}

The recorded env id is ``maniskill_dthrl:<Id>`` so that Gymnasium imports this package before
making the env: the unmodified replay tool resolves it with no extra import. The recorded
``env_kwargs`` leave out how the recording env rendered (``RENDER_ONLY_KWARGS``; collection runs
with ``render_backend="none"``): they choose no physics, and a replay that writes images or videos
(``-o rgb``, ``--save-video``) needs ManiSkill's default renderer, which a recorded "none" would turn off.
A replay renders the task's default camera (``base_camera``); add ``"perception_cameras": true`` to
the JSON's ``env_kwargs`` for the perception cameras too.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch
from mani_skill.utils import common

from policies.core.recording import EpisodeRecorder

ENV_ID_PREFIX = "maniskill_dthrl:"
RENDER_ONLY_KWARGS = ("render_backend", "render_mode", "perception_cameras")
"""``gym.make`` keyword arguments that only choose how the env renders, never what it simulates."""


def replay_env_kwargs(env_kwargs: dict) -> dict:
    """The ``env_kwargs`` to record for a replay: ``gym.make``'s, less ``RENDER_ONLY_KWARGS``."""
    return {k: v for k, v in env_kwargs.items() if k not in RENDER_ONLY_KWARGS}


def _to_numpy(tree):
    """A (possibly nested) dict of (1, ...) tensors as a dict of (...) NumPy arrays."""
    if isinstance(tree, dict):
        return {k: _to_numpy(v) for k, v in tree.items()}
    if isinstance(tree, torch.Tensor):
        tree = tree.cpu().numpy()
    return np.asarray(tree)[0]


def _stack(frames: list):
    """A list of (nested) per-step dicts or arrays stacked along a new first axis."""
    if isinstance(frames[0], dict):
        return {k: _stack([f[k] for f in frames]) for k in frames[0]}
    return np.stack(frames)


class ManiSkillRecorder(gym.Wrapper, EpisodeRecorder):
    """Records every control step of a single-env ManiSkill task, one episode at a time.

    A gym wrapper: ``reset`` starts a new recording (it keeps the reset's seed and options);
    ``take()`` returns the episode so far as arrays in the layout of ``traj_<id>`` (see the module
    docstring); ``file_metadata()`` the JSON's ``env_info``.

    Args:
        env: the ManiSkill task env (``gym.make``'s, with its time limit).
        env_kwargs: the keyword arguments it was made with (recorded in ``env_info`` less the
            rendering ones, :func:`replay_env_kwargs`).
    """

    def __init__(self, env: gym.Env, env_kwargs: Optional[dict] = None):
        super().__init__(env)
        self.env_kwargs = replay_env_kwargs(env_kwargs or {})
        self._reset_kwargs: dict[str, Any] = {}
        self._clear()

    def _clear(self) -> None:
        self._actions: list[np.ndarray] = []
        self._obs: list[np.ndarray] = []
        self._states: list[dict] = []
        self._rewards: list[float] = []
        self._terminated: list[bool] = []
        self._truncated: list[bool] = []
        self._success: list[bool] = []
        self._fail: list[bool] = []

    def _record_state(self, obs) -> None:
        self._obs.append(_to_numpy(obs).astype(np.float32))
        self._states.append(_to_numpy(self.env.unwrapped.get_state_dict()))

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._clear()
        self._reset_kwargs = {"seed": seed, "options": dict(options or {})}
        self._record_state(obs)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record_step(action, obs, reward, terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    def record_stepped(self, action: np.ndarray) -> None:
        """Record a control step of ``action`` that the caller has just run itself, physics and
        elapsed-step count (the primitive controller's lean inner loop): what ``env.step`` would
        have returned after it, computed here as ManiSkill's ``BaseEnv.step`` and its
        ``TimeLimitWrapper`` compute it (info, observation, reward, terminated, truncated), so
        that the file is the one ``env.step`` would have recorded, byte for byte."""
        base = self.env.unwrapped
        info = base.get_info()
        obs = base.get_obs(info, unflattened=True)
        batched = common.batch(common.to_tensor(action, device=base.device))  # as _step_action passes it on
        reward = base.get_reward(obs=obs, action=batched, info=info)
        obs = base._flatten_raw_obs(obs)
        terminated = torch.logical_or(info["success"], info["fail"])
        base._last_obs = obs
        max_steps = _max_episode_steps(self.env)
        truncated = (base.elapsed_steps >= max_steps if max_steps is not None
                     else torch.zeros(base.num_envs, dtype=torch.bool, device=base.device))
        self._record_step(action, obs, reward, terminated, truncated, info)

    def _record_step(self, action, obs, reward, terminated, truncated, info) -> None:
        self._actions.append(np.asarray(action, dtype=np.float32).reshape(-1))
        self._rewards.append(float(_to_numpy(reward)))
        self._terminated.append(bool(_to_numpy(terminated)))
        self._truncated.append(bool(_to_numpy(truncated)))
        self._success.append(bool(_to_numpy(info["success"])))
        self._fail.append(bool(_to_numpy(info["fail"])))
        self._record_state(obs)

    @property
    def num_steps(self) -> int:
        """Control steps recorded since the last reset."""
        return len(self._actions)

    def take(self, truncated_at_end: bool = False) -> tuple[dict, dict]:
        """The episode recorded since the last reset.

        Args:
            truncated_at_end: mark the last step truncated (the macro-level episode ended there
                on its step limit).
        Returns:
            (arrays, episode): ``arrays`` as stored under ``traj_<id>``; ``episode`` the JSON
            entry of the episode (without ``episode_id``, set when the file is assembled).
        """
        steps = self.num_steps
        action_dim = int(np.prod(self.env.unwrapped.single_action_space.shape))
        truncated = np.array(self._truncated, dtype=bool).reshape(steps)
        if truncated_at_end and steps:
            truncated[-1] = True
        arrays = {
            "actions": np.array(self._actions, dtype=np.float32).reshape(steps, action_dim),
            "terminated": np.array(self._terminated, dtype=bool).reshape(steps),
            "truncated": truncated,
            "success": np.array(self._success, dtype=bool).reshape(steps),
            "fail": np.array(self._fail, dtype=bool).reshape(steps),
            "rewards": np.array(self._rewards, dtype=np.float32).reshape(steps),
            "obs": np.stack(self._obs),
            "env_states": _stack(self._states),
        }
        episode = {
            "episode_seed": self._reset_kwargs["seed"],
            "reset_kwargs": self._reset_kwargs,
            "control_mode": self.env.unwrapped.control_mode,
            "elapsed_steps": steps,
            "success": bool(self._success[-1]) if steps else False,
            "fail": bool(self._fail[-1]) if steps else False,
        }
        return arrays, episode

    def file_metadata(self) -> dict[str, Any]:
        """``{"env_info": ...}``: the trajectory JSON's ``env_info`` (see :func:`env_info`)."""
        return {"env_info": env_info(self, self.env_kwargs)}


def env_info(env: gym.Env, env_kwargs: dict) -> dict:
    """The ``env_info`` entry of the trajectory JSON for a controller's ManiSkill env (made with
    ``env_kwargs``; the rendering ones are left out, :func:`replay_env_kwargs`)."""
    spec_id = env.unwrapped.spec.id if env.unwrapped.spec is not None else type(env.unwrapped).__name__
    return {
        "env_id": spec_id if ":" in spec_id else ENV_ID_PREFIX + spec_id,
        "env_kwargs": replay_env_kwargs(env_kwargs),
        "max_episode_steps": _max_episode_steps(env),
    }


def _max_episode_steps(env: gym.Env) -> Optional[int]:
    """The time limit of the wrapper stack ``env`` (ManiSkill's ``TimeLimitWrapper`` holds it), or None."""
    max_steps, layer = None, env
    while max_steps is None and isinstance(layer, gym.Wrapper):
        max_steps = getattr(layer, "_max_episode_steps", None)
        layer = layer.env
    return max_steps
