"""MTGC-DT: the causal mask, the context embeddings, padding, PEL, relabelling, checkpoints."""

import numpy as np
import pytest
import torch

from policies.core import geometry as g
from policies.core.state import STATE_DIM, STATE_SLICES
from policies.models.mtgc_dt import MTGCDT, ModelConfig, path_efficiency_loss

TINY = dict(embed_dim=32, layers=2, heads=2, max_steps=12, dropout=0.0)


def _inputs(b=3, t=6, seed=0):
    gen = torch.Generator().manual_seed(seed)
    states = torch.randn(b, t, STATE_DIM, generator=gen)
    actions = torch.randint(0, 10, (b, t), generator=gen)
    timesteps = torch.arange(t).expand(b, t)
    mask = torch.ones(b, t, dtype=torch.bool)
    rtg = torch.ones(b, t)
    return states, actions, timesteps, mask, rtg


@pytest.mark.parametrize("variant", ["rtg", "goal", "goal_pel"])
def test_a_future_step_does_not_change_earlier_outputs(variant):
    torch.manual_seed(0)
    model = MTGCDT(ModelConfig(variant, **TINY)).eval()
    states, actions, timesteps, mask, rtg = _inputs()
    before = model(states, actions, timesteps, mask, rtg)
    states2, actions2, rtg2 = states.clone(), actions.clone(), rtg.clone()
    states2[:, 4, 2:42] += 1.0  # the observed part of step 4 (the goal is the context of step 0)
    actions2[:, 3] = (actions2[:, 3] + 1) % 10  # a_3 enters at step 4 as the previous action
    rtg2[:, 4] = 0.0
    after = model(states2, actions2, timesteps, mask, rtg2)
    assert torch.allclose(before[:, :4], after[:, :4], atol=1e-6)
    assert not torch.allclose(before[:, 4:], after[:, 4:], atol=1e-4)


@pytest.mark.parametrize("block", ["task", "goal"])
def test_context_embeddings_reach_every_token(block):
    torch.manual_seed(0)
    model = MTGCDT(ModelConfig("goal", **TINY)).eval()
    states, actions, timesteps, mask, rtg = _inputs()
    before = model(states, actions, timesteps, mask, rtg)
    changed = states.clone()
    changed[:, 0, STATE_SLICES[block]] = torch.flip(changed[:, 0, STATE_SLICES[block]], dims=[-1])
    after = model(changed, actions, timesteps, mask, rtg)
    # changed only in step 0's context block, yet every step's output moves
    assert all(not torch.allclose(before[:, k], after[:, k], atol=1e-5) for k in range(states.shape[1]))


def test_rtg_variant_ignores_the_goal_and_goal_variant_ignores_rtg():
    torch.manual_seed(0)
    states, actions, timesteps, mask, rtg = _inputs()
    changed = states.clone()
    changed[:, :, STATE_SLICES["goal"]] += 1.0
    rtg_model = MTGCDT(ModelConfig("rtg", **TINY)).eval()
    assert torch.allclose(rtg_model(states, actions, timesteps, mask, rtg), rtg_model(changed, actions, timesteps, mask, rtg))
    goal_model = MTGCDT(ModelConfig("goal", **TINY)).eval()
    assert torch.allclose(goal_model(states, actions, timesteps, mask, rtg), goal_model(states, actions, timesteps, mask, rtg * 0))


def test_the_normalized_state_token_reads_lengths_in_cube_edges():
    from policies.core.state import length_scales
    from policies.models.mlp import LENGTH_UNIT

    torch.manual_seed(0)
    states, actions, timesteps, mask, rtg = _inputs()
    normalized = MTGCDT(ModelConfig("goal_pel", normalized=True, **TINY)).eval()
    raw = MTGCDT(ModelConfig("goal_pel", **TINY)).eval()
    raw.load_state_dict(normalized.state_dict())  # the scale is no weight: the same checkpoint keys
    scaled = states * torch.as_tensor(length_scales(LENGTH_UNIT))
    scaled[..., STATE_SLICES["goal"]] = states[..., STATE_SLICES["goal"]]  # the context bias reads the goal as it is
    scaled[..., STATE_SLICES["task"]] = states[..., STATE_SLICES["task"]]
    assert torch.allclose(normalized(states, actions, timesteps, mask), raw(scaled, actions, timesteps, mask), atol=1e-5)
    assert not torch.allclose(normalized(states, actions, timesteps, mask), raw(states, actions, timesteps, mask), atol=1e-3)


