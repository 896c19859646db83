"""Discrete CQL (``policies.methods.cql``): its regulariser on hand-made batches, its double-DQN
targets and target updates, that it learns from hac_offline's very transitions, that alpha > 0
lowers the values of actions the data never took, and train -> weights-only file -> policy ->
``dthrl train`` / ``dthrl eval`` in the symbolic backend (no simulator)."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.state import STATE_DIM


@pytest.fixture(scope="module")
def symbolic_dataset(tmp_path_factory) -> str:
    """Six 3-cube stacking episodes of the symbolic model: an expert one and five that wander first."""
    from policies.data.dataset import write_dataset
    from tests.test_training_seeds import _symbolic_episode

    path = str(tmp_path_factory.mktemp("cql") / "stack.h5")
    write_dataset(path, [_symbolic_episode("stack", seed, detour) for seed, detour in
                         ((1, 0), (2, 2), (3, 4), (4, 3), (5, 6), (6, 1))])
    return path


def _small(**overrides):
    from policies.methods.cql import CQLConfig

    return CQLConfig(**{"hidden": 32, "batch_size": 32, "steps": 40, **overrides})


# ---- the regulariser -----------------------------------------------------------------------------

def test_the_regulariser_is_logsumexp_minus_the_data_actions_value_over_the_allowed_actions():
    from policies.methods.cql import cql_regulariser

    q = torch.tensor([[0.0, -1.0, -2.0, -3.0], [-5.0, -5.0, 0.0, -5.0]], requires_grad=True)
    actions = torch.tensor([1, 2])
    value = cql_regulariser(q, actions)
    expected = torch.logsumexp(q.detach(), 1) - torch.tensor([-1.0, 0.0])
    assert torch.allclose(value, expected)
    assert float(value[0].detach()) == pytest.approx(float(np.log(np.exp([0.0, -1, -2, -3]).sum())) + 1.0)
    assert torch.all(value >= 0)
    # its gradient is softmax(Q) - onehot(a_data): every action pushed down by its weight, the data's pushed up
    value.sum().backward()
    assert torch.allclose(q.grad, torch.softmax(q.detach(), 1) - nn.functional.one_hot(actions, 4).float())
    assert torch.allclose(q.grad.sum(1), torch.zeros(2), atol=1e-6)  # a shift of every Q by a constant changes nothing

    # masked actions are left out: their value does not count and gets no gradient
    mask = torch.tensor([[False, True, True, False], [True, True, True, True]])
    q2 = q.detach().clone().requires_grad_(True)
    value = cql_regulariser(q2, actions, mask)
    assert float(value[0].detach()) == pytest.approx(float(np.log(np.exp(-1.0) + np.exp(-2.0))) + 1.0)
    assert float(value[1].detach()) == pytest.approx(float(expected[1]))
    value.sum().backward()
    assert q2.grad[0, 0] == 0 and q2.grad[0, 3] == 0 and q2.grad[0, 2] > 0 and q2.grad[0, 1] < 0
    raised = q.detach().clone()
    raised[0, [0, 3]] = 100.0  # masked actions valued far above the rest: no change
    assert torch.allclose(cql_regulariser(raised, actions, mask), value.detach())
    # the only allowed action is the data's: nothing to push down
    only = torch.nn.functional.one_hot(actions, 4).bool()
    assert torch.allclose(cql_regulariser(q.detach(), actions, only), torch.zeros(2))


def test_the_legal_masks_are_the_preconditions_plus_the_data_action():
    from policies.core.macro_actions import decode
    from policies.core.tasks import get_task
    from policies.methods.cql import batch_tensors, legal_masks
    from policies.methods.hac import Transitions
    from tests.conftest import stack_config

    spec = get_task("stack")
    s0 = spec.initial_state(stack_config(order=(0, 1, 2))).astype(np.float32)
    place_on_red, pick_green = decode("place_on(red)").index, decode("pick(green)").index
    masks = legal_masks(np.stack([s0, s0]), np.array([pick_green, place_on_red]))  # place_on(red): nothing is held
    assert not spec.action_mask(s0)[place_on_red]
    assert np.array_equal(masks[0], spec.action_mask(s0))
    assert masks[1, place_on_red] and np.array_equal(np.delete(masks[1], place_on_red), np.delete(masks[0], place_on_red))
    t = Transitions(np.stack([s0]), np.array([pick_green]), np.zeros(1, np.float32), np.stack([s0]), np.zeros(1, np.float32))
    assert "masks" not in batch_tensors(t, _small())
    assert torch.equal(batch_tensors(t, _small(regularise_over="legal"))["masks"][0], torch.as_tensor(masks[0]))


# ---- the TD part ---------------------------------------------------------------------------------

class _Fixed(nn.Module):
    """A 'network' that gives the same Q-values for every state."""

    def __init__(self, values):
        super().__init__()
        self.values = nn.Parameter(torch.tensor(values, dtype=torch.float32))

    def forward(self, states):
        return self.values.expand(len(states), -1)


def test_targets_are_double_dqn_the_online_argmax_valued_by_the_target_network():
    from policies.methods.cql import CQLLearner
    from policies.methods.hac import HORIZON, legal_floor

    learner = CQLLearner(_small(gamma=0.9))
    learner.q, learner.target = _Fixed([-3.0, -1.0, -2.0]), _Fixed([-0.5, -4.0, -6.0])
    batch = {"next_states": torch.zeros(3, STATE_DIM), "rewards": torch.tensor([-1.0, 0.0, -float(HORIZON)]),
             "discounts": torch.tensor([0.9, 0.0, 0.0])}
    # the online critic's best next action is 1; the target values it -4 (its own max, -0.5, is not taken)
    assert learner.targets(batch).tolist() == pytest.approx([-1.0 + 0.9 * -4.0, 0.0, -HORIZON])
    learner.target = _Fixed([-0.5, -40.0, -6.0])  # below the legal floor (-8.8): clipped there
    assert float(learner.targets(batch)[0]) == pytest.approx(-1.0 + 0.9 * legal_floor(0.9))


def test_the_target_network_follows_by_polyak_or_by_periodic_copies(symbolic_dataset):
    import copy

    from policies.methods.cql import CQLLearner, batch_tensors, training_transitions

    batch = batch_tensors(training_transitions(_small(), symbolic_dataset, np.random.default_rng(0)), _small())
    for cfg in (_small(target_every=2), _small(target_tau=0.5)):
        learner = CQLLearner(cfg)
        first = copy.deepcopy(learner.target.state_dict())
        learner.update(batch)
        after_one = learner.target.state_dict()
        same = all(torch.equal(first[k], after_one[k]) for k in first)
        equal_q = all(torch.equal(learner.q.state_dict()[k], after_one[k]) for k in first)
        assert (same, equal_q) == ((True, False) if cfg.target_every else (False, False))
        learner.update(batch)
        copied = all(torch.equal(learner.q.state_dict()[k], learner.target.state_dict()[k]) for k in first)
        assert copied == bool(cfg.target_every)


def test_it_learns_from_hac_offlines_own_transitions(symbolic_dataset):
    from policies.data.dataset import load_dataset
    from policies.methods.cql import hac_settings, training_transitions
    from policies.methods.hac import HACConfig, Transitions, dataset_transitions

    cfg = _small(her_future=2, seed=3)
    ours = training_transitions(cfg, symbolic_dataset, np.random.default_rng(3))
    hac = dataset_transitions(load_dataset(symbolic_dataset).episodes(), HACConfig(her_future=2, seed=3),
                              np.random.default_rng(3))
    assert len(ours) == len(hac) > 0 and any(r == 0.0 for r in hac.rewards)
    assert all(np.array_equal(getattr(ours, f), getattr(hac, f)) for f in Transitions._FIELDS)
    assert len(training_transitions(_small(her_future=0), symbolic_dataset, np.random.default_rng(0))) < len(ours)
    assert hac_settings(cfg).her_future == 2 and hac_settings(cfg).gamma == cfg.gamma


# ---- what the regulariser does -------------------------------------------------------------------

def _out_of_data_gap(alpha: float, transitions, steps: int = 300) -> float:
    """Mean over the data's states of (mean Q of the actions the data never took there) minus (mean
    Q of those it took), after ``steps`` updates with ``alpha``."""
    from policies.methods.cql import CQLLearner, batch_tensors

    cfg = _small(alpha=alpha, steps=steps, lr=3e-3)
    data = batch_tensors(transitions, cfg)
    learner = CQLLearner(cfg)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        learner.update({k: v[torch.as_tensor(rng.integers(len(transitions), size=cfg.batch_size))] for k, v in data.items()})
    taken: dict[bytes, set] = {}
    for s, a in zip(transitions.states, transitions.actions):
        taken.setdefault(s.tobytes(), set()).add(int(a))
    states = np.stack([np.frombuffer(k, np.float32) for k in taken])
    with torch.no_grad():
        q = learner.q(torch.as_tensor(states)).numpy()
    seen = np.zeros_like(q, dtype=bool)
    for i, actions in enumerate(taken.values()):
        seen[i, list(actions)] = True
    return float(np.mean([q[i, ~seen[i]].mean() - q[i, seen[i]].mean() for i in range(len(q)) if (~seen[i]).any()]))


def test_alpha_above_zero_lowers_the_values_of_actions_the_data_never_took(symbolic_dataset):
    from policies.methods.cql import training_transitions

    transitions = training_transitions(_small(), symbolic_dataset, np.random.default_rng(0))
    plain, conservative = _out_of_data_gap(0.0, transitions), _out_of_data_gap(1.0, transitions)
    # without the regulariser the untried actions are valued about like the tried ones (the network
    # extrapolates); with it they sit well below
    assert conservative < plain - 1.0, (plain, conservative)


# ---- checkpoint, policy, commands ----------------------------------------------------------------

def test_train_save_weights_only_load_acts_as_the_trained_critic(symbolic_dataset, tmp_path):
    from policies.data.dataset import load_dataset
    from policies.methods import get_method, load_policy
    from policies.methods.cql import train_cql

    states = np.concatenate([ep.states for ep in load_dataset(symbolic_dataset).episodes()])
    seen = {}

    def final_actions(network, updates):  # the critic as training leaves it, just before it is saved
        with torch.no_grad():
            seen["actions"] = network(torch.as_tensor(states)).argmax(1).tolist()
        return {}

    cfg = _small(steps=30, eval_every=30, regularise_over="legal", target_every=5)
    summary = train_cql(cfg, str(tmp_path / "run"), symbolic_dataset, progress=False, evaluate_fn=final_actions)
    assert summary["steps"] == 30 and summary["transitions"] > 0 and np.isfinite(summary["final_loss"])
    raw = torch.load(str(tmp_path / "run" / "ckpt.pt"), weights_only=True)
    assert raw["kind"] == "cql" and raw["config"]["regularise_over"] == "legal" and raw["meta"]["updates"] == 30
    policy = get_method("cql").load_policy(raw)
    policy.reset()
    assert [policy.act(s) for s in states] == seen["actions"]
    assert [load_policy(str(tmp_path / "run" / "ckpt.pt")).act(s) for s in states] == seen["actions"]
    assert len(set(seen["actions"])) > 1  # not a constant policy that would match anything constant


def test_dthrl_train_and_eval_in_the_symbolic_backend(symbolic_dataset, tmp_path, capsys):
    from policies.cli import main
    from policies.methods import get_method, method_names

    assert "cql" in method_names()
    out = tmp_path / "cql"
    assert main(["train", "--method", "cql", "--dataset", symbolic_dataset, "--out", str(out), "--steps", "20",
                 "--hidden", "16", "--batch-size", "16", "--alpha", "0.5", "--json", "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 20 and np.isfinite(summary["final_cql"])
    for extra in ([], ["--skip-refused"]):
        assert main(["eval", "--checkpoint", str(out / "ckpt.pt"), "--backend", "symbolic", "--task", "stack",
                     "--episodes", "3", "--seeds", "1", "--json", "--no-progress", *extra]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["episodes"] == 3 and 0.0 <= report["success_rate_mean"] <= 1.0
    method = get_method("cql")
    assert method.describe({**vars(method.config()), "steps": 20, "alpha": 0.5}) == "20 updates, alpha 0.5"
    with pytest.raises(ValueError, match="alpha must be >= 0"):
        method.config(alpha=-1.0)
    assert NUM_MACRO_ACTIONS == 10
