"""Flat behaviour-cloning baselines: ``bc`` clones every (state, macro-action) pair of the
dataset; ``filtered_bc`` only the episodes in the top ``filter_fraction`` by return, then by
length (successful episodes first, the shortest of them first). With ``relabel`` the kept failed
episodes are hindsight-relabelled with the goal they achieved, as MTGC-DT's goal variants do
(goal-conditioned BC: what our relabelling gives a model without history or a Transformer).

    dthrl train-bc --dataset runs/datasets/maniskill.h5 --out runs/train/bc
    dthrl train-bc --dataset runs/datasets/maniskill.h5 --filter-fraction 0.1 --out runs/train/filtered_bc
    dthrl train-bc --dataset runs/datasets/maniskill.h5 --relabel --out runs/train/bc_relabel

The network is an MLP from the whole abstract state (task and goal blocks included, so one model
serves both tasks and every goal) to the macro-action logits; no history. Same data, same
macro-action vocabulary and the same evaluation (``dthrl eval --checkpoint OUT/ckpt.pt``) as
MTGC-DT. Checkpoints carry ``kind = "bc"`` (``policies.methods.checkpoint``).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.data.dataset import MacroDataset, MacroEpisode, load_dataset
from policies.data.sequences import hindsight
from policies.methods.checkpoint import file_sha256, make_checkpoint, save_checkpoint
from policies.methods.registry import Method, register, setting
from policies.models.mlp import state_mlp
from policies.models.policy import GreedyStatePolicy

KIND = "bc"


@dataclass
class BCConfig:
    """Hyperparameters of a BC run (stored in its checkpoint)."""

    filter_fraction: float = setting(1.0, "keep the best share of episodes (by return, then length); 1 = plain BC",
                                     check="fraction")
    relabel: bool = setting(False, "hindsight-relabel the kept failed episodes (goal-conditioned BC)")
    hidden: int = setting(256, check="positive")
    layers: int = setting(2, check="positive")
    dropout: float = setting(0.1, check="fraction")
    steps: int = setting(3000, "gradient steps", check="positive")
    batch_size: int = setting(256, check="positive")
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        if not 0.0 < self.filter_fraction <= 1.0:
            raise ValueError(f"filter_fraction must be in (0, 1], got {self.filter_fraction}")


class BCNet(nn.Module):
    """(B, STATE_DIM) abstract states -> (B, NUM_MACRO_ACTIONS) logits."""

    def __init__(self, cfg: BCConfig):
        super().__init__()
        self.net = state_mlp(cfg.hidden, cfg.layers, cfg.dropout)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.net(states)


def top_episodes(dataset: MacroDataset, fraction: float) -> np.ndarray:
    """Indices of the best ``ceil(fraction * E)`` episodes: by return (success) first, then by
    length, ties by position (deterministic)."""
    keep = max(1, math.ceil(fraction * len(dataset)))
    order = sorted(range(len(dataset)), key=lambda i: (-float(dataset.success[i]), int(dataset.length[i]), i))
    return np.array(sorted(order[:keep]), dtype=np.int64)


def training_episodes(dataset: MacroDataset, cfg: BCConfig) -> list[MacroEpisode]:
    """The episodes BC clones: the top ``cfg.filter_fraction``, failed ones relabelled with ``cfg.relabel``
    (dropped where they achieved nothing)."""
    kept = [dataset.episode(int(i)) for i in top_episodes(dataset, cfg.filter_fraction)]
    if cfg.relabel:
        kept = [ep if ep.success else hindsight(ep) for ep in kept]
    return [ep for ep in kept if ep is not None and ep.length]


def step_pairs(episodes: list[MacroEpisode]) -> tuple[np.ndarray, np.ndarray]:
    """(N, STATE_DIM) float32 states and (N,) int64 macro-actions of ``episodes``' steps."""
    states, actions = [], []
    for ep in episodes:
        states.append(ep.states[:-1])
        actions.append(ep.actions)
    return np.concatenate(states).astype(np.float32), np.concatenate(actions).astype(np.int64)


def train_bc(cfg: BCConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False, progress: bool = True,
             evaluate_fn=None, backend: str = "maniskill") -> dict:
    """Train a BC policy on the dataset file ``dataset``; writes ``out/ckpt.pt`` and returns a
    summary. A finished run is trained again (BC is short); ``evaluate_fn`` and ``backend`` are unused."""
    from tqdm import tqdm

    if dataset is None:
        raise ValueError("BC trains on a dataset: pass --dataset")
    os.makedirs(out, exist_ok=True)
    episodes = training_episodes(load_dataset(dataset), cfg)
    states, actions = step_pairs(episodes)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = BCNet(cfg)
    optim = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    x, y = torch.as_tensor(states), torch.as_tensor(actions)
    start, loss_value = time.perf_counter(), float("nan")
    model.train()
    for _ in tqdm(range(cfg.steps), desc="train bc", unit="step", disable=not progress):
        idx = torch.as_tensor(rng.integers(len(x), size=cfg.batch_size))
        loss = F.cross_entropy(model(x[idx]), y[idx])
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        loss_value = float(loss.detach())
    seconds = time.perf_counter() - start
    used = {"episodes_used": int(len(episodes)), "pairs": int(len(x))}
    save_checkpoint(os.path.join(out, "ckpt.pt"), make_checkpoint(
        KIND, asdict(cfg), model.state_dict(), file_sha256(dataset), meta={"step": cfg.steps, **used}))
    return {"out": out, "steps": cfg.steps, "final_loss": loss_value, "seconds": seconds, "history": [], **used}


def bc_policy_from_checkpoint(ckpt: dict) -> GreedyStatePolicy:
    model = BCNet(METHOD.config_from_dict(ckpt["config"]))
    model.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(model)


def describe(cfg: dict) -> str:
    return (f"{cfg['steps']} steps" + (f", top {100 * cfg['filter_fraction']:.0f} %" if cfg["filter_fraction"] < 1 else "")
            + (", relabelled" if cfg["relabel"] else ""))


METHOD = register(Method(KIND, "BC", BCConfig, train=train_bc, load_policy=bc_policy_from_checkpoint,
                         describe_config=describe))
