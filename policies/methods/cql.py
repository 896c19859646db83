"""Discrete conservative Q-learning (CQL; Kumar et al., 2020) over the macro-action vocabulary, offline.

The macro-level offline-RL baseline: a goal-conditioned critic over the 10 macro-actions, learnt
from the dataset alone, acting greedily in it. What it learns from is exactly what ``hac_offline``
learns from: the same transitions, built by the same code (``policies.methods.hac.dataset_transitions``:
-1 per macro step, 0 on the step that reaches the goal, hindsight actions, HER goals, the failed-test
penalty -H without bootstrapping), the same bounded critic (``hac.QNet``: ``Q = -softplus(z)`` <= 0 on
the normalized state MLP, ``policies.models.mlp.state_mlp``, the input BC and HAC read) and the same
target bounds ([-H, 0], bootstrapped values no lower than ``hac.legal_floor``). Two things differ:

- **double DQN targets**: the next action is the online critic's argmax, valued by the target
  network, ``y = r + discount * Q_target(s', argmax_a' Q(s', a'))``; the target network follows the
  critic by Polyak averaging (``target_tau``) or is copied every ``target_every`` updates;
- **the CQL regulariser** (CQL(H), the discrete form of the paper's eq. 4):
  ``alpha * mean_batch(logsumexp_a Q(s, a) - Q(s, a_data))``, which pushes down every action's value
  in proportion to its softmax weight and pushes up the action the data took, so an action never
  tried in a state (under a goal) is not valued above the ones that were. This is the
  extrapolation error that stops ``hac_offline`` (docs/baselines.md: its max picks the optimistic
  values the network extrapolates to untried (state, goal, action) triples).

Which actions the logsumexp runs over: the dataset format records no action masks, so by default
(``regularise_over="all"``) it runs over the whole vocabulary, as in the paper. With
``regularise_over="legal"`` it runs over the actions whose preconditions hold in ``s``
(``TaskSpec.action_mask``: the symbolic model's preconditions, the model HAC's transitions already
ask for their penalties), always with the data's own action included (a penalty transition's
inapplicable action is in its own term, so the term stays >= 0).

The data term counts every transition's action, the failed tests' too (the behaviour did take
them): at the fixed point of a penalty transition's own two terms the failed action's value sits
above its target -H by at most ``alpha / 2`` (the TD loss is a plain MSE, where the paper writes
1/2 MSE, so alpha here is twice the paper's), still far below a legal action's bootstrapped value
(>= ``hac.legal_floor``, -16.6 at gamma 0.98).

The network is pluggable: ``NETWORKS`` maps ``network`` names to builders ``cfg -> nn.Module``
((B, state width) states -> (B, actions) Q-values).

**The rearrangement family** (``--network objects``, its datasets only). The critic is the object
model's set encoder and pointer head, memoryless (``policies.methods.set_steps``, the network of
MTGC-DT's ``--no-history`` twin and of ``bc --network objects``), ``Q = -softplus(logit)`` <= 0 on
the scene's 2 N + P + 1 macro-actions (per-cube scores for pick and place_on, per-place scores for
place_at, one for put_down; in the padded layout, absent objects -inf, so every max, argmax and
logsumexp runs over the scene's own actions). Its transitions (:func:`rearrange_transitions`) are
the dataset's own steps, camera states in and out, with a reward from success alone: -1 per macro
step, 0 on the step that reaches the goal (which ends the episode, discount 0); a failed episode's
last step bootstraps (the step limit cut it, not the task). No planner, no distance, no symbolic
model: with ``relabel`` each failed episode is also learnt relabelled with the structure it
achieved, cut where that first holds (``sequences.rearrange_hindsight``, the relabelling MTGC-DT and
BC get); the HER settings (``her_future``, ``her_goals``, ``n_step``, ``value_floor``) are HAC's and do
not apply. Targets lie in [-1 / (1 - gamma), 0]. ``regularise_over="legal"`` reads the legal masks
the dataset records beside each step (the camera's ``observed_action_mask``). ``reverse_relations``,
``action_mask`` and ``settled`` are the object model's own options (``set_steps.OBJECT_OPTIONS``, as
MTGC-DT's); with ``action_mask`` every max, argmax and logsumexp runs over the observed legal actions.

    dthrl train --method cql --dataset runs/datasets/maniskill.h5 --out runs/train/cql
    dthrl eval --checkpoint runs/train/cql/ckpt.pt --backend symbolic
    dthrl train --method cql --network objects --dataset runs/datasets/rearrange.h5 --out runs/train/cql_objects
    dthrl eval --checkpoint runs/train/cql_objects/ckpt.pt --task rearrange --backend symbolic --num-cubes 8

Written here rather than taken from d3rlpy (``DiscreteCQL``): d3rlpy 2.8.1 pins gymnasium 1.0.0 and
does not install beside our pins, and our own keeps one environment and the same data, transitions,
primitives and decoding as the other contenders. Checkpoints carry ``kind = "cql"``.
"""

