"""The long-horizon study's equal-information contenders on the rearrangement layout (issue 51):
step-filtered BC and discrete CQL over the object model's set encoder, memoryless
(``--network objects``, ``policies.methods.set_steps``). Trained on a small collected dataset,
loaded weights-only, acting at N = 3 and N = 8 (trained on 3-4), refusing the wrong layout in one
line; CQL's transitions and its regulariser moving Q. Symbolic backend, tiny models, seconds."""

import numpy as np
import pytest
import torch

from policies.cli import main
from policies.core.rearrange_observation import REARRANGE_LAYOUT

TINY = ["--embed-dim", "16", "--set-layers", "1", "--heads", "2", "--batch-size", "32", "--no-progress", "--json"]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> str:
    out = str(tmp_path_factory.mktemp("contenders") / "rearrange.h5")
    assert main(["collect", "--task", "rearrange", "--backend", "symbolic", "--num-cubes", "3-4", "--episodes", "30",
                 "--out", out, "--no-progress"]) == 0
    return out


def _acts_at_three_and_eight(ckpt: str) -> None:
    """The checkpoint loads weights-only as the object model's memoryless policy and plays whole
    episodes at N = 3 and N = 8, scoring the scene's own 2 N + P + 1 macro-actions."""
    from policies.evaluation.runner import evaluate_checkpoint
    from policies.methods import load_policy
    from policies.methods.checkpoint import read_weights_only
    from policies.models.object_dt import ObjectDT

    assert read_weights_only(ckpt)["format"] == "dthrl-checkpoint"  # torch.load(weights_only=True) reads it
    policy = load_policy(ckpt)
    assert isinstance(policy.model, ObjectDT) and not policy.model.cfg.history and policy.reads_layout == "rearrange"
    for n in (3, 8):  # trained on 3 and 4 cubes
        report = evaluate_checkpoint(ckpt, "rearrange", "symbolic", episodes=2, seeds=1, base_seed=7, progress=False,
                                     controller_kwargs={"num_cubes": n}, skip_refused=True)
        assert report.episodes == 2
    import gymnasium as gym

    for n, places in ((3, 4), (8, 6)):  # the family's default places at those sizes
        env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=n)
        obs, _ = env.reset(seed=3)
        policy.reset()
        action = policy.act(obs)
        assert policy.last_scores.shape == (2 * n + places + 1,) and 0 <= action < 2 * n + places + 1
        assert torch.isfinite(policy.last_scores).all()  # no padded (absent) action among the scene's
        env.close()


def test_step_filtered_bc_on_the_data_distance_trains_and_acts_at_any_n(dataset, tmp_path, capsys):
    from policies.methods.bc import BCConfig, training_pairs

    cfg = BCConfig(network="objects", step_filter=True, relabel=True, pel_distance="data")
    pairs, used = training_pairs(cfg, dataset)
    everything, _ = training_pairs(BCConfig(network="objects", relabel=True, pel_distance="data"), dataset)
    assert 0 < used["pairs"] < len(everything["actions"]) and (pairs["detour"] == 0).all()
    assert pairs["states"].shape[1] == REARRANGE_LAYOUT.state_dim
    assert int(pairs["actions"].max()) < REARRANGE_LAYOUT.num_actions  # the padded layout
    out = str(tmp_path / "bc")
    assert main(["train", "--method", "bc", "--network", "objects", "--step-filter", "--relabel", "--pel-distance",
                 "data", "--steps", "20", "--dataset", dataset, "--out", out, *TINY]) == 0
    assert '"pairs": %d' % used["pairs"] in capsys.readouterr().out
    _acts_at_three_and_eight(out + "/ckpt.pt")


def test_cql_on_the_rearrangement_layout_trains_and_acts_at_any_n(dataset, tmp_path):
    out = str(tmp_path / "cql")
    assert main(["train", "--method", "cql", "--network", "objects", "--steps", "20", "--dataset", dataset,
                 "--out", out, *TINY]) == 0
    _acts_at_three_and_eight(out + "/ckpt.pt")


def test_the_wrong_network_for_a_dataset_is_refused_in_one_line(dataset, tmp_path, capsys):
    from policies.data.dataset import write_dataset
    from tests.test_training_seeds import _symbolic_episode

    stack = str(tmp_path / "stack.h5")
    write_dataset(stack, [_symbolic_episode("stack", 1, 0)])
    for method, options, data, says in (("bc", ["--network", "mlp"], dataset, "--network objects"),
                                        ("cql", ["--network", "mlp"], dataset, "--network objects"),
                                        ("bc", ["--network", "objects"], stack, "--network mlp"),
                                        ("cql", ["--network", "objects"], stack, "--network mlp"),
                                        ("bc", ["--network", "objects", "--filter-fraction", "0.5"], dataset,
                                         "--filter-fraction"),
                                        ("cql", ["--network", "objects", "--eval-every", "5"], dataset, "--eval-every")):
        out = tmp_path / f"{method}_{len(options)}_{options[1]}"
        status = main(["train", "--method", method, *options, "--steps", "1", "--dataset", data, "--out", str(out),
                       "--no-progress"])
        err = capsys.readouterr().err.strip()
        assert not out.exists()
        assert status == 2 and len(err.splitlines()) == 1 and says in err, (method, options, err)


