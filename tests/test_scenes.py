"""Scenes of any size (policies.core.scene) and the symbolic model and planner over them
(policies.core.symbolic): the 3-cube codes and plans unchanged, optimal plans at every size."""

from collections import deque

import numpy as np
import pytest

from policies.core import geometry as g
from policies.core.macro_actions import VOCABULARY, decode, vocabulary
from policies.core.scene import SCENE_SIZES, checked_size, scene_of
from policies.core.symbolic import (
    GoalDistances,
    SymbolicState,
    inapplicable_reason,
    moves_needed,
    symbolic_goal_reached,
    symbolic_transition,
)
from policies.core.tasks import SORT, STACK


def test_three_cube_scene_keeps_todays_codes_and_vocabulary():
    three = scene_of(3)
    assert (three.table, three.on_cube(0), three.in_slot(0), three.any, three.num_support_codes, three.held, three.off) == \
           (g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE, g.SUPPORT_IN_SLOT, g.SUPPORT_ANY, g.NUM_SUPPORT_CODES, g.SUPPORT_HELD,
            g.SUPPORT_OFF) == (0, 1, 4, 7, 8, 8, 9)
    assert vocabulary(3) == VOCABULARY and [a.name for a in VOCABULARY][:4] == ["pick(red)", "pick(green)", "pick(blue)",
                                                                                 "place_on(red)"]
    assert three.container_pool() == (1, 2, 3, 4, 5)  # red, green, blue, brown, black: today's sorting pool
    assert [three.container_for_cube(c) for c in range(3)] == [g.container_for_cube(c) for c in range(3)]


@pytest.mark.parametrize("n", [4, 5, 6])
def test_larger_scenes_extend_the_codes(n):
    scene = scene_of(n)
    names = [a.name for a in vocabulary(n)]
    assert len(names) == 3 * n + 1 == len(set(names))
    assert names[n - 1] == f"pick({scene.cube_names[-1]})" and names[-1] == "put_down(table)"
    assert decode(f"place_in(slot{n - 1})", n).index == 3 * n - 1
    with pytest.raises(ValueError, match=rf"\[0, {3 * n + 1}\)"):
        decode(3 * n + 1, n)
    assert [scene.support_name(c) for c in (scene.on_cube(n - 1), scene.in_slot(n - 1), scene.any, scene.off)] == \
           [f"on({scene.cube_names[-1]})", f"in(slot{n - 1})", "any", "off"]
    pool = scene.container_pool()
    assert len(pool) == n + 2 and all(scene.container_for_cube(c) in pool for c in range(n))


@pytest.mark.parametrize("task, bad, message", [
    ("stack", 0, "one of 3, 4, 5, 6"), ("stack", 2, "one of 3, 4, 5, 6"), ("stack", 7, "got 7"),
    ("sort", 6, "one of 3, 4, 5 for sort"), ("stack", "5", "an integer"), ("stack", 5.0, "an integer"),
    ("stack", True, "an integer"), ("stack", None, "an integer"),
])
def test_bad_sizes_are_refused_clearly(task, bad, message):
    with pytest.raises(ValueError, match=message):
        checked_size(task, bad)


def test_sizes_accept_numpy_integers():
    assert checked_size("sort", np.int64(5)) == 5 and all(checked_size(t, n) == n for t in SCENE_SIZES for n in SCENE_SIZES[t])


# ---- the planner ---------------------------------------------------------------------------------

def _tower_supports(n: int, towers) -> tuple[int, ...]:
    """Support codes of cubes in ``towers`` (each bottom to top) on the table."""
    scene, supports = scene_of(n), [None] * n
    for tower in towers:
        supports[tower[0]] = scene.table
        for lower, upper in zip(tower[:-1], tower[1:]):
            supports[upper] = scene.on_cube(lower)
    return tuple(supports)