from __future__ import annotations

import copy
import os
import time
from dataclasses import asdict, dataclass
from typing import Callable, Optional

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from policies.core.state import STATE_SLICES
from policies.core.tasks import TASK_NAMES, get_task
from policies.core.token_layouts import token_layout
from policies.data.dataset import MacroDataset, MacroEpisode, load_dataset
from policies.data.sequences import rearrange_hindsight
from policies.methods.checkpoint import file_sha256, make_checkpoint, save_checkpoint
from policies.methods.curve import LearningCurve
from policies.methods.hac import HORIZON, HACConfig, QNet, dataset_transitions, legal_floor
from policies.methods.registry import Method, register, setting
from policies.methods.replay import Transitions
from policies.methods.set_steps import LAYOUT as OBJECT_LAYOUT
from policies.methods.set_steps import NETWORK as OBJECT_NETWORK
from policies.methods.set_steps import (
    ObjectNetworkConfig,
    PerStepScores,
    build_network,
    check_layout,
    check_object_options,
    policy_from_weights,
    training_set_tokens,
)
from policies.models.policy import GreedyStatePolicy, ObjectDTPolicy

KIND = "cql"
REGULARISE_OVER = ("all", "legal")


def _mlp_critic(cfg: "CQLConfig") -> nn.Module:
    """HAC's critic: the normalized state MLP with a ``-softplus`` head (Q <= 0)."""
    return QNet(hac_settings(cfg))


def _object_critic(cfg: "CQLConfig") -> PerStepScores:
    """The object model's set encoder and pointer head, memoryless, bounded (``set_steps``); no
    dropout (the targets read the same network)."""
    return PerStepScores(build_network(cfg.object_model_config(0.0), critic=True))


NETWORKS: dict[str, Callable[["CQLConfig"], nn.Module]] = {"mlp": _mlp_critic, OBJECT_NETWORK: _object_critic}
"""Critic builders by ``CQLConfig.network`` (see the module docstring)."""


