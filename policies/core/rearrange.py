"""The rearrangement family (``DTHRL-Rearrange-v0``), backend-agnostic: places, structures, goals,
the symbolic model, episode sampling and the structure-file format.

**Task card.**

- *Scene:* N = 3..10 cubes (``NUM_CUBES_RANGE``; colours ``scene.ALL_CUBE_COLOURS[:N]``) and P = 4..6
  marked table places (``PLACE_COUNTS``; centres ``PLACES_XY[:P]``, 16 cm apart), plus the free
  table: ``TABLE_SPOTS_XY``, the spots where ``put_down`` sets a cube, away from the places.
- *Structure:* towers, each a list of cubes bottom first, standing on a place or on the free table;
  no tower is taller than ``MAX_TOWER_HEIGHT`` (5) cubes.
- *Goal:* towers with a given order (bottom first) on given places (or on the free table: the
  stacking special case), and optionally cubes that may be anywhere (every cube no goal tower
  names).
- *Start:* a random structure (cubes already in towers, most of them wrong), or one given as a
  structure file (:func:`load_structure`).
- *Macro-actions* (``macro_actions.vocabulary(N, num_places=P)``, 2N + P + 1): pick(i), place_on(j),
  place_at(k), put_down. Preconditions: :func:`inapplicable_reason` (the one definition).
- *Success:* every goal tower stands complete on its base, each cube resting on the one below it
  (within ``geometry.STACK_XY_TOL`` = 3.3 cm in xy and ``geometry.REST_Z_TOL`` = 1 cm in height), the
  bottom cube at its place (centre within ``PLACE_XY_TOL`` = 3.3 cm of the place's centre, on the
  table within 1 cm), nothing held; in a simulator also every cube static (``geometry.STATIC_*``).
  From positions: ``rearrange_success.geometric_success`` (NumPy or batched torch), equal to the symbolic
  model's :func:`goal_reached` on the symbolic backend's scenes (``tests/test_rearrange.py``).
  Cubes the goal leaves free may lie anywhere, as long as they are not in a goal tower's way (the
  goal's relations then cannot all hold).
- *Fail:* a cube is lost for good (``geometry.cubes_lost``: off the table or beyond reach).
- *Episode limit:* ``6 N`` macro-steps (``macro_step_limit``); an optimal plan at N = 8-10 is
  about 15-30 macro-steps (``docs/rearrange.md``).

Special cases: Sequential Stacking (one tower on the free table, every cube on the table at the
start) and start-from-towers stacking (``--initial-towers``) are :func:`from_stacking_config`;
their optimal plan lengths agree with ``TaskSpec.optimal_plan_length`` (``tests/test_rearrange.py``).

**Why a height cap.** A tower of 6 cubes is 24 cm tall; carrying a cube over it at the primitives'
travel clearance puts the hand ~0.36 m above the table near the edge of the top-down reach, and
the arm's links brush 5-6-cube towers over (issue 49). ``MAX_TOWER_HEIGHT`` = 5 bounds every goal
and every start, and ``place_on`` a cube that is already the fifth of its tower is inapplicable.

Support codes follow the pattern of ``policies.core.scene`` with P places in place of the slots:
0 the free table, 1 + j on cube j, 1 + N + k at place k, 1 + N + P any (goals only), then held, off.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Optional, Sequence

import numpy as np

from policies.core import geometry as g
from policies.core.arguments import size_list
from policies.core.macro_actions import PICK, PLACE_AT, PLACE_ON, MacroAction, decode, vocabulary
from policies.core.scene import ALL_CUBE_COLOURS

# ---- the family's range and geometry ------------------------------------------------------------
NUM_CUBES_RANGE = tuple(range(3, 11))
"""The cube counts of the family."""
PLACE_COUNTS = (4, 5, 6)
"""The place counts of the family."""
MAX_TOWER_HEIGHT = 5
"""No tower (start, goal, or built on the way) is taller than this many cubes (module docstring)."""
PLACES_XY = ((-0.12, -0.16), (-0.12, 0.0), (-0.12, 0.16), (0.04, -0.16), (0.04, 0.0), (0.04, 0.16))
"""Centres (m, table frame) of the marked places, in index order; a scene of P places has the
first P. 16 cm apart: room for open fingers beside a tower on the next place."""
TABLE_SPOTS_XY = tuple([(-0.27, round(0.1 * i, 2)) for i in range(-3, 4)] + [(0.15, round(0.1 * i, 2)) for i in range(-2, 3)])
"""The free-table spots (m) where ``put_down`` sets a cube (the one nearest the hand that is
free) and where start towers off the places stand: two rows beside the places, 10 cm apart, 12 in
all (room for every cube of the largest scene), each within the top-down grasp's 0.80 m reach."""
PLACE_XY_TOL = g.STACK_XY_TOL
"""Max xy offset (m) of a cube's centre from a place's centre for it to stand at that place."""


