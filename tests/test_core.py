"""The backend-agnostic core: vocabulary, state layout, task sampling, symbolic success and the
optimal planner. No simulator is involved."""

import numpy as np
import pytest
import torch
from conftest import SPREAD_XY, in_slot_xyz, sort_config, stack_config, table_xyz, tower_xyz

from policies.core import geometry as g
from policies.core.macro_actions import NUM_MACRO_ACTIONS, VOCABULARY, decode
from policies.core.state import STATE_DIM, STATE_SLICES, decode_state, encode_state
from policies.core.tasks import SORT, STACK, EpisodeConfig, get_task, symbolic_state


def names(plan):
    return [VOCABULARY[a].name for a in plan]


def state_of(config, held=-1, cube_xyz=None, tcp=(0.0, 0.0, 0.2)):
    task = get_task(config.task)
    xyz = config.cube_xyz if cube_xyz is None else np.asarray(cube_xyz, float)
    return encode_state(task.task_id, xyz, config.cube_yaw, tcp, 0.08, held, config.slot_containers, config.goal_supports())


# ---- vocabulary and layout ----------------------------------------------------------------

def test_vocabulary_is_shared_and_decodes():
    assert NUM_MACRO_ACTIONS == 10
    assert [a.index for a in VOCABULARY] == list(range(10))
    assert decode("pick(red)").index == 0 and decode("put_down(table)").index == 9
    assert decode(np.int64(6)).name == "place_in(slot0)"
    for bad in (-1, 10, 2.5, "jump(red)", None):
        with pytest.raises(ValueError):
            decode(bad)


def test_state_layout_is_contiguous_and_round_trips():
    spans = sorted(STATE_SLICES.values(), key=lambda s: s.start)
    assert spans[0].start == 0 and spans[-1].stop == STATE_DIM == 66
    assert all(a.stop == b.start for a, b in zip(spans, spans[1:]))
    pos = np.array([[0.1, 0.2, 0.02], [-0.1, 0.0, 0.06], [0.0, -0.2, 0.1]])
    yaw = np.array([0.1, -0.5, 0.7])
    s = encode_state(1, pos, yaw, [0.0, 0.1, 0.3], 0.05, 2, [4, 1, 3], [7, 5, 6])
    d = decode_state(s)
    assert d.task_id == 1 and d.held == 2 and d.gripper_opening == pytest.approx(0.05)
    np.testing.assert_allclose(d.cube_pos, pos, atol=1e-6)
    # yaw is recovered modulo 90 degrees
    np.testing.assert_allclose(np.mod(d.cube_yaw - yaw + np.pi / 4, np.pi / 2) - np.pi / 4, 0, atol=1e-5)
    assert list(d.slot_containers) == [4, 1, 3] and list(d.goal_supports) == [7, 5, 6]
    with pytest.raises(ValueError):
        decode_state(np.zeros(5))


# ---- sampling ---------------------------------------------------------------------------------

@pytest.mark.parametrize("task", [STACK, SORT])
def test_sampling_is_seeded_and_valid(task):
    a = task.sample_config(np.random.RandomState(7))
    b = task.sample_config(np.random.RandomState(7))
    c = task.sample_config(np.random.RandomState(8))
    np.testing.assert_array_equal(a.cube_xyz, b.cube_xyz)
    assert not np.allclose(a.cube_xyz, c.cube_xyz)
    for seed in range(50):
        cfg = task.sample_config(np.random.RandomState(seed))
        xy = cfg.cube_xyz[:, :2]
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(3)
        assert d.min() >= g.CUBE_MIN_SEPARATION
        assert np.all((xy[:, 0] >= g.CUBE_SPAWN_X[0]) & (xy[:, 0] <= g.CUBE_SPAWN_X[1]))
        if task.has_containers:
            assert len(set(cfg.slot_containers)) == 3 and set(cfg.slot_containers) <= {1, 2, 3, 4, 5}
        else:
            assert sorted(cfg.stack_order) == [0, 1, 2] and not cfg.slot_containers.any()


def test_goals_and_distractors():
    assert list(stack_config(order=(2, 0, 1)).goal_supports()) == [g.SUPPORT_ON_CUBE + 2, g.SUPPORT_ON_CUBE + 0, g.SUPPORT_TABLE]
    # brown in slot 0, red in slot 1, black in slot 2: only the red cube has somewhere to go
    goal = sort_config(slots=(4, 1, 5)).goal_supports()
    assert list(goal) == [g.SUPPORT_IN_SLOT + 1, g.SUPPORT_ANY, g.SUPPORT_ANY]


def test_episode_config_round_trips_through_dict_and_abstract_state():
    cfg = SORT.sample_config(np.random.RandomState(3))
    back = EpisodeConfig.from_dict(cfg.to_dict())
    np.testing.assert_array_equal(back.slot_containers, cfg.slot_containers)
    cfg = STACK.sample_config(np.random.RandomState(4))
    from_state = EpisodeConfig.from_abstract_state(STACK.initial_state(cfg))
    assert list(from_state.stack_order) == list(cfg.stack_order)
    np.testing.assert_allclose(from_state.cube_xyz, cfg.cube_xyz, atol=1e-6)


# ---- relations, success -----------------------------------------------------------------------

