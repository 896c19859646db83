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
MTGC-DT. Checkpoints carry ``kind = "bc"``, the config and the dataset's SHA-256.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.data.dataset import MacroDataset, MacroEpisode, load_dataset
from policies.evaluation.runner import GreedyStatePolicy
from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.data.sequences import hindsight
from policies.core.state import STATE_DIM

KIND = "bc"


@dataclass
class BCConfig:
    """Hyperparameters of a BC run (stored in its checkpoint)."""

    filter_fraction: float = 1.0
    """Share of episodes kept, best first (1.0: plain BC)."""
    relabel: bool = False
    """Hindsight-relabel the kept failed episodes (``policies.data.sequences.hindsight``)."""
    hidden: int = 256
    layers: int = 2
    dropout: float = 0.1
    steps: int = 3000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        if not 0.0 < self.filter_fraction <= 1.0:
            raise ValueError(f"filter_fraction must be in (0, 1], got {self.filter_fraction}")


def state_mlp(hidden: int, layers: int, dropout: float = 0.0) -> nn.Sequential:
    """(B, STATE_DIM) -> (B, NUM_MACRO_ACTIONS): ``layers`` ReLU layers of width ``hidden``
    (each followed by dropout when ``dropout`` > 0), then a linear head. BC's and HAC's network."""
    modules: list[nn.Module] = []
    width = STATE_DIM
    for _ in range(layers):
        modules += [nn.Linear(width, hidden), nn.ReLU()] + ([nn.Dropout(dropout)] if dropout > 0 else [])
        width = hidden
    modules.append(nn.Linear(width, NUM_MACRO_ACTIONS))
    return nn.Sequential(*modules)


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


def train_bc(dataset_path: str, out: str, cfg: BCConfig, progress: bool = True) -> dict:
    """Train a BC policy; writes ``out/ckpt.pt`` and returns a summary."""
    from tqdm import tqdm

    from policies.methods.mtgc_dt import file_sha256, save_checkpoint

    os.makedirs(out, exist_ok=True)
    dataset = load_dataset(dataset_path)
    episodes = training_episodes(dataset, cfg)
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
    save_checkpoint(os.path.join(out, "ckpt.pt"), {
        "kind": KIND, "model": model.state_dict(), "bc_config": asdict(cfg), "step": cfg.steps,
        "dataset": os.path.abspath(dataset_path), "dataset_sha256": file_sha256(dataset_path),
        "episodes_used": int(len(episodes)), "pairs": int(len(x)),
    })
    return {"out": out, "steps": cfg.steps, "final_loss": loss_value, "seconds": seconds,
            "episodes_used": int(len(episodes)), "pairs": int(len(x))}


def bc_policy_from_checkpoint(ckpt: dict) -> GreedyStatePolicy:
    model = BCNet(BCConfig(**ckpt["bc_config"]))
    model.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(model)


def is_bc_checkpoint(ckpt: dict) -> bool:
    return ckpt.get("kind") == KIND

