"""The registry of token layouts a set model reads, by name: ``objects`` (``policies.core.objects``,
stacking and sorting up to 6 cubes) and ``rearrange`` (``policies.core.rearrange_observation``, the
rearrangement family up to 10 cubes). Above both modules, so that neither imports the other's."""

from __future__ import annotations

from policies.core.objects import OBJECT_LAYOUT, TokenLayout
from policies.core.rearrange_observation import REARRANGE_LAYOUT

LAYOUTS: dict[str, TokenLayout] = {layout.name: layout for layout in (OBJECT_LAYOUT, REARRANGE_LAYOUT)}
LAYOUT_NAMES = tuple(LAYOUTS)


def token_layout(name: str) -> TokenLayout:
    """The :class:`~policies.core.objects.TokenLayout` called ``name`` (one of ``LAYOUT_NAMES``)."""
    if name not in LAYOUTS:
        raise ValueError(f"unknown token layout {name!r}; one of {', '.join(LAYOUT_NAMES)}")
    return LAYOUTS[name]


def layout_of_width(width: int) -> "TokenLayout | None":
    """The token layout whose states have ``width`` floats (None: another width, e.g. the
    66-float vector)."""
    return next((layout for layout in LAYOUTS.values() if layout.state_dim == width), None)
