"""Macro-level episodes and the backend-agnostic training dataset (one HDF5 file).

A :class:`MacroEpisode` is one episode seen at the level of the high-level policy: the abstract
state before every macro-action and after the last one, the macro-actions, their durations in
control steps, the sparse rewards. It is what every native demo file carries as its annotation
and what MTGC-DT and the baselines train on.

Training dataset schema (``FORMAT`` version ``VERSION``; E episodes, S macro steps in all):

    attrs   format, version, state_dim, num_actions, action_names (JSON list), qualities (JSON
            list: the codes of episodes/quality), backends (JSON list), sources (JSON list of
            the files it was made from); version 2 also state_layout ("vector" | "objects"),
            version 3 "rearrange"
    states                      (S + E, state_dim) float32  per episode length+1 abstract states
                                (66-float vector, or version 2's object-centric 349 floats, or
                                version 3's rearrangement observation, 629 floats: the camera's
                                estimate by default, ``rearrange_observation``)
    true_states                 (S + E, state_dim) float32  version 3, where recorded: the true
                                state beside each of ``states`` (the rearrangement family's
                                ``state="true"`` observation: a reference, e.g. for a true-state
                                contender on the same episodes, and what relabelling and the
                                path-efficiency distance read)
    steps/actions               (S,) int16    macro-action index in ``vocabulary(num_cubes)`` of the episode
    steps/durations             (S,) int32    control steps the macro-action took (0: inapplicable)
    steps/rewards               (S,) float32  1.0 on the step the task succeeds, else 0
    steps/primitive_success     (S,) bool
    steps/action_mask           (S, num_actions) bool  version 3, where recorded: the macro-actions
                                legal in the state before the step as its observation shows them
                                (``info["action_mask"]``), in the episode's own vocabulary, False
                                past its size
    episodes/length             (E,) int32    macro steps
    episodes/step_offset        (E,) int64    first row in steps/*
    episodes/state_offset       (E,) int64    first row in states (= step_offset + episode index)
    episodes/task_id            (E,) int8     0 stack, 1 sort, 2 rearrange
    episodes/goal               (E, 24) float32  the goal slice of the state (objects: (E, 6) goal
                                codes, -1 past the scene's cubes; rearrange: (E, 10))
    episodes/num_cubes          (E,) int8     version 2 only: the scene size (version 1: all 3)
    episodes/num_places         (E,) int8     version 3, rearrange: the scene's table places
    episodes/quality            (E,) int8     index into attrs["qualities"]
    episodes/success            (E,) bool
    episodes/optimal_plan_length (E,) int16   from the initial state; -1 if unreachable
    episodes/seed               (E,) int64    the simulator episode seed
    episodes/backend            (E,) int8     index into attrs["backends"]: where it was recorded
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from policies.core.geometry import NUM_CUBES
from policies.core.macro_actions import vocabulary
from policies.core.objects import MAX_CUBES, split_objects
from policies.core.scene import scene_of
from policies.core.state import STATE_DIM, STATE_SLICES
from policies.core.tasks import get_task, symbolic_state
from policies.core.token_layouts import layout_of_width, token_layout

FORMAT = "dthrl-macro-dataset"
VERSION = 2
READABLE_VERSIONS = (1, 2, 3)
"""Version 1: 3-cube scenes, the 66-float state (still what such data is written as).
Version 2 adds scene sizes: ``attrs["state_layout"]``, ``episodes/num_cubes``, the
object-centric states and goals. Version 3 (what a file with the rearrangement layout, true
states or action masks is written as; others stay version 1 or 2) adds those."""
REARRANGE_VERSION = 3
QUALITIES = ("expert", "suboptimal", "random")
"""Episode quality labels: the optimal plan; the expert with detours and wasted macro-actions;
uniform random exploration over the macro-action vocabulary."""
BACKEND_NAMES = ("maniskill", "robosuite", "symbolic")
"""Where an episode was recorded (a file without symbolic episodes lists the first two, as before)."""
REARRANGE_TASK_ID = 2
"""``episodes/task_id`` of the rearrangement family (``rearrange.RearrangeTask.task_id``)."""


def task_name(task_id: int) -> str:
    """The task name of an ``episodes/task_id``."""
    from policies.core.tasks import TASK_NAMES

    return "rearrange" if task_id == REARRANGE_TASK_ID else TASK_NAMES[task_id]


def file_sha256(path: str) -> str:
    """The SHA-256 (hex) of a file's bytes: what checkpoints and exports record of their dataset."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass
