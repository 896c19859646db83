"""``SkipRefused`` (``dthrl eval --skip-refused``): a policy that never chooses again a
macro-action the controller refused in the same state, read from its own observations only."""

import gymnasium as gym
import numpy as np
import pytest
import torch

import policies  # noqa: F401 (registers the ids)
from policies.core.tasks import get_task
from policies.evaluation.runner import run_policy_episode
from policies.models.policy import GreedyStatePolicy, SkipRefused

PUT_DOWN, PICK_RED = 9, 0


class FixedScores(torch.nn.Module):
    """Scores that ignore the state: put_down first (refused while nothing is held), then pick red."""

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        scores = torch.zeros(states.shape[0], 10)
        scores[:, PUT_DOWN], scores[:, PICK_RED] = 2.0, 1.0
        return scores


@pytest.fixture
def env():
    env = gym.make(get_task("stack").gym_id, backend="symbolic", disable_env_checker=True)
    yield env
    env.close()


def test_a_greedy_policy_repeats_a_refused_action_and_skipping_it_takes_the_next_best(env):
    greedy = run_policy_episode(env, GreedyStatePolicy(FixedScores()), seed=5)
    assert greedy.inapplicable_steps == greedy.macro_steps and greedy.ended_looping  # put_down, refused, to the limit

    policy = SkipRefused(GreedyStatePolicy(FixedScores()))
    obs, _ = env.reset(seed=5)
    policy.reset()
    chosen, refused = [], []
    for _ in range(6):
        action = policy.act(obs)
        before = obs.copy()
        obs, *_, info = env.step(action)
        chosen.append(action)
        refused.append(info["duration"] == 0)
        assert refused[-1] == np.array_equal(obs, before)  # a refusal leaves the state bit for bit
    # refused put_down, then pick red; holding red, put_down applies: the list was cleared by the change
    assert chosen[:3] == [PUT_DOWN, PICK_RED, PUT_DOWN] and refused[:3] == [True, False, False]
    skipping = run_policy_episode(env, SkipRefused(GreedyStatePolicy(FixedScores())), seed=5)
    assert skipping.inapplicable_steps < skipping.macro_steps / 2 and not skipping.ended_looping


def test_every_action_refused_leaves_the_scores_alone_and_a_policy_that_cannot_skip_is_refused():
    policy = GreedyStatePolicy(FixedScores())
    policy.excluded = frozenset(range(10))
    assert policy.act(np.zeros(66, dtype=np.float32)) == PUT_DOWN
    with pytest.raises(ValueError, match="cannot skip refused"):
        SkipRefused(object())
    wrapped = SkipRefused(GreedyStatePolicy(FixedScores()))
    assert wrapped.readable_cubes == 3 and wrapped.temperature == 0.0  # the policy's own attributes


def test_a_checkpoint_exported_with_the_rule_acts_with_it_wherever_it_is_loaded(tmp_path):
    from policies.checkpoints import policy_checkpoint
    from policies.evaluation.runner import load_macro_policy
    from policies.methods import load_policy
    from policies.methods.checkpoint import export_checkpoint, weights_sha256

    shipped = policy_checkpoint("objects")
    export_checkpoint(shipped, str(tmp_path / "plain.pt"), skip_refused=False)
    export_checkpoint(str(tmp_path / "plain.pt"), str(tmp_path / "skip.pt"), skip_refused=True)
    export_checkpoint(str(tmp_path / "skip.pt"), str(tmp_path / "kept.pt"))  # None: as the source
    export_checkpoint(str(tmp_path / "plain.pt"), str(tmp_path / "still_plain.pt"))
    assert not isinstance(load_policy(str(tmp_path / "plain.pt")), SkipRefused)
    assert not isinstance(load_policy(str(tmp_path / "still_plain.pt")), SkipRefused)
    assert isinstance(load_policy(str(tmp_path / "skip.pt")), SkipRefused)
    assert isinstance(load_policy(str(tmp_path / "kept.pt")), SkipRefused)
    assert weights_sha256(str(tmp_path / "skip.pt")) == weights_sha256(shipped)
    sampled = load_macro_policy(str(tmp_path / "skip.pt"), temperature=1.0, skip_refused=True)
    assert isinstance(sampled, SkipRefused) and not isinstance(sampled.policy, SkipRefused)
    assert sampled.policy.temperature == 1.0