def test_relations_agree_on_numpy_and_torch():
    pos = tower_xyz((1, 0, 2))
    has = np.array([True, False, True])
    rel_np = g.relation_matrix(pos, has)
    rel_t = g.relation_matrix(torch.tensor(pos)[None], torch.tensor(has)[None])[0].numpy()
    np.testing.assert_array_equal(rel_np, rel_t)
    assert rel_np[1, g.SUPPORT_TABLE] and rel_np[0, g.SUPPORT_ON_CUBE + 1] and rel_np[2, g.SUPPORT_ON_CUBE + 0]
    assert not rel_np[0, g.SUPPORT_TABLE] and not rel_np[0, g.SUPPORT_ON_CUBE + 0]


def test_stack_success_positive_and_negative():
    cfg = stack_config(order=(1, 0, 2))
    assert STACK.is_success(state_of(cfg, cube_xyz=tower_xyz((1, 0, 2))))
    assert not STACK.is_success(state_of(cfg, cube_xyz=tower_xyz((0, 1, 2))))  # wrong order
    assert not STACK.is_success(state_of(cfg))  # nothing stacked
    assert not STACK.is_success(state_of(cfg, cube_xyz=tower_xyz((1, 0, 2)), held=2))  # still held


def test_sort_success_with_distractors():
    xyz = table_xyz(*SPREAD_XY)
    # red bin in slot 2, blue bin in slot 0, brown distractor in slot 1; green has no bin
    cfg = sort_config(slots=(3, 4, 1), cube_xyz=xyz)
    assert not SORT.is_success(state_of(cfg))
    done = xyz.copy()
    done[0], done[2] = in_slot_xyz(2), in_slot_xyz(0)
    assert SORT.is_success(state_of(cfg, cube_xyz=done))
    wrong = xyz.copy()
    wrong[0], wrong[2] = in_slot_xyz(1), in_slot_xyz(0)  # red cube in the brown distractor
    assert not SORT.is_success(state_of(cfg, cube_xyz=wrong))


# ---- planner and preconditions ----------------------------------------------------------------

def test_optimal_plan_stack():
    cfg = stack_config(order=(0, 1, 2))
    assert names(STACK.optimal_plan(state_of(cfg))) == ["pick(green)", "place_on(red)", "pick(blue)", "place_on(green)"]
    # the bottom two already right: two actions left
    partial = table_xyz(*SPREAD_XY)
    partial[:2] = tower_xyz((0, 1, 2))[:2]
    assert STACK.optimal_plan_length(state_of(cfg, cube_xyz=partial)) == 2
    # blue wrongly on red: unstack first (6 actions)
    blocked = table_xyz(*SPREAD_XY)
    blocked[2] = blocked[0] + [0, 0, 2 * g.CUBE_HALF_SIZE]
    plan = names(STACK.optimal_plan(state_of(cfg, cube_xyz=blocked)))
    assert len(plan) == 6 and plan[:2] == ["pick(blue)", "put_down(table)"]
    assert STACK.optimal_plan(state_of(cfg, cube_xyz=tower_xyz((0, 1, 2)))) == []


@pytest.mark.parametrize("slots,length", [((1, 2, 3), 6), ((1, 4, 3), 4), ((5, 4, 2), 2)])
def test_optimal_plan_sort_counts_only_present_containers(slots, length):
    assert SORT.optimal_plan_length(state_of(sort_config(slots=slots))) == length


def test_preconditions():
    cfg = stack_config()
    free = state_of(cfg)
    holding = state_of(cfg, held=0)
    assert STACK.inapplicable_reason(free, "pick(red)") is None
    assert STACK.inapplicable_reason(holding, "pick(green)") == "already holding a cube"
    assert STACK.inapplicable_reason(free, "place_on(green)") == "not holding a cube"
    assert STACK.inapplicable_reason(free, "put_down(table)") == "not holding a cube"
    assert STACK.inapplicable_reason(holding, "place_on(red)") == "cannot place a cube on itself"
    assert STACK.inapplicable_reason(holding, "place_in(slot0)") == "this task has no containers"
    covered = table_xyz(*SPREAD_XY)
    covered[2] = covered[1] + [0, 0, 2 * g.CUBE_HALF_SIZE]
    assert "not clear" in STACK.inapplicable_reason(state_of(cfg, cube_xyz=covered), "pick(green)")
    occupied = table_xyz(*SPREAD_XY)
    occupied[1] = in_slot_xyz(1)
    sort_cfg = sort_config(slots=(1, 2, 3))
    assert SORT.inapplicable_reason(state_of(sort_cfg, cube_xyz=occupied, held=0), "place_in(slot1)") == "slot is already occupied"
    assert symbolic_state(state_of(sort_cfg, cube_xyz=occupied)).supports[1] == g.SUPPORT_IN_SLOT + 1


def test_unknown_task_and_backend_errors(monkeypatch):
    from policies.core import controller

    with pytest.raises(ValueError, match="unknown task"):
        get_task("juggle")
    with pytest.raises(ValueError, match="unknown backend"):
        controller.make_controller("pybullet", "stack")
    monkeypatch.setitem(controller.BACKENDS, "isaac", None)  # a backend named but not shipped
    with pytest.raises(controller.BackendNotAvailableError, match="not available yet"):
        controller.make_controller("isaac", "stack")
