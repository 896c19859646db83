"""The two task specs, backend-agnostic: episode sampling, goals, symbolic state, success, optimal plan.

- ``stack`` (Sequential Stacking): three cubes at random non-overlapping spots, a random target
  order (bottom to top). Goal: order[0] on the table, order[1] on order[0], order[2] on order[1].
- ``sort`` (Spatial Sorting): three fixed slots hold three distinct containers drawn from
  red, green, blue, brown, black; each cube whose colour-matching container is present must lie
  inside it; the others (and the distractor bins) carry no requirement.

The symbolic layer reads an abstract state (``policies.core.state``) as "which cube rests on what",
checks a macro-action's preconditions and finds the shortest macro-plan by breadth-first search
over the (tiny) symbolic state space. The same precondition check is used by every backend's
primitive controller, so planner and simulator agree on what is applicable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import asdict, dataclass, field
from typing import Optional, Sequence

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import PICK, PLACE_IN, PLACE_ON, PUT_DOWN, VOCABULARY, MacroAction, decode
from policies.core.state import decode_state, encode_state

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


@dataclass(frozen=True)
class SymbolicState:
    """Discrete view of a scene: what each cube rests on, and which cube the gripper holds."""

    supports: tuple[int, ...]  # per cube: SUPPORT_TABLE, SUPPORT_ON_CUBE + j, SUPPORT_IN_SLOT + k, HELD or OFF
    held: int  # -1 if the gripper is empty

    def is_clear(self, cube: int) -> bool:
        """Nothing rests on ``cube``."""
        return all(s != g.SUPPORT_ON_CUBE + cube for s in self.supports)

    def slot_free(self, slot: int) -> bool:
        return all(s != g.SUPPORT_IN_SLOT + slot for s in self.supports)


def symbolic_state(state: np.ndarray) -> SymbolicState:
    """Read an abstract state as a :class:`SymbolicState` (relation tolerances from ``geometry``)."""
    s = decode_state(state)
    rel = g.relation_matrix(s.cube_pos, s.slot_has_container)  # (3, 8)
    supports = []
    for i in range(g.NUM_CUBES):
        if i == s.held:
            supports.append(g.SUPPORT_HELD)
            continue
        # Priority: inside a bin, then on a cube, then on the table.
        order = list(range(g.SUPPORT_IN_SLOT, g.SUPPORT_ANY)) + list(range(g.SUPPORT_ON_CUBE, g.SUPPORT_IN_SLOT)) + [g.SUPPORT_TABLE]
        code = next((c for c in order if rel[i, c] and c != g.SUPPORT_ON_CUBE + i), g.SUPPORT_OFF)
        supports.append(code)
    return SymbolicState(tuple(supports), s.held)


def inapplicable_reason(task: "TaskSpec", sym: SymbolicState, action: MacroAction) -> Optional[str]:
    """Why ``action`` cannot run in ``sym``, or None if its preconditions hold.

    The single definition of preconditions: the planner's transitions and every backend's
    primitives use it.
    """
    if action.primitive == PICK:
        if sym.held >= 0:
            return "already holding a cube"
        if sym.supports[action.target] == g.SUPPORT_OFF:
            return "target cube is not graspable (fallen or off the table)"
        if not sym.is_clear(action.target):
            return "target cube is not clear (another cube rests on it)"
        return None
    if sym.held < 0:
        return "not holding a cube"
    if action.primitive == PLACE_ON:
        if action.target == sym.held:
            return "cannot place a cube on itself"
        if sym.supports[action.target] in (g.SUPPORT_OFF,):
            return "target cube is not a stable support"
        if not sym.is_clear(action.target):
            return "target cube is not clear"
        return None
    if action.primitive == PLACE_IN:
        if not task.has_containers:
            return "this task has no containers"
        if not sym.slot_free(action.target):
            return "slot is already occupied"
        return None
    return None  # put_down: always possible while holding


def symbolic_transition(sym: SymbolicState, action: MacroAction) -> SymbolicState:
    """The symbolic effect of an applicable action (what the primitive is meant to achieve)."""
    supports = list(sym.supports)
    if action.primitive == PICK:
        supports[action.target] = g.SUPPORT_HELD
        return SymbolicState(tuple(supports), action.target)
    supports[sym.held] = {
        PLACE_ON: g.SUPPORT_ON_CUBE + action.target,
        PLACE_IN: g.SUPPORT_IN_SLOT + action.target,
        PUT_DOWN: g.SUPPORT_TABLE,
    }[action.primitive]
    return SymbolicState(tuple(supports), -1)


def goal_levels(goal_supports: Sequence[int]) -> np.ndarray:
    """(3,) level of each cube in its goal tower (0 for a cube whose goal is not on a cube):
    the order in which goals can be met bottom-up."""
    levels = np.zeros(len(goal_supports), dtype=np.int64)
    for _ in range(len(goal_supports)):
        for i, code in enumerate(goal_supports):
            if g.SUPPORT_ON_CUBE <= code < g.SUPPORT_IN_SLOT:
                levels[i] = levels[code - g.SUPPORT_ON_CUBE] + 1
    return levels


def symbolic_goal_reached(sym: SymbolicState, goal_supports: Sequence[int]) -> bool:
    return sym.held < 0 and all(gs == g.SUPPORT_ANY or s == gs for s, gs in zip(sym.supports, goal_supports))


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

        Breadth-first search over symbolic states; ties go to the lower action index.
        """
        start = symbolic_state(state)
        goal = decode_state(state).goal_supports
        if symbolic_goal_reached(start, goal):
            return []
        parents: dict[SymbolicState, tuple[SymbolicState, int]] = {start: (start, -1)}
        frontier = deque([start])
        while frontier:
            sym = frontier.popleft()
            for action in VOCABULARY:
                if inapplicable_reason(self, sym, action) is not None:
                    continue
                nxt = symbolic_transition(sym, action)
                if nxt in parents:
                    continue
                parents[nxt] = (sym, action.index)
                if symbolic_goal_reached(nxt, goal):
                    plan = []
                    while nxt != start:
                        nxt, a = parents[nxt]
                        plan.append(a)
                    return plan[::-1]
                frontier.append(nxt)
        return None

    def optimal_plan_length(self, state: np.ndarray) -> Optional[int]:
        plan = self.optimal_plan(state)
        return None if plan is None else len(plan)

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


def get_task(name: str) -> TaskSpec:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    return TASKS[name]

