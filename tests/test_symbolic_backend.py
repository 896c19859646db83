"""The symbolic backend: the controller interface over the tasks' symbolic model (no physics)."""

import gymnasium as gym
import numpy as np
import pytest

from policies.core.controller import make_controller
from policies.core.expert import run_expert
from policies.core.tasks import get_task, symbolic_state


@pytest.mark.parametrize("task", ["stack", "sort"])
def test_the_expert_succeeds_on_optimal_plans(task):
    report, records = run_expert(task, "symbolic", episodes=50, seed=0, progress=False)
    assert report.success_rate == 1.0
    assert all(r.macro_steps == r.optimal_steps for r in records)
    assert all(0 < r.low_level_steps == sum(r.durations) for r in records)


def test_same_seed_same_episode_and_episode_config_option():
    c = make_controller("symbolic", "sort")
    a = c.reset(seed=7)
    config = c.episode_config
    assert np.array_equal(c.reset(seed=7), a) and not np.array_equal(c.reset(seed=8), a)
    assert np.array_equal(c.reset(seed=99, options={"episode_config": config.to_dict()}), a)
    with pytest.raises(ValueError, match="episode_config is for task"):
        make_controller("symbolic", "stack").reset(seed=0, options={"episode_config": config})


def test_inapplicable_actions_fail_with_the_planners_reasons():
    c = make_controller("symbolic", "stack")
    s = c.reset(seed=0)
    r = c.execute("place_on(red)")
    assert (r.success, r.steps, r.reason) == (False, 0, "not holding a cube")
    assert np.array_equal(c.abstract_state(), s)
    assert c.execute("pick(green)").success and symbolic_state(c.abstract_state()).held == 1
    r = c.execute("pick(red)")
    assert (r.success, r.steps, r.reason) == (False, 0, "already holding a cube")
    r = c.execute("place_in(slot0)")
    assert (r.success, r.reason) == (False, "this task has no containers")


def test_injected_failures():
    c = make_controller("symbolic", "stack", failure_probs={"pick": 1.0})
    s = c.reset(seed=0)
    r = c.execute("pick(red)")
    assert (r.success, r.reason) == (False, "grasp missed") and r.steps > 0
    assert symbolic_state(c.abstract_state()) == symbolic_state(s)  # nothing moved but the TCP

    c = make_controller("symbolic", "stack", failure_probs={"place_on": 1.0})
    c.reset(seed=0)
    assert c.execute("pick(red)").success
    r = c.execute("place_on(green)")
    assert (r.success, r.reason) == (False, "placement missed")
    assert symbolic_state(c.abstract_state()).supports == (0, 0, 0)  # dropped on the table, let go

    rates = []
    for p in (0.0, 0.3):
        report, _ = run_expert("sort", "symbolic", episodes=40, seed=0, progress=False, failure_probs={"pick": p})
        rates.append(report.mean_macro_steps)
    assert rates[1] > rates[0]  # replanning after failed picks takes more macro steps
    with pytest.raises(ValueError, match="unknown primitives"):
        make_controller("symbolic", "stack", failure_probs={"grasp": 0.1})
    with pytest.raises(ValueError, match="lie in"):
        make_controller("symbolic", "stack", failure_probs={"pick": 1.5})


def test_hierarchical_env_spaces_and_render():
    from gymnasium.utils.env_checker import check_env

    import maniskill_dthrl  # noqa: F401  (registers the DTHRL ids)

    env = gym.make("DTHRL-Sort-v0", backend="symbolic", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (128, 128, 3) and frame.dtype == np.uint8
    colours = {tuple(int(255 * c) for c in rgba[:3]) for rgba in get_task_colours()}
    assert colours <= {tuple(p) for p in frame.reshape(-1, 3)}  # every cube drawn
    env.close()


def get_task_colours():
    from policies.core import geometry as g

    return g.CUBE_RGBA


@pytest.mark.sim
@pytest.mark.parametrize("task", ["stack", "sort"])
def test_seeds_give_the_maniskill_episodes(task):
    sym = make_controller("symbolic", task)
    ms = make_controller("maniskill", task)
    try:
        for seed in (0, 5, 123):
            sym.reset(seed=seed)
            ms.reset(seed=seed)
            a, b = sym.episode_config, ms.episode_config
            assert np.allclose(a.cube_xyz, b.cube_xyz) and np.allclose(a.cube_yaw, b.cube_yaw)
            assert np.array_equal(a.slot_containers, b.slot_containers)
            assert np.array_equal(get_task(task).goal_supports(a), get_task(task).goal_supports(b))
    finally:
        ms.close()
