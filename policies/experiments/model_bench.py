"""``dthrl bench-model``: training throughput and single-decision latency of MTGC-DT against the
peer, ``transformers.DecisionTransformerModel`` (GPT-2 backbone), in one run on one machine.

Both models get the same width, depth, heads, MLP width (4 x width), dropout and timestep table,
and the same batches drawn from a training dataset. The peer is configured the way a discrete
macro-action policy would use it: one-hot previous actions in, logits out (``action_tanh=False``),
its usual token layout ``[R_t, s_t, a_t]`` per step (3 tokens), trained with the same
cross-entropy loss and the same optimiser (``policies.methods.mtgc_dt.make_optimizer``). ``peer`` has our
dropout (0.1 on embeddings and residuals, none on the attention probabilities);
``peer_gpt2_dropout`` keeps GPT-2's 0.1 on the attention probabilities too. Ours is measured in the ``rtg`` variant (the same 3-token
layout as the peer) and in ``goal_pel`` (2 tokens per step, task + goal context, PEL in the loss).

- Training throughput: (forward + loss + backward + clip + AdamW step) over ``train_steps`` batches
  after a warm-up, in tokens/s (every real step's tokens, padding excluded) and macro steps/s.
  Every model sees the same episodes in every batch; ours in its training layout (episodes packed
  into rows of 32 steps, attention kept within each episode), the peer one episode per row,
  right-padded (it has no packed layout); both layouts give the same loss for the same weights.
- Single-decision latency: one forward pass for batch 1 with a context of ``context`` macro steps
  (inference mode, no gradient), median and 95th percentile over ``decisions`` calls; ours also
  through :class:`policies.evaluation.runner.DTPolicy` (the call the evaluation makes, numpy in, action out).

The peer is an optional dependency (``pip install -e .[peer]``, ``make bench-model``); it is
imported only here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.data.batching import MAX_STEPS, make_batch
from policies.methods.mtgc_dt import TrainConfig, loss_terms, make_optimizer
from policies.models.mtgc_dt import MTGCDT, OBSERVED, OBSERVED_DIM

PEER_PACKAGE = "transformers"


@dataclass
class BenchSettings:
    embed_dim: int = 64
    layers: int = 3
    heads: int = 4
    batch_size: int = 64
    train_steps: int = 100
    warmup: int = 10
    context: int = 8
    decisions: int = 300
    seed: int = 0


def peer_version() -> str | None:
    try:
        import transformers
    except ImportError:
        return None
    return transformers.__version__


def build_peer(s: BenchSettings, dropout: float, attention_dropout: float) -> torch.nn.Module:
    from transformers import DecisionTransformerConfig, DecisionTransformerModel
    from transformers.utils import logging

    logging.set_verbosity_error()  # its GPT-2 defaults warn about unused token ids
    cfg = DecisionTransformerConfig(
        state_dim=OBSERVED_DIM, act_dim=NUM_MACRO_ACTIONS, hidden_size=s.embed_dim, n_layer=s.layers,
        n_head=s.heads, n_inner=4 * s.embed_dim, max_ep_len=MAX_STEPS, n_positions=3 * MAX_STEPS,
        action_tanh=False, resid_pdrop=dropout, embd_pdrop=dropout, attn_pdrop=attention_dropout,
    )
    return DecisionTransformerModel(cfg)


def _peer_inputs(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The same batch in the peer's input format (previous action one-hot, as at decision time)."""
    actions = batch["actions"]
    prev = torch.zeros(*actions.shape, NUM_MACRO_ACTIONS)
    prev[:, 1:] = F.one_hot(actions[:, :-1], NUM_MACRO_ACTIONS).float()
    return {
        "states": batch["states"][..., OBSERVED], "actions": prev,
        "rewards": torch.zeros(*actions.shape, 1), "returns_to_go": batch["rtg"].unsqueeze(-1),
        "timesteps": batch["timesteps"], "attention_mask": batch["mask"].long(),
    }


