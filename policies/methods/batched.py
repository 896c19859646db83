"""Several training seeds of one configuration trained together, as one batched model.

    results = train_seeds("mtgc_dt", TrainConfig(), seeds=[0, 1, 2, 3, 4], outs=[...], dataset="runs/datasets/maniskill.h5")

Each seed ends exactly where its lone run (``policies.methods.mtgc_dt.train``,
``policies.methods.bc.train_bc``) ends, within float tolerance, and writes the same checkpoint and
returns the same summary, so nothing downstream can tell them apart (``tests/test_batched_seeds.py``):

- its own initialisation: the lone model built under ``torch.manual_seed(seed)``, as the lone run
  builds it; the seeds' parameters are then stacked ((S, *shape) each,
  ``torch.func.stack_module_state``) and the network runs once per step under ``torch.func.vmap``;
- its own data order: a ``numpy`` generator seeded with the seed draws its batch; the S batches are
  padded to the same rows (padding rows are masked steps: they add nothing to the loss);
- its own dropout: the lone run draws its masks from torch's global generator, which after the
  model's initialisation holds a state the seed's own ``torch.Generator`` here starts from; each
  dropout draws every seed's mask from that seed's generator in the shape its lone batch has,
  outside ``vmap``, and hands it to the seed by its seed index (``policies.models.dropout``). The
  lone run draws through the same code with one generator. (Chosen over ``vmap``'s own
  randomness, which cannot reproduce a lone run's masks: it draws all seeds' masks from one stream.)
- its own optimiser: AdamW is elementwise, so one AdamW over the stacked parameters is S
  independent ones (same hyperparameters, same step count); gradient clipping is computed per
  seed (each seed's global norm over its own parameters).

The seed's checkpoint (``resume`` included: its optimiser slice, the scheduler, its numpy and
torch generator states) resumes with the lone ``train --resume`` exactly. Not here: learning
curves (``eval_every``/``evaluate_fn``; a ValueError), dropout on the attention probabilities
(SDPA draws it from the global generator; a ValueError), resuming (resume each seed alone).
"""

from __future__ import annotations

import copy
import os
import time
from dataclasses import asdict, replace
from typing import Any, Callable, Optional

import numpy as np
import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

from policies.models.layers import DropoutMasks, seed_context

METHOD_KINDS = ("mtgc_dt", "bc")
"""Registry names ``train_seeds`` trains (MTGC-DT: fixed and object-centric, by ``cfg.architecture``)."""


class _LossOf(nn.Module):
    """``loss(model, batch)`` as a module, so ``functional_call`` can swap a seed's weights into ``model``."""

    def __init__(self, model: nn.Module, loss: Callable[[nn.Module, dict], Any]):
        super().__init__()
        self.model, self.loss = model, loss

    def forward(self, batch: dict[str, torch.Tensor]):
        return self.loss(self.model, batch)


class SeedStack:
    """S lone models of one architecture as one set of stacked weights.

    ``params`` / ``buffers``: name -> (S, *shape) tensors (the params are the optimiser's leaves);
    ``generators``: each seed's dropout generator."""

    def __init__(self, models: list[nn.Module], generators: list[torch.Generator], loss: Callable):
        self.models, self.generators = models, generators
        params, buffers = stack_module_state(models)
        self.params = {f"model.{k}": v for k, v in params.items()}
        self.buffers = {f"model.{k}": v for k, v in buffers.items()}
        self._template = _LossOf(copy.deepcopy(models[0]).to("meta"), loss)
        self._template.train()

    def losses(self, batch: dict[str, torch.Tensor], rows: list[int]) -> Any:
        """The loss function's output per seed (each leaf (S, ...)) for ``batch`` (leaves (S, R, ...):
        seed s's batch of ``rows[s]`` real rows padded to R)."""
        padded_rows = next(iter(batch.values())).shape[1]

        def one_seed(params, buffers, seed_index, seed_batch):
            masks = DropoutMasks(self.generators, rows, padded_rows, seed_index)
            with seed_context(masks):
                return functional_call(self._template, (params, buffers), (seed_batch,))

        seeds = torch.arange(len(self.models)).view(-1, 1)
        # randomness="same": the only random draws inside are the masks, each from its seed's generator
        return vmap(one_seed, randomness="same")(self.params, self.buffers, seeds, batch)

    def clip_grad_norm_(self, max_norm: float) -> torch.Tensor:
        """``torch.nn.utils.clip_grad_norm_`` of every seed over its own parameters; (S,) the norms."""
        grads = [p.grad for p in self.params.values() if p.grad is not None]
        norms = torch.stack([g.flatten(1).norm(dim=1) for g in grads]).norm(dim=0)  # (S,)
        scale = (max_norm / (norms + 1e-6)).clamp(max=1.0)
        for g in grads:
            g.mul_(scale.view(-1, *[1] * (g.dim() - 1)))
        return norms

    def seed_model(self, s: int) -> nn.Module:
        """Seed ``s``'s lone model holding its current weights."""
        model = self.models[s]
        with torch.no_grad():
            for name, p in model.named_parameters():
                p.copy_(self.params[f"model.{name}"][s])
            for name, b in model.named_buffers():
                b.copy_(self.buffers[f"model.{name}"][s])
        return model

    def seed_optimizer_state(self, optim: torch.optim.Optimizer, s: int) -> dict:
        """Seed ``s``'s slice of the stacked optimiser's ``state_dict``: the lone run's own."""
        full = optim.state_dict()
        stacked = list(self.params.values())
        state = {i: {k: v[s].clone() if torch.is_tensor(v) and v.dim() == stacked[i].dim() else copy.deepcopy(v)
                     for k, v in entry.items()} for i, entry in full["state"].items()}
        return {"state": state, "param_groups": copy.deepcopy(full["param_groups"])}


