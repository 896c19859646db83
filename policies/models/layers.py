"""Layers the models share that also run fast, and reproduce a lone run, with several training
seeds stacked under ``torch.func.vmap`` (``policies.methods.batched``). Alone they compute what
``nn.Linear``, ``nn.Dropout`` and ``F.scaled_dot_product_attention`` compute (same state dicts).

- Dropout (:class:`SeedDropout`): outside a :func:`seed_context` block it is ``nn.Dropout``
  (torch's global generator, e.g. HAC's critic, a benchmark). Inside one, the masks come from a
  :class:`DropoutMasks`: a seed's mask for a tensor of shape (n, *rest) is ``uniform >= p`` of
  exactly that shape from that seed's generator, whether the seed trains alone (one generator,
  no ``vmap``) or with others (under ``vmap``: every seed's mask drawn from its own generator in
  the shape its lone batch has, outside ``vmap``'s randomness, then handed to the seed by
  indexing with its seed index). So a seed trained with others draws the masks it draws alone.
  Batches of several seeds are padded to the same rows; every dropout's input then has a leading
  size proportional to the rows (rows, rows x steps or batch), and a seed's real rows are its
  leading part (padding goes at the end), which is what lets its lone-shaped mask fit.
- :class:`Linear` flattens its input to 2-D first: under ``vmap`` a non-contiguous N-D input
  with per-seed weights would otherwise become a batched matmul over every leading index, with
  the weight copied for each (the object model's slices: 3 x slower steps); and under the seeds'
  ``vmap`` it goes through an op whose batching rule is one ``baddbmm`` (``vmap``'s own rule
  adds the bias in a second pass).
- :func:`attention`: under the seeds' ``vmap``, SDPA through an op whose batching rule folds the
  seeds into SDPA's batch (``vmap`` has no rule for the CPU flash kernel and would loop over the
  seeds, copying every one's queries, keys and values).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator, Optional, Sequence

import torch
import torch.nn.functional as F
from torch import nn

_SOURCE: Optional["DropoutMasks"] = None


class DropoutMasks:
    """Masks of S seeds.

    Args:
        generators: one torch.Generator (CPU) per seed.
        rows: (S,) each seed's real rows in the batch (None: one seed, its batch as it is).
        padded_rows: rows of the padded batch every seed computes on (under ``vmap``).
        seed_index: under ``vmap``, the seed's own index, a (1,) int64 tensor batched over seeds.
    """

    def __init__(self, generators: Sequence[torch.Generator], rows: Optional[Sequence[int]] = None,
                 padded_rows: Optional[int] = None, seed_index: Optional[torch.Tensor] = None):
        self.generators, self.rows, self.padded_rows, self.seed_index = list(generators), rows, padded_rows, seed_index

    @property
    def under_vmap(self) -> bool:
        return self.seed_index is not None

    @staticmethod
    def _kept(shape: tuple, p: float, generator: torch.Generator) -> torch.Tensor:
        """One seed's kept elements, bool: ``uniform >= p`` (``torch.rand`` is about 1.8 x faster
        than ``bernoulli_`` on the CPU)."""
        return torch.rand(shape, generator=generator) >= p

    @staticmethod
    def _scaled(x: torch.Tensor, kept: torch.Tensor, p: float) -> torch.Tensor:
        """What ``F.dropout`` computes from its mask: ``x`` times 1 / (1 - p) where kept, else 0."""
        return x * kept.to(device=x.device, dtype=x.dtype).mul_(1.0 / (1.0 - p))

    def apply(self, x: torch.Tensor, p: float) -> torch.Tensor:
        if not self.under_vmap:  # one seed on its own batch
            (generator,) = self.generators
            return self._scaled(x, self._kept(tuple(x.shape), p, generator), p)
        n, rest = x.shape[0], tuple(x.shape[1:])
        if n % self.padded_rows:
            raise ValueError(f"dropout input of leading size {n} is not a multiple of the {self.padded_rows} rows")
        per_row = n // self.padded_rows
        kept = torch.zeros((len(self.generators), n, *rest), dtype=torch.bool)  # plain, outside vmap
        for s, (generator, rows) in enumerate(zip(self.generators, self.rows)):
            kept[s, : rows * per_row] = self._kept((rows * per_row, *rest), p, generator)
        # (S, n, *rest) plain -> this seed's (n, *rest) under vmap
        return self._scaled(x, kept.index_select(0, self.seed_index)[0], p)


@contextmanager
def seed_context(source: DropoutMasks) -> Iterator[None]:
    """Inside the block every :class:`SeedDropout` in training mode draws from ``source``, and
    :func:`attention` knows whether it runs under the seeds' ``vmap``."""
    global _SOURCE
    previous, _SOURCE = _SOURCE, source
    try:
        yield
    finally:
        _SOURCE = previous


