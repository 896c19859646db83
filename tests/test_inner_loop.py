"""The lean inner loop of the primitives gives bitwise the physics of the simulator's own step.

Each backend runs the same macro-actions three ways from the same episode: ``lean`` (the
default: drive targets and physics only), ``legacy`` (the previous loop: ManiSkill's
``_step_action``, robosuite's ``env.step``) and, for ManiSkill, the whole gym ``env.step``; every
pose, joint position, velocity and drive target after each macro-action must be equal, bit for
bit, and the simulator's own step count must be kept, with ``early_stop`` off and on. With it on the
same plans take fewer control steps and reach the same symbolic outcome (on by default, off in a
recording controller or under ``DTHRL_EARLY_STOP=0``)."""

import numpy as np
import pytest
from conftest import sort_config, stack_config

from policies.core.controller import INNER_LOOPS, make_controller
from policies.core.tasks import symbolic_state

pytestmark = pytest.mark.sim  # every test here runs on a live simulator

STACK_PLAN = ("pick(green)", "place_on(red)", "pick(blue)", "place_on(green)")
SORT_PLAN = ("pick(red)", "place_in(slot1)", "pick(green)", "place_in(slot2)")


def _maniskill_trace(c, config, plan):
    c.reset(seed=0, options={"episode_config": config})
    robot, trace = c.sim.agent.robot, []
    for action in plan:
        r = c.execute(action)
        trace.append(dict(
            result=(r.success, r.steps, r.reason), elapsed=int(c.sim.elapsed_steps[0]), state=c.abstract_state(),
            cubes=c.sim.cube_poses().numpy().copy(), qpos=robot.get_qpos().numpy().copy(),
            qvel=robot.get_qvel().numpy().copy(), targets=robot.get_drive_targets().numpy().copy(),
        ))
    return trace


def _assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for key in x:
            if isinstance(x[key], np.ndarray):
                np.testing.assert_array_equal(x[key], y[key], err_msg=key)
            else:
                assert x[key] == y[key], key


@pytest.mark.parametrize("early_stop", [False, True])
@pytest.mark.parametrize("task, config, plan", [("stack", stack_config(), STACK_PLAN), ("sort", sort_config(), SORT_PLAN)])
def test_maniskill_lean_legacy_and_full_steps_agree_bitwise(stack_controller, sort_controller, monkeypatch, task, config, plan,
                                                            early_stop):
    c = stack_controller if task == "stack" else sort_controller
    assert c.inner_loop == "lean" and c._targets_stand
    monkeypatch.setattr(c, "early_stop", early_stop)
    sent = []
    step_action = c.sim._step_action
    monkeypatch.setattr(c.sim, "_step_action", lambda action: sent.append(action is not None) or step_action(action))
    lean = _maniskill_trace(c, config, plan)
    assert not sent  # the lean loop never goes through ManiSkill's step
    assert lean[-1]["result"][0] and lean[-1]["elapsed"] == sum(step["result"][1] for step in lean)
    monkeypatch.setattr(c, "inner_loop", "legacy")
    legacy = _maniskill_trace(c, config, plan)
    # a repeated action keeps the drive targets it set, without ManiSkill's set_action again
    assert 0 < sent.count(False) < len(sent) == lean[-1]["elapsed"]
    monkeypatch.setattr(c, "_control_step", lambda action: c.env.step(action))
    full = _maniskill_trace(c, config, plan)
    _assert_same(lean, legacy)
    _assert_same(lean, full)


def _robosuite_trace(c, config, plan):
    c.reset(seed=0, options={"episode_config": config})
    env, trace = c.env, []
    for action in plan:
        r = c.execute(action)
        trace.append(dict(
            result=(r.success, r.steps, r.reason), timestep=env.timestep, time=env.cur_time, state=c.abstract_state(),
            qpos=env.sim.data.qpos.copy(), qvel=env.sim.data.qvel.copy(), ctrl=env.sim.data.ctrl.copy(),
            act=env.sim.data.act.copy(), gripper=np.array(env.robots[0].gripper["right"].current_action),
        ))
    return trace