def default_num_places(num_cubes: int) -> int:
    """The place count of a scene of ``num_cubes`` cubes when none is given: 4 up to 5 cubes,
    5 up to 7, 6 beyond."""
    return 4 if num_cubes <= 5 else 5 if num_cubes <= 7 else 6


def macro_step_limit(num_cubes: int) -> int:
    """The episode's macro-step limit: 6 per cube (60 at 10 cubes; the optimal plans are
    15-30 steps at 8-10 cubes, so the limit leaves room for replanning after failures)."""
    return 6 * num_cubes


def cube_name(cube: int) -> str:
    return ALL_CUBE_COLOURS[cube]


# ---- support codes ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Codes:
    """The support codes of a scene of ``n`` cubes and ``p`` places (module docstring)."""

    n: int
    p: int

    table = 0

    def on_cube(self, cube: int) -> int:
        return 1 + cube

    def at_place(self, place: int) -> int:
        return 1 + self.n + place

    @property
    def any(self) -> int:
        return 1 + self.n + self.p

    @property
    def held(self) -> int:
        return 2 + self.n + self.p

    @property
    def off(self) -> int:
        return 3 + self.n + self.p

    def cube_of(self, code: int) -> int:
        """The cube a code rests on, or -1."""
        return code - 1 if 1 <= code <= self.n else -1

    def place_of(self, code: int) -> int:
        """The place a code stands at, or -1."""
        return code - 1 - self.n if self.n < code <= self.n + self.p else -1

    def name(self, code: int) -> str:
        if code == self.table:
            return "table"
        if (c := self.cube_of(code)) >= 0:
            return f"on({cube_name(c)})"
        if (k := self.place_of(code)) >= 0:
            return f"at(place{k})"
        return {self.any: "any", self.held: "held", self.off: "off"}[code]


# ---- structures (what the start and the goal are) -------------------------------------------------
TABLE_BASE = -1
"""The ``base`` of a tower standing on the free table instead of a place."""


@dataclass(frozen=True)
class Tower:
    """Cubes bottom first, standing at place ``base`` (or on the free table: ``TABLE_BASE``)."""

    base: int
    cubes: tuple[int, ...]


@dataclass(frozen=True)
class Structure:
    """Towers of a scene of ``num_cubes`` cubes and ``num_places`` places. A start names every
    cube once; a goal names some (the others may be anywhere)."""

    num_cubes: int
    num_places: int
    towers: tuple[Tower, ...]

    def supports(self, free_code: Optional[int] = None) -> tuple[int, ...]:
        """(N,) each cube's support code; cubes in no tower get ``free_code`` (a goal's "any")."""
        codes = Codes(self.num_cubes, self.num_places)
        out = [codes.any if free_code is None else free_code] * self.num_cubes
        for t in self.towers:
            out[t.cubes[0]] = codes.table if t.base == TABLE_BASE else codes.at_place(t.base)
            for lower, upper in zip(t.cubes[:-1], t.cubes[1:]):
                out[upper] = codes.on_cube(lower)
        return tuple(out)

    def to_dict(self) -> dict:
        return {"towers": [{"place": None if t.base == TABLE_BASE else t.base, "cubes": list(t.cubes)} for t in self.towers]}


def towers_of(supports: Sequence[int], num_places: int) -> list[Tower]:
    """The towers of a complete support assignment (no cube held), in base order: places first,
    then the free-table towers by their bottom cube."""
    n = len(supports)
    codes = Codes(n, num_places)
    above = {codes.cube_of(s): c for c, s in enumerate(supports) if codes.cube_of(s) >= 0}
    towers = []
    for c, s in enumerate(supports):
        if s == codes.table or codes.place_of(s) >= 0:
            cubes = [c]
            while cubes[-1] in above:
                cubes.append(above[cubes[-1]])
            towers.append(Tower(TABLE_BASE if s == codes.table else codes.place_of(s), tuple(cubes)))
    return sorted(towers, key=lambda t: (t.base == TABLE_BASE, t.base, t.cubes[0]))


