"""The staged reward of ``policies.core.reward`` (no simulator): its stages, the order in which
cubes are rewarded, the targets, batching, and that it imports no simulator."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import in_slot_xyz, sort_config, stack_config, table_xyz, tower_xyz

from policies.core import geometry as g
from policies.core.reward import NO_CUBE, STAGED_REWARD_MAX, goal_target, next_cube, staged_reward
from policies.core.tasks import SORT, STACK

H = g.CUBE_HALF_SIZE
NONE3 = np.zeros(3, bool)


def reach(d):
    return 1 - np.tanh(5 * d)


def test_max_is_nine():
    assert STAGED_REWARD_MAX == 9.0


def test_success_gives_the_maximum_whatever_the_rest():
    goal = STACK.goal_supports(stack_config())
    pos = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    r = staged_reward(pos, [0.3, 0.3, 0.3], goal, NONE3, np.ones(3, bool), True)
    assert r == STAGED_REWARD_MAX and r.shape == ()


def test_stack_reaches_for_the_lowest_unmet_cube():
    # order (2, 0, 1): blue on the table, red on blue, green on red
    goal = STACK.goal_supports(stack_config(order=(2, 0, 1)))
    pos = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    satisfied = np.array([False, False, True])  # blue already lies on the table
    assert next_cube(goal, satisfied) == 0  # red (level 1) before green (level 2)
    tcp = pos[0] + [0.0, 0.0, 0.1]
    r = staged_reward(pos, tcp, goal, satisfied, NONE3, False)
    assert r == pytest.approx(2.0 + reach(0.1))


def test_grasp_and_carry_the_next_cube():
    goal = STACK.goal_supports(stack_config(order=(2, 0, 1)))
    pos = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    satisfied = np.array([False, False, True])
    held = np.array([True, False, False])
    target = pos[2] + [0, 0, 2 * H]  # red goes on blue
    r = staged_reward(pos, pos[0], goal, satisfied, held, False)
    assert r == pytest.approx(2.0 + 1.0 + 1.0 + reach(np.linalg.norm(target - pos[0])))
    # right above its target: the carry term is full
    pos_at = pos.copy()
    pos_at[0] = target
    r = staged_reward(pos_at, pos_at[0], goal, satisfied, held, False)
    assert r == pytest.approx(2.0 + 3.0)
    # grasping a cube other than the next one earns nothing
    r = staged_reward(pos, pos[1], goal, satisfied, np.array([False, True, False]), False)
    assert r == pytest.approx(2.0 + reach(np.linalg.norm(pos[1] - pos[0])))


def test_every_goal_met_but_not_success_gives_two_per_relation():
    goal = STACK.goal_supports(stack_config(order=(2, 0, 1)))
    pos = tower_xyz((2, 0, 1))
    assert next_cube(goal, np.ones(3, bool)) == NO_CUBE
    for held in (NONE3, np.array([False, True, False])):  # e.g. still holding the top cube
        assert staged_reward(pos, pos[1], goal, np.ones(3, bool), held, False) == 6.0


def test_sort_skips_cubes_without_a_bin():
    # bins: green in slot 0, black in slot 1, brown in slot 2 -> only green has a goal
    config = sort_config(slots=(2, 5, 4))
    goal = SORT.goal_supports(config)
    assert list(goal) == [g.SUPPORT_ANY, g.SUPPORT_IN_SLOT + 0, g.SUPPORT_ANY]
    pos = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    satisfied = goal == g.SUPPORT_ANY  # what goal_satisfied gives for "any"
    assert next_cube(goal, satisfied) == 1
    r = staged_reward(pos, pos[1], goal, satisfied, np.array([False, True, False]), False)
    target = np.array(in_slot_xyz(0))
    assert r == pytest.approx(4.0 + 1.0 + 1.0 + reach(np.linalg.norm(target - pos[1])))


def test_goal_targets():
    pos = np.array([[[-0.1, 0.05, 0.03], [0.0, 0.1, 0.05], [0.1, -0.1, 0.02]]] * 3)
    codes = np.array([g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE + 2, g.SUPPORT_IN_SLOT + 1])
    cubes = np.array([0, 1, 0])
    t = goal_target(codes, cubes, pos)
    np.testing.assert_allclose(t[0], [-0.1, 0.05, H])  # on the table where it is, at rest
    np.testing.assert_allclose(t[1], pos[1, 2] + [0, 0, 2 * H])  # on cube 2
    np.testing.assert_allclose(t[2], in_slot_xyz(1))  # in slot 1, on the bin floor


def test_batched_equals_one_by_one():
    rng = np.random.default_rng(0)
    n = 200
    goals = np.stack([(STACK if i % 2 else SORT).goal_supports((STACK if i % 2 else SORT).sample_config(rng))
                      for i in range(n)])
    pos = rng.normal(scale=0.1, size=(n, 3, 3))
    tcp = rng.normal(scale=0.2, size=(n, 3))
    sat = (rng.random((n, 3)) < 0.5) | (goals == g.SUPPORT_ANY)
    held = rng.random((n, 3)) < 0.3
    succ = rng.random(n) < 0.1
    batched = staged_reward(pos, tcp, goals, sat, held, succ)
    assert batched.shape == (n,) and batched.dtype == np.float64
    one_by_one = [float(staged_reward(pos[i], tcp[i], goals[i], sat[i], held[i], succ[i])) for i in range(n)]
    np.testing.assert_array_equal(batched, one_by_one)
    assert np.all((batched >= 0) & (batched <= STAGED_REWARD_MAX))
    assert np.all(batched[~succ] < STAGED_REWARD_MAX)
    # float32 inputs (ManiSkill's tensors) give the same reward up to float32 rounding
    low = staged_reward(pos.astype(np.float32), tcp.astype(np.float32), goals, sat, held, succ)
    np.testing.assert_allclose(low, batched, atol=1e-5)


def test_imports_no_simulator():
    code = ("import sys, policies.core.reward; "
            "print(sorted(m for m in ('torch', 'sapien', 'mani_skill', 'mujoco', 'robosuite') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
