"""The two task specs, backend-agnostic: episode sampling, goals, symbolic state, success, optimal plan.

- ``stack`` (Sequential Stacking): three cubes at random non-overlapping spots, a random target
  order (bottom to top). Goal: order[0] on the table, order[1] on order[0], order[2] on order[1].
- ``sort`` (Spatial Sorting): three fixed slots hold three distinct containers drawn from
  red, green, blue, brown, black; each cube whose colour-matching container is present must lie
  inside it; the others (and the distractor bins) carry no requirement.

The symbolic layer reads an abstract state (``policies.core.state``) as "which cube rests on what"
(the model itself, for any scene size, and its A* planner: ``policies.core.symbolic``). The same
precondition check is used by every backend's primitive controller, so planner and simulator agree
on what is applicable.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import decode
from policies.core.state import decode_state, encode_state
from policies.core.symbolic import (  # noqa: F401 (the symbolic model's names, as this module always gave them)
    GoalDistances,
    SymbolicState,
    goal_levels,
    inapplicable_reason,
    moves_needed,
    read_symbolic_state,
    symbolic_goal_reached,
    symbolic_transition,
)

# ---- episode configurations ----------------------------------------------------------------


@dataclass
class EpisodeConfig:
    """Everything that defines an episode's initial scene and goal (what a reset samples).

    Attributes:
        task: "stack" or "sort".
        cube_xyz: (3, 3) initial cube centres in the table frame (m).
        cube_yaw: (3,) initial cube yaw (rad).
        slot_containers: (3,) container type code per slot (all 0 for stacking).
        stack_order: (3,) cube indices bottom to top (stacking only).
    """

    task: str
    cube_xyz: np.ndarray
    cube_yaw: np.ndarray
    slot_containers: np.ndarray
    stack_order: Optional[np.ndarray] = None

    def goal_supports(self) -> np.ndarray:
        """(3,) target support code per cube (see ``geometry.SUPPORT_*``)."""
        return TASKS[self.task].goal_supports(self)

    def to_dict(self) -> dict:
        """JSON-friendly dict (lists instead of arrays), e.g. for reset kwargs in a trajectory file."""
        d = asdict(self)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "EpisodeConfig":
        order = d.get("stack_order")
        return cls(
            task=d["task"],
            cube_xyz=np.asarray(d["cube_xyz"], dtype=np.float64).reshape(g.NUM_CUBES, 3),
            cube_yaw=np.asarray(d["cube_yaw"], dtype=np.float64).reshape(g.NUM_CUBES),
            slot_containers=np.asarray(d["slot_containers"], dtype=np.int64).reshape(g.NUM_SLOTS),
            stack_order=None if order is None else np.asarray(order, dtype=np.int64).reshape(g.NUM_CUBES),
        )

    @classmethod
    def from_abstract_state(cls, state: np.ndarray) -> "EpisodeConfig":
        """The configuration that reproduces an abstract state's objects and goal (robot aside)."""
        s = decode_state(state)
        task = TASK_NAMES[s.task_id]
        order = None
        if task == "stack":
            goal = s.goal_supports
            bottom = int(np.flatnonzero(goal == g.SUPPORT_TABLE)[0])
            order = [bottom]
            for _ in range(g.NUM_CUBES - 1):
                order.append(int(np.flatnonzero(goal == g.SUPPORT_ON_CUBE + order[-1])[0]))
            order = np.asarray(order)
        return cls(task, s.cube_pos, s.cube_yaw, s.slot_containers.astype(np.int64), order)


def _sample_cube_xy(rng, n: int = g.NUM_CUBES, max_tries: int = 1000) -> np.ndarray:
    """(n, 2) cube centres in the spawn region, pairwise at least ``CUBE_MIN_SEPARATION`` apart."""
    (x_lo, x_hi), (y_lo, y_hi) = g.CUBE_SPAWN_X, g.CUBE_SPAWN_Y
    points: list[np.ndarray] = []
    for _ in range(max_tries):
        p = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
        if all(np.linalg.norm(p - q) >= g.CUBE_MIN_SEPARATION for q in points):
            points.append(p)
            if len(points) == n:
                return np.stack(points)
    raise RuntimeError("could not place the cubes without overlap; the spawn region is too small")


# ---- symbolic state ------------------------------------------------------------------------


def symbolic_state(state: np.ndarray) -> SymbolicState:
    """Read an abstract state as a :class:`SymbolicState` (relation tolerances from ``geometry``)."""
    s = decode_state(state)
    return read_symbolic_state(s.cube_pos, s.held, s.slot_has_container)


# ---- task specs ----------------------------------------------------------------------------