class SeedDropout(nn.Dropout):
    """``nn.Dropout`` that takes its masks from the active :func:`seed_context`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if _SOURCE is None or not self.training or self.p == 0.0:
            return super().forward(x)
        return _SOURCE.apply(x, self.p)


@torch.library.custom_op("dthrl::seed_linear", mutates_args=())
def _seed_linear(x: torch.Tensor, weight: torch.Tensor, bias: Optional[torch.Tensor]) -> torch.Tensor:
    return F.linear(x, weight, bias)


@_seed_linear.register_fake
def _(x, weight, bias):
    return x.new_empty(x.shape[0], weight.shape[0])


@_seed_linear.register_vmap
def _(info, in_dims, x, weight, bias):
    """(S, N, in) inputs, (S, out, in) weights -> one ``baddbmm`` (the bias added in it)."""
    seeds = info.batch_size

    def batched(t: torch.Tensor, dim: Optional[int]) -> torch.Tensor:
        return t.movedim(dim, 0) if dim is not None else t.expand(seeds, *t.shape)

    x = batched(x, in_dims[0])
    if in_dims[1] is None and (bias is None or in_dims[2] is None):  # shared weights
        return F.linear(x, weight, bias), 0
    weight = batched(weight, in_dims[1]).transpose(1, 2)
    if bias is None:
        return torch.bmm(x, weight), 0
    return torch.baddbmm(batched(bias, in_dims[2]).unsqueeze(1), x, weight), 0


def linear(x: torch.Tensor, weight: torch.Tensor, bias: Optional[torch.Tensor] = None) -> torch.Tensor:
    """``F.linear`` of (..., in) -> (..., out), computed on the input flattened to (N, in) (under
    the seeds' ``vmap``: through the op with a batching rule)."""
    flat = x.reshape(-1, x.shape[-1])
    if _SOURCE is not None and _SOURCE.under_vmap:
        y = _seed_linear(flat, weight, bias)
    else:
        y = F.linear(flat, weight, bias)
    return y.view(*x.shape[:-1], weight.shape[0])


class Linear(nn.Linear):
    """``nn.Linear`` through :func:`linear`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return linear(x, self.weight, self.bias)


@torch.library.custom_op("dthrl::seed_attention", mutates_args=())
def _seed_attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: Optional[torch.Tensor],
                    is_causal: bool) -> torch.Tensor:
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=is_causal)


@_seed_attention.register_fake
def _(q, k, v, mask, is_causal):
    return torch.empty_like(q)


@_seed_attention.register_vmap
def _(info, in_dims, q, k, v, mask, is_causal):
    """(S, B, ...) seeds of (B, H, L, d / H) -> one SDPA over S B rows (a view, no copy, for
    ``CausalSelfAttention``'s layout); autograd records the plain SDPA it calls."""
    seeds = info.batch_size

    def fold(t: torch.Tensor, dim: Optional[int]) -> torch.Tensor:
        t = t.movedim(dim, 0) if dim is not None else t.expand(seeds, *t.shape)
        return t.reshape(seeds * t.shape[1], *t.shape[2:])

    if mask is not None and (in_dims[3] is not None or mask.shape[0] != 1):
        mask = fold(mask, in_dims[3])  # a shared (1, ...) mask broadcasts as it is
    y = F.scaled_dot_product_attention(fold(q, in_dims[0]), fold(k, in_dims[1]), fold(v, in_dims[2]),
                                       attn_mask=mask, is_causal=is_causal)
    return y.view(seeds, -1, *y.shape[1:]), 0


def attention(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: Optional[torch.Tensor], is_causal: bool,
              dropout_p: float = 0.0) -> torch.Tensor:
    """``F.scaled_dot_product_attention``; under the seeds' ``vmap`` (no attention dropout there:
    it would draw from the global generator) through the op with a batching rule."""
    if _SOURCE is not None and _SOURCE.under_vmap and dropout_p == 0.0:
        return _seed_attention(q, k, v, mask, is_causal)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=mask, is_causal=is_causal, dropout_p=dropout_p)
