"""MTGC-DT as a method: offline training on a macro-level dataset (``dthrl train``).

    dthrl train --dataset runs/datasets/maniskill.h5 --variant goal_pel --steps 3000 --out runs/train/goal_pel

Loss: cross-entropy of the data's macro-actions (behaviour cloning), plus in ``goal_pel`` the
path-efficiency loss ``pel_coef * PEL`` (``policies.models.mtgc_dt.path_efficiency_loss``, growth
rate ``pel_growth``). Sequences come from ``policies.data.sequences`` (hindsight relabelling in the
goal variants), batches from ``policies.data.batching``. Checkpoints (``ckpt.pt``, the latest;
``ckpt_<step>.pt`` every ``checkpoint_every``) hold the model, the config, the dataset's SHA-256 and
the optimiser and random-generator states, so ``--resume`` continues exactly.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, Optional

import numpy as np
import torch
import torch.nn.functional as F

from policies.checkpoints import shipped
from policies.core.token_layouts import layout_of_width, token_layout
from policies.data.batching import MAX_STEPS, make_batch
from policies.data.dataset import load_dataset
from policies.data.sequences import (
    PEL_DISTANCES,
    PEL_FAILURES,
    PEL_FAILURES_HELP,
    PEL_FAILURES_LABELS,
    Sequences,
    build_sequences,
    object_sequences,
)
from policies.methods.checkpoint import file_sha256, load_checkpoint, make_checkpoint, save_checkpoint
from policies.methods.registry import Method, register, setting
from policies.models.mtgc_dt import MTGCDT, VARIANTS, ModelConfig, path_efficiency_loss
from policies.models.object_dt import HEIGHTS, ObjectDT, ObjectModelConfig, max_set_tokens
from policies.models.policy import greedy_policy

KIND = "mtgc_dt"
ARCHITECTURES = ("fixed", "objects")


@dataclass
class TrainConfig:
    """Hyperparameters of one MTGC-DT training run (stored in every checkpoint)."""

    variant: str = setting("goal_pel", "rtg | goal | goal_pel (the paper's ablations)", choices=VARIANTS)
    architecture: str = setting("fixed", "fixed (the 66-float 3-cube state, 10 actions: the paper's) or objects "
                                "(object tokens, a pointer head: scenes of any size; goal variants)",
                                choices=ARCHITECTURES)
    set_layers: int = setting(2, "objects: depth of the per-step set encoder", check="positive")
    history: bool = setting(True, "objects: the causal Transformer over the episode (off: each decision sees its "
                            "own state only, the memoryless baseline)")
    previous_action: bool = setting(True, "objects: the history reads each step's previous macro-action too (off: "
                                    "the states only)")
    heights: str = setting("absolute", "objects: absolute (a cube's height over the table, the TCP's) or relative "
                           "(a cube's over what it rests on; no TCP height): the same values at every tower height",
                           choices=HEIGHTS)
    settled: bool = setting(False, "objects: flag each cube that rests, with everything under it, where the goal says")
    reverse_relations: bool = setting(False, "objects: each object token also reads the cubes resting on it and the "
                                      "cubes whose goal it is (the pointers read backwards)")
    action_mask: bool = setting(False, "objects, rearrange data: -inf on the macro-actions the observation rules out "
                                "(the camera's observed preconditions), in training and decoding; equal information "
                                "only where every contender gets the same mask")
    embed_dim: int = setting(64, check="positive")
    layers: int = setting(3, check="positive")
    heads: int = setting(4, check="positive")
    dropout: float = setting(0.1, check="fraction")
    attention_dropout: float = setting(0.0, check="fraction")
    task_embedding: bool = setting(True, "the task embedding in the context bias (off: ablation)")
    relabel: bool = setting(True, "hindsight-relabel failed episodes (goal variants); off keeps them with their goal")
    pel_coef: float = setting(10.0, "weight of the path-efficiency loss (goal_pel)")
    pel_growth: float = setting(1.0, "growth rate beta of the PEL penalty with the detour")
    pel_distance: str = setting("oracle", "the detour's distance: oracle (planner) or data (the dataset's transitions)",
                                choices=PEL_DISTANCES)
    pel_failures: str = setting("charge", PEL_FAILURES_HELP, choices=PEL_FAILURES)
    normalized: bool = setting(False, "fixed: the state token reads lengths in cube edges, not metres (as the "
                               "normalized MLP reads them)")
    steps: int = setting(3000, "gradient steps", check="positive")
    batch_size: int = setting(64, "episodes per batch", check="positive")
    lr: float = 3e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    grad_clip: float = 1.0
    checkpoint_every: int = setting(1000, "also keep ckpt_<step>.pt every this many steps", check="positive")
    eval_every: int = setting(0, "evaluate in the simulator every this many steps (0: never), for learning curves")
    seed: int = 0
    device: str = setting("auto", "auto (CUDA when present), cpu or cuda")

    def model_config(self, max_steps: int, layout: str = "objects") -> "ModelConfig | ObjectModelConfig":
        """The network's config; ``layout``: the object model's token layout (the data's)."""
        if self.architecture != "objects" and (self.heights != "absolute" or self.settled or not self.previous_action
                                               or self.action_mask or self.reverse_relations):
            raise ValueError("heights, settled, previous_action, reverse_relations and action_mask are options of the "
                             "objects architecture")
        if self.architecture == "objects" and self.normalized:
            raise ValueError("normalized is an option of the fixed architecture (the object model's tokens have their own scales)")
        if self.architecture == "objects":  # room for the largest scene's step limit at evaluation
            return ObjectModelConfig(self.variant, self.embed_dim, self.set_layers, self.layers, self.heads,
                                     2 * max_steps, self.dropout, self.attention_dropout, self.task_embedding,
                                     self.history, self.previous_action, heights=self.heights,
                                     settled=self.settled, layout=layout, action_mask=self.action_mask,
                                     reverse_relations=self.reverse_relations)
        return ModelConfig(self.variant, self.embed_dim, self.layers, self.heads, max_steps, self.dropout,
                           self.task_embedding, self.attention_dropout, rtg_sees_goal=True, normalized=self.normalized)

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        return METHOD.config_from_dict(d)


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


_RESUMABLE = {"steps": 0, "checkpoint_every": 0, "eval_every": 0, "device": ""}
"""Options a resumed run may change (train longer, checkpoint or evaluate at another rate, move device)."""


def loss_terms(model: MTGCDT, batch: dict[str, torch.Tensor], cfg: TrainConfig,
               set_tokens: Optional[int] = None) -> dict[str, torch.Tensor]:
    """{"loss", "bc", "pel"} (scalars) for one batch of ``make_batch`` (B rows of W steps; the
    cross-entropy is a masked mean over the real steps). ``set_tokens``: the object model's
    (``ObjectDT.encode_steps``; the data's ``training_set_tokens``)."""
    if isinstance(model, ObjectDT):
        logits = model(batch["states"], batch["actions"], batch["timesteps"], batch["mask"], batch.get("segments"),
                       set_tokens)
    else:
        logits = model(batch["states"], batch["actions"], batch["timesteps"], batch["mask"], batch["rtg"],
                       batch.get("segments"))
    mask = batch["mask"]
    per_step = F.cross_entropy(logits.flatten(0, 1), batch["actions"].flatten(), reduction="none").view(mask.shape)
    bc = torch.where(mask, per_step, 0.0).sum() / mask.sum().clamp(min=1)  # where: a padded step's inf stays out
    pel = path_efficiency_loss(logits, batch["actions"], batch["detour"], mask, cfg.pel_growth)
    loss = bc + (cfg.pel_coef * pel if cfg.variant == "goal_pel" else 0.0)
    return {"loss": loss, "bc": bc.detach(), "pel": pel.detach()}


def make_optimizer(model: torch.nn.Module, cfg: TrainConfig) -> torch.optim.AdamW:
    """AdamW with its fused kernel (one pass over all parameters; ~15 % faster steps on the CPU)."""
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)