@dataclass
class CQLConfig(ObjectNetworkConfig):
    """Hyperparameters of a CQL run (stored in its checkpoint)."""

    alpha: float = setting(1.0, "weight of the CQL regulariser logsumexp_a Q(s,a) - Q(s,a_data); 0: plain double DQN "
                           "on the same transitions")
    regularise_over: str = setting("all", "the regulariser's logsumexp over: all (every macro-action; the dataset "
                                   "records no masks) or legal (the actions whose preconditions hold in s, from the "
                                   "symbolic model, plus the data's own)", choices=REGULARISE_OVER)
    gamma: float = setting(0.98, check="fraction")
    lr: float = setting(1e-3, "Adam learning rate")
    steps: int = setting(5000, "gradient updates", check="positive")
    batch_size: int = setting(256, check="positive")
    target_tau: float = setting(0.05, "Polyak rate of the target network per update (with target_every 0)",
                                check="fraction")
    target_every: int = setting(0, "copy the critic into the target network every this many updates; 0: Polyak "
                                "averaging with target_tau")
    network: str = setting("mlp", "the critic: mlp (the state MLP BC and HAC read) or objects (the object model's "
                           "set encoder, memoryless: rearrangement datasets, any N)", choices=tuple(NETWORKS))
    hidden: int = setting(256, "mlp: width", check="positive")
    layers: int = setting(2, "mlp: depth", check="positive")
    relabel: bool = setting(True, "objects: also learn each failed episode relabelled with the structure it achieved")
    normalized: bool = setting(True, "the critic reads lengths in cube edges, LayerNorm in every layer")
    her_future: int = setting(4, "hindsight goals per transition (achieved later in its episode); 0: no hindsight "
                              "goal relabelling")
    her_goals: str = setting("task", "hindsight goals in the task's goal space (task) or every cube's support (full), "
                             "as hac_offline's", choices=("task", "full"))
    n_step: int = setting(1, "n-step returns under the transition's goal (1: one-step targets)", check="positive")
    value_floor: str = setting("legal", "bootstrapped values clipped below at hac.legal_floor (legal) or at -H "
                               "(horizon), as hac_offline's", choices=("legal", "horizon"))
    eval_every: int = setting(0, "a learning-curve point every this many updates; 0: none")
    seed: int = 0

    def __post_init__(self):
        check_object_options(self)
        if self.alpha < 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")
        if self.target_every < 0:
            raise ValueError(f"target_every must be >= 0, got {self.target_every}")
        if self.her_future < 0:
            raise ValueError(f"her_future must be >= 0, got {self.her_future}")
        if self.network == "objects" and self.eval_every:
            raise ValueError("--eval-every: learning curves evaluate stacking and sorting, not with --network objects")


def hac_settings(cfg: CQLConfig) -> HACConfig:
    """The HAC config whose transitions and critic are this run's (the settings the two share;
    the sparse reward, HAC offline's default)."""
    return HACConfig(hidden=cfg.hidden, layers=cfg.layers, normalized=cfg.normalized, gamma=cfg.gamma,
                     her_future=cfg.her_future, her_goals=cfg.her_goals, n_step=cfg.n_step, value_floor=cfg.value_floor,
                     seed=cfg.seed)