def test_padding_does_not_change_real_steps():
    torch.manual_seed(0)
    model = MTGCDT(ModelConfig("goal_pel", **TINY)).eval()
    states, actions, timesteps, mask, rtg = _inputs(b=1, t=4)
    short = model(states, actions, timesteps, mask, rtg)
    pad = 3
    states_p = torch.cat([states, torch.randn(1, pad, STATE_DIM) * 5], 1)
    actions_p = torch.cat([actions, torch.randint(0, 10, (1, pad))], 1)
    mask_p = torch.cat([mask, torch.zeros(1, pad, dtype=torch.bool)], 1)
    padded = model(states_p, actions_p, torch.arange(4 + pad)[None], mask_p, torch.ones(1, 4 + pad))
    assert torch.allclose(short, padded[:, :4], atol=1e-6)


def test_fused_causal_path_matches_the_explicit_padding_mask(monkeypatch):
    # Right-padded batches skip the (B, L, L) mask; real steps must come out as with it.
    from policies.models import mtgc_dt

    torch.manual_seed(0)
    model = MTGCDT(ModelConfig("rtg", **TINY)).eval()
    states, actions, timesteps, mask, rtg = _inputs(b=3, t=6)
    mask[0, 4:] = False
    mask[1, 2:] = False
    fused = model(states, actions, timesteps, mask, rtg)
    monkeypatch.setattr(mtgc_dt, "right_padded", lambda m: False)
    explicit = model(states, actions, timesteps, mask, rtg)
    assert torch.allclose(fused[mask], explicit[mask], atol=1e-5)


def test_packed_rows_compute_what_the_episodes_compute_alone():
    from policies.data.batching import make_batch
    from policies.data.sequences import pack_rows
    from policies.methods.mtgc_dt import TrainConfig, loss_terms

    assert pack_rows(np.array([20, 4, 12, 16, 9]), 32) == [[0, 2], [3, 4, 1]]
    with pytest.raises(ValueError):
        pack_rows(np.array([33]), 32)
    torch.manual_seed(0)
    n, t = 6, 9
    lengths = np.array([9, 3, 5, 7, 2, 4])
    seq = type("Seq", (), {})()
    seq.states = np.random.default_rng(0).normal(size=(n, t, STATE_DIM)).astype(np.float32)
    seq.actions = np.random.default_rng(1).integers(0, 10, size=(n, t))
    seq.mask = np.arange(t)[None] < lengths[:, None]
    seq.rtg, seq.detour = seq.mask.astype(np.float32), np.random.default_rng(2).uniform(0, 2, (n, t)).astype(np.float32)
    idx = np.arange(n)
    for variant in ("rtg", "goal_pel"):
        cfg = TrainConfig(variant=variant, embed_dim=32, layers=2, heads=2, dropout=0.0)
        model = MTGCDT(cfg.model_config(12)).eval()
        packed, padded = make_batch(seq, idx, torch.device("cpu")), make_batch(seq, idx, torch.device("cpu"), pack=False)
        assert packed["mask"].numel() < padded["mask"].numel()
        a, b = loss_terms(model, packed, cfg), loss_terms(model, padded, cfg)
        assert all(torch.allclose(a[k], b[k], atol=1e-5) for k in a)
        logits = model(padded["states"], padded["actions"], padded["timesteps"], padded["mask"], padded["rtg"])
        alone = [model(*(torch.as_tensor(x[None, : lengths[i]]) for x in (seq.states[i], seq.actions[i])),
                       torch.arange(lengths[i])[None], torch.ones(1, lengths[i], dtype=torch.bool),
                       torch.ones(1, lengths[i]))[0] for i in range(n)]
        assert all(torch.allclose(logits[i, : lengths[i]], alone[i], atol=1e-5) for i in range(n))