# ---- CQL on the family: its transitions and what the regulariser does ---------------------------

def test_cql_transitions_are_the_datasets_steps_with_a_reward_from_success_only(dataset):
    from policies.data.dataset import load_dataset
    from policies.methods.cql import CQLConfig, rearrange_transitions

    data = load_dataset(dataset)
    plain = rearrange_transitions(data, CQLConfig(network="objects", relabel=False))
    episodes = [ep for ep in data.episodes() if ep.length]
    assert len(plain) == sum(ep.length for ep in episodes) and len(plain.table) == len(plain) + len(episodes)
    np.testing.assert_array_equal(plain.next_rows, plain.rows + 1)  # s' is the state after s
    ends = plain.discounts == 0
    assert ends.sum() == sum(ep.success for ep in episodes)  # only reaching the goal ends an episode
    assert (plain.rewards[ends] == 0).all() and (plain.rewards[~ends] == -1).all()
    first = episodes[0]
    table = REARRANGE_LAYOUT.padded_table(first.num_cubes, first.num_places)
    np.testing.assert_array_equal(plain.actions[:first.length], table[first.actions])
    np.testing.assert_array_equal(plain.table[: first.length + 1], first.states)  # the camera's states
    relabelled = rearrange_transitions(data, CQLConfig(network="objects"))
    assert len(relabelled) > len(plain) and (relabelled.discounts == 0).sum() > ends.sum()
    legal = rearrange_transitions(data, CQLConfig(network="objects", relabel=False, regularise_over="legal"))
    assert legal.masks[np.arange(len(legal)), legal.actions].all()
    assert not legal.masks[:, 2 * first.num_cubes:REARRANGE_LAYOUT.max_cubes].any()  # past the scene's cubes: none


def _out_of_data_gap(alpha: float, transitions, updates: int = 100) -> float:
    """Mean over the data's states of (mean Q of the scene's actions the data never took there)
    minus (mean Q of those it took), after ``updates`` CQL updates with ``alpha``."""
    from policies.methods.cql import CQLConfig, CQLLearner, table_batch, table_tensors
    from policies.methods.set_steps import training_set_tokens

    cfg = CQLConfig(network="objects", alpha=alpha, embed_dim=16, set_layers=1, heads=2, lr=3e-3, batch_size=64)
    data = table_tensors(transitions)
    learner = CQLLearner(cfg)
    learner.q.set_tokens = learner.target.set_tokens = training_set_tokens(transitions.table)
    rng = np.random.default_rng(0)
    for _ in range(updates):
        learner.update(table_batch(data, torch.as_tensor(rng.integers(len(transitions), size=cfg.batch_size))))
    taken: dict[int, set] = {}
    for row, action in zip(transitions.rows, transitions.actions):
        taken.setdefault(int(row), set()).add(int(action))
    rows = sorted(taken)
    with torch.no_grad():
        q = learner.q(torch.as_tensor(transitions.table[rows])).numpy()
    gaps = []
    for i, row in enumerate(rows):
        seen = np.zeros(q.shape[1], bool)
        seen[list(taken[row])] = True
        untried = ~seen & np.isfinite(q[i])
        if untried.any():
            gaps.append(q[i, untried].mean() - q[i, seen].mean())
    return float(np.mean(gaps))


def test_the_conservative_term_lowers_the_actions_the_data_never_took(dataset):
    from policies.data.dataset import load_dataset
    from policies.methods.cql import CQLConfig, rearrange_transitions

    transitions = rearrange_transitions(load_dataset(dataset), CQLConfig(network="objects"))
    plain, conservative = _out_of_data_gap(0.0, transitions), _out_of_data_gap(2.0, transitions)
    # the same seed, batches and updates: only alpha differs; with it the untried actions sit lower
    assert conservative < plain - 1.0, (plain, conservative)


# ---- the recipe's three options, passed to the shared object model --------------------------------

RECIPE = ["--reverse-relations", "--action-mask", "--settled"]


