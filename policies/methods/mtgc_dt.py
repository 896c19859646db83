"""Offline training of MTGC-DT on a macro-level dataset (``dthrl train``).

    dthrl train --dataset runs/datasets/maniskill.h5 --variant goal_pel --steps 3000 --out runs/train/goal_pel

Loss: cross-entropy of the data's macro-actions (behaviour cloning), plus in ``goal_pel`` the
path-efficiency loss ``pel_coef * PEL`` (``policies.models.mtgc_dt.path_efficiency_loss``, growth rate
``pel_growth``). Sequences come from ``policies.data.sequences`` (hindsight relabelling in the goal
variants). Checkpoints (``ckpt.pt``, the latest; ``ckpt_<step>.pt`` every ``checkpoint_every``)
hold the model, both configs, the optimiser, the step and the dataset's SHA-256, so ``--resume``
continues exactly and a checkpoint says what it was trained on.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Callable, Optional

import numpy as np
import torch
import torch.nn.functional as F

from policies.checkpoints import shipped
from policies.data.dataset import load_dataset
from policies.models.mtgc_dt import MTGCDT, ModelConfig, path_efficiency_loss
from policies.data.sequences import Sequences, build_sequences, pack_rows


@dataclass
class TrainConfig:
    """Hyperparameters of one training run (stored in every checkpoint)."""

    variant: str = "goal_pel"
    embed_dim: int = 64
    layers: int = 3
    heads: int = 4
    dropout: float = 0.1
    attention_dropout: float = 0.0
    task_embedding: bool = True
    relabel: bool = True
    """Hindsight-relabel failed episodes (goal variants); False keeps them with their goal."""
    pel_coef: float = 10.0
    pel_growth: float = 1.0
    steps: int = 3000
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    grad_clip: float = 1.0
    checkpoint_every: int = 1000
    eval_every: int = 0
    """Run ``evaluate_fn`` every this many steps (0: never) for learning curves."""
    seed: int = 0
    device: str = "auto"

    def model_config(self, max_steps: int) -> ModelConfig:
        return ModelConfig(self.variant, self.embed_dim, self.layers, self.heads, max_steps, self.dropout,
                           self.task_embedding, self.attention_dropout)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def file_sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


_RESUMABLE = {"steps": 0, "checkpoint_every": 0, "eval_every": 0, "device": ""}
"""Options a resumed run may change (train longer, checkpoint or evaluate at another rate, move device)."""

MAX_STEPS = 32
"""Timestep-embedding length: above every task's macro-step limit (16, 20)."""


@dataclass
class TrainResult:
    out: str
    steps: int
    final_loss: float
    tokens_per_second: float
    seconds: float
    history: list[dict] = field(default_factory=list)


def _batch(seq: Sequences, idx: np.ndarray, device: torch.device, pack: bool = True) -> dict[str, torch.Tensor]:
    """The episodes ``idx`` as model inputs: packed into rows of ``MAX_STEPS`` steps
    (``segments`` says which episode of its row a step belongs to), or one right-padded
    episode per row (``pack=False``)."""
    lengths = seq.mask[idx].sum(1)
    rows = pack_rows(lengths, MAX_STEPS) if pack else [[i] for i in range(len(idx))]
    width = max(sum(int(lengths[i]) for i in row) for row in rows)
    out = {
        "states": np.zeros((len(rows), width, seq.states.shape[2]), np.float32),
        "actions": np.zeros((len(rows), width), np.int64), "mask": np.zeros((len(rows), width), bool),
        "rtg": np.zeros((len(rows), width), np.float32), "detour": np.zeros((len(rows), width), np.float32),
        "timesteps": np.zeros((len(rows), width), np.int64), "segments": np.zeros((len(rows), width), np.int64),
    }
    for r, row in enumerate(rows):
        at = 0
        for segment, i in enumerate(row):
            e, n = idx[i], int(lengths[i])
            where = slice(at, at + n)
            out["states"][r, where] = seq.states[e, :n]
            for key in ("actions", "mask", "rtg", "detour"):
                out[key][r, where] = getattr(seq, key)[e, :n]
            out["timesteps"][r, where] = np.arange(n)
            out["segments"][r, where] = segment
            at += n
    batch = {k: torch.as_tensor(v, device=device) for k, v in out.items()}
    if not pack:
        del batch["segments"]  # one episode per row: the fused causal kernel applies
    return batch


