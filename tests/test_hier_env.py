"""The hierarchical Gymnasium environment over the ManiSkill backend."""

import gymnasium as gym
import numpy as np
import pytest
from conftest import sort_config, stack_config
from gymnasium.utils.env_checker import check_env

from policies import STATE_DIM, STATE_SLICES

pytestmark = pytest.mark.sim  # every test here runs on a live simulator


@pytest.fixture(scope="module", params=["DTHRL-Stack-v0", "DTHRL-Sort-v0"])
def env(request):
    e = gym.make(request.param)
    yield e
    e.close()


def test_check_env_passes(env):
    check_env(env.unwrapped, skip_render_check=True)


def test_spaces_and_seeding(env):
    assert env.observation_space.shape == (STATE_DIM,) and env.action_space.n == 10
    a, info = env.reset(seed=11)
    b, _ = env.reset(seed=12)
    c, _ = env.reset(seed=11)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, b)
    assert info["task_id"] == int(a[STATE_SLICES["task"]].argmax())
    np.testing.assert_array_equal(info["goal"], a[STATE_SLICES["goal"]])
    assert info["optimal_plan_length"] in (2, 4, 6)


def test_same_seed_same_steps_whatever_ran_before(env):
    # A grasp is where PhysX state left over from an earlier episode would show.
    outcomes = []
    for previous in (1, 2, 0):
        env.reset(seed=5)
        env.step(previous)  # a different episode before each repetition
        env.reset(seed=21)
        outcomes.append(env.step(0)[0])
    for other in outcomes[1:]:
        np.testing.assert_array_equal(outcomes[0], other)


def test_inapplicable_action_fails_without_ending_the_episode(env):
    env.reset(seed=3)
    obs, reward, terminated, truncated, info = env.step(9)  # put_down with nothing held
    assert (reward, terminated, truncated) == (0.0, False, False)
    assert info["primitive_success"] is False and info["failure_reason"] == "not holding a cube"
    assert info["duration"] == 0 and info["macro_steps"] == 1
    with pytest.raises(ValueError):
        env.step(42)


def test_expert_episode_gives_sparse_reward_and_durations():
    from policies.core.expert import SymbolicExpert

    env = gym.make("DTHRL-Stack-v0")
    obs, info = env.reset(options={"episode_config": stack_config(order=(1, 2, 0))}, seed=0)
    expert = SymbolicExpert(env.unwrapped.task)
    rewards, durations = [], []
    for _ in range(info["optimal_plan_length"]):
        obs, reward, terminated, truncated, info = env.step(expert.act(obs))
        rewards.append(reward)
        durations.append(info["duration"])
    assert rewards == [0.0, 0.0, 0.0, 1.0] and terminated and info["success"]
    assert all(d > 0 for d in durations) and info["low_level_steps"] == sum(durations)
    env.close()


def test_macro_step_limit_truncates():
    env = gym.make("DTHRL-Sort-v0", max_macro_steps=2)
    env.reset(options={"episode_config": sort_config()}, seed=0)
    assert env.step(9)[3] is False
    _, _, terminated, truncated, _ = env.step(9)
    assert truncated and not terminated
    env.close()


def test_render_rgb_array():
    env = gym.make("DTHRL-Sort-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (512, 512, 3) and frame.dtype == np.uint8
    env.close()


def test_a_renderer_is_made_beside_a_renderer_less_env_that_holds_a_render_material():
    """A renderer-less ManiSkill task holds one render material for its life (cheap rebuilds);
    an env with a renderer made in the same process meanwhile frees it first (a live one would tie
    SAPIEN to another device), and both go on working."""
    from maniskill_dthrl.tasks import common

    plain = gym.make("DTHRL-Stack-v0")
    first = plain.reset(seed=3)[0]
    assert plain.unwrapped.controller.sim in common._MATERIAL_HOLDERS
    rendering = gym.make("DTHRL-Sort-v0", render_mode="rgb_array")
    rendering.reset(seed=0)
    assert rendering.render().shape == (512, 512, 3)
    np.testing.assert_array_equal(plain.reset(seed=3)[0], first)
    rendering.reset(seed=1)
    assert rendering.render().shape == (512, 512, 3)
    plain.close()
    rendering.close()
