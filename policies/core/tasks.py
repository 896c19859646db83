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

from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import decode, vocabulary
from policies.core.objects import OBJECT_STATE_DIM, encode_objects, split_objects
from policies.core.scene import SCENE_SIZES, Scene, checked_size, scene_of
from policies.core.state import STATE_DIM, decode_state, encode_state
from policies.core.symbolic import (  # noqa: F401 (the symbolic model's names, as this module always gave them)
    GoalDistances,
    SymbolicState,
    cubes_to_move,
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
        cube_xyz: (N, 3) initial cube centres in the table frame (m); N is the scene's size.
        cube_yaw: (N,) initial cube yaw (rad).
        slot_containers: (N,) container type code per slot (all 0 for stacking).
        stack_order: (N,) cube indices bottom to top (stacking only).
    """

    task: str
    cube_xyz: np.ndarray
    cube_yaw: np.ndarray
    slot_containers: np.ndarray
    stack_order: Optional[np.ndarray] = None

    @property
    def num_cubes(self) -> int:
        return len(self.cube_xyz)

    def goal_supports(self) -> np.ndarray:
        """(N,) target support code per cube (``policies.core.scene``)."""
        return get_task(self.task, num_cubes=self.num_cubes).goal_supports(self)

    def to_dict(self) -> dict:
        """JSON-friendly dict (lists instead of arrays), e.g. for reset kwargs in a trajectory file."""
        d = asdict(self)
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()}

    @classmethod
    def from_dict(cls, d: dict) -> "EpisodeConfig":
        order = d.get("stack_order")
        xyz = np.asarray(d["cube_xyz"], dtype=np.float64).reshape(-1, 3)
        n = len(xyz)
        return cls(
            task=d["task"],
            cube_xyz=xyz,
            cube_yaw=np.asarray(d["cube_yaw"], dtype=np.float64).reshape(n),
            slot_containers=np.asarray(d["slot_containers"], dtype=np.int64).reshape(n),
            stack_order=None if order is None else np.asarray(order, dtype=np.int64).reshape(n),
        )

    @classmethod
    def from_abstract_state(cls, state: np.ndarray) -> "EpisodeConfig":
        """The configuration that reproduces an abstract state's objects and goal (robot aside),
        from either layout (the 66-float vector or the object-centric state)."""
        s = read_scene(state)
        task = TASK_NAMES[s.task_id]
        order = None
        if task == "stack":
            scene, goal = scene_of(len(s.goal_supports)), s.goal_supports
            order = [int(np.flatnonzero(goal == scene.table)[0])]
            for _ in range(len(goal) - 1):
                order.append(int(np.flatnonzero(goal == scene.on_cube(order[-1]))[0]))
            order = np.asarray(order)
        return cls(task, s.cube_pos, s.cube_yaw, s.slot_containers.astype(np.int64), order)


def _sample_cube_xy(rng, n: int = g.NUM_CUBES, region=None, max_tries: int = 1000) -> np.ndarray:
    """(n, 2) cube centres in ``region`` (default the 3-cube spawn region), pairwise at least
    ``CUBE_MIN_SEPARATION`` apart."""
    (x_lo, x_hi), (y_lo, y_hi) = region or (g.CUBE_SPAWN_X, g.CUBE_SPAWN_Y)
    points: list[np.ndarray] = []
    for _ in range(max_tries):
        p = np.array([rng.uniform(x_lo, x_hi), rng.uniform(y_lo, y_hi)])
        if all(np.linalg.norm(p - q) >= g.CUBE_MIN_SEPARATION for q in points):
            points.append(p)
            if len(points) == n:
                return np.stack(points)
    raise RuntimeError("could not place the cubes without overlap; the spawn region is too small")


MAX_TOWER_HEIGHT = 3
"""Initial towers are at most this many cubes tall."""
TOWER_GAP = 0.001
"""Initial towers: each cube starts this far (m) above the one below it, and drops onto it."""


def _sample_wrong_towers(rng, n: int, goal, scene: Scene, max_tries: int = 1000) -> list[list[int]]:
    """The cubes in towers (each bottom to top, heights 1..``MAX_TOWER_HEIGHT``), at least one
    tower of two or more, and every such tower's top cube one that must move for ``goal`` (so the
    tower has to be taken apart, at least in part)."""
    for _ in range(max_tries):
        cubes, towers = list(rng.permutation(n)), []
        while cubes:
            draw = rng.integers if hasattr(rng, "integers") else rng.randint  # a Generator or a RandomState
            height = int(draw(1, min(MAX_TOWER_HEIGHT, len(cubes)) + 1))
            towers.append([int(c) for c in cubes[:height]])
            cubes = cubes[height:]
        stacked = [t for t in towers if len(t) > 1]
        if not stacked:
            continue
        supports = [scene.table] * n
        for tower in towers:
            for lower, upper in zip(tower[:-1], tower[1:]):
                supports[upper] = scene.on_cube(lower)
        to_move = cubes_to_move(SymbolicState(tuple(supports), -1), goal)
        if all(to_move[t[-1]] for t in stacked):
            return towers
    raise RuntimeError(f"no tower arrangement of {n} cubes needs taking apart for this goal")


# ---- symbolic state ------------------------------------------------------------------------


def symbolic_state(state: np.ndarray) -> SymbolicState:
    """Read an abstract state (either layout) as a :class:`SymbolicState` (relation tolerances
    from ``geometry``)."""
    if np.shape(state) == (OBJECT_STATE_DIM,):
        s = split_objects(state)
        return SymbolicState(tuple(int(c) for c in s.supports), s.held)
    s = decode_state(state)
    return read_symbolic_state(s.cube_pos, s.held, s.slot_has_container)


def goal_of(state: np.ndarray) -> np.ndarray:
    """(N,) the goal's support code per cube, from an abstract state of either layout."""
    return read_scene(state).goal_supports