def _bfs_plan(task, start: SymbolicState, goal) -> list[int]:
    """An independent reference: breadth-first search, ties to the lower action index."""
    if symbolic_goal_reached(start, goal):
        return []
    parents = {start: (start, -1)}
    frontier = deque([start])
    while frontier:
        sym = frontier.popleft()
        for action in vocabulary(len(goal)):
            if inapplicable_reason(task, sym, action) is None and (nxt := symbolic_transition(sym, action)) not in parents:
                parents[nxt] = (sym, action.index)
                if symbolic_goal_reached(nxt, goal):
                    plan = []
                    while nxt != start:
                        nxt, a = parents[nxt]
                        plan.append(a)
                    return plan[::-1]
                frontier.append(nxt)
    raise AssertionError("goal unreachable")


def _reachable(task, start: SymbolicState, n: int) -> set:
    seen, frontier = {start}, [start]
    while frontier:
        sym = frontier.pop()
        for action in vocabulary(n):
            if inapplicable_reason(task, sym, action) is None and (nxt := symbolic_transition(sym, action)) not in seen:
                seen.add(nxt)
                frontier.append(nxt)
    return seen


def test_reversing_a_five_tower_takes_ten_steps_in_order():
    goal = _tower_supports(5, [(4, 3, 2, 1, 0)])
    start = SymbolicState(_tower_supports(5, [(0, 1, 2, 3, 4)]), -1)
    plan = GoalDistances(STACK, goal).plan(start)
    # pick(4) put_down, then each cube onto the one that was above it: pick(3) place_on(4), ...
    assert plan == [4, 15, 3, 9, 2, 8, 1, 7, 0, 6]
    assert moves_needed(start, goal) == 10  # the bound is tight here


def test_six_cubes_in_two_wrong_towers():
    goal = _tower_supports(6, [(2, 5, 1, 4, 0, 3)])
    start = SymbolicState(_tower_supports(6, [(0, 1, 2), (3, 4, 5)]), -1)
    distances = GoalDistances(STACK, goal)
    plan = distances.plan(start)
    assert plan == _bfs_plan(STACK, start, goal)
    assert len(plan) == distances.distance(start) == 12  # every cube moves once: 2 is the only base that fits


@pytest.mark.parametrize("task, goals", [
    (STACK, [_tower_supports(3, [(0, 1, 2)]), _tower_supports(3, [(2, 0, 1)])]),
    (SORT, [(4, 7, 6), (7, 5, 4)]),  # red in slot 0, blue in slot 2 / green in slot 1, blue in slot 0
])
def test_three_cube_plans_are_the_breadth_first_ones(task, goals):
    for goal in goals:
        distances = GoalDistances(task, goal)
        for sym in _reachable(task, SymbolicState((0, 0, 0), -1), 3):
            assert distances.plan(sym) == _bfs_plan(task, sym, goal), sym


@pytest.mark.parametrize("task, n", [(STACK, 4), (SORT, 4)])
def test_bound_is_admissible_and_distances_exact(task, n):
    scene = scene_of(n)
    rng = np.random.default_rng(0)
    for _ in range(4):
        if task is STACK:
            goal = _tower_supports(n, [tuple(rng.permutation(n))])
        else:  # cubes to random slots, one with no requirement
            goal = [scene.in_slot(int(k)) for k in rng.permutation(n)]
            goal[int(rng.integers(n))] = scene.any
        distances = GoalDistances(task, goal)
        states = sorted(_reachable(task, SymbolicState((0,) * n, -1), n), key=repr)
        for i in rng.choice(len(states), 25, replace=False):
            sym = states[i]
            plan = distances.plan(sym)
            assert len(plan) == len(_bfs_plan(task, sym, goal)) == distances.distance(sym)
            assert moves_needed(sym, goal) <= len(plan)


def test_an_unreachable_goal_has_no_plan():
    scene = scene_of(4)
    fallen = SymbolicState((scene.off, 0, 0, 0), -1)
    assert GoalDistances(STACK, _tower_supports(4, [(0, 1, 2, 3)])).plan(fallen) is None