def test_pel_value_and_gradient_on_a_hand_made_case():
    # two steps; uniform logits over 10 actions -> p = 0.1 for every action
    logits = torch.zeros(1, 2, 10, requires_grad=True)
    actions = torch.tensor([[3, 5]])
    detour = torch.tensor([[0.0, 2.0]])  # a direct step and a step away from the goal
    mask = torch.tensor([[True, True]])
    beta = 0.5
    loss = path_efficiency_loss(logits, actions, detour, mask, growth=beta)
    expected = (0.1 * 0.0 + 0.1 * (np.exp(beta * 2.0) - 1.0)) / 2
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    loss.backward()
    w = (np.exp(beta * 2.0) - 1.0) / 2
    grad = logits.grad[0, 1]
    # d p_a / d logit_j = p_a (1[j=a] - p_j)
    assert grad[5].item() == pytest.approx(w * 0.1 * 0.9, rel=1e-5)
    assert grad[0].item() == pytest.approx(-w * 0.1 * 0.1, rel=1e-5)
    assert torch.all(logits.grad[0, 0] == 0)  # no penalty, no gradient on a direct step
    # a padded step contributes nothing
    masked = path_efficiency_loss(logits, actions, detour, torch.tensor([[True, False]]), growth=beta)
    assert masked.item() == 0.0
    # the growth coefficient sets how fast the penalty rises with the detour
    steep = path_efficiency_loss(logits, actions, detour, mask, growth=1.0)
    assert steep.item() > loss.item()


def test_hindsight_relabelling_and_detours():
    from policies.core.tasks import get_task
    from policies.data.dataset import MacroEpisode
    from policies.data.sequences import PlanLengths, detours, hindsight
    from tests.conftest import stack_config
    from tests.conftest import state_with as _with

    s0 = get_task("stack").initial_state(stack_config(order=(0, 1, 2))).astype(np.float32)
    red = s0[STATE_SLICES["cubes"]].reshape(3, 5)[0, :3]
    lifted = red + [0.0, 0.1, 0.1]
    on_red = red + [0.0, 0.0, 2 * g.CUBE_HALF_SIZE]
    green_held = _with(s0, held=1, cube=1, xyz=lifted)
    green_on_red = _with(s0, cube=1, xyz=on_red)
    blue_held = _with(green_on_red, held=2, cube=2, xyz=lifted)

    # pick(green), place_on(red), pick(blue): the episode ends holding blue, its goal not reached
    states = np.stack([s0, green_held, green_on_red, blue_held])
    ep = MacroEpisode("stack", 0, states, np.array([1, 3, 2]), np.array([40, 45, 41]), np.zeros(3, np.float32),
                      np.ones(3, bool), "random", False, 4, 0, "maniskill")
    new = hindsight(ep)
    # relabelled with what it achieved with nothing held (green on red), cut where that first holds
    assert new is not None and new.success and new.length == 2 and new.rewards.tolist() == [0.0, 1.0]
    goal = new.states[0, STATE_SLICES["goal"]].reshape(3, -1).argmax(1)
    assert goal.tolist() == [g.SUPPORT_TABLE, g.SUPPORT_ON_CUBE + 0, g.SUPPORT_TABLE]
    assert np.array_equal(new.states[:, :STATE_SLICES["goal"].start], states[:3, :STATE_SLICES["goal"].start])
    # an episode that ends where it started achieved nothing worth a goal
    assert hindsight(MacroEpisode("stack", 0, np.stack([s0, green_held, s0]), np.array([1, 9]), np.array([40, 40]),
                                  np.zeros(2, np.float32), np.ones(2, bool), "random", False, 4, 0, "maniskill")) is None

    lengths = PlanLengths()  # detours for the true goal: red, green, blue bottom to top
    assert detours(states, lengths).tolist() == [0.0, 0.0, 0.0]  # every step on a shortest path
    wandering = np.stack([s0, green_held, green_held, _with(s0, cube=1, xyz=red + [0.0, 0.2, 0.0])])
    assert detours(wandering, lengths).tolist() == [0.0, 1.0, 2.0]  # pick; a wasted step; put it back down


def test_checkpoint_round_trip(tmp_path):
    from policies.methods.checkpoint import make_checkpoint, save_checkpoint
    from policies.methods.mtgc_dt import load_policy_model

    torch.manual_seed(0)
    model = MTGCDT(ModelConfig("goal_pel", **TINY)).eval()
    path = str(tmp_path / "ckpt.pt")
    save_checkpoint(path, make_checkpoint("mtgc_dt", {}, model.state_dict(), None, {"model_config": model.cfg.to_dict()}))
    loaded, _ = load_policy_model(path)
    inputs = _inputs()
    assert torch.equal(model(*inputs), loaded(*inputs))
    with pytest.raises(ValueError):
        load_policy_model(str(tmp_path / "missing.pt"))