class StructureError(ValueError):
    """A structure (file, dict or arguments) that the family cannot hold; the message is one line."""


def checked_num_cubes(num_cubes) -> int:
    lo, hi = NUM_CUBES_RANGE[0], NUM_CUBES_RANGE[-1]
    if isinstance(num_cubes, bool) or not isinstance(num_cubes, (int, np.integer)) or not lo <= num_cubes <= hi:
        raise StructureError(f"num_cubes must be an integer from {lo} to {hi} for rearrange; got {num_cubes!r}")
    return int(num_cubes)


def checked_num_places(num_places) -> int:
    if isinstance(num_places, bool) or not isinstance(num_places, (int, np.integer)) or num_places not in PLACE_COUNTS:
        raise StructureError(f"num_places must be one of {', '.join(map(str, PLACE_COUNTS))} for rearrange; got {num_places!r}")
    return int(num_places)


def _cube_index(value, num_cubes: int, where: str) -> int:
    names = ALL_CUBE_COLOURS[:num_cubes]
    if isinstance(value, str) and value in names:
        return names.index(value)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < num_cubes:
        raise StructureError(f"{where}: cube {value!r} does not exist; cubes are 0-{num_cubes - 1} "
                             f"or {', '.join(names)}")
    return value


def structure_from_dict(d, num_cubes: int, num_places: int, where: str, complete: bool) -> Structure:
    """A :class:`Structure` from ``{"towers": [{"place": k or null, "cubes": [...]}, ...]}``
    (cubes by index or colour name, bottom first), checked: places that exist, each place used
    once, each cube at most once (``complete``: exactly once), towers of 1 to ``MAX_TOWER_HEIGHT``
    cubes. :class:`StructureError` (one line, naming the value and the allowed range) otherwise."""
    if not isinstance(d, dict) or not isinstance(d.get("towers"), list):
        raise StructureError(f"{where}: expected an object with a list 'towers'")
    towers, seen, bases = [], set(), set()
    for i, t in enumerate(d["towers"]):
        w = f"{where} tower {i}"
        if not isinstance(t, dict) or not isinstance(t.get("cubes"), list):
            raise StructureError(f"{w}: expected an object with a list 'cubes'")
        place = t.get("place")
        if place is None or place == "table":
            base = TABLE_BASE
        elif isinstance(place, bool) or not isinstance(place, int) or not 0 <= place < num_places:
            raise StructureError(f"{w}: place {place!r} does not exist; places are 0-{num_places - 1} (or null: the table)")
        else:
            base = place
            if base in bases:
                raise StructureError(f"{w}: place {base} already holds another tower")
            bases.add(base)
        cubes = tuple(_cube_index(c, num_cubes, w) for c in t["cubes"])
        if not 1 <= len(cubes) <= MAX_TOWER_HEIGHT:
            raise StructureError(f"{w}: {len(cubes)} cubes; a tower holds 1 to {MAX_TOWER_HEIGHT} (the height cap)")
        if seen & set(cubes) or len(set(cubes)) != len(cubes):
            raise StructureError(f"{w}: cube {sorted((seen & set(cubes)) or cubes)[0]} appears twice")
        seen |= set(cubes)
        towers.append(Tower(base, cubes))
    if complete and len(seen) != num_cubes:
        missing = sorted(set(range(num_cubes)) - seen)
        raise StructureError(f"{where}: every cube must stand in a tower; missing {', '.join(map(str, missing))}")
    if sum(t.base == TABLE_BASE for t in towers) > len(TABLE_SPOTS_XY):
        raise StructureError(f"{where}: at most {len(TABLE_SPOTS_XY)} towers fit on the free table")
    return Structure(num_cubes, num_places, tuple(towers))


# ---- episodes -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RearrangeEpisode:
    """An episode's start and goal (what a reset samples or a structure file gives)."""

    start: Structure
    goal: Structure

    @property
    def num_cubes(self) -> int:
        return self.start.num_cubes

    @property
    def num_places(self) -> int:
        return self.start.num_places

    @cached_property
    def goal_supports(self) -> tuple[int, ...]:
        """(N,) the goal's support code per cube ("any" for a free cube)."""
        return self.goal.supports()

    def to_dict(self) -> dict:
        return {"num_cubes": self.num_cubes, "num_places": self.num_places, "start": self.start.to_dict(),
                "goal": self.goal.to_dict()}