class MacroEpisode:
    """One episode at the macro level.

    Attributes:
        task: "stack" or "sort"; ``task_id`` its index.
        states: (M+1, state_dim) float32 abstract states before each macro-action and at the end
            (the 66-float vector, or the object-centric state of any size).
        actions: (M,) macro-action indices.
        durations: (M,) control steps each took.
        rewards: (M,) sparse rewards.
        primitive_success: (M,) whether each primitive achieved its effect.
        quality: one of ``QUALITIES``.
        success: whether the simulator reported task success at the end.
        optimal_plan_length: shortest macro-plan from ``states[0]`` (-1: unreachable).
        seed: the simulator episode seed.
        backend: where it was recorded.
        start_step: (M,) first control step of each macro-action in the native recording.
        episode_config: the scene (``EpisodeConfig.to_dict()``), enough to set it up again.
        failure_reasons: (M,) why each primitive failed ("" on success).
        true_states: (M+1, state_dim) the true state beside each of ``states`` (rearrange; None:
            not recorded).
        action_masks: (M, 2N + P + 1) bool, the observed legal macro-actions before each step
            (rearrange; None: not recorded).
    """

    task: str
    task_id: int
    states: np.ndarray
    actions: np.ndarray
    durations: np.ndarray
    rewards: np.ndarray
    primitive_success: np.ndarray
    quality: str
    success: bool
    optimal_plan_length: int
    seed: int
    backend: str
    start_step: Optional[np.ndarray] = None
    episode_config: Optional[dict] = None
    failure_reasons: list[str] = field(default_factory=list)
    true_states: Optional[np.ndarray] = None
    action_masks: Optional[np.ndarray] = None

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def state_layout(self) -> str:
        """"vector" (the 66-float state), "objects" (``policies.core.objects``) or "rearrange"
        (``policies.core.rearrange_observation``), from the states' width."""
        if self.states.shape[1] == STATE_DIM:
            return "vector"
        layout = layout_of_width(self.states.shape[1])
        if layout is None:
            raise DatasetError(f"states of {self.states.shape[1]} floats are no known layout")
        return layout.name

    @property
    def num_cubes(self) -> int:
        if self.state_layout == "vector":
            return NUM_CUBES
        return token_layout(self.state_layout).scene_size(self.states[0])[0]

    @property
    def num_places(self) -> int:
        """The rearrangement scene's table places (0 for the other layouts)."""
        return token_layout("rearrange").scene_size(self.states[0])[1] if self.state_layout == "rearrange" else 0

    @property
    def initial_towers(self) -> bool:
        """Whether the episode started in towers: a cube rests on another in its first state (a
        table start never has one, a tower start always does: ``tasks._sample_wrong_towers``)."""
        scene = scene_of(self.num_cubes)
        return any(scene.supporting_cube(code) >= 0 for code in symbolic_state(self.states[0]).supports)

    def scene_task(self):
        """The :class:`~policies.core.tasks.TaskSpec` the episode was recorded in: its task, size,
        start and state layout."""
        return get_task(self.task, self.num_cubes, self.initial_towers, self.state_layout)

    @property
    def goal(self) -> np.ndarray:
        """The goal: the 66-float state's goal slice (24,), or for the object-centric layout the
        (MAX_CUBES,) goal support codes, -1 past the scene's cubes (float32 either way)."""
        if self.state_layout == "vector":
            return self.states[0, STATE_SLICES["goal"]]
        if self.state_layout == "rearrange":
            from policies.core.rearrange_observation import MAX_CUBES as REARRANGE_CUBES
            from policies.core.rearrange_observation import read_observation

            codes = np.full(REARRANGE_CUBES, -1.0, np.float32)
            goal = read_observation(self.states[0]).goal
            codes[: len(goal)] = goal
            return codes
        codes = np.full(MAX_CUBES, -1.0, np.float32)
        goal = split_objects(self.states[0]).goal_supports
        codes[: len(goal)] = goal
        return codes


class DatasetError(ValueError):
    """A dataset file that cannot be read as what it claims to be (message is one line)."""


def _atomic_h5(path: str):
    """An h5py file at ``path + '.tmp'`` and a function that moves it into place."""
    import h5py

    tmp = f"{path}.tmp"
    handle = h5py.File(tmp, "w")

    def commit():
        handle.close()
        os.replace(tmp, path)

    return handle, commit, tmp


