"""The macro-action vocabulary: discrete (primitive, target) pairs shared by both tasks.

Index  Macro-action
0-2    pick(red|green|blue)          grasp a cube and lift it
3-5    place_on(red|green|blue)      put the held cube on top of another cube
6-8    place_in(slot0|slot1|slot2)   put the held cube into the container standing in a slot
9      put_down(table)               put the held cube on a free spot of the table

The high level only chooses an index; where exactly to go is computed by the primitive from the
live simulator state.
"""

from __future__ import annotations

from dataclasses import dataclass

from policies.core.geometry import CUBE_NAMES, NUM_CUBES, NUM_SLOTS

PICK, PLACE_ON, PLACE_IN, PUT_DOWN = "pick", "place_on", "place_in", "put_down"
PRIMITIVES = (PICK, PLACE_ON, PLACE_IN, PUT_DOWN)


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
            return f"{self.primitive}({CUBE_NAMES[self.target]})"
        if self.primitive == PLACE_IN:
            return f"{self.primitive}(slot{self.target})"
        return f"{self.primitive}(table)"


def _build_vocabulary() -> tuple[MacroAction, ...]:
    pairs = (
        [(PICK, c) for c in range(NUM_CUBES)]
        + [(PLACE_ON, c) for c in range(NUM_CUBES)]
        + [(PLACE_IN, s) for s in range(NUM_SLOTS)]
        + [(PUT_DOWN, 0)]
    )
    return tuple(MacroAction(i, p, t) for i, (p, t) in enumerate(pairs))


VOCABULARY: tuple[MacroAction, ...] = _build_vocabulary()
NUM_MACRO_ACTIONS = len(VOCABULARY)
_BY_NAME = {a.name: a for a in VOCABULARY}


def decode(action) -> MacroAction:
    """Turn an index (int or 0-d array) or a name like ``"pick(red)"`` into a :class:`MacroAction`.

    Raises:
        ValueError: for an index outside ``[0, NUM_MACRO_ACTIONS)`` or an unknown name.
    """
    if isinstance(action, MacroAction):
        return action
    if isinstance(action, str):
        if action not in _BY_NAME:
            raise ValueError(f"unknown macro-action {action!r}; known: {', '.join(_BY_NAME)}")
        return _BY_NAME[action]
    try:
        index = int(action)
    except (TypeError, ValueError):
        raise ValueError(f"a macro-action is an index or a name, got {action!r}") from None
    if index != action or not 0 <= index < NUM_MACRO_ACTIONS:
        raise ValueError(f"macro-action index must be an integer in [0, {NUM_MACRO_ACTIONS}), got {action!r}")
    return VOCABULARY[index]
