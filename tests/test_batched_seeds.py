"""Seeds trained together (``policies.methods.batched``) end where their lone runs end, with
dropout on: the fixed and the object-centric MTGC-DT and the BC MLP. No simulator."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import rollout_episode

from policies.methods.batched import train_seeds
from policies.methods.bc import BCConfig, train_bc
from policies.methods.checkpoint import load_checkpoint
from policies.methods.mtgc_dt import TrainConfig, train

SEEDS = [0, 1, 2]
STEPS = 4
# full learning rate from the first step (no warm-up), so that 4 steps move every weight well past the tolerance
_TINY_DT = dict(embed_dim=16, layers=1, heads=2, set_layers=1, dropout=0.1, steps=STEPS, batch_size=6,
                warmup_steps=1, lr=1e-3)
CONFIGS = {
    "fixed": ("mtgc_dt", TrainConfig(**_TINY_DT)),
    "fixed_normalized": ("mtgc_dt", TrainConfig(normalized=True, **_TINY_DT)),
    "objects": ("mtgc_dt", TrainConfig(architecture="objects", **_TINY_DT)),
    "bc": ("bc", BCConfig(hidden=16, layers=2, dropout=0.1, steps=STEPS, batch_size=16)),
}
ATOL = 1e-5


def _episode(task: str, seed: int, random_steps: int):
    """A 3-cube symbolic episode: ``random_steps`` legal random macro-actions, then the optimal plan."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController
    from policies.core.tasks import get_task
    spec = get_task(task)
    controller = SymbolicPrimitiveController(spec)
    rng = np.random.default_rng(seed)
    states, actions = [controller.reset(seed=seed)], []
    for _ in range(random_steps):
        legal = [a for a in range(spec.num_actions) if spec.inapplicable_reason(states[-1], a) is None]
        actions.append(int(rng.choice(legal)))
        controller.execute(actions[-1])
        states.append(controller.abstract_state())
    for a in spec.optimal_plan(states[-1])[: 1 + seed % 3 if random_steps else None]:  # some stop short: failures
        actions.append(int(a))
        controller.execute(a)
        states.append(controller.abstract_state())
    return rollout_episode(task, spec, states, actions, seed, "expert" if not random_steps else "random")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    from policies.data.dataset import write_dataset

    episodes = [_episode(task, seed, random_steps) for task in ("stack", "sort") for seed, random_steps in
                ((1, 0), (2, 3), (3, 5), (4, 2))]
    path = str(tmp_path_factory.mktemp("data") / "symbolic.h5")
    write_dataset(path, episodes)
    return path


def _lone(kind: str, cfg, seed: int, out: str, data: str) -> dict:
    return (train if kind == "mtgc_dt" else train_bc)(replace(cfg, seed=seed), out, data, progress=False)


def _initial_weights(kind: str, cfg, seed: int) -> dict:
    from policies.methods.bc import BCNet
    from policies.methods.mtgc_dt import build_model

    torch.manual_seed(seed)
    return (build_model(cfg) if kind == "mtgc_dt" else BCNet(cfg)).state_dict()


def _assert_same_checkpoint(a: dict, b: dict) -> None:
    """Same format, keys, config and meta; weights (and optimiser moments) within ``ATOL``;
    the generator states exactly."""
    assert a.keys() == b.keys() and a["config"] == b["config"] and a["meta"] == b["meta"]
    assert a["kind"] == b["kind"] and a["dataset_sha256"] == b["dataset_sha256"]
    assert a["model"].keys() == b["model"].keys()
    for k in a["model"]:
        assert torch.allclose(a["model"][k], b["model"][k], atol=ATOL, rtol=0), k
    if "resume" in b:
        ra, rb = a["resume"], b["resume"]
        assert ra.keys() == rb.keys() and ra["scheduler"] == rb["scheduler"] and ra["numpy_rng"] == rb["numpy_rng"]
        assert torch.equal(ra["torch_rng"], rb["torch_rng"])  # every dropout mask drawn, none more
        oa, ob = ra["optimizer"], rb["optimizer"]
        assert oa["param_groups"] == ob["param_groups"] and oa["state"].keys() == ob["state"].keys()
        for i, state in ob["state"].items():
            assert state.keys() == oa["state"][i].keys()
            for k, v in state.items():
                assert oa["state"][i][k].shape == v.shape and torch.allclose(oa["state"][i][k], v, atol=ATOL, rtol=0)


@pytest.mark.parametrize("name", list(CONFIGS))
def test_each_seed_trained_with_others_ends_where_it_ends_alone(name, dataset, tmp_path):
    kind, cfg = CONFIGS[name]
    outs = [str(tmp_path / f"batched_{s}") for s in SEEDS]
    together = train_seeds(kind, cfg, SEEDS, outs, dataset, progress=False)
    for seed, out, summary in zip(SEEDS, outs, together):
        alone = _lone(kind, cfg, seed, str(tmp_path / f"alone_{seed}"), dataset)
        assert summary.keys() == alone.keys() and summary["steps"] == alone["steps"] == STEPS
        assert summary["final_loss"] == pytest.approx(alone["final_loss"], abs=1e-5)
        a, b = load_checkpoint(f"{out}/ckpt.pt"), load_checkpoint(f"{tmp_path}/alone_{seed}/ckpt.pt")
        _assert_same_checkpoint(a, b)
    # the seeds really differ (initialisation, data order, dropout), and training moved the weights
    first, second = (load_checkpoint(f"{out}/ckpt.pt")["model"] for out in outs[:2])
    assert all(not torch.allclose(first[k], second[k], atol=1e-3) for k in first if first[k].numel() > 1
               and first[k].std() > 0)
    initial = _initial_weights(kind, cfg, SEEDS[0])
    assert min(float((first[k] - initial[k]).abs().max()) for k in first) > 10 * ATOL


