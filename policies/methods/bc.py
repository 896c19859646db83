"""Flat behaviour-cloning baselines: ``bc`` clones every (state, macro-action) pair of the
dataset; ``filtered_bc`` only the episodes in the top ``filter_fraction`` of each task by return,
then by length (successful episodes first, the shortest of them first). With ``relabel`` the kept
failed episodes are hindsight-relabelled with the goal they achieved, as MTGC-DT's goal variants
do (goal-conditioned BC: what our relabelling gives a model without history or a Transformer).

The oracle-equal variants get the per-step detour MTGC-DT's path-efficiency loss uses
(``policies.data.sequences``; ``pel_distance`` oracle = the planner, data = the dataset's own
transition graph):

- ``step_filter``: clone only the steps with detour 0 (on a shortest path to their goal);
- ``pel_coef`` > 0: MLP + relabelling + PEL, the same loss as ``goal_pel`` with an MLP in place of
  the Transformer (``--relabel --pel-coef 10``).

    dthrl train --method bc --dataset runs/datasets/maniskill.h5 --out runs/train/bc
    dthrl train --method bc --dataset runs/datasets/maniskill.h5 --filter-fraction 0.1 --out runs/train/filtered_bc
    dthrl train --method bc --dataset runs/datasets/maniskill.h5 --relabel --out runs/train/bc_relabel
    dthrl train --method bc --dataset runs/datasets/maniskill.h5 --step-filter --out runs/train/step_filtered_bc
    dthrl train --method bc --dataset runs/datasets/maniskill.h5 --relabel --pel-coef 10 --out runs/train/mlp_pel

The network is an MLP from the whole abstract state (task and goal blocks included, so one model
serves both tasks and every goal) to the macro-action logits; no history. Same data, same
macro-action vocabulary and the same evaluation (``dthrl eval --checkpoint OUT/ckpt.pt``) as
MTGC-DT. Checkpoints carry ``kind = "bc"`` (``policies.methods.checkpoint``).

On the rearrangement family's datasets (``--network objects``): the object model's set encoder and
pointer head, memoryless (``policies.methods.set_steps``: MTGC-DT's ``--no-history`` twin's
network), over the same token layout and the same sequences (relabelling, the detour), cloned step
by step; its policy acts at any N = 3..10 (``dthrl eval --task rearrange --num-cubes N``).
Step-filtered BC on the data distance, the long-horizon study's contender::

    dthrl train --method bc --network objects --step-filter --relabel --pel-distance data \
        --dataset runs/datasets/rearrange.h5 --out runs/train/step_filtered_bc_objects

``--reverse-relations``, ``--action-mask`` and ``--settled`` there are the object model's own options
(``set_steps.OBJECT_OPTIONS``), with the meaning they have for MTGC-DT; the mask holds in training
and decoding alike.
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
from policies.data.sequences import (
    PEL_DISTANCES,
    PEL_FAILURES,
    PEL_FAILURES_HELP,
    PEL_FAILURES_LABELS,
    episode_detours,
    hindsight,
    step_distances,
)
from policies.methods.checkpoint import file_sha256, make_checkpoint, save_checkpoint
from policies.methods.curve import LearningCurve
from policies.methods.registry import Method, register, setting
from policies.methods.set_steps import NETWORK as OBJECT_NETWORK
from policies.methods.set_steps import (
    ObjectNetworkConfig,
    PerStepScores,
    build_network,
    check_layout,
    check_object_options,
    policy_from_weights,
    rearrange_steps,
    training_set_tokens,
)
from policies.models.mlp import state_mlp
from policies.models.mtgc_dt import path_efficiency_loss
from policies.models.policy import GreedyStatePolicy, ObjectDTPolicy

KIND = "bc"
NETWORKS = ("mlp", OBJECT_NETWORK)


@dataclass
class BCConfig(ObjectNetworkConfig):
    """Hyperparameters of a BC run (stored in its checkpoint)."""

    filter_fraction: float = setting(1.0, "keep the best share of episodes (by return, then length); 1 = plain BC",
                                     check="fraction")
    relabel: bool = setting(False, "hindsight-relabel the kept failed episodes (goal-conditioned BC)")
    step_filter: bool = setting(False, "clone only the steps with detour 0 (step-filtered BC)")
    pel_coef: float = setting(0.0, "weight of the path-efficiency loss (MLP + PEL); 0: none")
    pel_growth: float = setting(1.0, "growth rate beta of the PEL penalty with the detour")
    pel_distance: str = setting("oracle", "the detour's distance: oracle (planner) or data (the dataset's transitions)",
                                choices=PEL_DISTANCES)
    pel_failures: str = setting("charge", PEL_FAILURES_HELP, choices=PEL_FAILURES)
    network: str = setting("mlp", "mlp (the 66-float 3-cube state) or objects (the object model's set encoder and "
                           "pointer head, memoryless: rearrangement datasets, any N)", choices=NETWORKS)
    hidden: int = setting(256, "mlp: width", check="positive")
    layers: int = setting(2, "mlp: depth", check="positive")
    dropout: float = setting(0.1, check="fraction")
    normalized: bool = setting(True, "the MLP reads lengths in cube edges, LayerNorm in every layer")
    steps: int = setting(3000, "gradient steps", check="positive")
    eval_every: int = setting(0, "evaluate in the simulator every this many steps (0: never), for learning curves")
    batch_size: int = setting(256, check="positive")
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self):
        check_object_options(self)
        if not 0.0 < self.filter_fraction <= 1.0:
            raise ValueError(f"filter_fraction must be in (0, 1], got {self.filter_fraction}")
        if self.pel_coef < 0:
            raise ValueError(f"pel_coef must be >= 0, got {self.pel_coef}")
        if self.network == OBJECT_NETWORK and self.filter_fraction < 1:
            raise ValueError("--filter-fraction: not with --network objects (step-filtered or plain BC there)")
        if self.network == OBJECT_NETWORK and self.eval_every:
            raise ValueError("--eval-every: learning curves evaluate stacking and sorting, not with --network objects")

    @property
    def uses_detours(self) -> bool:
        return self.step_filter or self.pel_coef > 0


class BCNet(nn.Module):
    """(B, STATE_DIM) abstract states -> (B, NUM_MACRO_ACTIONS) logits."""

    def __init__(self, cfg: BCConfig):
        super().__init__()
        self.net = state_mlp(cfg.hidden, cfg.layers, cfg.dropout, cfg.normalized)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return self.net(states)


def top_episodes(dataset: MacroDataset, fraction: float) -> np.ndarray:
    """Indices of the best ``ceil(fraction * E_task)`` episodes of each task: by return (success)
    first, then by length, ties by position (deterministic). Ranked within each task, so the
    shorter task's episodes do not crowd out the longer one's."""
    kept: list[int] = []
    for task_id in np.unique(dataset.task_id):
        members = np.flatnonzero(dataset.task_id == task_id)
        keep = max(1, math.ceil(fraction * len(members)))
        kept += sorted(members.tolist(), key=lambda i: (-float(dataset.success[i]), int(dataset.length[i]), i))[:keep]
    return np.array(sorted(kept), dtype=np.int64)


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


def step_detours(episodes: list[MacroEpisode], distance, failures: str = "charge") -> np.ndarray:
    """(N,) float32 detour of every step of ``episodes`` (the order of :func:`step_pairs`),
    each measured to its episode's (possibly relabelled) goal with ``distance``, failed primitives'
    steps charged by ``failures`` (``PEL_FAILURES``)."""
    return np.concatenate([episode_detours(ep, distance, failures) for ep in episodes]).astype(np.float32)


def training_pairs(cfg: BCConfig, dataset: str) -> tuple[dict[str, torch.Tensor], dict]:
    """The (state, macro-action, detour) pairs BC clones from the dataset file: {"states" (N,
    state width), "actions" (N,), "detour" (N,)}, and {"episodes_used", "pairs"}. With
    ``network="objects"`` the rearrangement family's steps (``set_steps.rearrange_steps``), actions
    in the padded layout."""
    data = load_dataset(dataset)
    check_layout(data, dataset, cfg.network)
    if cfg.network == OBJECT_NETWORK:
        steps = rearrange_steps(data, cfg.relabel, cfg.pel_distance, cfg.pel_failures)
        states, actions, detour, episodes_used = steps.states, steps.actions, steps.detour, steps.episodes
    else:
        episodes = training_episodes(data, cfg)
        states, actions = step_pairs(episodes)
        detour = np.zeros(len(actions), np.float32)
        if cfg.uses_detours:  # the distance sees the whole dataset, as MTGC-DT's does
            detour = step_detours(episodes, step_distances(cfg.pel_distance, data.episodes()), cfg.pel_failures)
        episodes_used = len(episodes)
    if cfg.step_filter:
        keep = detour == 0
        if not keep.any():
            raise ValueError(f"{dataset}: no step with detour 0 to clone")
        states, actions, detour = states[keep], actions[keep], detour[keep]
    pairs = {"states": torch.as_tensor(states), "actions": torch.as_tensor(actions), "detour": torch.as_tensor(detour)}
    return pairs, {"episodes_used": int(episodes_used), "pairs": int(len(actions))}


def build_bc_network(cfg: BCConfig, states: Optional[np.ndarray] = None) -> nn.Module:
    """The network of ``cfg``: (B, state width) -> (B, actions) logits. ``objects``: the memoryless
    object model (``set_steps.PerStepScores``), its set encoder sized for the training ``states``."""
    if cfg.network != OBJECT_NETWORK:
        return BCNet(cfg)
    model = build_network(cfg.object_model_config(cfg.dropout))
    return PerStepScores(model, None if states is None else training_set_tokens(states))


def bc_loss(model: nn.Module, batch: dict[str, torch.Tensor], cfg: BCConfig) -> torch.Tensor:
    """The loss of one batch of pairs ({"states" (B, STATE_DIM), "actions" (B,), "detour" (B,)}):
    cross-entropy, plus ``pel_coef`` x PEL."""
    logits = model(batch["states"])
    loss = F.cross_entropy(logits, batch["actions"])
    if cfg.pel_coef > 0:  # the same loss as goal_pel's, over single steps (a batch of length-1 "sequences")
        ones = torch.ones(1, logits.shape[0], dtype=torch.bool)
        loss = loss + cfg.pel_coef * path_efficiency_loss(logits[None], batch["actions"][None], batch["detour"][None],
                                                          ones, cfg.pel_growth)
    return loss


def train_bc(cfg: BCConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False, progress: bool = True,
             evaluate_fn=None, backend: str = "maniskill") -> dict:
    """Train a BC policy on the dataset file ``dataset``; writes ``out/ckpt.pt`` and returns a
    summary. A finished run is trained again (BC is short). With ``cfg.eval_every``, a learning-curve
    point ``evaluate_fn(model, step)`` every that many steps (the model in eval mode; it draws no
    random numbers, so the weights are those of a run without the curve). ``backend`` is unused."""
    from tqdm import tqdm

    if dataset is None:
        raise ValueError("BC trains on a dataset: pass --dataset")
    os.makedirs(out, exist_ok=True)
    pairs, used = training_pairs(cfg, dataset)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = build_bc_network(cfg, pairs["states"].numpy())
    optim = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    start, loss_value = time.perf_counter(), float("nan")
    curve = LearningCurve(evaluate_fn, cfg.eval_every, out)
    model.train()
    for step in tqdm(range(1, cfg.steps + 1), desc="train bc", unit="step", disable=not progress):
        idx = torch.as_tensor(rng.integers(used["pairs"], size=cfg.batch_size))
        loss = bc_loss(model, {k: v[idx] for k, v in pairs.items()}, cfg)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        loss_value = float(loss.detach())
        curve.maybe(model, step, final=step == cfg.steps, loss=loss_value)
    seconds = time.perf_counter() - start - curve.seconds
    weights, meta = model.state_dict(), {"step": cfg.steps, **used}
    if isinstance(model, PerStepScores):  # the object model's own weights and config, as MTGC-DT stores them
        weights, meta = model.model.state_dict(), {**meta, "model_config": model.model.cfg.to_dict()}
    save_checkpoint(os.path.join(out, "ckpt.pt"), make_checkpoint(KIND, asdict(cfg), weights, file_sha256(dataset),
                                                                  meta=meta))
    return {"out": out, "steps": cfg.steps, "final_loss": loss_value, "seconds": seconds, "history": curve.history,
            "curve_seconds": curve.seconds, **used}


def bc_policy_from_checkpoint(ckpt: dict) -> "GreedyStatePolicy | ObjectDTPolicy":
    if ckpt["config"].get("network") == OBJECT_NETWORK:
        return policy_from_weights(ckpt["meta"]["model_config"], ckpt["model"])
    model = BCNet(METHOD.config_from_dict({"normalized": False, **ckpt["config"]}))  # older checkpoints: raw MLP
    model.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(model)


def describe(cfg: dict) -> str:
    oracle = f" ({cfg.get('pel_distance', 'oracle')} distance" + (
        f", {PEL_FAILURES_LABELS[rule]})" if (rule := cfg.get("pel_failures", "charge")) != "charge" else ")")
    return (f"{cfg['steps']} steps" + (", set encoder" if cfg.get("network") == OBJECT_NETWORK else "")
            + (f", top {100 * cfg['filter_fraction']:.0f} %" if cfg["filter_fraction"] < 1 else "")
            + (", relabelled" if cfg["relabel"] else "")
            + (", detour-0 steps" + oracle if cfg.get("step_filter") else "")
            + (f", PEL {cfg['pel_coef']:g}" + oracle if cfg.get("pel_coef", 0) > 0 else ""))


METHOD = register(Method(KIND, "BC", BCConfig, train=train_bc, load_policy=bc_policy_from_checkpoint,
                         describe_config=describe))