def loss_terms(model: MTGCDT, batch: dict[str, torch.Tensor], cfg: TrainConfig) -> dict[str, torch.Tensor]:
    """{"loss", "bc", "pel"} for one batch."""
    logits = model(batch["states"], batch["actions"], batch["timesteps"], batch["mask"], batch["rtg"],
                   batch.get("segments"))
    mask = batch["mask"]
    bc = F.cross_entropy(logits[mask], batch["actions"][mask])
    pel = path_efficiency_loss(logits, batch["actions"], batch["detour"], mask, cfg.pel_growth)
    loss = bc + (cfg.pel_coef * pel if cfg.variant == "goal_pel" else 0.0)
    return {"loss": loss, "bc": bc.detach(), "pel": pel.detach()}


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW with its fused kernel (one pass over all parameters; ~15 % faster steps on the CPU)."""
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)


def save_checkpoint(path: str, payload: dict) -> None:
    tmp = path + ".tmp"
    torch.save(payload, tmp)
    os.replace(tmp, path)


def train(
    dataset_path: str,
    out: str,
    cfg: TrainConfig,
    resume: bool = False,
    progress: bool = True,
    evaluate_fn: Optional[Callable[[MTGCDT, int], dict[str, Any]]] = None,
) -> TrainResult:
    """Train MTGC-DT on ``dataset_path``; checkpoints and ``history.jsonl`` go to folder ``out``."""
    from tqdm import tqdm

    os.makedirs(out, exist_ok=True)
    latest = os.path.join(out, "ckpt.pt")
    if os.path.exists(latest) and not resume:
        raise ValueError(f"{latest} exists; pass --resume to continue it or choose another --out")
    dataset_hash = file_sha256(dataset_path)
    seq = build_sequences(load_dataset(dataset_path), relabel=cfg.relabel and cfg.variant != "rtg", max_steps=MAX_STEPS)
    device = pick_device(cfg.device)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = MTGCDT(cfg.model_config(MAX_STEPS)).to(device)
    optim = make_optimizer(model, cfg)
    schedule = torch.optim.lr_scheduler.LambdaLR(optim, lambda s: min(1.0, (s + 1) / max(1, cfg.warmup_steps)))
    step, history = 0, []
    if resume and os.path.exists(latest):
        ckpt = torch.load(latest, map_location=device, weights_only=False)
        if ckpt["dataset_sha256"] != dataset_hash:
            raise ValueError(f"{latest} was trained on another dataset (SHA-256 differs)")
        saved = TrainConfig.from_dict(ckpt["train_config"])
        if {**asdict(saved), **_RESUMABLE} != {**asdict(cfg), **_RESUMABLE}:
            raise ValueError(f"{latest} was trained with another configuration; rerun with the same options")
        model.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["optimizer"])
        schedule.load_state_dict(ckpt["scheduler"])
        step, history = ckpt["step"], ckpt["history"]
        rng.bit_generator.state = ckpt["numpy_rng"]
        torch.set_rng_state(ckpt["torch_rng"])

    def payload() -> dict:
        return {
            "model": model.state_dict(), "model_config": model.cfg.to_dict(), "train_config": asdict(cfg),
            "optimizer": optim.state_dict(), "scheduler": schedule.state_dict(), "step": step, "history": history,
            "dataset": os.path.abspath(dataset_path), "dataset_sha256": dataset_hash,
            "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
        }

    tokens_per_step = model.cfg.tokens_per_step
    bar = tqdm(total=cfg.steps, initial=step, desc=f"train {cfg.variant}", unit="step", disable=not progress)
    start, tokens, loss_value = time.perf_counter(), 0, float("nan")
    eval_seconds = 0.0  # excluded from tokens/s
    model.train()
    while step < cfg.steps:
        idx = rng.integers(len(seq), size=cfg.batch_size)
        batch = _batch(seq, idx, device)
        terms = loss_terms(model, batch, cfg)
        optim.zero_grad(set_to_none=True)
        terms["loss"].backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optim.step()
        schedule.step()
        step += 1
        tokens += int(batch["mask"].sum()) * tokens_per_step
        loss_value = float(terms["loss"].detach())
        rate = tokens / max(time.perf_counter() - start - eval_seconds, 1e-9)
        bar.set_postfix(loss=f"{loss_value:.3f}", pel=f"{float(terms['pel']):.3f}", tok_s=f"{rate:,.0f}", refresh=False)
        bar.update()
        if cfg.eval_every and evaluate_fn is not None and (step % cfg.eval_every == 0 or step == cfg.steps):
            model.eval()
            eval_start = time.perf_counter()
            record = {"step": step, "loss": loss_value, **evaluate_fn(model, step)}
            eval_seconds += time.perf_counter() - eval_start
            model.train()
            history.append(record)
            with open(os.path.join(out, "history.jsonl"), "a") as f:
                f.write(json.dumps(record) + "\n")
            if progress:  # learning-curve lines go with the progress bar, to stderr
                bar.write(" ".join(f"{k}={v:.3f}" if isinstance(v, float) else f"{k}={v}" for k, v in record.items()),
                          file=sys.stderr)
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            save_checkpoint(latest, payload())
            if step % cfg.checkpoint_every == 0:
                save_checkpoint(os.path.join(out, f"ckpt_{step}.pt"), payload())
    bar.close()
    seconds = time.perf_counter() - start
    return TrainResult(out, step, loss_value, tokens / max(seconds - eval_seconds, 1e-9), seconds, history)


def load_checkpoint(path: str, device: str = "cpu") -> dict:
    """The dict a checkpoint file holds (any kind: MTGC-DT, BC, HAC); ValueError if it is none."""
    if not os.path.exists(path):
        raise ValueError(f"{path}: no such checkpoint")
    try:
        ckpt = torch.load(path, map_location=device, weights_only=False)
    except (RuntimeError, EOFError, OSError) as exc:
        raise ValueError(f"{path}: not a checkpoint ({str(exc).splitlines()[0]})") from None
    if not isinstance(ckpt, dict):
        raise ValueError(f"{path}: not a checkpoint")
    return ckpt


def model_from_checkpoint(ckpt: dict, path: str, device: str = "cpu") -> MTGCDT:
    """The MTGC-DT model (in eval mode) of a loaded checkpoint dict (``path`` for messages)."""
    try:
        model = MTGCDT(ModelConfig(**ckpt["model_config"]))
        model.load_state_dict(ckpt["model"])
    except (KeyError, RuntimeError, TypeError) as exc:
        raise ValueError(f"{path}: not an MTGC-DT checkpoint ({str(exc).splitlines()[0]})") from None
    return model.to(device).eval()


def load_policy_model(path: str, device: str = "cpu") -> tuple[MTGCDT, dict]:
    """A trained model (in eval mode) and its checkpoint dict."""
    ckpt = load_checkpoint(path, device)
    return model_from_checkpoint(ckpt, path, device), ckpt


SHIPPED_CHECKPOINT = shipped("mtgc_dt_goal_pel.pt")
"""The checkpoint shipped in the repository (``dthrl eval``'s default)."""


def export_checkpoint(src: str, dst: str) -> None:
    """Copy a checkpoint without its optimiser and random-generator states (a third of the size):
    enough to evaluate, not to resume."""
    ckpt = torch.load(src, map_location="cpu", weights_only=False)
    keep = ("model", "model_config", "train_config", "step", "history", "dataset", "dataset_sha256")
    os.makedirs(os.path.dirname(os.path.abspath(dst)), exist_ok=True)
    save_checkpoint(dst, {k: ckpt[k] for k in keep if k in ckpt})