def _check_outs(seeds: list[int], outs: list[str]) -> None:
    if len(seeds) != len(outs) or not seeds:
        raise ValueError(f"one output folder per seed: {len(seeds)} seeds, {len(outs)} folders")
    if len(set(seeds)) != len(seeds) or len(set(map(os.path.abspath, outs))) != len(outs):
        raise ValueError("seeds and output folders must be distinct")
    for out in outs:
        if os.path.exists(os.path.join(out, "ckpt.pt")):
            raise ValueError(f"{os.path.join(out, 'ckpt.pt')} exists; choose another folder (resume a seed alone)")


def _seed_models(build: Callable[[], nn.Module], seeds: list[int], device: torch.device):
    """Each seed's lone model (built under ``torch.manual_seed(seed)``), numpy generator and
    dropout generator (torch's global state right after the build, as the lone run trains from)."""
    models, rngs, generators = [], [], []
    for seed in seeds:
        torch.manual_seed(seed)
        rngs.append(np.random.default_rng(seed))
        models.append(build().to(device))
        generator = torch.Generator()
        generator.set_state(torch.get_rng_state())
        generators.append(generator)
    return models, rngs, generators


def train_seeds(method_kind: str, cfg, seeds: list[int], outs: list[str], dataset: Optional[str], progress: bool = True,
                evaluate_fn=None) -> list[dict]:
    """Train ``seeds`` of the configuration ``cfg`` (its own ``seed`` is ignored) together; seed
    ``seeds[i]`` writes to folder ``outs[i]`` what its lone run would write there and gets its
    summary, in order. ``method_kind``: "mtgc_dt" (``TrainConfig``) or "bc" (``BCConfig``)."""
    if method_kind not in METHOD_KINDS:
        raise ValueError(f"train_seeds trains {' and '.join(METHOD_KINDS)}, not {method_kind!r}")
    if evaluate_fn is not None or getattr(cfg, "eval_every", 0):
        raise ValueError("seeds trained together take no learning curve (eval_every / evaluate_fn): train them alone")
    if dataset is None:
        raise ValueError("offline training needs a dataset: pass --dataset")
    seeds = [int(s) for s in seeds]
    _check_outs(seeds, outs)
    for out in outs:
        os.makedirs(out, exist_ok=True)
    if method_kind == "bc":
        return _train_bc_seeds(cfg, seeds, outs, dataset, progress)
    return _train_mtgc_dt_seeds(cfg, seeds, outs, dataset, progress)


def _stack_batches(batches: list[dict[str, torch.Tensor]]) -> tuple[dict[str, torch.Tensor], list[int]]:
    """S per-seed batches (leaves (R_s, ...)) as one (leaves (S, R, ...), R = max R_s) and the R_s."""
    from policies.methods.mtgc_dt import padded

    rows = [int(b["mask"].shape[0]) for b in batches]
    most = max(rows)
    return {k: torch.stack([padded(b[k], 0, most) for b in batches]) for k in batches[0]}, rows