def legal_masks(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """(N, NUM_MACRO_ACTIONS) bool: the macro-actions whose preconditions hold in each of the (N,
    STATE_DIM) ``states`` (``TaskSpec.action_mask``, the task read from the state's task block),
    and each row's data action ``actions`` (N,) too."""
    masks = np.stack([get_task(TASK_NAMES[int(s[STATE_SLICES["task"]].argmax())]).action_mask(s) for s in states])
    masks[np.arange(len(actions)), actions] = True
    return masks


def cql_regulariser(q: torch.Tensor, actions: torch.Tensor, mask: Optional[torch.Tensor] = None) -> torch.Tensor:
    """(B,) ``logsumexp_a Q(s, a) - Q(s, a_data)`` of (B, A) Q-values ``q`` and (B,) data ``actions``,
    the logsumexp over the actions where the (B, A) bool ``mask`` is True (all of them without one;
    the data action must be among them). Each term is >= 0, and 0 only where every other action's
    value is -inf."""
    scores = q if mask is None else q.masked_fill(~mask, -torch.inf)
    return torch.logsumexp(scores, dim=1) - q.gather(1, actions[:, None]).squeeze(1)


class CQLLearner:
    """The critic, its target network and one update: double-DQN TD error + alpha x the regulariser."""

    def __init__(self, cfg: CQLConfig):
        self.cfg = cfg
        torch.manual_seed(cfg.seed)
        self.q = NETWORKS[cfg.network](cfg)
        self.target = copy.deepcopy(self.q)
        self.target.requires_grad_(False)
        self.optim = torch.optim.Adam(self.q.parameters(), lr=cfg.lr)
        self.updates = 0

    @property
    def lowest_value(self) -> float:
        """The targets' lower bound: -H (HAC's transitions), or -1 / (1 - gamma) (the rearrangement
        family's: -1 for ever)."""
        return -1.0 / (1.0 - self.cfg.gamma) if self.cfg.network == OBJECT_NETWORK else -float(HORIZON)

    @torch.no_grad()
    def targets(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """(B,) double-DQN targets ``r + discount * Q_target(s', argmax_a' Q(s', a'))`` in
        [``lowest_value``, 0]."""
        best = self.q(batch["next_states"]).argmax(1, keepdim=True)
        bootstrap = self.target(batch["next_states"]).gather(1, best).squeeze(1)
        if self.cfg.value_floor == "legal" and self.cfg.network != OBJECT_NETWORK:
            bootstrap = bootstrap.clamp(min=legal_floor(self.cfg.gamma))
        return (batch["rewards"] + batch["discounts"] * bootstrap).clamp(self.lowest_value, 0.0)

    def losses(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(TD loss, mean regulariser) of one batch (``batch_tensors``' fields)."""
        y = self.targets(batch)
        q = self.q(batch["states"])
        td = F.mse_loss(q.gather(1, batch["actions"][:, None]).squeeze(1), y)
        return td, cql_regulariser(q, batch["actions"], batch.get("masks")).mean()

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        td, reg = self.losses(batch)
        loss = td + self.cfg.alpha * reg
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        self.optim.step()
        self.updates += 1
        with torch.no_grad():
            if self.cfg.target_every > 0:
                if self.updates % self.cfg.target_every == 0:
                    self.target.load_state_dict(self.q.state_dict())
            else:
                for p, tp in zip(self.q.parameters(), self.target.parameters()):
                    tp.lerp_(p, self.cfg.target_tau)
        return {"loss": float(loss.detach()), "td": float(td.detach()), "cql": float(reg.detach())}


def batch_tensors(transitions: Transitions, cfg: CQLConfig) -> dict[str, torch.Tensor]:
    """The transitions as tensors: states, actions, rewards, next_states, discounts, and with
    ``regularise_over="legal"`` the (N, A) masks of :func:`legal_masks`."""
    out = {f: torch.as_tensor(getattr(transitions, f)) for f in Transitions._FIELDS}
    if cfg.regularise_over == "legal":
        out["masks"] = torch.as_tensor(legal_masks(transitions.states, transitions.actions))
    return out


def training_transitions(cfg: CQLConfig, dataset: str, rng: np.random.Generator) -> Transitions:
    """``hac_offline``'s transitions of the dataset file (the same for the same seed and settings)."""
    data = load_dataset(dataset)
    check_layout(data, dataset, cfg.network)
    return dataset_transitions(data.episodes(), hac_settings(cfg), rng)


@dataclass
class TableTransitions:
    """The rearrangement family's transitions, each state stored once: ``table`` (S, state width)
    float32 the episodes' camera states (relabelled copies have their own rows); ``rows`` /
    ``next_rows`` (N,) int64 the rows of each transition's s and s'; ``actions`` (N,) int64 in the
    padded layout; ``rewards``, ``discounts`` (N,) float32; ``masks`` (N, padded actions) bool the
    recorded legal actions (and the data's own), or None."""

    table: np.ndarray
    rows: np.ndarray
    next_rows: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    discounts: np.ndarray
    masks: Optional[np.ndarray] = None

    def __len__(self) -> int:
        return len(self.actions)


def rearrange_transitions(data: MacroDataset, cfg: CQLConfig) -> TableTransitions:
    """The transitions of the rearrangement dataset ``data`` (the module docstring: -1 per step, 0
    and the end on reaching the goal, failed episodes bootstrapped at their cut; with
    ``cfg.relabel`` each failed one also relabelled in hindsight)."""
    layout = token_layout(OBJECT_LAYOUT)
    legal = cfg.regularise_over == "legal"
    episodes: list[MacroEpisode] = [ep for ep in data.episodes() if ep.length]
    if cfg.relabel:
        episodes += [new for ep in episodes if not ep.success and (new := rearrange_hindsight(ep)) is not None]
    if legal and any(ep.action_masks is None for ep in episodes):
        raise ValueError("regularise_over=legal reads the legal masks the dataset records; this one has none")
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("table", "rows", "next_rows", "actions", "rewards",
                                                          "discounts", "masks")}
    start = 0
    for ep in episodes:
        m = ep.length
        table = layout.padded_table(*layout.scene_size(ep.states[0]))
        rewards, discounts = np.full(m, -1.0, np.float32), np.full(m, cfg.gamma, np.float32)
        if ep.success:  # its last step reached the goal: the episode ends there
            rewards[-1], discounts[-1] = 0.0, 0.0
        actions = table[ep.actions]
        parts["table"].append(ep.states.astype(np.float32))
        parts["rows"].append(start + np.arange(m))
        parts["next_rows"].append(start + 1 + np.arange(m))
        parts["actions"].append(actions)
        parts["rewards"].append(rewards)
        parts["discounts"].append(discounts)
        if legal:
            masks = np.zeros((m, layout.num_actions), bool)
            masks[:, table] = np.asarray(ep.action_masks, bool)
            masks[np.arange(m), actions] = True
            parts["masks"].append(masks)
        start += m + 1
    if not episodes:
        return TableTransitions(np.zeros((0, layout.state_dim), np.float32), *(np.zeros(0, np.int64),) * 3,
                                np.zeros(0, np.float32), np.zeros(0, np.float32))
    joined = {k: np.concatenate(v) for k, v in parts.items() if v}
    return TableTransitions(**joined)


def table_tensors(transitions: TableTransitions) -> dict[str, torch.Tensor]:
    """:class:`TableTransitions` as tensors (what :func:`table_batch` samples from)."""
    return {k: torch.as_tensor(v) for k, v in vars(transitions).items() if v is not None}


def table_batch(data: dict[str, torch.Tensor], index: torch.Tensor) -> dict[str, torch.Tensor]:
    """The learner's batch (``batch_tensors``' fields) of the transitions at ``index`` (B,)."""
    batch = {"states": data["table"][data["rows"][index]], "next_states": data["table"][data["next_rows"][index]]}
    batch.update({k: data[k][index] for k in ("actions", "rewards", "discounts", "masks") if k in data})
    return batch


def train_cql(cfg: CQLConfig, out: str, dataset: Optional[str] = None, *, resume: bool = False, progress: bool = True,
              evaluate_fn=None, backend: str = "maniskill") -> dict:
    """Train the critic on the dataset file ``dataset``; writes ``out/ckpt.pt`` and returns a summary.
    A learning-curve point ``evaluate_fn(critic, updates)`` every ``cfg.eval_every`` updates.
    ``resume`` and ``backend`` are unused (a run is short and starts over)."""
    from tqdm import tqdm

    if dataset is None:
        raise ValueError("CQL trains on a dataset: pass --dataset")
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(cfg.seed)
    if cfg.network == OBJECT_NETWORK:
        data_file = load_dataset(dataset)
        check_layout(data_file, dataset, cfg.network)
        transitions = rearrange_transitions(data_file, cfg)
        data = table_tensors(transitions)
    else:
        transitions = training_transitions(cfg, dataset, rng)
        data = batch_tensors(transitions, cfg)

    def batch_at(index: torch.Tensor) -> dict[str, torch.Tensor]:
        return table_batch(data, index) if "table" in data else {k: v[index] for k, v in data.items()}

    if not len(transitions):
        raise ValueError(f"{dataset}: no transitions to learn from")
    learner = CQLLearner(cfg)
    if cfg.network == OBJECT_NETWORK:  # the set encoder skips the token slots no training state fills
        learner.q.set_tokens = learner.target.set_tokens = training_set_tokens(transitions.table)
    curve = LearningCurve(evaluate_fn, cfg.eval_every, out)
    start, last = time.perf_counter(), {"loss": float("nan"), "td": float("nan"), "cql": float("nan")}
    losses = np.zeros((cfg.steps, 2))  # (updates, [td, regulariser]): whether the TD loss has flattened
    for i in tqdm(range(cfg.steps), desc="train cql", unit="update", disable=not progress):
        last = learner.update(batch_at(torch.as_tensor(rng.integers(len(transitions), size=cfg.batch_size))))
        losses[i] = last["td"], last["cql"]
        curve.maybe(learner.q, learner.updates, final=learner.updates == cfg.steps, **last)
    seconds = time.perf_counter() - start - curve.seconds
    weights, meta = learner.q.state_dict(), {"updates": learner.updates, "transitions": len(transitions)}
    if isinstance(learner.q, PerStepScores):  # the object model's own weights and config, as MTGC-DT stores them
        weights, meta = learner.q.model.state_dict(), {**meta, "model_config": learner.q.model.cfg.to_dict()}
    save_checkpoint(os.path.join(out, "ckpt.pt"), make_checkpoint(KIND, asdict(cfg), weights, file_sha256(dataset),
                                                                  meta=meta))
    return {"out": out, "steps": learner.updates, "updates": learner.updates, "transitions": len(transitions),
            "final_loss": last["loss"], "final_td": last["td"], "final_cql": last["cql"], "seconds": seconds,
            "curve_seconds": curve.seconds, "history": curve.history, "loss_by_tenth": loss_by_tenth(losses)}


def loss_by_tenth(losses: np.ndarray) -> list[dict]:
    """The mean TD loss and regulariser over each tenth of the run's updates (``losses`` (U, 2)):
    {"updates": the tenth's last update, "td", "cql"}; a flat TD loss over the last tenths is the
    budget's stopping rule."""
    parts = np.array_split(np.arange(len(losses)), min(10, len(losses)))
    return [{"updates": int(p[-1]) + 1, "td": float(losses[p, 0].mean()), "cql": float(losses[p, 1].mean())}
            for p in parts if len(p)]


def cql_policy_from_checkpoint(ckpt: dict) -> "GreedyStatePolicy | ObjectDTPolicy":
    """Greedy in the critic: ``act(state) = argmax_a Q(state, a)`` (the shared selection rule, so
    ``--temperature`` and ``--skip-refused`` apply as to every method); the set-encoder critic's
    through the object model's policy (the scene's own vocabulary, any N)."""
    cfg = METHOD.config_from_dict(ckpt["config"])
    if cfg.network == OBJECT_NETWORK:
        return policy_from_weights(ckpt["meta"]["model_config"], ckpt["model"], critic=True)
    q = NETWORKS[cfg.network](cfg)
    q.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(q)


def describe(cfg: dict) -> str:
    return (f"{cfg['steps']} updates, alpha {cfg['alpha']:g}"
            + (", set encoder" if cfg.get("network") == OBJECT_NETWORK else "")
            + (", logsumexp over legal actions" if cfg.get("regularise_over") == "legal" else "")
            + (", no hindsight goals" if cfg.get("her_future", 4) == 0 else "")
            + (f", target copied every {cfg['target_every']}" if cfg.get("target_every", 0) > 0 else ""))


METHOD = register(Method(KIND, "discrete CQL (Kumar et al. 2020), offline", CQLConfig, train=train_cql,
                         load_policy=cql_policy_from_checkpoint, describe_config=describe))
