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

import json
from typing import Any, Callable, Optional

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

    def record_stepped(self, action: np.ndarray, lean_step: Callable[..., None]) -> None:
        """Record a control step of ``action`` run by the primitive controller's lean inner loop
        (``lean_step(action, after_substep)``, the physics and the step count): the state before it,
        then what ``env.step`` would have returned, computed as robosuite's ``MujocoEnv.step``
        computes it (the observables updated after every physics substep, since each samples on its
        own clock, then ``_post_action``'s reward and the observations), so that the file is the one
        ``env.step`` would have recorded, byte for byte. Every sensor reads the simulation, not the
        robot's proprioceptive history the lean loop leaves alone."""
        env = self.env
        self._states.append(np.array(env.sim.get_state().flatten()))
        lean_step(action, env._update_observables)
        reward, _, _ = env._post_action(action)
        self._actions.append(np.asarray(action, dtype=np.float64))
        self._rewards.append(float(reward))
        self._obs.append(low_dim_obs(env._get_observations()))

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


class RearrangeRecorder(RobosuiteRecorder):
    """:class:`RobosuiteRecorder` plus the rearrangement family's record of each macro step, taken
    as the group ``data/demo_<i>/rearrange`` (robosuite's playback and robomimic read the other
    datasets and leave it alone). With M macro steps, N cubes and C perception cameras:

        action            (M,) int64     macro-action index (``attrs["vocabulary"]`` names them)
        start_step        (M,) int64     the control step the macro step began at (an index into
        end_step          (M,) int64     ``states``: the state before its first action), and its end
        primitive_success (M,) bool
        injected          (M,) bool      the failure was injected (``failure_probs``), not physical
        disturbed         (M, N) bool    other cubes whose support the step changed
                                         (``rearrange.disturbed_cubes``, read from the poses)
        frame_step        (M+1,) int64   the control step each observation below was taken at
                                         (``states[k]``; ``final_state`` for k = T): the reset, then
                                         the end of each macro step
        observed_state    (M+1, D) float32  what the policy was given (``abstract_state()``: the
                                         camera estimate, or the truth where ``state`` is "true")
        true_state        (M+1, D) float32  the same observation in its ``true`` setting
        true_supports     (M+1, N) int64 each cube's support code read from the poses
        failure_reason    (M,) bytes     "" on success
        vocabulary        (2N + P + 1,) bytes  the macro-actions' names, by index
        setting           () bytes       JSON {"state" ("true" or "camera"), "perception" (the
                                         noise grade), "num_cubes", "num_places"}
        camera/names (C,), size (2,), intrinsic (C, 3, 3), cam_to_table (C, 4, 4)
                                         the perception cameras (fixed in the world): with the
                                         state at ``frame_step`` they re-render each frame exactly

    Everything is a dataset of the episode's arrays (no attributes), so it travels wherever the
    arrays go (``demos.native``'s part files and assembly copy them whole).
    """

    def __init__(self, env, env_name: Optional[str] = None, env_kwargs: Optional[dict] = None,
                 setting: Optional[dict] = None):
        super().__init__(env, env_name, env_kwargs)
        self.setting = dict(setting or {})
        self._frames: list[tuple[int, np.ndarray, np.ndarray, tuple]] = []
        self._steps: list[tuple] = []

    def start(self, obs: dict, seed: Optional[int], episode_config: dict) -> None:
        super().start(obs, seed, episode_config)
        self._frames, self._steps = [], []

    def observe(self, observed: np.ndarray, true: np.ndarray, supports) -> None:
        """The observation now (after the reset, then after each macro step)."""
        self._frames.append((self.num_steps, np.asarray(observed, np.float32).copy(),
                             np.asarray(true, np.float32).copy(), tuple(int(s) for s in supports)))

    def macro_step(self, action: int, start_step: int, success: bool, injected: bool, reason: Optional[str],
                   disturbed) -> None:
        """One macro step just executed (call :meth:`observe` after it)."""
        self._steps.append((int(action), int(start_step), self.num_steps, bool(success), bool(injected), reason or "",
                            tuple(int(c) for c in disturbed)))

    def take(self, truncated_at_end: bool = False) -> tuple[dict, dict]:
        arrays, attrs = super().take(truncated_at_end)
        n = len(self._frames[0][3]) if self._frames else 0
        disturbed = np.zeros((len(self._steps), n), dtype=bool)
        for m, step in enumerate(self._steps):
            disturbed[m, list(step[6])] = True
        column = lambda k, dtype: np.array([s[k] for s in self._steps], dtype=dtype)  # noqa: E731
        record = {
            "action": column(0, np.int64), "start_step": column(1, np.int64), "end_step": column(2, np.int64),
            "primitive_success": column(3, bool), "injected": column(4, bool), "disturbed": disturbed,
            "frame_step": np.array([f[0] for f in self._frames], dtype=np.int64),
            "observed_state": np.stack([f[1] for f in self._frames]),
            "true_state": np.stack([f[2] for f in self._frames]),
            "true_supports": np.array([f[3] for f in self._frames], dtype=np.int64).reshape(len(self._frames), n),
            "failure_reason": np.array([s[5].encode() for s in self._steps], dtype="S"),
            "vocabulary": np.array([name.encode() for name in self.setting.get("vocabulary", ())], dtype="S"),
            "setting": np.bytes_(json.dumps({k: v for k, v in self.setting.items() if k not in ("camera", "vocabulary")})),
            "camera": dict(self.setting.get("camera", {})),
        }
        arrays["rearrange"] = record
        return arrays, attrs


def write_demo_file(path: str, file_meta: dict[str, Any], demos: list[tuple[dict, dict]]) -> None:
    """Write recorded episodes (``take()``'s ``(arrays, attrs)``, in order) as a robosuite
    ``demo.hdf5`` at ``path`` (layout in the module docstring; nested dicts become groups; attrs
    that are dicts or lists are stored as JSON). The collection pipeline (``demos.native``)
    writes the same layout from part files."""
    import datetime

    import h5py

    def write_tree(group, tree: dict) -> None:
        for key, value in tree.items():
            if isinstance(value, dict):
                write_tree(group.create_group(key), value)
            else:
                value = np.asarray(value)  # big per-step arrays gzipped, as demos.native does (transparent to h5py)
                group.create_dataset(key, data=value, compression="gzip" if value.size > 4096 else None)

    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        total = 0
        for i, (arrays, attrs) in enumerate(demos):
            grp = data.create_group(f"demo_{i}")
            write_tree(grp, arrays)
            for key, value in attrs.items():
                grp.attrs[key] = json.dumps(value) if isinstance(value, (dict, list)) else value
            total += int(attrs["num_samples"])
        for key, value in file_meta.items():
            data.attrs[key] = json.dumps(value) if isinstance(value, dict) else value
        now = datetime.datetime.now()
        data.attrs["total"] = total
        data.attrs["date"], data.attrs["time"] = now.strftime("%m-%d-%Y"), now.strftime("%H:%M:%S")
        names = np.array([f"demo_{i}".encode() for i in range(len(demos))], dtype="S")
        f.create_group("mask")["train"] = names
