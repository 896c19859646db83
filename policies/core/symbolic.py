"""The tasks' symbolic model, for a scene of any size: states, preconditions, effects, goals, and
the optimal planner.

A :class:`SymbolicState` says what each cube rests on (a support code of its scene,
``policies.core.scene``) and which cube the gripper holds. :func:`inapplicable_reason` is the
single definition of preconditions (the planner and every backend's primitives use it);
:func:`symbolic_transition` is the effect a primitive is meant to achieve.

The planner (:class:`GoalDistances`) finds shortest macro-plans with A* and an admissible,
consistent heuristic (:func:`moves_needed`): every cube that must still move costs a pick and a
place, a held cube a place. Its plan is the lexicographically first of the shortest plans (at each
step the lowest-index action that stays on a shortest path), which is exactly what breadth-first
search with ties to the lower index returns: the 3-cube plans are the ones the BFS planner made.
Distances are cached per goal, so an expert that replans after every macro-action pays for each
state once.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from policies.core import geometry as g
from policies.core.macro_actions import PICK, PLACE_IN, PLACE_ON, MacroAction, vocabulary
from policies.core.scene import Scene, scene_of


@dataclass(frozen=True)
class SymbolicState:
    """Discrete view of a scene: what each cube rests on, and which cube the gripper holds."""

    supports: tuple[int, ...]
    """Per cube: a support code of the scene (table, on cube j, in slot k), held or off."""
    held: int  # -1 if the gripper is empty

    @property
    def scene(self) -> Scene:
        return scene_of(len(self.supports))

    def is_clear(self, cube: int) -> bool:
        """Nothing rests on ``cube``."""
        code = self.scene.on_cube(cube)
        return all(s != code for s in self.supports)

    def slot_free(self, slot: int) -> bool:
        code = self.scene.in_slot(slot)
        return all(s != code for s in self.supports)


def read_symbolic_state(cube_pos: np.ndarray, held: int, slot_has_container, slot_xy=None) -> SymbolicState:
    """The symbolic state of a scene from its cube centres ((N, 3), m), the held cube (-1: none)
    and which of its N slots hold a bin ((N,) bool; ``slot_xy``: their centres, default
    ``geometry.slots_xy(N)``). A cube's support, by priority: inside a bin, on a cube, on the
    table, else off (relation tolerances from ``geometry``)."""
    scene = scene_of(len(cube_pos))
    rel = g.relation_matrix(np.asarray(cube_pos, np.float64), np.asarray(slot_has_container, bool),
                            g.slots_xy(scene.num_slots) if slot_xy is None else slot_xy)
    priority = ([scene.in_slot(k) for k in range(scene.num_slots)] + [scene.on_cube(j) for j in range(scene.num_cubes)]
                + [scene.table])
    supports = []
    for i in range(scene.num_cubes):
        if i == held:
            supports.append(scene.held)
            continue
        supports.append(next((c for c in priority if rel[i, c] and c != scene.on_cube(i)), scene.off))
    return SymbolicState(tuple(supports), held)


def inapplicable_reason(task, sym: SymbolicState, action: MacroAction) -> Optional[str]:
    """Why ``action`` cannot run in ``sym``, or None if its preconditions hold (``task``: anything
    with ``has_containers``, a :class:`~policies.core.tasks.TaskSpec`).

    The single definition of preconditions: the planner's transitions and every backend's
    primitives use it.
    """
    scene = sym.scene
    if action.primitive == PICK:
        if sym.held >= 0:
            return "already holding a cube"
        if sym.supports[action.target] == scene.off:
            return "target cube is not graspable (fallen or off the table)"
        if not sym.is_clear(action.target):
            return "target cube is not clear (another cube rests on it)"
        return None
    if sym.held < 0:
        return "not holding a cube"
    if action.primitive == PLACE_ON:
        if action.target == sym.held:
            return "cannot place a cube on itself"
        if sym.supports[action.target] == scene.off:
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
    scene = sym.scene
    supports = list(sym.supports)
    if action.primitive == PICK:
        supports[action.target] = scene.held
        return SymbolicState(tuple(supports), action.target)
    if action.primitive == PLACE_ON:
        supports[sym.held] = scene.on_cube(action.target)
    elif action.primitive == PLACE_IN:
        supports[sym.held] = scene.in_slot(action.target)
    else:
        supports[sym.held] = scene.table  # put_down
    return SymbolicState(tuple(supports), -1)


def goal_levels(goal_supports: Sequence[int]) -> np.ndarray:
    """(N,) level of each cube in its goal tower (0 for a cube whose goal is not on a cube):
    the order in which goals can be met bottom-up. Any support codes work: for a state's
    ``supports``, each cube's count of cubes below it."""
    scene = scene_of(len(goal_supports))
    levels = np.zeros(len(goal_supports), dtype=np.int64)
    for _ in range(len(goal_supports)):
        for i, code in enumerate(goal_supports):
            if (below := scene.supporting_cube(code)) >= 0:
                levels[i] = levels[below] + 1
    return levels


