"""The MLP shared by the memoryless baselines (BC logits, HAC's critic)."""

from __future__ import annotations

import torch
from torch import nn

from policies.core import geometry as g
from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.state import STATE_DIM, length_scales

LENGTH_UNIT = 2 * g.CUBE_HALF_SIZE
"""m: the unit a normalized MLP reads lengths in (one cube edge, so resting on a cube is +1 in z)."""


class LengthScale(nn.Module):
    """(..., STATE_DIM) -> the same state with lengths in ``LENGTH_UNIT``s (a fixed scale, no weights)."""

    def __init__(self):
        super().__init__()
        self.register_buffer("scale", torch.as_tensor(length_scales(LENGTH_UNIT)), persistent=False)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        return states * self.scale


def state_mlp(hidden: int, layers: int, dropout: float = 0.0, normalized: bool = False) -> nn.Sequential:
    """(B, STATE_DIM) -> (B, NUM_MACRO_ACTIONS): ``layers`` ReLU layers of width ``hidden``
    (each followed by dropout when ``dropout`` > 0), then a linear head. ``normalized`` reads
    lengths in cube edges and puts a LayerNorm before every ReLU: on the raw state (centimetre
    differences decide which cube rests on which) the plain MLP fits even an exact Q-function
    poorly (greedy success 20 % vs 97 % with both, stacking, symbolic backend; docs/baselines.md)."""
    modules: list[nn.Module] = [LengthScale()] if normalized else []
    width = STATE_DIM
    for _ in range(layers):
        modules += [nn.Linear(width, hidden)] + ([nn.LayerNorm(hidden)] if normalized else []) + [nn.ReLU()]
        modules += [nn.Dropout(dropout)] if dropout > 0 else []
        width = hidden
    modules.append(nn.Linear(width, NUM_MACRO_ACTIONS))
    return nn.Sequential(*modules)