@pytest.mark.parametrize("early_stop", [False, True])
def test_robosuite_lean_and_legacy_steps_agree_bitwise(rs_stack, monkeypatch, early_stop):
    c = rs_stack
    assert c.inner_loop == "lean" and c.early_stop is True  # the default
    monkeypatch.setattr(c, "early_stop", early_stop)
    steps = []
    env_step = c.env.step
    monkeypatch.setattr(c.env, "step", lambda action: steps.append(1) or env_step(action))
    lean = _robosuite_trace(c, stack_config(), STACK_PLAN)
    assert not steps  # the lean loop never goes through robosuite's env.step
    assert lean[-1]["result"][0] and lean[-1]["timestep"] == sum(step["result"][1] for step in lean)
    monkeypatch.setattr(c, "inner_loop", "legacy")
    legacy = _robosuite_trace(c, stack_config(), STACK_PLAN)
    assert len(steps) == legacy[-1]["timestep"]
    _assert_same(lean, legacy)


@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
def test_an_unknown_inner_loop_is_refused(backend):
    with pytest.raises(ValueError, match="inner_loop must be one of"):
        make_controller(backend, "stack", inner_loop="fast")
    assert INNER_LOOPS[0] == "lean"


def _macro_outcomes(c, config, plan):
    """Per macro-action of ``plan`` from ``config`` (seed 0): ((success, reason, support codes), control steps)."""
    c.reset(seed=0, options={"episode_config": config})
    outcomes = []
    for action in plan:
        r = c.execute(action)
        outcomes.append(((r.success, r.reason, symbolic_state(c.abstract_state()).supports), r.steps))
    return outcomes


@pytest.mark.parametrize("task, config, plan", [("stack", stack_config(), STACK_PLAN), ("sort", sort_config(), SORT_PLAN)])
def test_maniskill_early_stop_cuts_control_steps_keeping_the_macro_outcome(stack_controller, sort_controller, monkeypatch,
                                                                          task, config, plan):
    c = stack_controller if task == "stack" else sort_controller
    assert c.early_stop is True  # on by default
    monkeypatch.setattr(c, "early_stop", False)  # the full waits: the episodes of before it, bitwise
    off = _macro_outcomes(c, config, plan)
    monkeypatch.setattr(c, "early_stop", True)
    on = _macro_outcomes(c, config, plan)
    assert [outcome for outcome, _ in on] == [outcome for outcome, _ in off]
    assert all(outcome[0] for outcome, _ in on)
    steps_off, steps_on = sum(s for _, s in off), sum(s for _, s in on)
    assert steps_on <= 0.85 * steps_off, (steps_on, steps_off)  # measured: about 0.77 (docs/tasks_and_primitives.md)
    assert all(s_on < s_off for (_, s_on), (_, s_off) in zip(on, off))  # every primitive waits less


@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
def test_early_stop_is_on_by_default_but_not_in_a_recording_controller(backend, monkeypatch):
    from policies.primitives.waypoints import EARLY_STOP_ENV, early_stop_or_default

    monkeypatch.delenv(EARLY_STOP_ENV, raising=False)
    assert [early_stop_or_default(None, record) for record in (False, True)] == [True, False]
    assert [early_stop_or_default(given, True) for given in (False, True)] == [False, True]  # a caller's choice wins
    monkeypatch.setenv(EARLY_STOP_ENV, "0")  # what ``dthrl reproduce`` sets: the store's records' full waits
    assert [early_stop_or_default(None, record) for record in (False, True)] == [False, False]
    assert early_stop_or_default(True, False) is True
    monkeypatch.setenv(EARLY_STOP_ENV, "1")
    assert early_stop_or_default(None, True) is True
    monkeypatch.delenv(EARLY_STOP_ENV)
    c = make_controller(backend, "stack", record=True)
    try:
        assert c.early_stop is False  # a collection keeps the full waits of the store's demonstrations
    finally:
        c.close()


def test_reproduce_runs_with_the_full_waits_and_restores_the_environment(monkeypatch):
    import argparse
    import os

    import experiments.cli
    from policies.primitives.waypoints import EARLY_STOP_ENV

    seen = []
    monkeypatch.setattr(experiments.cli, "_reproduce", lambda args: seen.append(os.environ.get(EARLY_STOP_ENV)) or 0)
    monkeypatch.delenv(EARLY_STOP_ENV, raising=False)
    assert experiments.cli._cmd_reproduce(argparse.Namespace()) == 0
    assert seen == ["0"] and EARLY_STOP_ENV not in os.environ  # the store's records' setting, for that command only
    monkeypatch.setenv(EARLY_STOP_ENV, "1")  # a user's explicit choice stands
    experiments.cli._cmd_reproduce(argparse.Namespace())
    assert seen == ["0", "1"] and os.environ[EARLY_STOP_ENV] == "1"


