"""Every ManiSkill primitive's success path and failure paths, on real physics."""

import numpy as np
import pytest
from conftest import in_slot_xyz, sort_config, stack_config, table_xyz

from policies.core import geometry as g
from policies.core.tasks import symbolic_state

pytestmark = pytest.mark.sim  # every test here runs on a live simulator


def reset(controller, config):
    return controller.reset(seed=0, options={"episode_config": config})


def supports(controller):
    return symbolic_state(controller.abstract_state()).supports


def test_pick_success_then_pick_again_fails(stack_controller):
    c = stack_controller
    reset(c, stack_config())
    r = c.execute("pick(green)")
    assert r.success and r.reason is None and 0 < r.steps <= c.budgets["pick"]
    assert symbolic_state(c.abstract_state()).held == 1
    assert c.abstract_state()[19] > 0.05  # TCP lifted (robot block z)
    r = c.execute("pick(red)")
    assert not r.success and r.steps == 0 and r.reason == "already holding a cube"


def test_place_on_success_and_inapplicable_cases(stack_controller):
    c = stack_controller
    reset(c, stack_config())
    r = c.execute("place_on(red)")
    assert (r.success, r.steps, r.reason) == (False, 0, "not holding a cube")
    assert c.execute("pick(blue)").success
    r = c.execute("place_on(blue)")
    assert (r.success, r.steps, r.reason) == (False, 0, "cannot place a cube on itself")
    r = c.execute("place_in(slot1)")
    assert (r.success, r.reason) == (False, "this task has no containers")
    r = c.execute("place_on(red)")
    assert r.success and r.steps > 0
    assert supports(c)[2] == g.SUPPORT_ON_CUBE + 0
    r = c.execute("pick(red)")
    assert not r.success and "not clear" in r.reason


def test_put_down_finds_a_free_spot(stack_controller):
    c = stack_controller
    reset(c, stack_config())
    assert c.execute("pick(red)").success
    r = c.execute("put_down(table)")
    assert r.success and supports(c) == (g.SUPPORT_TABLE,) * 3
    pos = c._query().cube_pos
    d = np.linalg.norm(pos[0, :2] - pos[1:, :2], axis=1)
    assert d.min() >= g.CUBE_MIN_SEPARATION - 0.01


def test_place_in_success_and_occupied_slot(sort_controller):
    c = sort_controller
    xyz = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    xyz[2] = in_slot_xyz(2)
    reset(c, sort_config(slots=(1, 4, 3), cube_xyz=xyz))
    assert c.execute("pick(red)").success
    r = c.execute("place_in(slot2)")
    assert (r.success, r.steps, r.reason) == (False, 0, "slot is already occupied")
    r = c.execute("place_in(slot0)")
    assert r.success, r.reason
    assert supports(c)[0] == g.SUPPORT_IN_SLOT + 0
    assert c.evaluate()["success"]


def test_grasp_missed_is_reported(stack_controller, monkeypatch):
    c = stack_controller
    reset(c, stack_config())
    real_query = c._query
    calls = {"n": 0}

    def misleading_query():
        s = real_query()
        calls["n"] += 1
        if calls["n"] == 1:  # the pick's waypoint query: pretend the cube is 8 cm off
            s.cube_pos[0, 1] += 0.08
        return s

    monkeypatch.setattr(c, "_query", misleading_query)
    r = c.execute("pick(red)")
    assert not r.success and r.reason == "grasp missed" and r.steps > 0
    monkeypatch.setattr(c, "_query", real_query)
    assert symbolic_state(c.abstract_state()).held == -1
    assert c.execute("pick(red)").success  # the episode goes on


def test_placement_missed_is_reported(stack_controller, monkeypatch):
    c = stack_controller
    reset(c, stack_config())
    assert c.execute("pick(blue)").success
    real_query = c._query

    def misleading_query():
        s = real_query()
        s.cube_pos[0, 0] += 0.10  # the place's waypoint query: red looks 10 cm further away
        return s

    monkeypatch.setattr(c, "_query", misleading_query)
    r = c.execute("place_on(red)")
    monkeypatch.setattr(c, "_query", real_query)
    assert not r.success and r.reason == "placement missed" and r.steps > 0
    assert supports(c)[2] != g.SUPPORT_ON_CUBE + 0 and symbolic_state(c.abstract_state()).held == -1


def test_place_on_a_covered_cube_is_inapplicable(stack_controller):
    c = stack_controller
    xyz = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    xyz[1] = xyz[0] + [0, 0, 2 * g.CUBE_HALF_SIZE]  # green on red
    reset(c, stack_config(cube_xyz=xyz))
    assert c.execute("pick(blue)").success
    r = c.execute("place_on(red)")
    assert (r.success, r.steps, r.reason) == (False, 0, "target cube is not clear")
    assert c.execute("place_on(green)").success


def test_step_budget_is_enforced():
    from policies.core.controller import make_controller

    c = make_controller("maniskill", "stack", budgets={"pick": 7})
    try:
        reset(c, stack_config())
        r = c.execute("pick(red)")
        assert (r.success, r.steps, r.reason) == (False, 7, "step budget exhausted")
    finally:
        c.close()


@pytest.mark.parametrize("bad", [10, -1, "fly(red)"])
def test_invalid_macro_action_raises_value_error(stack_controller, bad):
    with pytest.raises(ValueError):
        stack_controller.execute(bad)


def test_only_absolute_joint_targets_let_a_repeated_action_skip_set_action(stack_controller):
    """The joint path's ``pd_joint_pos`` sets the same targets for the same action; the old path's
    ``pd_ee_pose`` (a subclass of ManiSkill's joint controller) solves IK from the current joints."""
    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from policies.core.tasks import get_task

    assert stack_controller._targets_stand
    ee = ManiSkillPrimitiveController(get_task("stack"), control="ee_pose")
    try:
        assert not ee._targets_stand
    finally:
        ee.close()