def episode_from_dict(d, where: str = "structure") -> RearrangeEpisode:
    """A :class:`RearrangeEpisode` from a structure dict (the file format of :func:`load_structure`)."""
    if not isinstance(d, dict):
        raise StructureError(f"{where}: expected a JSON object with num_cubes, start and goal")
    for key in ("num_cubes", "start", "goal"):
        if key not in d:
            raise StructureError(f"{where}: missing {key!r}")
    n = checked_num_cubes(d["num_cubes"])
    p = checked_num_places(d.get("num_places", default_num_places(n)))
    start = structure_from_dict(d["start"], n, p, f"{where} start", complete=True)
    goal = structure_from_dict(d["goal"], n, p, f"{where} goal", complete=False)
    if not goal.towers:
        raise StructureError(f"{where} goal: no towers (a goal names at least one)")
    return RearrangeEpisode(start, goal)


def load_structure(path: str) -> RearrangeEpisode:
    """Read a structure file (JSON)::

        {"num_cubes": 8, "num_places": 5,
         "start": {"towers": [{"place": 0, "cubes": [3, 1, 2]}, {"place": null, "cubes": ["red"]}, ...]},
         "goal":  {"towers": [{"place": 4, "cubes": [0, 1, 2, 3]}, ...]}}

    Towers bottom first; ``place`` null stands a tower on the free table; cubes by index or colour;
    the start names every cube, goal cubes left out may end anywhere. :class:`StructureError` (one
    line) for a file that is missing or does not parse, or a structure the family cannot hold."""
    try:
        with open(path) as f:
            text = f.read()
    except OSError as exc:
        raise StructureError(f"structure file {path!r}: {exc.strerror or exc}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise StructureError(f"structure file {path!r} is not JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})") from None
    return episode_from_dict(d, f"structure file {path!r}")


def _random_towers(rng: np.random.Generator, cubes: Sequence[int], max_height: int) -> list[tuple[int, ...]]:
    cubes, towers = list(cubes), []
    while cubes:
        h = int(rng.integers(1, min(max_height, len(cubes)) + 1))
        towers.append(tuple(int(c) for c in cubes[:h]))
        cubes = cubes[h:]
    return towers