def write_dataset(path: str, episodes: Sequence[MacroEpisode], sources: Sequence[str] = ()) -> None:
    """Write ``episodes`` as a training dataset at ``path`` (atomically: a crash leaves no file)."""
    if not episodes:
        raise DatasetError("no episodes to write")
    layouts = {e.state_layout for e in episodes}
    if len(layouts) > 1:
        raise DatasetError("episodes of both state layouts (66-float vector and object-centric): convert them apart")
    sizes = sorted({e.num_cubes for e in episodes})
    extras = {name: [getattr(e, name) is not None for e in episodes] for name in ("true_states", "action_masks")}
    for name, has in extras.items():
        if any(has) and not all(has):
            raise DatasetError(f"some episodes have {name} and some not: write them apart")
    rearrange = layouts == {"rearrange"}
    # 3-cube vector data keep version 1, byte for byte; other sizes or the object layout are version 2;
    # the rearrangement layout, true states or masks version 3.
    if rearrange or any(all(has) for has in extras.values()):
        version = REARRANGE_VERSION
    else:
        version = 1 if layouts == {"vector"} and sizes == [NUM_CUBES] else VERSION
    largest = vocabulary(max(sizes), max(e.num_places for e in episodes)) if rearrange else vocabulary(max(sizes))
    backends = BACKEND_NAMES if any(e.backend == "symbolic" for e in episodes) else BACKEND_NAMES[:2]
    lengths = np.array([e.length for e in episodes], dtype=np.int32)
    step_offset = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    cat = lambda name, dtype: np.concatenate([np.asarray(getattr(e, name), dtype=dtype).reshape(-1) for e in episodes])
    handle, commit, tmp = _atomic_h5(path)
    try:
        a = handle.attrs
        a["format"], a["version"] = FORMAT, version
        a["state_dim"], a["num_actions"] = episodes[0].states.shape[1], len(largest)
        a["action_names"] = json.dumps([m.name for m in largest])
        if version > 1:
            a["state_layout"] = layouts.pop()
        a["qualities"], a["backends"] = json.dumps(list(QUALITIES)), json.dumps(list(backends))
        a["sources"] = json.dumps(list(sources))
        handle.create_dataset("states", data=np.concatenate([e.states for e in episodes]).astype(np.float32), compression="gzip")
        if all(extras["true_states"]):
            handle.create_dataset("true_states", data=np.concatenate([e.true_states for e in episodes]).astype(np.float32),
                                  compression="gzip")
        steps = handle.create_group("steps")
        steps["actions"] = cat("actions", np.int16)
        steps["durations"] = cat("durations", np.int32)
        steps["rewards"] = cat("rewards", np.float32)
        steps["primitive_success"] = cat("primitive_success", bool)
        if all(extras["action_masks"]):
            masks = np.zeros((int(lengths.sum()), len(largest)), bool)
            for e, at in zip(episodes, step_offset):
                m = np.asarray(e.action_masks, bool).reshape(e.length, -1)
                masks[at:at + e.length, :m.shape[1]] = m
            steps.create_dataset("action_mask", data=masks, compression="gzip")
        ep = handle.create_group("episodes")
        ep["length"], ep["step_offset"] = lengths, step_offset
        ep["state_offset"] = step_offset + np.arange(len(episodes))
        ep["task_id"] = np.array([e.task_id for e in episodes], dtype=np.int8)
        ep["goal"] = np.stack([e.goal for e in episodes]).astype(np.float32)
        ep["quality"] = np.array([QUALITIES.index(e.quality) for e in episodes], dtype=np.int8)
        ep["success"] = np.array([e.success for e in episodes], dtype=bool)
        ep["optimal_plan_length"] = np.array([e.optimal_plan_length for e in episodes], dtype=np.int16)
        ep["seed"] = np.array([e.seed for e in episodes], dtype=np.int64)
        ep["backend"] = np.array([BACKEND_NAMES.index(e.backend) for e in episodes], dtype=np.int8)
        if version > 1:
            ep["num_cubes"] = np.array([e.num_cubes for e in episodes], dtype=np.int8)
        if rearrange:
            ep["num_places"] = np.array([e.num_places for e in episodes], dtype=np.int8)
        commit()
    except BaseException:
        handle.close()
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