@pytest.mark.parametrize("name", ["fixed", "bc"])
def test_a_seed_with_another_seeds_dropout_masks_fails_the_comparison(name, dataset, tmp_path, monkeypatch):
    # The comparison is sensitive to dropout: the same batched run with every seed drawing its
    # masks from the first seed's generator state no longer matches the lone runs.
    from policies.methods import batched

    kind, cfg = CONFIGS[name]
    build = batched._seed_models

    def shared_masks(*args):
        models, rngs, generators = build(*args)
        for g in generators[1:]:
            g.set_state(generators[0].get_state())
        return models, rngs, generators

    monkeypatch.setattr(batched, "_seed_models", shared_masks)
    outs = [str(tmp_path / f"batched_{s}") for s in SEEDS[:2]]
    train_seeds(kind, cfg, SEEDS[:2], outs, dataset, progress=False)
    _lone(kind, cfg, SEEDS[1], str(tmp_path / "alone"), dataset)
    a, b = load_checkpoint(f"{outs[1]}/ckpt.pt")["model"], load_checkpoint(f"{tmp_path}/alone/ckpt.pt")["model"]
    assert not all(torch.allclose(a[k], b[k], atol=ATOL, rtol=0) for k in a)


def test_a_batched_checkpoint_resumes_alone_exactly(dataset, tmp_path):
    kind, cfg = CONFIGS["objects"]
    short = replace(cfg, steps=2)
    outs = [str(tmp_path / f"batched_{s}") for s in SEEDS[:2]]
    train_seeds(kind, short, SEEDS[:2], outs, dataset, progress=False)
    train(replace(cfg, seed=SEEDS[1]), outs[1], dataset, resume=True, progress=False)  # 2 -> 4 steps alone
    _lone(kind, cfg, SEEDS[1], str(tmp_path / "alone"), dataset)
    _assert_same_checkpoint(load_checkpoint(f"{outs[1]}/ckpt.pt"), load_checkpoint(f"{tmp_path}/alone/ckpt.pt"))


def test_what_seeds_trained_together_refuse(dataset, tmp_path):
    kind, cfg = CONFIGS["fixed"]
    outs = [str(tmp_path / "a"), str(tmp_path / "b")]
    with pytest.raises(ValueError, match="learning curve"):
        train_seeds(kind, replace(cfg, eval_every=2), [0, 1], outs, dataset, progress=False)
    with pytest.raises(ValueError, match="attention_dropout"):
        train_seeds(kind, replace(cfg, attention_dropout=0.1), [0, 1], outs, dataset, progress=False)
    with pytest.raises(ValueError, match="one output folder per seed"):
        train_seeds(kind, cfg, [0, 1], outs[:1], dataset, progress=False)
    with pytest.raises(ValueError, match="trains"):
        train_seeds("hac_offline", cfg, [0, 1], outs, dataset, progress=False)
    train_seeds(kind, replace(cfg, steps=1), [0, 1], outs, dataset, progress=False)
    with pytest.raises(ValueError, match="exists"):
        train_seeds(kind, cfg, [0, 1], outs, dataset, progress=False)


def test_the_object_model_on_present_tokens_only_computes_what_it_computes_on_all(dataset):
    from policies.data.dataset import load_dataset
    from policies.data.sequences import build_sequences, object_sequences
    from policies.methods.mtgc_dt import build_model, loss_terms, training_batch, training_set_tokens

    cfg = TrainConfig(architecture="objects", embed_dim=16, layers=1, heads=2, set_layers=2, dropout=0.0)
    seq = object_sequences(build_sequences(load_dataset(dataset), max_steps=32))
    set_tokens = training_set_tokens(cfg, seq)
    assert set_tokens == 7  # header, 3 cubes, 3 slots of 13
    torch.manual_seed(0)
    model = build_model(cfg)
    batch = training_batch(seq, np.arange(len(seq)), torch.device("cpu"))
    results = []
    for tokens in (None, set_tokens):
        model.zero_grad()
        terms = loss_terms(model, batch, cfg, tokens)
        terms["loss"].backward()
        logits = model(batch["states"], batch["actions"], batch["timesteps"], batch["mask"], batch["segments"], tokens)
        results.append((logits[batch["mask"]].detach(), terms["loss"].detach(),
                        {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}))
    (logits_all, loss_all, grads_all), (logits_few, loss_few, grads_few) = results
    assert torch.equal(torch.isinf(logits_all), torch.isinf(logits_few))
    real = torch.isfinite(logits_all)
    assert torch.allclose(logits_all[real], logits_few[real], atol=1e-5)
    assert torch.allclose(loss_all, loss_few, atol=1e-6) and grads_all.keys() == grads_few.keys()
    assert all(torch.allclose(grads_all[n], grads_few[n], atol=1e-6) for n in grads_all)