def make_schedule(optim: torch.optim.Optimizer, cfg: TrainConfig) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up over ``cfg.warmup_steps``, then the constant learning rate."""
    return torch.optim.lr_scheduler.LambdaLR(optim, lambda s: min(1.0, (s + 1) / max(1, cfg.warmup_steps)))


def training_sequences(cfg: TrainConfig, dataset: str) -> Sequences:
    """The dataset file's training sequences for ``cfg`` (relabelled in the goal variants; the
    object layout for ``architecture="objects"``). A rearrangement dataset (its own token layout,
    ``objects`` only) keeps episodes up to the object model's timestep range (``2 MAX_STEPS``: the
    family's step limits are 18-60 macro-steps)."""
    data = load_dataset(dataset)
    rearrange = data.state_layout == "rearrange"
    if rearrange and cfg.architecture != "objects":
        raise ValueError(f"{dataset} holds rearrangement episodes (10 cube and 6 place tokens): train them with "
                         "--architecture objects")
    seq = build_sequences(data, relabel=cfg.relabel and cfg.variant != "rtg",
                          max_steps=cfg.model_config(MAX_STEPS, "rearrange").max_steps if rearrange else MAX_STEPS,
                          distance=cfg.pel_distance, failures=cfg.pel_failures)
    return object_sequences(seq) if cfg.architecture == "objects" else seq