def symbolic_goal_reached(sym: SymbolicState, goal_supports: Sequence[int]) -> bool:
    any_code = sym.scene.any
    return sym.held < 0 and all(gs == any_code or s == gs for s, gs in zip(sym.supports, goal_supports))


def cubes_to_move(sym: SymbolicState, goal_supports: Sequence[int]) -> list[bool]:
    """(N,) whether each cube must still move: it is held, or its support differs from its goal,
    or it rests on a cube that must move (that cube cannot be picked from under it). A fallen
    cube (off) cannot move and is never counted."""
    scene = sym.scene
    must_move: dict[int, bool] = {}

    def moves(cube: int) -> bool:
        if cube not in must_move:
            support, goal = sym.supports[cube], goal_supports[cube]
            if support == scene.off:
                must_move[cube] = False
            elif cube == sym.held:
                must_move[cube] = True
            else:
                below = scene.supporting_cube(support)
                must_move[cube] = (goal != scene.any and support != goal) or (below >= 0 and moves(below))
        return must_move[cube]

    return [moves(c) for c in range(len(sym.supports))]


def moves_needed(sym: SymbolicState, goal_supports: Sequence[int]) -> int:
    """A lower bound on the macro-actions from ``sym`` to the goal: 2 per cube that must still
    move (:func:`cubes_to_move`: a pick and a place), 1 for a held cube (a place).

    Each such cube needs its own pick and place, so the bound is admissible; one action changes
    it by at most 1, so it is consistent, and A* with it expands every state at most once.
    """
    to_move = cubes_to_move(sym, goal_supports)
    return 2 * sum(m for c, m in enumerate(to_move) if c != sym.held) + (sym.held >= 0)


class GoalDistances:
    """Exact macro-step distances to one goal, from any symbolic state, and optimal plans.

    Args:
        task: anything with ``has_containers`` (which decides whether ``place_in`` applies).
        goal_supports: (N,) the goal's support code per cube.
    """

    def __init__(self, task, goal_supports: Sequence[int]):
        self.task = task
        self.goal = tuple(int(c) for c in goal_supports)
        self.actions = vocabulary(len(self.goal))
        self._distance: dict[SymbolicState, Optional[int]] = {}
        self.expanded = 0
        """States A* expanded so far (all queries together): the planner's cost."""

    def successors(self, sym: SymbolicState) -> list[tuple[int, SymbolicState]]:
        """(action index, next state) for every applicable action, by index."""
        return [(a.index, symbolic_transition(sym, a)) for a in self.actions
                if inapplicable_reason(self.task, sym, a) is None]

    def distance(self, start: SymbolicState) -> Optional[int]:
        """Shortest macro-plan length from ``start`` to the goal; None if the goal is unreachable."""
        if start in self._distance:
            return self._distance[start]
        # A* from start; every state on the path found gets its exact distance too.
        best = {start: 0}
        parent: dict[SymbolicState, SymbolicState] = {}
        heap = [(moves_needed(start, self.goal), 0, 0, start)]  # (f, -g: deeper first, tie, state)
        tie = 1
        closed: set[SymbolicState] = set()
        found: Optional[SymbolicState] = None
        while heap:
            _, neg_cost, _, sym = heapq.heappop(heap)
            cost = -neg_cost
            if sym in closed:
                continue
            closed.add(sym)
            self.expanded += 1
            if symbolic_goal_reached(sym, self.goal):
                found = sym
                break
            known = self._distance.get(sym, -1)
            if known is None:
                continue  # a dead end found by an earlier query
            for _, nxt in self.successors(sym):
                if nxt not in closed and cost + 1 < best.get(nxt, 1 << 30):
                    best[nxt], parent[nxt] = cost + 1, sym
                    heapq.heappush(heap, (cost + 1 + moves_needed(nxt, self.goal), -(cost + 1), tie, nxt))
                    tie += 1
        if found is None:
            self._distance[start] = None
            return None
        total, sym = best[found], found
        while True:
            self._distance[sym] = total - best[sym]
            if sym == start:
                break
            sym = parent[sym]
        return total

    def plan(self, start: SymbolicState) -> Optional[list[int]]:
        """The lexicographically first shortest macro-plan (action indices) from ``start``;
        None if the goal is unreachable."""
        remaining = self.distance(start)
        if remaining is None:
            return None
        plan, sym = [], start
        while remaining > 0:
            for index, nxt in self.successors(sym):
                if self.distance(nxt) == remaining - 1:
                    plan.append(index)
                    sym, remaining = nxt, remaining - 1
                    break
        return plan
