"""Low-level recording in robosuite's ``demo.hdf5`` layout (the one robomimic reads).

    demo.hdf5  data.attrs: env (robosuite env name),
                           env_info (JSON {"env_name", **kwargs} as robosuite's scripts expect, less
                               the kwargs its playback script passes itself: ``PLAYBACK_KWARGS``),
                           env_args (JSON {"env_name", "type": 1, "env_kwargs"} as robomimic expects;
                               env_kwargs: every kwarg the env was made with),
                           total (control steps in all demos), date, time, repository_version
               data/demo_<i>/states       (T, D) float64  sim.get_state().flatten() BEFORE action t
               data/demo_<i>/actions      (T, 8) float64  absolute JOINT_POSITION actions (7 joint
                                                          targets, gripper); (T, 7) absolute OSC_POSE
                                                          (world frame) on the old path
               data/demo_<i>/rewards      (T,) float64    sparse reward after action t
               data/demo_<i>/dones        (T,) int64      1 on the episode's last step
               data/demo_<i>/obs/<key>    (T, ...)        low-dimensional observations before action t
               data/demo_<i>/next_obs/<key>  (T, ...)     the same after action t
               data/demo_<i>/final_state  (D,) float64    the state after the last action (ours)
               data/demo_<i>.attrs: model_file (MJCF XML, ``sim.model.get_xml()``), num_samples (T),
                           ep_meta (JSON of ``env.get_ep_meta()`` after the reset, plus the
                           collection's ``seed``; robosuite 1.5's per-episode metadata key)
               mask/train, mask/valid     demo names of a 90/10 split (robomimic's filter keys)

The episode travels twice: in ``ep_meta`` (``env.set_ep_meta(meta)`` before ``reset()``
reproduces it) and inside ``model_file`` (the ``dthrl_episode`` record of
``robosuite_dthrl.tasks.base``), so that robosuite's own playback (``reset()``,
``reset_from_xml_string(model_file)``, ``sim.reset()``, then ``sim.set_state_from_flattened`` per
state) restores the goal and the bins' slots along with the physical state.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import robosuite

from policies.core.recording import EpisodeRecorder

ROBOSUITE_ENV_TYPE = 1
"""robomimic's ``EnvType.ROBOSUITE_TYPE``."""
PLAYBACK_KWARGS = ("has_renderer", "has_offscreen_renderer", "ignore_done", "use_camera_obs", "reward_shaping",
                   "control_freq")
"""The ``robosuite.make`` kwargs that robosuite's ``playback_demonstrations_from_hdf5.py`` passes
beside ``**env_info`` (so ``env_info`` must not hold them)."""


def low_dim_obs(obs: dict) -> dict[str, np.ndarray]:
    """The per-quantity low-dimensional entries of a robosuite observation dict (no images and
    no ``*-state`` concatenations)."""
    return {k: np.asarray(v) for k, v in obs.items() if not k.endswith("-state") and np.ndim(v) <= 1}


def _stack(frames: list[dict]) -> dict[str, np.ndarray]:
    return {k: np.stack([f[k] for f in frames]) for k in frames[0]} if frames else {}


class RobosuiteRecorder(EpisodeRecorder):
    """Records every control step of a robosuite env, one episode at a time.

    The controller calls ``start(obs, ...)`` after each reset and steps through ``step(action)``;
    ``take()`` returns the episode as arrays in the layout of ``data/demo_<i>``;
    ``file_metadata()`` the ``data`` attributes.

    Args:
        env: the robosuite task env.
        env_name: its robosuite registry name (default: its class name, which robosuite registers).
        env_kwargs: the ``robosuite.make`` keyword arguments it was made with.
    """

    def __init__(self, env, env_name: Optional[str] = None, env_kwargs: Optional[dict] = None):
        self.env = env
        self.env_name = env_name or type(env).__name__
        self.env_kwargs = dict(env_kwargs or {})
        self._clear()
        self._meta: dict[str, Any] = {}

    def _clear(self) -> None:
        self._states: list[np.ndarray] = []
        self._actions: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._obs: list[dict] = []

    def start(self, obs: dict, seed: Optional[int], episode_config: dict) -> None:
        """Begin an episode after ``env.reset()``; its ``ep_meta`` is ``env.get_ep_meta()`` (which
        holds ``episode_config``) plus ``seed``."""
        self._clear()
        self._obs.append(low_dim_obs(obs))
        self._meta = {**self.env.get_ep_meta(), "seed": seed}

    def step(self, action: np.ndarray):
        self._states.append(np.array(self.env.sim.get_state().flatten()))
        out = self.env.step(action)
        self._actions.append(np.asarray(action, dtype=np.float64))
        self._rewards.append(float(out[1]))
        self._obs.append(low_dim_obs(out[0]))
        return out

    @property
    def num_steps(self) -> int:
        return len(self._actions)

    def take(self, truncated_at_end: bool = False) -> tuple[dict, dict]:
        """(arrays, attrs): the datasets of ``data/demo_<i>`` and its attributes.

        ``truncated_at_end`` is ignored: the layout has no truncation flag (``dones`` marks the
        last step of every demo)."""
        steps = self.num_steps
        dones = np.zeros(steps, dtype=np.int64)
        if steps:
            dones[-1] = 1
        state_dim = len(self.env.sim.get_state().flatten())
        arrays = {
            "states": np.array(self._states, dtype=np.float64).reshape(steps, state_dim),
            "actions": np.array(self._actions, dtype=np.float64).reshape(steps, -1),
            "rewards": np.array(self._rewards, dtype=np.float64).reshape(steps),
            "dones": dones,
            "obs": _stack(self._obs[:-1]),
            "next_obs": _stack(self._obs[1:]),
            "final_state": np.array(self.env.sim.get_state().flatten()),
        }
        attrs = {
            "model_file": self.env.sim.model.get_xml(),
            "num_samples": steps,
            "ep_meta": self._meta,
            "success": bool(self._rewards[-1] > 0) if steps else False,
        }
        return arrays, attrs

    def file_metadata(self) -> dict[str, Any]:
        """The ``data`` attributes (see :func:`env_metadata`)."""
        return env_metadata(self.env_name, self.env_kwargs)


def env_metadata(env_name: str, env_kwargs: dict) -> dict[str, Any]:
    """The ``data`` attributes robosuite and robomimic read (JSON-encoded where they expect it)."""
    return {
        "env": env_name,
        "env_info": {"env_name": env_name, **{k: v for k, v in env_kwargs.items() if k not in PLAYBACK_KWARGS}},
        "env_args": {"env_name": env_name, "type": ROBOSUITE_ENV_TYPE, "env_kwargs": env_kwargs},
        "repository_version": robosuite.__version__,
    }
