"""The MLP head shared by the memoryless baselines (BC logits, HAC's critic)."""

from __future__ import annotations

from torch import nn

from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.state import STATE_DIM


def state_mlp(hidden: int, layers: int, dropout: float = 0.0) -> nn.Sequential:
    """(B, STATE_DIM) -> (B, NUM_MACRO_ACTIONS): ``layers`` ReLU layers of width ``hidden``
    (each followed by dropout when ``dropout`` > 0), then a linear head."""
    modules: list[nn.Module] = []
    width = STATE_DIM
    for _ in range(layers):
        modules += [nn.Linear(width, hidden), nn.ReLU()] + ([nn.Dropout(dropout)] if dropout > 0 else [])
        width = hidden
    modules.append(nn.Linear(width, NUM_MACRO_ACTIONS))
    return nn.Sequential(*modules)