def _train_mtgc_dt_seeds(cfg, seeds: list[int], outs: list[str], dataset: str, progress: bool) -> list[dict]:
    from tqdm import tqdm

    from policies.data.batching import MAX_STEPS
    from policies.methods.checkpoint import file_sha256, save_checkpoint
    from policies.methods.mtgc_dt import (
        build_model,
        loss_terms,
        make_optimizer,
        make_schedule,
        pick_device,
        training_batch,
        training_checkpoint,
        training_sequences,
        training_set_tokens,
    )

    if cfg.attention_dropout > 0:
        raise ValueError("seeds trained together need attention_dropout 0 (SDPA draws it from the global generator)")
    cfgs = [replace(cfg, seed=seed) for seed in seeds]
    dataset_hash = file_sha256(dataset)
    cfg.model_config(MAX_STEPS)  # an impossible combination fails before the data are read
    seq = training_sequences(cfg, dataset)
    device = pick_device(cfg.device)
    models, rngs, generators = _seed_models(lambda: build_model(cfg), seeds, device)
    set_tokens = training_set_tokens(cfg, seq)
    stack = SeedStack(models, generators, lambda model, batch: loss_terms(model, batch, cfg, set_tokens))
    optim = make_optimizer(list(stack.params.values()), cfg)
    schedule = make_schedule(optim, cfg)
    tokens_per_step = models[0].cfg.tokens_per_step
    tokens = np.zeros(len(seeds), np.int64)
    losses = np.full(len(seeds), np.nan)

    def save(step: int) -> None:
        for s, out in enumerate(outs):
            ckpt = training_checkpoint(cfgs[s], stack.seed_model(s), dataset_hash, step, [],
                                       stack.seed_optimizer_state(optim, s), schedule.state_dict(),
                                       rngs[s].bit_generator.state, generators[s].get_state())
            save_checkpoint(os.path.join(out, "ckpt.pt"), ckpt)
            if step % cfg.checkpoint_every == 0:
                save_checkpoint(os.path.join(out, f"ckpt_{step}.pt"), ckpt)

    bar = tqdm(total=cfg.steps, desc=f"train {cfg.variant} x{len(seeds)} seeds", unit="step", disable=not progress)
    start = time.perf_counter()
    for step in range(1, cfg.steps + 1):
        batch, rows = _stack_batches([training_batch(seq, rng.integers(len(seq), size=cfg.batch_size), device)
                                      for rng in rngs])
        terms = stack.losses(batch, rows)
        optim.zero_grad(set_to_none=True)
        terms["loss"].sum().backward()
        stack.clip_grad_norm_(cfg.grad_clip)
        optim.step()
        schedule.step()
        tokens += batch["mask"].flatten(1).sum(1).cpu().numpy() * tokens_per_step
        losses = terms["loss"].detach().cpu().numpy()
        rate = tokens.sum() / max(time.perf_counter() - start, 1e-9)
        bar.set_postfix(loss=f"{losses.mean():.3f}", tok_s=f"{rate:,.0f}", refresh=False)
        bar.update()
        if step % cfg.checkpoint_every == 0 or step == cfg.steps:
            save(step)
    bar.close()
    seconds = time.perf_counter() - start
    # seconds: the wall time of the whole batched run, which every seed shares
    return [{"out": out, "steps": cfg.steps, "final_loss": float(losses[s]), "seconds": seconds, "history": [],
             "tokens_per_second": float(tokens[s]) / max(seconds, 1e-9)} for s, out in enumerate(outs)]


def _train_bc_seeds(cfg, seeds: list[int], outs: list[str], dataset: str, progress: bool) -> list[dict]:
    from tqdm import tqdm

    from policies.methods.bc import KIND, BCNet, bc_loss, make_bc_optimizer, training_pairs
    from policies.methods.checkpoint import file_sha256, make_checkpoint, save_checkpoint

    pairs, used = training_pairs(cfg, dataset)
    models, rngs, generators = _seed_models(lambda: BCNet(cfg), seeds, torch.device("cpu"))
    stack = SeedStack(models, generators, lambda model, batch: bc_loss(model, batch, cfg))
    optim = make_bc_optimizer(list(stack.params.values()), cfg)
    losses = np.full(len(seeds), np.nan)
    start = time.perf_counter()
    for _ in tqdm(range(cfg.steps), desc=f"train bc x{len(seeds)} seeds", unit="step", disable=not progress):
        draws = [torch.as_tensor(rng.integers(used["pairs"], size=cfg.batch_size)) for rng in rngs]
        batch = {k: torch.stack([v[idx] for idx in draws]) for k, v in pairs.items()}
        loss = stack.losses(batch, [cfg.batch_size] * len(seeds))
        optim.zero_grad(set_to_none=True)
        loss.sum().backward()
        optim.step()
        losses = loss.detach().numpy()
    seconds = time.perf_counter() - start
    sha = file_sha256(dataset)
    for s, out in enumerate(outs):
        save_checkpoint(os.path.join(out, "ckpt.pt"), make_checkpoint(
            KIND, asdict(replace(cfg, seed=seeds[s])), stack.seed_model(s).state_dict(), sha,
            meta={"step": cfg.steps, **used}))
    return [{"out": out, "steps": cfg.steps, "final_loss": float(losses[s]), "seconds": seconds, "history": [],
             "curve_seconds": 0.0, **used} for s, out in enumerate(outs)]