def _play(c, config, plan) -> None:
    """``plan``'s macro-actions from ``config`` (seed 0), each succeeding."""
    c.reset(seed=0, options={"episode_config": config})
    for action in plan:
        assert c.execute(action).success


def _differing(lean: dict, full: dict) -> list:
    """The keys whose values differ (arrays: dtype, shape or bytes; anything else: by ``!=``)."""
    assert lean.keys() == full.keys()
    return [key for key in lean if (
        (lean[key].dtype, lean[key].shape, lean[key].tobytes()) != (full[key].dtype, full[key].shape, full[key].tobytes())
        if isinstance(lean[key], np.ndarray) else lean[key] != full[key])]


def _recorded(c, config, plan) -> dict:
    """The arrays ``ManiSkillRecorder.take()`` gives for ``plan`` from ``config`` (seed 0), flattened."""
    _play(c, config, plan)
    arrays, episode = c.recorder.take()
    flat = {f"env_states/{kind}/{name}": a for kind, named in arrays.pop("env_states").items() for name, a in named.items()}
    return {**arrays, **flat, "episode": episode}


def test_maniskill_recording_on_the_lean_loop_records_what_env_step_returns(monkeypatch):
    c = make_controller("maniskill", "stack", record=True)
    try:
        assert c.inner_loop == "lean" and c.recorder is not None
        full_steps = []
        recorder_step = c.recorder.step
        monkeypatch.setattr(c.recorder, "step", lambda action: full_steps.append(1) or recorder_step(action))
        lean = _recorded(c, stack_config(), STACK_PLAN[:2])
        assert not full_steps and len(lean["actions"]) == lean["episode"]["elapsed_steps"] > 0
        monkeypatch.setattr(c, "inner_loop", "legacy")  # the legacy loop records through env.step
        legacy = _recorded(c, stack_config(), STACK_PLAN[:2])
        assert len(full_steps) == len(legacy["actions"])
        # byte for byte: obs, rewards, success, fail, terminated, truncated, every env state, the episode
        assert _differing(lean, legacy) == []
    finally:
        c.close()


def _robosuite_recorded(c, config, plan) -> dict:
    """The datasets and attributes ``RobosuiteRecorder.take()`` gives for ``plan`` from ``config`` (seed 0), flattened."""
    _play(c, config, plan)
    arrays, attrs = c.recorder.take()
    flat = {f"{group}/{key}": a for group in ("obs", "next_obs") for key, a in arrays.pop(group).items()}
    return {**arrays, **flat, "attrs": attrs}


def test_robosuite_recording_on_the_lean_loop_records_what_env_step_returns(monkeypatch):
    c = make_controller("robosuite", "stack", record=True)
    try:
        assert c.inner_loop == "lean" and c.recorder is not None
        full_steps = []
        env_step = c.env.step
        monkeypatch.setattr(c.env, "step", lambda action: full_steps.append(1) or env_step(action))
        lean = _robosuite_recorded(c, stack_config(), STACK_PLAN[:2])
        assert not full_steps and len(lean["actions"]) == lean["attrs"]["num_samples"] == c.env.timestep > 0
        assert lean["rewards"][-1] == 0 and len(lean) > 10  # obs and next_obs: one entry per observable
        monkeypatch.setattr(c, "inner_loop", "legacy")  # the legacy loop records through env.step
        full = _robosuite_recorded(c, stack_config(), STACK_PLAN[:2])
        assert len(full_steps) == len(full["actions"])
        # byte for byte: states, actions, rewards, dones, every observation before and after, the final
        # state, the model XML and the episode's metadata
        assert _differing(lean, full) == []
        # the comparison sees one flipped bit in any one field
        for key in ("states", "rewards", "next_obs/robot0_eef_pos", "final_state"):
            broken = lean[key].copy()
            broken.view(np.uint8)[-1] ^= 1
            assert _differing({**lean, key: broken}, full) == [key]
        assert _differing({**lean, "attrs": {**lean["attrs"], "success": True}}, full) == ["attrs"]
    finally:
        c.close()
