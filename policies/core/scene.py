"""Scene sizes: how many cubes and slots a scene has, and every code that depends on it.

A scene of size N has N cubes (colours ``CUBE_COLOURS[:N]``) and N slots: sorting stands a
container in each slot, stacking leaves them empty. Keeping the slot count equal to the cube
count gives both tasks of one size the same macro-action vocabulary, so one model can act in both.

Support codes (what a cube rests on, and what a goal asks for) for a scene of size N:

    0              the table
    1 + j          on cube j                (j < N)
    1 + N + k      in the container of slot k  (k < N)
    1 + 2N         any (a goal only: no requirement)
    2 + 2N, 3 + 2N held, off (the symbolic state only: fallen, tilted or off the table)

For N = 3 these are today's codes (``policies.core.geometry.SUPPORT_*``), and the vocabulary is
today's 10 macro-actions in today's order (``policies.core.macro_actions``): data and checkpoints
made before sizes existed mean what they meant.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

CUBE_COLOURS = ("red", "green", "blue", "yellow", "purple", "orange")
"""Cube colours by index; a scene of size N uses the first N (the first three: today's cubes)."""
MORE_CUBE_COLOURS = ("cyan", "magenta", "white", "grey")
"""The colours of cubes 6-9, which only the rearrangement family (``policies.core.rearrange``, up to
10 cubes) has. Kept out of ``CUBE_COLOURS``: its length sizes the object-centric state's colour
one-hot (``policies.core.objects``), which existing checkpoints read."""
ALL_CUBE_COLOURS = CUBE_COLOURS + MORE_CUBE_COLOURS
CUBE_COLOUR_RGBA = {
    "red": (0.85, 0.10, 0.10, 1.0),
    "green": (0.10, 0.70, 0.15, 1.0),
    "blue": (0.10, 0.25, 0.85, 1.0),
    "yellow": (0.90, 0.80, 0.10, 1.0),
    "purple": (0.55, 0.20, 0.70, 1.0),
    "orange": (0.95, 0.50, 0.10, 1.0),
    "cyan": (0.10, 0.80, 0.85, 1.0),
    "magenta": (0.85, 0.10, 0.60, 1.0),
    "white": (0.92, 0.92, 0.92, 1.0),
    "grey": (0.45, 0.45, 0.45, 1.0),
}
CONTAINER_KINDS = ("none", "red", "green", "blue", "brown", "black", "yellow", "purple", "orange")
"""Container type codes by index. 0: no container (stacking). The first six are the 3-cube
scene's codes (``geometry.CONTAINER_TYPES``); a cube colour beyond the third comes after them."""
CONTAINER_KIND_RGBA = {
    "red": (0.80, 0.20, 0.20, 1.0),
    "green": (0.20, 0.65, 0.25, 1.0),
    "blue": (0.20, 0.35, 0.80, 1.0),
    "brown": (0.45, 0.30, 0.15, 1.0),
    "black": (0.08, 0.08, 0.08, 1.0),
    "yellow": (0.85, 0.75, 0.20, 1.0),
    "purple": (0.50, 0.25, 0.65, 1.0),
    "orange": (0.90, 0.55, 0.20, 1.0),
}
"""Bin colours (a little duller than the cubes')."""
DISTRACTOR_KINDS = ("brown", "black")
"""Containers that match no cube: the sorting pool holds each cube colour plus these."""
SCENE_SIZES = {"stack": (3, 4, 5, 6), "sort": (3, 4, 5)}
"""The sizes each task is defined for."""
DEFAULT_SIZE = 3


@dataclass(frozen=True)
class Scene:
    """The codes of a scene of ``num_cubes`` cubes and as many slots (see the module docstring)."""

    num_cubes: int

    @property
    def num_slots(self) -> int:
        return self.num_cubes

    @property
    def cube_names(self) -> tuple[str, ...]:
        return CUBE_COLOURS[: self.num_cubes]

    # -- support codes --
    @property
    def table(self) -> int:
        return 0

    def on_cube(self, cube: int) -> int:
        return 1 + cube

    def in_slot(self, slot: int) -> int:
        return 1 + self.num_cubes + slot

    @property
    def any(self) -> int:
        return 1 + 2 * self.num_cubes

    @property
    def num_support_codes(self) -> int:
        """The size of a goal one-hot (table, on each cube, in each slot, any)."""
        return self.any + 1

    @property
    def held(self) -> int:
        return self.num_support_codes

    @property
    def off(self) -> int:
        return self.num_support_codes + 1

    def supporting_cube(self, code: int) -> int:
        """The cube a support code rests on, or -1 if it is not a cube."""
        return code - 1 if 1 <= code <= self.num_cubes else -1

    def supporting_slot(self, code: int) -> int:
        """The slot a support code is in, or -1 if it is not a slot."""
        return code - 1 - self.num_cubes if self.num_cubes < code <= 2 * self.num_cubes else -1

    def support_name(self, code: int) -> str:
        """Readable name of a support code, e.g. ``on(green)`` or ``in(slot2)``."""
        if code == self.table:
            return "table"
        if (cube := self.supporting_cube(code)) >= 0:
            return f"on({self.cube_names[cube]})"
        if (slot := self.supporting_slot(code)) >= 0:
            return f"in(slot{slot})"
        names = {self.any: "any", self.held: "held", self.off: "off"}
        if code not in names:
            raise ValueError(f"no support code {code} in a scene of {self.num_cubes} cubes")
        return names[code]

    def container_for_cube(self, cube: int) -> int:
        """The container type code that matches cube ``cube``."""
        return CONTAINER_KINDS.index(CUBE_COLOURS[cube])

    @property
    def num_container_codes(self) -> int:
        """The size of a slot's container one-hot in this scene: the codes up to the largest in
        its pool (6 for 3 cubes: none, red, green, blue, brown, black)."""
        return max(self.container_pool()) + 1

    def container_pool(self) -> tuple[int, ...]:
        """The container type codes sorting draws its N containers from: each cube's colour and
        the distractors, in code order."""
        kinds = set(self.cube_names) | set(DISTRACTOR_KINDS)
        return tuple(code for code, kind in enumerate(CONTAINER_KINDS) if kind in kinds)


@lru_cache(maxsize=None)
def scene_of(num_cubes: int) -> Scene:
    """The :class:`Scene` of size ``num_cubes`` (any size a task allows; not checked here)."""
    return Scene(num_cubes)


def checked_size(task: str, num_cubes) -> int:
    """``num_cubes`` if ``task`` is defined for it, else ``ValueError`` naming the allowed sizes
    (for a value that is no integer too: a string, a float, a bool)."""
    sizes = SCENE_SIZES[task]
    allowed = ", ".join(map(str, sizes))
    if isinstance(num_cubes, bool) or not isinstance(num_cubes, int):
        try:
            is_int = not isinstance(num_cubes, (bool, float, str)) and int(num_cubes) == num_cubes
        except (TypeError, ValueError):
            is_int = False
        if not is_int:
            raise ValueError(f"num_cubes must be an integer, one of {allowed} for {task}; got {num_cubes!r}")
        num_cubes = int(num_cubes)
    if num_cubes not in sizes:
        raise ValueError(f"num_cubes must be one of {allowed} for {task}; got {num_cubes}")
    return num_cubes