def sample_episode(rng: np.random.Generator, num_cubes: int, num_places: int) -> RearrangeEpisode:
    """A random goal and a random start of a scene.

    Goal: 0-2 cubes (at most N - 3) left free; the others split at random into 1 to min(P - 1, 3)
    towers of at most ``MAX_TOWER_HEIGHT`` on distinct random places. Start: every cube in random
    towers of 1 to 4 cubes on random places (at most P - 1 of them, so one place is free) and on the
    free table; redrawn while it already satisfies the goal."""
    codes = Codes(num_cubes, num_places)
    n_free = int(rng.integers(0, min(2, num_cubes - 3) + 1))
    order = [int(c) for c in rng.permutation(num_cubes)]
    placed = order[n_free:]
    n_towers_lo = -(-len(placed) // MAX_TOWER_HEIGHT)
    n_towers = int(rng.integers(n_towers_lo, max(n_towers_lo, min(num_places - 1, 3)) + 1))
    cuts = sorted(int(x) for x in rng.choice(np.arange(1, len(placed)), size=n_towers - 1, replace=False)) if n_towers > 1 else []
    parts = [tuple(placed[a:b]) for a, b in zip([0, *cuts], [*cuts, len(placed)])]
    if any(len(p) > MAX_TOWER_HEIGHT for p in parts):  # rebalance: deal the cubes round-robin
        parts = [tuple(placed[i::n_towers]) for i in range(n_towers)]
    places = [int(k) for k in rng.permutation(num_places)[:n_towers]]
    goal = Structure(num_cubes, num_places, tuple(Tower(k, p) for k, p in zip(places, parts)))
    goal_supports = goal.supports()
    for _ in range(1000):
        towers = _random_towers(rng, [int(c) for c in rng.permutation(num_cubes)], 4)
        on_places = int(rng.integers(0, min(num_places - 1, len(towers)) + 1))
        bases = [int(k) for k in rng.permutation(num_places)[:on_places]] + [TABLE_BASE] * (len(towers) - on_places)
        start = Structure(num_cubes, num_places, tuple(Tower(b, t) for b, t in zip(bases, towers)))
        if not goal_reached(RState(start.supports(), -1), goal_supports, codes):
            return RearrangeEpisode(start, goal)
    raise RuntimeError("could not draw a start that differs from the goal")


def from_stacking_config(config) -> RearrangeEpisode:
    """The rearrangement episode of a stacking episode (``policies.core.tasks.EpisodeConfig`` of
    task "stack", any size, towers or not): one goal tower in ``stack_order`` on the free table;
    the start's towers read from the cubes' heights, on the free table."""
    n = config.num_cubes
    pos = np.asarray(config.cube_xyz)
    towers = []
    for bottom in np.flatnonzero(pos[:, 2] < 1.5 * g.CUBE_HALF_SIZE):
        xy = pos[bottom, :2]
        column = [c for c in np.argsort(pos[:, 2]) if np.linalg.norm(pos[c, :2] - xy) <= g.STACK_XY_TOL]
        towers.append(Tower(TABLE_BASE, tuple(int(c) for c in column)))
    p = default_num_places(n)
    goal = Structure(n, p, (Tower(TABLE_BASE, tuple(int(c) for c in config.stack_order)),))
    return RearrangeEpisode(Structure(n, p, tuple(towers)), goal)


# ---- the symbolic model -------------------------------------------------------------------------
@dataclass(frozen=True)
class RState:
    """What each cube rests on (a support code) and which cube the gripper holds (-1: none)."""

    supports: tuple[int, ...]
    held: int = -1


def tower_level(supports: Sequence[int], cube: int, codes: Codes) -> int:
    """How many cubes lie below ``cube`` (0 for a cube on its base)."""
    level, c = 0, codes.cube_of(supports[cube])
    while c >= 0:
        level, c = level + 1, codes.cube_of(supports[c])
    return level


def is_clear(supports: Sequence[int], cube: int, codes: Codes) -> bool:
    return codes.on_cube(cube) not in supports


def place_free(supports: Sequence[int], place: int, codes: Codes) -> bool:
    return codes.at_place(place) not in supports


def inapplicable_reason(sym: RState, action: MacroAction, codes: Codes) -> Optional[str]:
    """Why ``action`` cannot run in ``sym``, or None: the single definition of the family's
    preconditions (the planner, the masks and every backend's primitives use it)."""
    s = sym.supports
    if action.primitive == PICK:
        if sym.held >= 0:
            return "already holding a cube"
        if s[action.target] == codes.off:
            return "target cube is not graspable (fallen or off the table)"
        if not is_clear(s, action.target, codes):
            return "target cube is not clear (another cube rests on it)"
        return None
    if sym.held < 0:
        return "not holding a cube"
    if action.primitive == PLACE_ON:
        if action.target == sym.held:
            return "cannot place a cube on itself"
        if s[action.target] == codes.off:
            return "target cube is not a stable support"
        if not is_clear(s, action.target, codes):
            return "target cube is not clear"
        if tower_level(s, action.target, codes) + 1 >= MAX_TOWER_HEIGHT:
            return f"the tower would be taller than {MAX_TOWER_HEIGHT} cubes"
        return None
    if action.primitive == PLACE_AT:
        if not place_free(s, action.target, codes):
            return "place is already occupied"
        return None
    return None  # put_down: always possible while holding (the free table has a spot per cube)


def transition(sym: RState, action: MacroAction, codes: Codes) -> RState:
    """The intended effect of an applicable action."""
    s = list(sym.supports)
    if action.primitive == PICK:
        s[action.target] = codes.held
        return RState(tuple(s), action.target)
    if action.primitive == PLACE_ON:
        s[sym.held] = codes.on_cube(action.target)
    elif action.primitive == PLACE_AT:
        s[sym.held] = codes.at_place(action.target)
    else:
        s[sym.held] = codes.table
    return RState(tuple(s), -1)


def disturbed_cubes(before: RState, after: RState, action: MacroAction) -> tuple[int, ...]:
    """Cubes whose support changed across one primitive although it does not move them: all but
    the picked cube (``pick``) or the held one (a placement). In a simulator this is collateral
    damage, e.g. a tower brushed over by the arm; the symbolic model never has any."""
    moved = action.target if action.primitive == PICK else before.held
    return tuple(c for c, (was, now) in enumerate(zip(before.supports, after.supports)) if c != moved and was != now)


def goal_reached(sym: RState, goal: Sequence[int], codes: Codes) -> bool:
    return sym.held < 0 and all(gs == codes.any or s == gs for s, gs in zip(sym.supports, goal))


# ---- the task spec ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RearrangeTask:
    """The spec of one scene size of the family (``get_rearrange_task``)."""

    num_cubes: int
    num_places: int
    name: str = "rearrange"
    task_id: int = 2
    gym_id: str = "DTHRL-Rearrange-v0"
    maniskill_id: str = "RearrangeCubes-v1"
    robosuite_name: str = "RearrangeCubes"
    description: str = field(default="Rearrange up to 10 cubes from one structure of ordered towers on table places "
                             "into another, seen through the camera.", compare=False)

    has_containers = False
    """No bins (read by the shared waypoint primitives, as ``TaskSpec.has_containers``)."""
    paper_scene = False
    """Not the paper's 3-cube scene (read by the shared waypoint primitives, as ``TaskSpec.paper_scene``)."""

    @property
    def codes(self) -> Codes:
        return Codes(self.num_cubes, self.num_places)

    @property
    def places_xy(self) -> tuple[tuple[float, float], ...]:
        """(P,) the scene's place centres (m): ``PLACES_XY[:P]`` (where ``place_at`` sets a cube)."""
        return PLACES_XY[: self.num_places]

    @property
    def max_macro_steps(self) -> int:
        return macro_step_limit(self.num_cubes)

    @property
    def vocabulary(self) -> tuple[MacroAction, ...]:
        return vocabulary(self.num_cubes, self.num_places)

    @property
    def num_actions(self) -> int:
        return len(self.vocabulary)

    def decode(self, action) -> MacroAction:
        return decode(action, self.num_cubes, self.num_places)

    def sample_episode(self, rng: np.random.Generator) -> RearrangeEpisode:
        return sample_episode(rng, self.num_cubes, self.num_places)

    def checked_episode(self, episode) -> RearrangeEpisode:
        """``episode`` (a :class:`RearrangeEpisode` or its dict) checked against this scene size."""
        if not isinstance(episode, RearrangeEpisode):
            episode = episode_from_dict(episode, "episode_config")
        if (episode.num_cubes, episode.num_places) != (self.num_cubes, self.num_places):
            raise StructureError(f"episode has {episode.num_cubes} cubes and {episode.num_places} places; this task "
                                 f"{self.num_cubes} and {self.num_places}")
        return episode

    def inapplicable_reason(self, sym: RState, action) -> Optional[str]:
        return inapplicable_reason(sym, self.decode(action), self.codes)

    def action_mask_of(self, sym: RState) -> np.ndarray:
        """(num_actions,) bool: True where the macro-action's preconditions hold in ``sym``."""
        codes = self.codes
        return np.array([inapplicable_reason(sym, a, codes) is None for a in self.vocabulary], dtype=bool)

    def is_success(self, sym: RState, goal: Sequence[int]) -> bool:
        return goal_reached(sym, goal, self.codes)


@lru_cache(maxsize=None)
def _task(num_cubes: int, num_places: int) -> RearrangeTask:
    return RearrangeTask(num_cubes, num_places)


def get_rearrange_task(num_cubes: int = 8, num_places: Optional[int] = None) -> RearrangeTask:
    """The spec of a rearrangement scene of ``num_cubes`` (3-10) cubes and ``num_places`` (4-6;
    default :func:`default_num_places`) places; :class:`StructureError` (a ``ValueError``) outside."""
    n = checked_num_cubes(num_cubes)
    return _task(n, checked_num_places(default_num_places(n) if num_places is None else num_places))


def parse_scene_sizes(text: str) -> tuple[int, ...]:
    """``arguments.size_list``'s sizes of ``text``, each one the family has (``get_rearrange_task``);
    ValueError otherwise."""
    try:
        sizes = size_list(text)
    except ValueError as exc:
        raise ValueError(f"scene_sizes: {exc}") from None
    for n in sizes:
        get_rearrange_task(n)  # its own error for a size out of the family's range
    return sizes


LONGEST_MACRO_STEP_LIMIT = macro_step_limit(NUM_CUBES_RANGE[-1])
"""The registered ``max_episode_steps`` (every size's own limit is at most this)."""