def read_scene(state: np.ndarray):
    """An abstract state of either layout as named fields (``task_id``, ``cube_pos`` (N, 3),
    ``cube_yaw``, ``tcp_pos``, ``gripper_opening``, ``held``, ``slot_containers``,
    ``goal_supports``): ``state.DecodedState`` for the 66-float vector, ``objects.ObjectState``
    for the object-centric one."""
    return split_objects(state) if np.shape(state) == (OBJECT_STATE_DIM,) else decode_state(state)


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
    num_cubes: int = g.NUM_CUBES
    """The scene's size (``policies.core.scene``): N cubes and N slots."""
    initial_towers: bool = False
    """Start with some cubes stacked on others, in an order the goal does not want (stacking:
    towers to take apart first; sorting: cubes to unstack before they go into bins)."""
    state_layout: str = "vector"
    """The observation: "vector" (the 66-float state, 3 cubes only) or "objects"
    (``policies.core.objects``, any size)."""

    @property
    def scene(self) -> Scene:
        return scene_of(self.num_cubes)

    @property
    def paper_scene(self) -> bool:
        """The paper's scene: 3 cubes starting on the table. Its recorded demonstrations and every
        result measured on them predate the other scene sizes, so the rules added for those keep
        their old form here (sampling; ``put_down`` above a tower, ``geometry.free_table_spot``)."""
        return self.num_cubes == g.NUM_CUBES and not self.initial_towers

    @property
    def num_actions(self) -> int:
        """The size of the macro-action vocabulary, 3 N + 1."""
        return len(vocabulary(self.num_cubes))

    @property
    def observation_dim(self) -> int:
        return STATE_DIM if self.state_layout == "vector" else OBJECT_STATE_DIM

    def encode(self, cube_pos, cube_yaw, tcp_pos, gripper_opening: float, held: int, slot_containers,
               goal_supports) -> np.ndarray:
        """The abstract state in this task's layout (``policies.core.state.encode_state``'s
        arguments, for N cubes)."""
        if self.state_layout == "vector":
            return encode_state(self.task_id, cube_pos, cube_yaw, tcp_pos, gripper_opening, held, slot_containers,
                                goal_supports)
        return encode_objects(self.task_id, cube_pos, cube_yaw, tcp_pos, gripper_opening, held, slot_containers,
                              goal_supports)

    # -- sampling --
    def sample_config(self, rng) -> EpisodeConfig:
        """Sample an initial scene and goal. ``rng``: ``np.random.RandomState`` or ``Generator``.

        The 3-cube scene without towers draws exactly as it always has (same seed, same episode).
        """
        if not self.paper_scene:
            return self._sample_sized_config(rng)
        xy = _sample_cube_xy(rng)
        xyz = np.concatenate([xy, np.full((g.NUM_CUBES, 1), g.CUBE_HALF_SIZE)], 1)
        yaw = np.array([rng.uniform(-np.pi, np.pi) for _ in range(g.NUM_CUBES)])
        if self.has_containers:
            types = np.arange(1, g.NUM_CONTAINER_TYPES)  # every real container type
            slots = np.asarray(rng.permutation(types)[: g.NUM_SLOTS], dtype=np.int64)
            return EpisodeConfig(self.name, xyz, yaw, slots)
        order = np.asarray(rng.permutation(g.NUM_CUBES), dtype=np.int64)
        return EpisodeConfig(self.name, xyz, yaw, np.zeros(g.NUM_SLOTS, np.int64), order)

    def _sample_sized_config(self, rng) -> EpisodeConfig:
        """Any size, towers or not: the goal (order or containers), then the towers (each bottom
        to top), then their places on the table and each tower's yaw."""
        n, scene = self.num_cubes, self.scene
        if self.has_containers:
            slots = np.asarray(rng.permutation(np.array(scene.container_pool()))[:n], dtype=np.int64)
            order = None
        else:
            slots, order = np.zeros(n, np.int64), np.asarray(rng.permutation(n), dtype=np.int64)
        towers = [[c] for c in rng.permutation(n)]
        if self.initial_towers:
            goal = self.goal_supports(EpisodeConfig(self.name, np.zeros((n, 3)), np.zeros(n), slots, order))
            towers = _sample_wrong_towers(rng, n, goal, scene)
        xy = _sample_cube_xy(rng, len(towers), g.spawn_region(n))
        xyz, yaw = np.zeros((n, 3)), np.zeros(n)
        for (x, y), tower in zip(xy, towers):
            tower_yaw = rng.uniform(-np.pi, np.pi)
            for level, cube in enumerate(tower):
                # Square on the cube below (a cube turned against it made MuJoCo's box-box collider
                # return more contacts than it allows, a fatal error, in robosuite), 1 mm above it.
                xyz[cube] = (x, y, g.CUBE_HALF_SIZE * (1 + 2 * level) + TOWER_GAP * level)
                yaw[cube] = tower_yaw
        return EpisodeConfig(self.name, xyz, yaw, slots, order)

    def checked_config(self, config) -> EpisodeConfig:
        """``config`` (an :class:`EpisodeConfig` or its dict) as an EpisodeConfig of this task;
        ``ValueError`` if it is another task's. What every backend does with a given episode."""
        if not isinstance(config, EpisodeConfig):
            config = EpisodeConfig.from_dict(config)
        if config.task != self.name:
            raise ValueError(f"episode_config is for task {config.task!r}, this one is {self.name!r}")
        if config.num_cubes != self.num_cubes:
            raise ValueError(f"episode_config has {config.num_cubes} cubes, this task {self.num_cubes}")
        return config

    def goal_supports(self, config: EpisodeConfig) -> np.ndarray:
        """(N,) target support code per cube."""
        scene = self.scene
        goal = np.full(scene.num_cubes, scene.any, dtype=np.int64)
        if self.has_containers:
            for slot, ctype in enumerate(config.slot_containers):
                for cube in range(scene.num_cubes):
                    if scene.container_for_cube(cube) == ctype:
                        goal[cube] = scene.in_slot(slot)
        else:
            order = config.stack_order
            goal[order[0]] = scene.table
            for lower, upper in zip(order[:-1], order[1:]):
                goal[upper] = scene.on_cube(lower)
        return goal

    def initial_state(self, config: EpisodeConfig, tcp_pos=(0.0, 0.0, 0.2), gripper_opening=0.08) -> np.ndarray:
        """The abstract state of a freshly reset scene (the robot part given), in this task's layout."""
        return self.encode(config.cube_xyz, config.cube_yaw, tcp_pos, gripper_opening, -1,
                           config.slot_containers, self.goal_supports(config))

    # -- symbolic success and planning --
    def is_success(self, state: np.ndarray) -> bool:
        """Symbolic success from an abstract state: every goal relation holds and nothing is held.

        (The simulators' own success adds physical checks such as "static".)
        """
        return symbolic_goal_reached(symbolic_state(state), goal_of(state))

    def optimal_plan(self, state: np.ndarray) -> Optional[list[int]]:
        """Shortest macro-action sequence (indices) from ``state`` to the goal; None if unreachable.

        The lexicographically first of the shortest plans (``policies.core.symbolic.GoalDistances``:
        A*, ties to the lower action index, as breadth-first search gives them).
        """
        return goal_distances(self, goal_of(state)).plan(symbolic_state(state))

    def optimal_plan_length(self, state: np.ndarray) -> Optional[int]:
        return goal_distances(self, goal_of(state)).distance(symbolic_state(state))

    def inapplicable_reason(self, state: np.ndarray, action) -> Optional[str]:
        """Why ``action`` (index, name or MacroAction) cannot run from ``state``; None if it can."""
        return inapplicable_reason(self, symbolic_state(state), decode(action, self.num_cubes))

    def action_mask(self, state: np.ndarray) -> np.ndarray:
        """(num_actions,) bool by vocabulary index: True where the macro-action's preconditions
        hold in ``state`` (:meth:`inapplicable_reason` is None), the mask of a masked policy."""
        sym = symbolic_state(state)
        return np.array([inapplicable_reason(self, sym, a) is None for a in vocabulary(self.num_cubes)], dtype=bool)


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