@dataclass
class MacroDataset:
    """A training dataset loaded into memory (arrays named as in the module docstring)."""

    states: np.ndarray
    actions: np.ndarray
    durations: np.ndarray
    rewards: np.ndarray
    primitive_success: np.ndarray
    length: np.ndarray
    step_offset: np.ndarray
    state_offset: np.ndarray
    task_id: np.ndarray
    goal: np.ndarray
    quality: np.ndarray
    success: np.ndarray
    optimal_plan_length: np.ndarray
    seed: np.ndarray
    backend: np.ndarray
    sources: list[str]
    num_cubes: Optional[np.ndarray] = None
    """(E,) each episode's scene size (all 3 in a version-1 file)."""
    state_layout: str = "vector"
    true_states: Optional[np.ndarray] = None
    """(S + E, state_dim) the true state beside each of ``states`` (version 3, where recorded)."""
    action_mask: Optional[np.ndarray] = None
    """(S, num_actions) bool, the observed legal macro-actions before each step (version 3, where recorded)."""
    num_places: Optional[np.ndarray] = None
    """(E,) the rearrangement scenes' table places."""

    def __post_init__(self):
        if self.num_cubes is None:
            self.num_cubes = np.full(len(self.length), NUM_CUBES, np.int8)

    def __len__(self) -> int:
        return len(self.length)

    def episode(self, i: int) -> MacroEpisode:
        """Episode ``i`` as a :class:`MacroEpisode`."""
        s0, n = int(self.step_offset[i]), int(self.length[i])
        z0 = int(self.state_offset[i])
        masks = None
        if self.action_mask is not None:
            width = (2 * int(self.num_cubes[i]) + (int(self.num_places[i]) if self.num_places is not None
                                                    else int(self.num_cubes[i])) + 1)
            masks = self.action_mask[s0 : s0 + n, :width]
        return MacroEpisode(
            task=task_name(int(self.task_id[i])),
            task_id=int(self.task_id[i]),
            states=self.states[z0 : z0 + n + 1],
            actions=self.actions[s0 : s0 + n].astype(np.int64),
            durations=self.durations[s0 : s0 + n],
            rewards=self.rewards[s0 : s0 + n],
            primitive_success=self.primitive_success[s0 : s0 + n],
            quality=QUALITIES[int(self.quality[i])],
            success=bool(self.success[i]),
            optimal_plan_length=int(self.optimal_plan_length[i]),
            seed=int(self.seed[i]),
            backend=BACKEND_NAMES[int(self.backend[i])],
            true_states=None if self.true_states is None else self.true_states[z0 : z0 + n + 1],
            action_masks=masks,
        )

    def episodes(self) -> list[MacroEpisode]:
        return [self.episode(i) for i in range(len(self))]


def is_dataset(handle) -> bool:
    """Whether an open h5py file is a training dataset."""
    return handle.attrs.get("format") == FORMAT


def load_dataset(path: str) -> MacroDataset:
    """Read a training dataset written by :func:`write_dataset`."""
    import h5py

    if not os.path.exists(path):
        raise DatasetError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            if not is_dataset(f):
                raise DatasetError(f"{path}: not a DT-HRL training dataset (convert a demo file with `dthrl convert`)")
            if int(f.attrs["version"]) not in READABLE_VERSIONS:
                raise DatasetError(f"{path}: dataset version {f.attrs['version']}, this code reads "
                                   f"{', '.join(map(str, READABLE_VERSIONS))}")
            steps, ep = f["steps"], f["episodes"]
            return MacroDataset(
                states=f["states"][:],
                sources=json.loads(f.attrs["sources"]),
                num_cubes=ep["num_cubes"][:] if "num_cubes" in ep else None,
                state_layout=str(f.attrs.get("state_layout", "vector")),
                true_states=f["true_states"][:] if "true_states" in f else None,
                action_mask=steps["action_mask"][:] if "action_mask" in steps else None,
                num_places=ep["num_places"][:] if "num_places" in ep else None,
                **{k: steps[k][:] for k in ("actions", "durations", "rewards", "primitive_success")},
                **{k: ep[k][:] for k in ("length", "step_offset", "state_offset", "task_id", "goal", "quality",
                                         "success", "optimal_plan_length", "seed", "backend")},
            )
    except (OSError, KeyError) as exc:
        raise DatasetError(f"{path}: unreadable training dataset ({str(exc).splitlines()[0]})") from None