def _peer_loss(peer: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    # The peer predicts a_t from the hidden state of the s_t token, as ours does.
    action_preds = peer(**_peer_inputs(batch))[1]
    mask = batch["mask"]
    return F.cross_entropy(action_preds[mask], batch["actions"][mask])


def _train_rate(model: torch.nn.Module, loss_fn: Callable, batches: list, tokens_per_step: int, warmup: int) -> dict:
    optim = make_optimizer(model, TrainConfig())  # the same optimiser (fused AdamW) for every model
    model.train()
    elapsed, tokens, steps = 0.0, 0, 0
    for k, batch in enumerate(batches):
        start = time.perf_counter()
        loss = loss_fn(model, batch)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optim.step()
        if k >= warmup:
            elapsed += time.perf_counter() - start
            real = int(batch["mask"].sum())
            tokens, steps = tokens + real * tokens_per_step, steps + real
    return {"tokens_per_second": tokens / elapsed, "macro_steps_per_second": steps / elapsed,
            "seconds_per_batch": elapsed / (len(batches) - warmup)}


def _latency(call: Callable[[], object], decisions: int) -> dict:
    times = []
    with torch.inference_mode():
        for k in range(decisions + 20):
            start = time.perf_counter()
            call()
            if k >= 20:
                times.append(time.perf_counter() - start)
    ms = np.array(times) * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def _decision_latencies(name: str, model, decision: dict, s: "BenchSettings") -> dict:
    """One decision's latency of ``model`` on the ``decision`` batch (1 x context); ours also through
    the evaluation's policy call (``policy_latency``). ``name``: a peer's starts with "peer"."""
    from policies.models.policy import DTPolicy

    model.eval()
    if name.startswith("peer"):
        inputs = _peer_inputs(decision)
        return {"latency": _latency(lambda: model(**inputs), s.decisions)}
    args = (decision["states"], decision["actions"], decision["timesteps"], decision["mask"], decision["rtg"])
    states = decision["states"][0].numpy()
    actions = decision["actions"][0].tolist()

    def policy_call(policy=DTPolicy(model)):
        # The evaluation's call: s.context - 1 decisions already made, this is the next one.
        policy.states = list(states[:-1])
        policy.actions = actions[:-1]
        policy.act(states[-1])

    return {"latency": _latency(lambda: model(*args), s.decisions), "policy_latency": _latency(policy_call, s.decisions)}


def run_model_bench(dataset: str, settings: BenchSettings | None = None, progress: bool = True) -> dict:
    """Throughput and latency of ours (rtg, goal_pel) and the peer on batches from ``dataset``."""
    from tqdm import tqdm

    from policies.data.dataset import load_dataset
    from policies.data.sequences import build_sequences

    s = settings or BenchSettings()
    version = peer_version()
    if version is None:
        raise ValueError(f"the peer is not installed: pip install -e '.[peer]' (or make bench-model) installs {PEER_PACKAGE}")
    torch.manual_seed(s.seed)
    rng = np.random.default_rng(s.seed)
    seq = build_sequences(load_dataset(dataset), relabel=True, max_steps=MAX_STEPS)
    cpu = torch.device("cpu")
    draws = [rng.integers(len(seq), size=s.batch_size) for _ in range(s.warmup + s.train_steps)]
    # The same episodes for every model: ours packs them into rows (its training layout), the
    # peer takes them one per row, right-padded (the layout it supports).
    packed = [make_batch(seq, idx, cpu) for idx in draws]
    padded = [make_batch(seq, idx, cpu, pack=False) for idx in draws]
    decision = make_batch(seq, np.array([int(np.argmax(seq.mask.sum(1) >= s.context))]), cpu, pack=False)
    decision = {k: v[:, : s.context] for k, v in decision.items()}

    ours = {}
    for variant in ("rtg", "goal_pel"):
        cfg = TrainConfig(variant=variant, embed_dim=s.embed_dim, layers=s.layers, heads=s.heads)
        ours[variant] = (MTGCDT(cfg.model_config(MAX_STEPS)), cfg)
    base = TrainConfig()
    peers = {
        # our dropout everywhere it has a knob (0.1 on embeddings and residuals, none on attention)
        "peer": build_peer(s, base.dropout, base.attention_dropout),
        # its GPT-2 defaults: 0.1 on the attention probabilities too
        "peer_gpt2_dropout": build_peer(s, 0.1, 0.1),
    }

    result: dict = {"settings": s.__dict__, "dataset": dataset, "peer": f"{PEER_PACKAGE} {version}",
                    "torch": torch.__version__, "threads": torch.get_num_threads(), "models": {}}
    jobs = [(f"ours_{v}", m, (lambda m_, b, c=c: loss_terms(m_, b, c)["loss"]), m.cfg.tokens_per_step, packed)
            for v, (m, c) in ours.items()]
    jobs += [(name, peer, _peer_loss, 3, padded) for name, peer in peers.items()]
    for name, model, loss_fn, per_step, batches in tqdm(jobs, desc="bench-model", disable=not progress):
        entry = {"parameters": sum(p.numel() for p in model.parameters()), "tokens_per_step": per_step,
                 "positions_per_batch": float(np.mean([b["mask"].numel() for b in batches]))}
        entry["train"] = _train_rate(model, loss_fn, batches, per_step, s.warmup)
        entry.update(_decision_latencies(name, model, decision, s))
        result["models"][name] = entry
    peer = result["models"]["peer"]["train"]
    for m in result["models"].values():
        m["throughput_vs_peer"] = m["train"]["tokens_per_second"] / peer["tokens_per_second"]
        m["macro_steps_vs_peer"] = m["train"]["macro_steps_per_second"] / peer["macro_steps_per_second"]
    return result


def format_model_bench(r: dict) -> str:
    s = r["settings"]
    lines = [
        f"MTGC-DT vs {r['peer']} (torch {r['torch']}, {r['threads']} threads): width {s['embed_dim']}, "
        f"{s['layers']} layers, {s['heads']} heads, batch {s['batch_size']}, {s['train_steps']} training steps timed",
        f"{'model':16s} {'params':>8s} {'tokens/s':>10s} {'steps/s':>9s} {'vs peer':>8s} {'latency ms (p95)':>17s} {'policy.act ms':>14s}",
    ]
    for name, m in r["models"].items():
        vs = f"{m['throughput_vs_peer']:.2f}x"
        pol = f"{m['policy_latency']['median_ms']:.2f}" if "policy_latency" in m else "-"
        lines.append(
            f"{name:16s} {m['parameters']:8,d} {m['train']['tokens_per_second']:10,.0f} "
            f"{m['train']['macro_steps_per_second']:9,.0f} {vs:>8s} "
            f"{m['latency']['median_ms']:8.2f} ({m['latency']['p95_ms']:.2f}) {pol:>14s}"
        )
    lines.append(f"latency: batch 1, context {s['context']} macro steps, median of {s['decisions']} calls")
    return "\n".join(lines)