def get_task(name: str, num_cubes=g.NUM_CUBES, initial_towers: bool = False, state_layout: Optional[str] = None) -> TaskSpec:
    """The spec of task ``name`` for a scene of ``num_cubes`` cubes (``scene.SCENE_SIZES``:
    stacking 3-6, sorting 3-5), optionally starting in towers; its observation layout is
    ``state_layout`` ("vector", the 66-float state, only for 3 cubes; "objects"; default
    "vector" for 3 cubes, "objects" beyond). ``ValueError`` for anything else. The macro-step
    limit grows with the size (16 and 20 steps at 3 cubes, in proportion beyond)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")
    num_cubes = checked_size(name, num_cubes)
    if not isinstance(initial_towers, (bool, np.bool_)):
        raise ValueError(f"initial_towers must be True or False, got {initial_towers!r}")
    layout = state_layout or ("vector" if num_cubes == g.NUM_CUBES else "objects")
    if layout not in STATE_LAYOUTS:
        raise ValueError(f"state_layout must be one of {', '.join(STATE_LAYOUTS)}, got {layout!r}")
    if layout == "vector" and num_cubes != g.NUM_CUBES:
        raise ValueError(f"the 66-float state holds 3 cubes; use state_layout='objects' for {num_cubes}")
    return _sized_task(name, num_cubes, bool(initial_towers), layout)


STATE_LAYOUTS = ("vector", "objects")


def longest_macro_step_limit(name: str) -> int:
    """The largest macro-step limit of task ``name`` over its scene sizes (stacking 6 cubes: 32,
    sorting 5: 33): the registered gym spec's ``max_episode_steps``. gymnasium's ``make`` wraps
    every env of an id, whatever its size, in a ``TimeLimit`` of that value, so it must be no
    shorter than any scene's own limit, which stays the one that truncates."""
    return max(get_task(name, n).max_macro_steps for n in SCENE_SIZES[name])


def task_size_kwargs(task: TaskSpec) -> dict:
    """The keyword arguments that make a simulator's task at ``task``'s size and start
    (``num_cubes``, ``initial_towers``, ``state_layout``), only those that differ from the
    defaults: a 3-cube task's recorded env kwargs stay what they always were."""
    base = TASKS[task.name]
    wanted = {"num_cubes": task.num_cubes, "initial_towers": task.initial_towers, "state_layout": task.state_layout}
    return {k: v for k, v in wanted.items() if v != getattr(base, k)}


@lru_cache(maxsize=None)
def _sized_task(name: str, num_cubes: int, initial_towers: bool, layout: str) -> TaskSpec:
    base = TASKS[name]
    if (num_cubes, initial_towers, layout) == (base.num_cubes, base.initial_towers, base.state_layout):
        return base
    return replace(base, num_cubes=num_cubes, initial_towers=initial_towers, state_layout=layout,
                   max_macro_steps=round(base.max_macro_steps * num_cubes / g.NUM_CUBES))

