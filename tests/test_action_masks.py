"""Action masks on the macro envs (``env.unwrapped.action_masks()``, ``info["action_mask"]``):
they agree with the symbolic model's preconditions in every backend, a masked action taken fails
as inapplicable, MaskablePPO trains on them; and the registered ``max_episode_steps``."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import policies  # noqa: F401 (registers the ids)
from policies.core.expert import SymbolicExpert
from policies.core.macro_actions import vocabulary
from policies.core.scene import SCENE_SIZES
from policies.core.tasks import TASKS, get_task


def symbolic_applicability(task, state: np.ndarray) -> np.ndarray:
    """(num_actions,) bool, action by action from the symbolic model: the reference the masks are
    checked against (not ``TaskSpec.action_mask``, which they come from)."""
    return np.array([task.inapplicable_reason(state, a) is None for a in vocabulary(task.num_cubes)])


def check_episode(env, actions_of, seed: int) -> tuple[int, int]:
    """Run one episode of ``env`` (a made DTHRL env), choosing each action with
    ``actions_of(obs, mask)``, and check at every step that the mask is the symbolic model's
    applicability, and that an action taken against the mask failed in zero control steps with
    the model's reason while one the mask allowed ran. Returns (steps, masked actions taken)."""
    task = env.unwrapped.task
    obs, info = env.reset(seed=seed)
    steps = masked_taken = 0
    done = False
    while not done:
        mask = info["action_mask"]
        assert mask.shape == (task.num_actions,) and mask.dtype == bool
        np.testing.assert_array_equal(mask, symbolic_applicability(task, obs))
        np.testing.assert_array_equal(env.unwrapped.action_masks(), mask)
        action = actions_of(obs, mask)
        reason = task.inapplicable_reason(obs, action)
        obs, _, terminated, truncated, info = env.step(action)
        if mask[action]:
            assert info["duration"] > 0, info
        else:
            masked_taken += 1
            assert (info["primitive_success"], info["duration"], info["failure_reason"]) == (False, 0, reason), info
        steps += 1
        done = terminated or truncated
    return steps, masked_taken


@pytest.mark.parametrize("name, num_cubes, initial_towers", [("stack", 3, False), ("sort", 3, False),
                                                             ("stack", 5, True), ("sort", 4, True)])
def test_symbolic_masks_are_the_preconditions(name, num_cubes, initial_towers):
    env = gym.make(get_task(name).gym_id, backend="symbolic", num_cubes=num_cubes, initial_towers=initial_towers,
                   failure_probs={"pick": 0.2, "place_on": 0.2, "place_in": 0.2})  # states after failures too
    expert = SymbolicExpert(env.unwrapped.task)
    rng = np.random.default_rng(0)
    masked_taken = 0
    for seed in range(3):
        check_episode(env, lambda obs, mask: expert.act(obs), seed)
        # uniformly random, masked actions included (most of them are masked in most states)
        masked_taken += check_episode(env, lambda obs, mask: int(rng.integers(len(mask))), 100 + seed)[1]
        # random among the applicable ones: the masked agent's view, deeper into the episode
        check_episode(env, lambda obs, mask: int(rng.choice(np.flatnonzero(mask))), 200 + seed)
    assert masked_taken > 0
    env.close()


def test_action_masks_before_reset_is_an_error():
    env = gym.make("DTHRL-Stack-v0", backend="symbolic")
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.action_masks()
    env.close()


def test_check_env_passes_with_masks():
    for spec in TASKS.values():
        env = gym.make(spec.gym_id, backend="symbolic", disable_env_checker=True)
        check_env(env.unwrapped, skip_render_check=True)
        env.close()


class ChosenActions(gym.Wrapper):
    """Records, per step, the mask the env gave for the state and the action chosen in it."""

    def __init__(self, env):
        super().__init__(env)
        self.chosen: list[tuple[np.ndarray, int]] = []

    def step(self, action):
        self.chosen.append((self.env.unwrapped.action_masks(), int(action)))
        return self.env.step(action)


def test_maskable_ppo_never_picks_a_masked_action():
    sb3_contrib = pytest.importorskip("sb3_contrib", reason="the test extra's sb3-contrib is not installed")
    env = ChosenActions(gym.make("DTHRL-Stack-v0", backend="symbolic"))
    # two rollouts, each followed by an update: the second acts on weights the first trained
    model = sb3_contrib.MaskablePPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    assert len(env.chosen) >= 128
    assert all(mask[action] for mask, action in env.chosen)
    assert any(not mask.all() for mask, _ in env.chosen)  # the masks did exclude actions
    obs, _ = env.reset(seed=7)
    action, _ = model.predict(obs, action_masks=env.unwrapped.action_masks(), deterministic=True)
    assert env.unwrapped.action_masks()[int(action)]
    env.close()


# ---- max_episode_steps ---------------------------------------------------------------------------


def truncation_step(env, seed: int = 0) -> int:
    """The macro step at which an episode of put_down-with-nothing-held (always inapplicable, so
    never a success) is truncated."""
    env.reset(seed=seed)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step(env.unwrapped.task.num_actions - 1)
        assert not terminated
        steps += 1
    return steps


@pytest.mark.parametrize("name", sorted(TASKS))
def test_registered_time_limit_never_truncates_before_the_env(name):
    spec = gym.spec(TASKS[name].gym_id)
    limits = {n: get_task(name, n).max_macro_steps for n in SCENE_SIZES[name]}
    assert spec.max_episode_steps == max(limits.values())
    assert limits[3] == TASKS[name].max_macro_steps  # the default scene: 16 stacking, 20 sorting
    for n, limit in limits.items():
        env = gym.make(spec.id, backend="symbolic", num_cubes=n)
        assert env.spec.max_episode_steps == spec.max_episode_steps and env.unwrapped.max_macro_steps == limit
        assert truncation_step(env) == limit  # the env's own limit, at every size
        env.close()
    env = gym.make(spec.id, backend="symbolic", max_macro_steps=3)  # a shorter limit of one's own still holds
    assert truncation_step(env) == 3
    env.close()


# ---- the simulators: one short episode each --------------------------------------------------------

SIM_ACTIONS = ("put_down(table)", "pick(red)", "pick(green)", "place_on(red)", "place_in(slot0)", "put_down(table)")
"""Masked, applicable, masked (holding), masked (on itself), masked (no bins), applicable."""


@pytest.mark.sim
@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
def test_simulator_masks_are_the_preconditions(backend):
    from policies.core.macro_actions import decode

    env = gym.make("DTHRL-Stack-v0", backend=backend, max_macro_steps=len(SIM_ACTIONS))
    planned = iter(decode(a).index for a in SIM_ACTIONS)
    steps, masked_taken = check_episode(env, lambda obs, mask: next(planned), seed=3)
    env.close()
    assert (steps, masked_taken) == (len(SIM_ACTIONS), 4)