@pytest.mark.sim
@pytest.mark.slow
def test_tiny_train_resume_and_eval_in_the_simulator(tmp_path, capsys):
    import json

    from demos.collect import CollectionSpec, collect
    from demos.convert import to_dataset
    from policies.cli import main
    from policies.methods.checkpoint import file_sha256, load_checkpoint
    from policies.methods.mtgc_dt import TrainConfig, train

    demo = str(tmp_path / "stack.h5")
    collect(CollectionSpec("stack", episodes=2, expert_fraction=0.5, suboptimal_fraction=0.5, seed=3), out=demo, progress=False)
    data = str(tmp_path / "data.h5")
    to_dataset([demo], data)
    cfg = TrainConfig(embed_dim=16, layers=1, heads=2, steps=20, batch_size=4, checkpoint_every=10)
    result = train(cfg, str(tmp_path / "run"), data, progress=False)
    assert result["steps"] == 20 and np.isfinite(result["final_loss"]) and result["tokens_per_second"] > 0
    ckpt = load_checkpoint(str(tmp_path / "run" / "ckpt.pt"))
    assert ckpt["kind"] == "mtgc_dt" and ckpt["dataset_sha256"] == file_sha256(data) and ckpt["config"]["steps"] == 20
    assert (tmp_path / "run" / "ckpt_10.pt").exists()
    with pytest.raises(ValueError, match="resume"):
        train(cfg, str(tmp_path / "run"), data, progress=False)
    with pytest.raises(ValueError, match="configuration"):
        train(TrainConfig(**{**cfg.__dict__, "lr": 1e-3}), str(tmp_path / "run"), data, resume=True, progress=False)
    # a run stopped at step 10 and resumed to 20 ends exactly where the uninterrupted one did
    part = tmp_path / "run2"
    train(TrainConfig(**{**cfg.__dict__, "steps": 10}), str(part), data, progress=False)
    train(cfg, str(part), data, resume=True, progress=False)
    a, b = load_checkpoint(str(tmp_path / "run" / "ckpt.pt")), load_checkpoint(str(part / "ckpt.pt"))
    assert b["meta"]["step"] == 20 and all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])

    # learning curves: the simulator evaluation hook writes history.jsonl
    from policies.evaluation.runner import learning_curve_evaluator

    curve = learning_curve_evaluator("maniskill", episodes=1)
    try:
        train(TrainConfig(**{**cfg.__dict__, "eval_every": 10}), str(tmp_path / "curve"), data, progress=False,
              evaluate_fn=curve)
    finally:
        curve.close()
    lines = (tmp_path / "curve" / "history.jsonl").read_text().splitlines()
    records = [json.loads(line) for line in lines]
    assert [r["step"] for r in records] == [10, 20]
    assert all(0.0 <= r["stack_success"] <= 1.0 and 0.0 <= r["sort_success"] <= 1.0 for r in records)

    assert main(["eval", "--checkpoint", str(tmp_path / "run" / "ckpt.pt"), "--task", "stack", "--episodes", "1",
                 "--seeds", "1", "--json", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in ("success_rate_mean", "success_rate_std", "mean_macro_steps", "optimal_ratio", "normalized_return",
                "normalized_score"):
        assert key in report
    assert report["episodes"] == 1 and 0.0 <= report["success_rate_mean"] <= 1.0


def test_the_shipped_checkpoint_loads_and_acts():
    from policies.core.tasks import get_task
    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT, load_policy_model
    from policies.models.policy import DTPolicy
    from tests.conftest import stack_config

    model, ckpt = load_policy_model(SHIPPED_CHECKPOINT)
    assert model.cfg.variant == "goal_pel" and len(ckpt["dataset_sha256"]) == 64 and "resume" not in ckpt
    assert ckpt["format_version"] == 1 and ckpt["kind"] == "mtgc_dt"
    assert not any(isinstance(v, str) and v.startswith("/") for v in ckpt["meta"].values())  # no machine paths
    task = get_task("stack")
    policy = DTPolicy(model)
    state = task.initial_state(stack_config(order=(2, 0, 1)))
    # from a clean scene it starts the plan: pick the cube that goes second (red onto blue)
    assert policy.act(state) == task.optimal_plan(state)[0]