@pytest.mark.parametrize("method", ["bc", "cql"])
def test_the_recipes_options_reach_the_object_model_in_training_and_decoding(method, dataset, tmp_path, capsys):
    """``--reverse-relations --action-mask --settled`` on ``bc`` / ``cql --network objects`` set the
    shared ``ObjectModelConfig`` fields (MTGC-DT's, not a copy): the reverse-relation weights and the
    settled flag's input exist in the stored model, the training loss stays finite under the mask
    (no data action is masked), and in decoding every action the camera rules out has probability
    0 while the others keep some, the policy choosing only allowed ones, at N = 3 and N = 8."""
    import json

    import gymnasium as gym

    from policies.core.rearrange_observation import observed_action_mask
    from policies.methods import load_policy
    from policies.methods.set_steps import set_encoder_config

    out = tmp_path / method
    extra = ["--step-filter", "--relabel", "--pel-distance", "data"] if method == "bc" else []
    assert main(["train", "--method", method, "--network", "objects", *extra, *RECIPE, "--steps", "5",
                 "--dataset", dataset, "--out", str(out), *TINY]) == 0
    assert np.isfinite(json.loads(capsys.readouterr().out)["final_loss"])
    policy = load_policy(str(out / "ckpt.pt"))
    model = policy.model
    assert (model.cfg.reverse_relations, model.cfg.action_mask, model.cfg.settled) == (True, True, True)
    keys = model.state_dict().keys()
    assert {"support_rev.weight", "goal_rev.weight"} <= set(keys)
    plain_dim = set_encoder_config(16, 1, 2, 0.0).own_cube_dim
    assert model.cube_embed[0].in_features == plain_dim + 1  # the settled flag is read
    masked_somewhere = False
    for n in (3, 8):
        env = gym.make("DTHRL-Rearrange-v0", backend="symbolic", num_cubes=n)
        obs, _ = env.reset(seed=5)
        policy.reset()
        for _ in range(6):
            allowed = observed_action_mask(obs)
            action = policy.act(obs)
            probs = torch.softmax(policy.last_scores.double(), -1).numpy()
            assert (probs[~allowed] == 0).all() and (probs[allowed] > 0).all()
            assert allowed[action]
            masked_somewhere |= bool((~allowed).any())
            obs, _, done, truncated, _ = env.step(action)
            if done or truncated:
                break
        env.close()
    assert masked_somewhere  # the check above had something to rule out


@pytest.mark.parametrize("method", ["bc", "cql"])
def test_without_the_options_the_contenders_model_is_the_plain_one_and_mlp_refuses_them(method, dataset, tmp_path,
                                                                                         capsys):
    """The defaults keep the plain memoryless model (no reverse weights, every scene action scored),
    and the options on the MLP network are refused in one line."""
    from policies.methods import load_policy

    out = tmp_path / f"{method}_plain"
    assert main(["train", "--method", method, "--network", "objects", "--steps", "2", "--dataset", dataset,
                 "--out", str(out), *TINY]) == 0
    model = load_policy(str(out / "ckpt.pt")).model
    assert not (model.cfg.reverse_relations or model.cfg.action_mask or model.cfg.settled)
    assert "support_rev.weight" not in model.state_dict()
    capsys.readouterr()
    refused = tmp_path / f"{method}_mlp"
    assert main(["train", "--method", method, "--network", "mlp", "--action-mask", "--steps", "1", "--dataset",
                 dataset, "--out", str(refused), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--action-mask" in err and "--network objects" in err, err
    assert not refused.exists()


def test_cql_reports_its_td_loss_by_tenth_of_the_run():
    """The summary's ``loss_by_tenth``: the mean TD loss and regulariser of each tenth of the updates,
    in order (how a budget shows its TD loss flat)."""
    from policies.methods.cql import loss_by_tenth

    losses = np.stack([np.arange(20.0), 100 + np.arange(20.0)], 1)
    tenths = loss_by_tenth(losses)
    assert [t["updates"] for t in tenths] == list(range(2, 21, 2))
    assert tenths[0] == {"updates": 2, "td": 0.5, "cql": 100.5} and tenths[-1]["td"] == 18.5
    assert [t["updates"] for t in loss_by_tenth(losses[:3])] == [1, 2, 3]


def test_bc_cql_and_hac_offer_the_object_network_settings_with_one_definition():
    """``--embed-dim``, ``--set-layers``, ``--heads``, ``--reverse-relations``, ``--action-mask`` and
    ``--settled``: the same flags, defaults and help under ``dthrl train --method bc``, ``cql`` and
    ``hac_online`` (``set_steps.ObjectNetworkConfig``), and no method redeclares one of them."""
    import argparse
    from dataclasses import fields

    from policies.cli.common import add_config_arguments
    from policies.methods.bc import BCConfig
    from policies.methods.cql import CQLConfig
    from policies.methods.hac import HACConfig
    from policies.methods.set_steps import ObjectNetworkConfig

    shared = [f.name for f in fields(ObjectNetworkConfig)]
    assert shared == ["embed_dim", "set_layers", "heads", "reverse_relations", "action_mask", "settled"]
    options = {}
    for config_class in (BCConfig, CQLConfig, HACConfig):
        assert all(name not in vars(config_class).get("__annotations__", {}) for name in shared)
        parser = argparse.ArgumentParser()
        add_config_arguments(parser, config_class)
        options[config_class] = {a.dest: (a.option_strings, a.default, a.help) for a in parser._actions
                                 if a.dest in shared}
    assert options[BCConfig] == options[CQLConfig] == options[HACConfig] and len(options[BCConfig]) == len(shared)
    assert options[BCConfig]["embed_dim"] == (["--embed-dim"], 64, "objects: width of the set encoder (default 64)")