def sequences_layout(seq: Sequences) -> str:
    """The token layout of object sequences (``object_sequences``): the object model's ``layout``."""
    layout = layout_of_width(seq.states.shape[2])
    return "objects" if layout is None else layout.name


def training_set_tokens(cfg: TrainConfig, seq: Sequences) -> Optional[int]:
    """The object model's ``set_tokens`` for the training sequences ``seq`` (the fullest scene's
    tokens: the set encoder skips the absent ones); None for the fixed model."""
    if cfg.architecture != "objects":
        return None
    return max_set_tokens(torch.as_tensor(seq.states), token_layout(sequences_layout(seq)))


def batch_capacity(seq: Sequences) -> int:
    """Steps per packed training row: ``MAX_STEPS``, or the longest episode where one is longer
    (the rearrangement family's)."""
    return max(MAX_STEPS, int(seq.mask.sum(1).max()))


def build_model(cfg: TrainConfig, layout: str = "objects") -> "MTGCDT | ObjectDT":
    """A freshly initialised network of ``cfg`` (draws its initial weights from torch's global
    generator); ``layout``: the object model's token layout."""
    model_cfg = cfg.model_config(MAX_STEPS, layout)
    return ObjectDT(model_cfg) if cfg.architecture == "objects" else MTGCDT(model_cfg)


def training_checkpoint(cfg: TrainConfig, model: "MTGCDT | ObjectDT", dataset_hash: str, step: int, history: list,
                        optimizer: dict, scheduler: dict, numpy_rng: dict, torch_rng: torch.Tensor) -> dict:
    """The checkpoint of a training run at ``step``: the model, ``cfg``, the dataset's SHA-256 and
    the training state ``--resume`` continues from."""
    return make_checkpoint(
        KIND, asdict(cfg), model.state_dict(), dataset_hash,
        meta={"model_config": model.cfg.to_dict(), "step": step, "history": history},
        resume={"optimizer": optimizer, "scheduler": scheduler, "numpy_rng": numpy_rng, "torch_rng": torch_rng})


