"""The macro-action vocabulary: discrete (primitive, target) pairs shared by both tasks.

For the 3-cube scene (``VOCABULARY``, 10 macro-actions):

Index  Macro-action
0-2    pick(red|green|blue)          grasp a cube and lift it
3-5    place_on(red|green|blue)      put the held cube on top of another cube
6-8    place_in(slot0|slot1|slot2)   put the held cube into the container standing in a slot
9      put_down(table)               put the held cube on a free spot of the table

A scene of N cubes and N slots (``policies.core.scene``) has ``vocabulary(N)``, 3N + 1 actions in
the same order: pick 0..N-1, place_on 0..N-1, place_in 0..N-1, put_down; ``vocabulary(3)`` is
``VOCABULARY``. The high level only chooses an index; where exactly to go is computed by the
primitive from the live simulator state.

The rearrangement family (``policies.core.rearrange``) has table *places* instead of slots:
``vocabulary(N, num_places=P)`` is pick 0..N-1, place_on 0..N-1, place_at 0..P-1 (put the held cube
on the free marked place k), put_down (a free spot of the table outside the places), 2N + P + 1
actions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np

from policies.core.geometry import NUM_CUBES
from policies.core.scene import ALL_CUBE_COLOURS, SCENE_SIZES

PICK, PLACE_ON, PLACE_IN, PUT_DOWN = "pick", "place_on", "place_in", "put_down"
PLACE_AT = "place_at"
PRIMITIVES = (PICK, PLACE_ON, PLACE_IN, PUT_DOWN)
REARRANGE_PRIMITIVES = (PICK, PLACE_ON, PLACE_AT, PUT_DOWN)
"""The primitives of the rearrangement family (``place_at`` instead of ``place_in``)."""


@dataclass(frozen=True)
class MacroAction:
    """One option of the high-level SMDP."""

    index: int
    primitive: str
    target: int
    """Cube index for pick/place_on, slot index for place_in, 0 for put_down."""

    @property
    def name(self) -> str:
        if self.primitive in (PICK, PLACE_ON):
            return f"{self.primitive}({ALL_CUBE_COLOURS[self.target]})"
        if self.primitive == PLACE_IN:
            return f"{self.primitive}(slot{self.target})"
        if self.primitive == PLACE_AT:
            return f"{self.primitive}(place{self.target})"
        return f"{self.primitive}(table)"


@lru_cache(maxsize=None)
def vocabulary(num_cubes: int = NUM_CUBES, num_places: Optional[int] = None) -> tuple[MacroAction, ...]:
    """The macro-actions of a scene of ``num_cubes`` cubes and as many slots, by index; with
    ``num_places``, of a rearrangement scene with that many table places (``place_at``)."""
    third = [(PLACE_IN, s) for s in range(num_cubes)] if num_places is None else [(PLACE_AT, k) for k in range(num_places)]
    pairs = (
        [(PICK, c) for c in range(num_cubes)]
        + [(PLACE_ON, c) for c in range(num_cubes)]
        + third
        + [(PUT_DOWN, 0)]
    )
    return tuple(MacroAction(i, p, t) for i, (p, t) in enumerate(pairs))


VOCABULARY: tuple[MacroAction, ...] = vocabulary()
NUM_MACRO_ACTIONS = len(VOCABULARY)


@lru_cache(maxsize=None)
def _by_name(num_cubes: int, num_places: Optional[int] = None) -> dict[str, MacroAction]:
    return {a.name: a for a in vocabulary(num_cubes, num_places)}


def decode(action, num_cubes: int = NUM_CUBES, num_places: Optional[int] = None) -> MacroAction:
    """Turn an index (int or 0-d array) or a name like ``"pick(red)"`` into a :class:`MacroAction`
    of the scene of ``num_cubes`` cubes (``num_places``: of a rearrangement scene).

    Raises:
        ValueError: for an index outside ``[0, len(vocabulary(num_cubes)))`` or an unknown name.
    """
    if isinstance(action, MacroAction):
        return action
    by_name = _by_name(num_cubes, num_places)
    if isinstance(action, str):
        if action not in by_name:
            raise ValueError(f"unknown macro-action {action!r}; known: {', '.join(by_name)}")
        return by_name[action]
    try:
        index = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"a macro-action is an index or a name, got {action!r}") from None
    size = len(by_name)
    if index != action or not 0 <= index < size:
        raise ValueError(f"macro-action index must be an integer in [0, {size}), got {action!r}")
    return vocabulary(num_cubes, num_places)[index]


# ---- the padded layout: one action space for scenes of every size --------------------------------

MAX_SCENE_CUBES = max(n for sizes in SCENE_SIZES.values() for n in sizes)
"""The largest scene's cubes (and slots): the padded layout's block size, the object state's token count."""
POINTER_ACTIONS = 3 * MAX_SCENE_CUBES + 1
"""Actions in the padded layout: pick 0..5, place_on 0..5, place_in 0..5, put_down (what the
object-centric model scores; a scene of N cubes uses 3N + 1 of them)."""
PUT_DOWN_INDEX = 3 * MAX_SCENE_CUBES
_BLOCK_OF = {PICK: 0, PLACE_ON: 1, PLACE_IN: 2}


def to_padded(action: int, num_cubes: int) -> int:
    """The padded index of macro-action ``action`` of a scene of ``num_cubes`` cubes."""
    a = vocabulary(num_cubes)[action]
    return PUT_DOWN_INDEX if a.primitive == PUT_DOWN else _BLOCK_OF[a.primitive] * MAX_SCENE_CUBES + a.target


def from_padded(index: int, num_cubes: int) -> int:
    """The scene's own macro-action index of padded index ``index`` (ValueError for an object the
    scene does not have)."""
    if index == PUT_DOWN_INDEX:
        return 3 * num_cubes
    block, target = divmod(int(index), MAX_SCENE_CUBES)
    if not 0 <= index < PUT_DOWN_INDEX or target >= num_cubes:
        raise ValueError(f"padded action {index} names no object of a scene of {num_cubes} cubes")
    return block * num_cubes + target


@lru_cache(maxsize=None)
def _padded_table(num_cubes: int) -> tuple[int, ...]:
    return tuple(to_padded(a, num_cubes) for a in range(len(vocabulary(num_cubes))))


def padded_table(num_cubes: int) -> np.ndarray:
    """(3N + 1,) int64: the padded index of each of the scene's macro-actions."""
    return np.array(_padded_table(num_cubes), np.int64)