@dataclass(frozen=True)
class TaskSpec:
    """What defines a task, independent of any simulator."""

    name: str
    task_id: int
    gym_id: str
    maniskill_id: str
    robosuite_name: str
    has_containers: bool
    max_macro_steps: int
    description: str = field(default="", compare=False)

    # -- sampling --
    def sample_config(self, rng) -> EpisodeConfig:
        """Sample an initial scene and goal. ``rng``: ``np.random.RandomState`` or ``Generator``."""
        xy = _sample_cube_xy(rng)
        xyz = np.concatenate([xy, np.full((g.NUM_CUBES, 1), g.CUBE_HALF_SIZE)], 1)
        yaw = np.array([rng.uniform(-np.pi, np.pi) for _ in range(g.NUM_CUBES)])
        if self.has_containers:
            types = np.arange(1, g.NUM_CONTAINER_TYPES)  # every real container type
            slots = np.asarray(rng.permutation(types)[: g.NUM_SLOTS], dtype=np.int64)
            return EpisodeConfig(self.name, xyz, yaw, slots)
        order = np.asarray(rng.permutation(g.NUM_CUBES), dtype=np.int64)
        return EpisodeConfig(self.name, xyz, yaw, np.zeros(g.NUM_SLOTS, np.int64), order)

    def checked_config(self, config) -> EpisodeConfig:
        """``config`` (an :class:`EpisodeConfig` or its dict) as an EpisodeConfig of this task;
        ``ValueError`` if it is another task's. What every backend does with a given episode."""
        if not isinstance(config, EpisodeConfig):
            config = EpisodeConfig.from_dict(config)
        if config.task != self.name:
            raise ValueError(f"episode_config is for task {config.task!r}, this one is {self.name!r}")
        return config

    def goal_supports(self, config: EpisodeConfig) -> np.ndarray:
        """(3,) target support code per cube."""
        goal = np.full(g.NUM_CUBES, g.SUPPORT_ANY, dtype=np.int64)
        if self.has_containers:
            for slot, ctype in enumerate(config.slot_containers):
                for cube in range(g.NUM_CUBES):
                    if g.container_for_cube(cube) == ctype:
                        goal[cube] = g.SUPPORT_IN_SLOT + slot
        else:
            order = config.stack_order
            goal[order[0]] = g.SUPPORT_TABLE
            for lower, upper in zip(order[:-1], order[1:]):
                goal[upper] = g.SUPPORT_ON_CUBE + lower
        return goal

    def initial_state(self, config: EpisodeConfig, tcp_pos=(0.0, 0.0, 0.2), gripper_opening=0.08) -> np.ndarray:
        """The abstract state of a freshly reset scene (the robot part given)."""
        return encode_state(
            self.task_id, config.cube_xyz, config.cube_yaw, tcp_pos, gripper_opening, -1,
            config.slot_containers, self.goal_supports(config),
        )

    # -- symbolic success and planning --
    def is_success(self, state: np.ndarray) -> bool:
        """Symbolic success from an abstract state: every goal relation holds and nothing is held.

        (The simulators' own success adds physical checks such as "static".)
        """
        s = decode_state(state)
        return symbolic_goal_reached(symbolic_state(state), s.goal_supports)

    def optimal_plan(self, state: np.ndarray) -> Optional[list[int]]:
        """Shortest macro-action sequence (indices) from ``state`` to the goal; None if unreachable.

        The lexicographically first of the shortest plans (``policies.core.symbolic.GoalDistances``:
        A*, ties to the lower action index, as breadth-first search gives them).
        """
        return goal_distances(self, decode_state(state).goal_supports).plan(symbolic_state(state))

    def optimal_plan_length(self, state: np.ndarray) -> Optional[int]:
        return goal_distances(self, decode_state(state).goal_supports).distance(symbolic_state(state))

    def inapplicable_reason(self, state: np.ndarray, action) -> Optional[str]:
        """Why ``action`` (index, name or MacroAction) cannot run from ``state``; None if it can."""
        return inapplicable_reason(self, symbolic_state(state), decode(action))


STACK = TaskSpec(
    name="stack", task_id=0, gym_id="DTHRL-Stack-v0", maniskill_id="StackCubeSequence-v1",
    robosuite_name="StackCubeSequence", has_containers=False, max_macro_steps=16,
    description="Stack the red, green and blue cubes in a sampled order (bottom to top).",
)
SORT = TaskSpec(
    name="sort", task_id=1, gym_id="DTHRL-Sort-v0", maniskill_id="SpatialSort-v1",
    robosuite_name="SpatialSort", has_containers=True, max_macro_steps=20,
    description="Put each cube into the container of its colour, where one is present; ignore distractors.",
)
TASKS: dict[str, TaskSpec] = {STACK.name: STACK, SORT.name: SORT}
TASK_NAMES = tuple(t.name for t in sorted(TASKS.values(), key=lambda t: t.task_id))


@lru_cache(maxsize=1024)
def _goal_distances(task: TaskSpec, goal: tuple[int, ...]) -> GoalDistances:
    return GoalDistances(task, goal)


def goal_distances(task: TaskSpec, goal_supports) -> GoalDistances:
    """The planner of ``task`` for one goal ((N,) support codes), cached: an expert replanning
    after every macro-action, or a dataset's detours, reuse every distance found before."""
    return _goal_distances(task, tuple(int(c) for c in goal_supports))


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    return TASKS[name]