def train(
    cfg: TrainConfig,
    out: str,
    dataset: Optional[str] = None,
    *,
    resume: bool = False,
    progress: bool = True,
    evaluate_fn: Optional[Callable[[MTGCDT, int], dict[str, Any]]] = None,
    backend: str = "maniskill",
) -> dict:
    """Train MTGC-DT on the dataset file ``dataset``; checkpoints and ``history.jsonl`` go to
    folder ``out``. Returns the registry's summary plus ``tokens_per_second`` (learning-curve
    evaluations excluded). ``backend`` is unused (offline)."""
    from tqdm import tqdm

    if dataset is None:
        raise ValueError("MTGC-DT trains on a dataset: pass --dataset")
    os.makedirs(out, exist_ok=True)
    latest = os.path.join(out, "ckpt.pt")
    if os.path.exists(latest) and not resume:
        raise ValueError(f"{latest} exists; pass --resume to continue it or choose another --out")
    dataset_hash = file_sha256(dataset)
    cfg.model_config(MAX_STEPS, "rearrange" if cfg.action_mask else "objects")  # an impossible combination fails before the data are read
    seq = training_sequences(cfg, dataset)
    device = pick_device(cfg.device)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = build_model(cfg, sequences_layout(seq)).to(device)
    optim = make_optimizer(model, cfg)
    schedule = make_schedule(optim, cfg)
    set_tokens = training_set_tokens(cfg, seq)
    capacity = batch_capacity(seq)
    step, history = 0, []
    if resume and os.path.exists(latest):
        ckpt = load_checkpoint(latest, str(device))
        if ckpt["dataset_sha256"] != dataset_hash:
            raise ValueError(f"{latest} was trained on another dataset (SHA-256 differs)")
        saved = TrainConfig.from_dict(ckpt["config"])
        if {**asdict(saved), **_RESUMABLE} != {**asdict(cfg), **_RESUMABLE}:
            raise ValueError(f"{latest} was trained with another configuration; rerun with the same options")
        if "resume" not in ckpt:
            raise ValueError(f"{latest} holds no training state (an exported checkpoint); it cannot be resumed")
        model.load_state_dict(ckpt["model"])
        optim.load_state_dict(ckpt["resume"]["optimizer"])
        schedule.load_state_dict(ckpt["resume"]["scheduler"])
        step, history = ckpt["meta"]["step"], ckpt["meta"]["history"]
        rng.bit_generator.state = ckpt["resume"]["numpy_rng"]
        torch.set_rng_state(ckpt["resume"]["torch_rng"].cpu())

    def checkpoint() -> dict:
        return training_checkpoint(cfg, model, dataset_hash, step, history, optim.state_dict(), schedule.state_dict(),
                                   rng.bit_generator.state, torch.get_rng_state())

    tokens_per_step = model.cfg.tokens_per_step
    bar = tqdm(total=cfg.steps, initial=step, desc=f"train {cfg.variant}", unit="step", disable=not progress)
    start, tokens, loss_value = time.perf_counter(), 0, float("nan")
    eval_seconds = 0.0  # excluded from tokens/s
    model.train()
    while step < cfg.steps:
        idx = rng.integers(len(seq), size=cfg.batch_size)
        batch = make_batch(seq, idx, device, capacity=capacity)
        terms = loss_terms(model, batch, cfg, set_tokens)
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
            save_checkpoint(latest, checkpoint())
            if step % cfg.checkpoint_every == 0:
                save_checkpoint(os.path.join(out, f"ckpt_{step}.pt"), checkpoint())
    bar.close()
    seconds = time.perf_counter() - start
    return {"out": out, "steps": step, "final_loss": loss_value, "seconds": seconds, "history": history,
            "tokens_per_second": tokens / max(seconds - eval_seconds, 1e-9)}


def model_from_checkpoint(ckpt: dict, path: str = "checkpoint", device: str = "cpu") -> "MTGCDT | ObjectDT":
    """The MTGC-DT model (in eval mode; fixed or object-centric) of a loaded checkpoint dict
    (``path`` for messages)."""
    try:
        saved = ckpt["meta"]["model_config"]
        model = ObjectDT(ObjectModelConfig(**saved)) if "set_layers" in saved else MTGCDT(ModelConfig(**saved))
        model.load_state_dict(ckpt["model"])
    except (KeyError, RuntimeError, TypeError) as exc:
        raise ValueError(f"{path}: not an MTGC-DT checkpoint ({str(exc).splitlines()[0]})") from None
    return model.to(device).eval()


def load_policy_model(path: str, device: str = "cpu") -> "tuple[MTGCDT | ObjectDT, dict]":
    """A trained model (in eval mode) and its checkpoint dict."""
    ckpt = load_checkpoint(path, device)
    return model_from_checkpoint(ckpt, path, device), ckpt


SHIPPED_CHECKPOINT = shipped("mtgc_dt_goal_pel.pt")
"""The checkpoint shipped with the package (``dthrl eval``'s default)."""


def _describe(cfg: dict) -> str:
    """A checkpoint's config in words (settings it predates read as TrainConfig's defaults)."""
    objects = "object tokens, " if cfg.get("architecture", "fixed") == "objects" else ""
    if cfg.get("variant") != "goal_pel":
        return f"{objects}{cfg['steps']} steps"
    default = TrainConfig()
    return (f"{objects}{cfg['steps']} steps, PEL {cfg.get('pel_coef', default.pel_coef):g} growth "
            f"{cfg.get('pel_growth', default.pel_growth):g} ({cfg.get('pel_distance', default.pel_distance)} distance)"
            + (f", {PEL_FAILURES_LABELS[rule]}" if (rule := cfg.get("pel_failures", "charge")) != "charge" else ""))


METHOD = register(Method(KIND, "MTGC-DT", TrainConfig, train=train,
                         load_policy=lambda ckpt: greedy_policy(model_from_checkpoint(ckpt)),
                         describe_config=_describe))
