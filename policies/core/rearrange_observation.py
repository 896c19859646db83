"""The rearrangement family's state layout and its symbolic camera model (occlusion, noise grades).

**Layout** (``REARRANGE_STATE_DIM`` floats, metres, table frame): a header, ``MAX_CUBES`` = 10 cube
tokens and ``MAX_PLACES`` = 6 place tokens, absent tokens all zero; the token structure of
``policies.core.objects`` (present flag, identity, pose, support and goal as kind + pointer), with
what a camera can and cannot tell added:

    header      tcp         3   tool centre point x, y, z
                gripper     1   opening (m between the fingers)
                holding     1   1 if a cube is held (the robot's own sense)
    per cube    present     1   1 for the scene's cubes
                colour     10   one-hot over ``scene.ALL_CUBE_COLOURS`` (the cube's identity)
                seen        1   1 if the camera sees the cube now (its top face is uncovered)
                known       1   1 if ``pose`` holds a position: seen now, or seen before (last seen)
                pose        5   x, y, z, sin(4 yaw), cos(4 yaw): the estimate now if seen, else the
                                last-seen estimate, else zeros
                support     6   one-hot: table, cube, place, held, off, unknown
                support_at 16   one-hot: the cube it rests on (first MAX_CUBES) or its place (last MAX_PLACES)
                goal        4   one-hot target: table, cube, place, any
                goal_at    16   one-hot: the target cube or place
    per place   present     1   1 for the scene's places
                xy          2   the place's centre
                occupied    1   1 if a known cube stands at it

**Observation settings** (``STATE_SETTINGS``): ``"camera"`` (the default) and ``"true"``, the
simulator's truth, a named reference for diagnosis.

*camera*: a cube is seen unless another cube rests on it (covered cubes are hidden). A seen
cube's support is read from its estimated height and position: level 0 at a place's centre is
``place`` (pointer to it), elsewhere on the table ``table``, off the table ``off``; higher up it is
``cube`` with no pointer, since the cube below is hidden. A cube not seen is ``unknown``, its pose
the last estimate the camera made of it (``known`` 0 if it never saw it: a cube buried in a
start tower). The held cube is ``held`` whether or not the camera sees it (the robot knows what
its grasp took). The goal is given, exactly.

*true*: every cube ``seen`` and ``known``, its exact pose, its exact support with its pointer.

**Noise grades** (``perception``: ``"camera"`` noise-free, or a grade of
``policies.core.sensor_noise.SENSOR_NOISE``), per frame: each seen cube is missed (not seen this
frame) with the grade's ``dropout`` probability; each estimate gets Gaussian noise of ``pose_std``
(m) in x and y and ``hypot(pose_std, depth_std)`` in z; with probability ``wrong_segment`` the
labels of two seen cubes are swapped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.objects import TokenLayout, layout_fields
from policies.core.rearrange import MAX_TOWER_HEIGHT, NUM_CUBES_RANGE, PLACE_COUNTS, PLACE_XY_TOL, PLACES_XY, Codes, RState
from policies.core.scene import ALL_CUBE_COLOURS
from policies.core.sensor_noise import SENSOR_NOISE, SensorNoise
from policies.core.state import STATE_BOUND

MAX_CUBES = NUM_CUBES_RANGE[-1]
MAX_PLACES = max(PLACE_COUNTS)
SUPPORT_KINDS = ("table", "cube", "place", "held", "off", "unknown")
GOAL_KINDS = ("table", "cube", "place", "any")
POINTER_SIZE = MAX_CUBES + MAX_PLACES
STATE_SETTINGS = ("camera", "true")
PERCEPTION_GRADES = ("camera", *SENSOR_NOISE)


HEADER_FIELDS = layout_fields({"tcp": 3, "gripper": 1, "holding": 1})
CUBE_FIELDS = layout_fields({"present": 1, "colour": len(ALL_CUBE_COLOURS), "seen": 1, "known": 1, "pose": 5,
                       "support": len(SUPPORT_KINDS), "support_at": POINTER_SIZE, "goal": len(GOAL_KINDS),
                       "goal_at": POINTER_SIZE})
PLACE_FIELDS = layout_fields({"present": 1, "xy": 2, "occupied": 1})
HEADER_DIM = HEADER_FIELDS["holding"].stop
CUBE_TOKEN_DIM = CUBE_FIELDS["goal_at"].stop
PLACE_TOKEN_DIM = PLACE_FIELDS["occupied"].stop
CUBES_START = HEADER_DIM
PLACES_START = CUBES_START + MAX_CUBES * CUBE_TOKEN_DIM
REARRANGE_STATE_DIM = PLACES_START + MAX_PLACES * PLACE_TOKEN_DIM
REARRANGE_LAYOUT = TokenLayout("rearrange", HEADER_FIELDS, CUBE_FIELDS, PLACE_FIELDS, MAX_CUBES, MAX_PLACES,
                               SUPPORT_KINDS, cube_flags=("seen", "known"), slot_flag="occupied",
                               slot_flag_inverted=False)
"""This layout as a set model reads it (``policies.core.objects.TokenLayout``): place tokens in the
slot tokens' role; pick / place_on per cube token, place_at per place token, put_down."""


def checked_setting(state: str, perception: str) -> Optional[SensorNoise]:
    """The sensor noise of an observation setting (None: noise-free); ``ValueError`` for a name
    outside ``STATE_SETTINGS`` / ``PERCEPTION_GRADES``."""
    if state not in STATE_SETTINGS:
        raise ValueError(f"state must be one of {', '.join(STATE_SETTINGS)} for rearrange, got {state!r}")
    if perception not in PERCEPTION_GRADES:
        raise ValueError(f"perception must be one of {', '.join(PERCEPTION_GRADES)} for rearrange (it reads the "
                         f"camera; state='true' gives the truth), got {perception!r}")
    return SENSOR_NOISE.get(perception)


def level_of(z: float) -> int:
    """The tower level (0: on the table) of a cube centre at height ``z`` (m)."""
    return int(round((z - g.CUBE_HALF_SIZE) / (2 * g.CUBE_HALF_SIZE)))


_PLACES = np.array(PLACES_XY)


def places_at_xy(xy, num_places: int) -> np.ndarray:
    """(M,) :func:`place_at_xy` of (M, 2) points."""
    d = np.linalg.norm(np.asarray(xy)[:, None, :2] - _PLACES[None, :num_places], axis=-1) <= PLACE_XY_TOL
    return np.where(d.any(-1), d.argmax(-1), -1)


def place_at_xy(xy, num_places: int) -> int:
    """The place whose centre lies within ``PLACE_XY_TOL`` of ``xy``, or -1."""
    for k in range(num_places):
        if math.hypot(xy[0] - PLACES_XY[k][0], xy[1] - PLACES_XY[k][1]) <= PLACE_XY_TOL:
            return k
    return -1


class Camera:
    """The camera model of one episode: it keeps the last-seen estimates between frames.

    Args:
        num_cubes, num_places: the scene. state: ``"camera"`` or ``"true"``. noise: a grade's
        :class:`SensorNoise` or None. rng: the frames' random stream (noise only).
    """

    def __init__(self, num_cubes: int, num_places: int, state: str = "camera", noise: Optional[SensorNoise] = None,
                 rng: Optional[np.random.Generator] = None):
        self.n, self.p, self.state, self.noise = num_cubes, num_places, state, noise
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.codes = Codes(num_cubes, num_places)
        self.last_pose = np.zeros((num_cubes, 5))
        self.known = np.zeros(num_cubes, bool)

    def observe(self, supports, cube_pos, cube_yaw, tcp, gripper: float, held: int, goal) -> np.ndarray:
        """The (REARRANGE_STATE_DIM,) float32 observation of the true scene (``supports`` (N,) codes,
        ``cube_pos`` (N, 3), ``cube_yaw`` (N,), ``goal`` (N,) codes) through the symbolic sensor:
        covered cubes hidden, then the noise grade."""
        n = self.n
        pos = np.asarray(cube_pos, np.float64)
        yaw4 = 4.0 * np.asarray(cube_yaw, np.float64)
        pose = np.concatenate([pos, np.sin(yaw4)[:, None], np.cos(yaw4)[:, None]], 1)
        true = self.state == "true"
        covered = np.zeros(n, bool)
        below = np.asarray(supports) - 1
        covered[below[(below >= 0) & (below < n)]] = True
        seen = ~covered if not true else np.ones(n, bool)
        if self.noise is not None and not true:
            seen &= self.rng.random(n) >= self.noise.dropout
            sigma = np.array([self.noise.pose_std, self.noise.pose_std, math.hypot(self.noise.pose_std, self.noise.depth_std)])
            pose = pose.copy()
            pose[:, :3] += self.rng.normal(0.0, 1.0, (n, 3)) * sigma
            visible = np.flatnonzero(seen)
            if len(visible) >= 2 and self.rng.random() < self.noise.wrong_segment:
                a, b = self.rng.choice(visible, size=2, replace=False)
                pose[[a, b]] = pose[[b, a]]
        return self._fill(pose, seen, tcp, gripper, held, goal, supports if true else None)

    def observe_estimates(self, cube_pos, cube_yaw, seen, tcp, gripper: float, held: int, goal) -> np.ndarray:
        """The (REARRANGE_STATE_DIM,) float32 observation of a real camera's frame: ``cube_pos``
        (N, 3) m and ``cube_yaw`` (N,) rad, the per-cube estimates (e.g.
        ``policies.primitives.perception.estimate_cube_poses`` of rendered RGB-D frames), valid
        where ``seen`` (N,) bool (the camera saw the cube's top face); the rest as :meth:`observe`.
        Only the ``camera`` setting reads a frame."""
        if self.state != "camera":
            raise ValueError("observe_estimates is the camera setting's; the true setting reads the truth (observe)")
        yaw4 = 4.0 * np.asarray(cube_yaw, np.float64)
        pose = np.concatenate([np.asarray(cube_pos, np.float64), np.sin(yaw4)[:, None], np.cos(yaw4)[:, None]], 1)
        return self._fill(pose, np.asarray(seen, bool), tcp, gripper, held, goal, None)

    def _fill(self, pose: np.ndarray, seen: np.ndarray, tcp, gripper: float, held: int, goal,
              true_supports=None) -> np.ndarray:
        """The observation of one frame: ``pose`` (N, 5) the frame's estimates, valid where
        ``seen``; the last-seen poses and ``known`` flags updated; supports from the truth
        (``true_supports``, the true setting) or read from the estimates."""
        n, codes = self.n, self.codes
        true = true_supports is not None
        self.last_pose[seen] = pose[seen]
        self.known |= seen
        lost = g.cubes_lost(self.last_pose[:, :3])
        at_place = places_at_xy(self.last_pose[:, :2], self.p)

        idx = np.arange(n)
        if true:
            kind_ptr = [_true_support(int(c), codes) for c in true_supports]
            kind = np.array([k for k, _ in kind_ptr])
            pointer = np.array([q for _, q in kind_ptr])
        else:
            level = np.rint((self.last_pose[:, 2] - g.CUBE_HALF_SIZE) / (2 * g.CUBE_HALF_SIZE))
            kind = np.where(level >= 1, _CUBE, np.where(at_place >= 0, _PLACE, _TABLE))
            kind = np.where(lost, _OFF, kind)
            kind = np.where(seen, kind, _UNKNOWN)
            if held >= 0:  # the robot's own sense: it holds the cube its grasp took
                kind[held] = _HELD
            pointer = np.where(kind == _PLACE, MAX_CUBES + at_place, -1)
        goal = tuple(int(c) for c in goal)
        out = self._template(goal).copy()
        out[HEADER_FIELDS["tcp"]] = tcp
        out[HEADER_FIELDS["gripper"]] = gripper
        out[HEADER_FIELDS["holding"]] = float(held >= 0)
        base = CUBES_START + idx * CUBE_TOKEN_DIM
        f = CUBE_FIELDS
        out[base + f["seen"].start] = seen
        out[base + f["known"].start] = self.known
        out[CUBES_START:PLACES_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)[:n, f["pose"]] = self.last_pose
        out[base + f["support"].start + kind] = 1.0
        has = pointer >= 0
        out[base[has] + f["support_at"].start + pointer[has]] = 1.0
        occupied = np.zeros(MAX_PLACES, bool)
        standing = self.known & (at_place >= 0)
        if held >= 0:
            standing[held] = False
        occupied[at_place[standing]] = True
        out[PLACES_START + np.arange(self.p) * PLACE_TOKEN_DIM + PLACE_FIELDS["occupied"].start] = occupied[: self.p]
        self.last = RearrangeObservation(n, self.p, held >= 0, seen.copy(), self.known.copy(), self.last_pose[:, :3].copy(),
                                         kind, pointer, goal, occupied[: self.p].copy(), held)
        """The frame just made, split (what :func:`read_observation` of it returns)."""
        return np.clip(out, -STATE_BOUND, STATE_BOUND, out=out)

    def _template(self, goal: tuple[int, ...]) -> np.ndarray:
        """The parts of every frame of an episode that do not change: presence, colours, the goal,
        the places."""
        if getattr(self, "_template_goal", None) != goal:
            out = np.zeros(REARRANGE_STATE_DIM, np.float32)
            cubes = out[CUBES_START:PLACES_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)
            idx, f = np.arange(self.n), CUBE_FIELDS
            goal_kind, goal_ptr = _goal_table(self.codes, goal)
            cubes[idx, f["present"].start] = 1.0
            cubes[idx, f["colour"].start + idx] = 1.0
            cubes[idx, f["goal"].start + goal_kind] = 1.0
            has = goal_ptr >= 0
            cubes[idx[has], f["goal_at"].start + goal_ptr[has]] = 1.0
            places = out[PLACES_START:].reshape(MAX_PLACES, PLACE_TOKEN_DIM)
            for k in range(self.p):
                places[k, PLACE_FIELDS["present"]] = 1.0
                places[k, PLACE_FIELDS["xy"]] = PLACES_XY[k]
            self._template_goal, self._template_out = goal, out
        return self._template_out


def _true_support(code: int, codes: Codes) -> tuple[int, int]:
    if code == codes.table:
        return 0, -1
    if (c := codes.cube_of(code)) >= 0:
        return 1, c
    if (k := codes.place_of(code)) >= 0:
        return 2, MAX_CUBES + k
    return (3 if code == codes.held else 4), -1


def _goal_kind(code: int, codes: Codes) -> tuple[int, int]:
    if code == codes.any:
        return 3, -1
    return _true_support(code, codes)


@lru_cache(maxsize=256)
def _goal_table(codes: Codes, goal: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    pairs = [_goal_kind(c, codes) for c in goal]
    return np.array([k for k, _ in pairs]), np.array([q for _, q in pairs])


_TABLE, _CUBE, _PLACE, _HELD, _OFF, _UNKNOWN = range(len(SUPPORT_KINDS))


# ---- reading an observation ------------------------------------------------------------------
@dataclass(frozen=True)
class RearrangeObservation:
    """An observation split into named fields (what the expert and the masks read)."""

    num_cubes: int
    num_places: int
    holding: bool
    seen: np.ndarray  # (N,) bool
    known: np.ndarray  # (N,) bool
    pos: np.ndarray  # (N, 3) estimate now, last seen, or zeros
    support_kind: np.ndarray  # (N,) index into SUPPORT_KINDS
    support_at: np.ndarray  # (N,) pointer index or -1
    goal: tuple[int, ...]  # (N,) goal support codes
    occupied: np.ndarray  # (P,) bool
    held: int  # the cube seen in the hand, or -1


def read_observation(obs: np.ndarray) -> RearrangeObservation:
    obs = np.asarray(obs, np.float32)
    if obs.shape != (REARRANGE_STATE_DIM,):
        raise ValueError(f"a rearrangement observation has shape ({REARRANGE_STATE_DIM},), got {obs.shape}")
    cubes = obs[CUBES_START:PLACES_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)
    places = obs[PLACES_START:].reshape(MAX_PLACES, PLACE_TOKEN_DIM)
    f = CUBE_FIELDS
    n = int((cubes[:, f["present"].start] > 0.5).sum())
    p = int((places[:, PLACE_FIELDS["present"].start] > 0.5).sum())
    codes = Codes(n, p)
    c = cubes[:n]

    def pointer(block):
        has = block.max(-1) > 0.5
        return np.where(has, block.argmax(-1), -1)

    kinds = c[:, f["support"]].argmax(-1)
    held = np.flatnonzero(kinds == SUPPORT_KINDS.index("held"))
    gk, gp = c[:, f["goal"]].argmax(-1), pointer(c[:, f["goal_at"]])
    goal = np.where(gk == 3, codes.any, np.where(gk == 1, 1 + gp, np.where(gk == 2, 1 + n + gp - MAX_CUBES, codes.table)))
    goal = tuple(int(x) for x in goal)
    return RearrangeObservation(
        n, p, bool(obs[HEADER_FIELDS["holding"].start] > 0.5), c[:, f["seen"].start] > 0.5,
        c[:, f["known"].start] > 0.5, c[:, f["pose"]][:, :3].astype(np.float64), kinds,
        pointer(c[:, f["support_at"]]), tuple(goal), places[:p, PLACE_FIELDS["occupied"].start] > 0.5,
        int(held[0]) if len(held) else -1)


def observed_action_mask(obs: np.ndarray) -> np.ndarray:
    """(2N + P + 1,) bool: the macro-actions whose preconditions hold *as the observation shows
    them* (what a policy's mask may use; in the ``true`` setting the preconditions themselves):
    pick a seen cube with the hand empty; with a cube held, place it on another seen cube whose
    tower is below the height cap, at a place no known cube stands at, or down on the table."""
    return mask_of(read_observation(obs))


def mask_of(o: RearrangeObservation) -> np.ndarray:
    """:func:`observed_action_mask` of a split observation (the one definition of the rule)."""
    n, p = o.num_cubes, o.num_places
    mask = np.zeros(2 * n + p + 1, bool)
    clear = o.seen & (o.support_kind != _OFF)
    below = o.support_at[(o.support_at >= 0) & (o.support_at < n)]
    clear[below] = False  # the true setting points at the cube below
    if not o.holding:
        mask[:n] = clear
        return mask
    level = np.rint((o.pos[:, 2] - g.CUBE_HALF_SIZE) / (2 * g.CUBE_HALF_SIZE))
    mask[n:2 * n] = clear & (level + 1 < MAX_TOWER_HEIGHT)
    if o.held >= 0:
        mask[n + o.held] = False
    mask[2 * n:2 * n + p] = ~o.occupied
    mask[-1] = True
    return mask


def true_symbolic_state(obs: np.ndarray) -> RState:
    """The symbolic state an observation of the ``true`` setting states (its exact supports and
    pointers; ``Camera.observe`` with ``state="true"``, e.g. ``SymbolicRearrangeController.true_state``).
    ``ValueError`` for a camera frame that hides a support (``unknown``) or leaves out a pointer."""
    o = read_observation(obs)
    codes = Codes(o.num_cubes, o.num_places)
    supports = []
    for c, (kind, at) in enumerate(zip(o.support_kind.tolist(), o.support_at.tolist())):
        if kind == _TABLE:
            supports.append(codes.table)
        elif kind in (_CUBE, _PLACE) and at >= 0:
            supports.append(codes.on_cube(at) if kind == _CUBE else codes.at_place(at - MAX_CUBES))
        elif kind in (_HELD, _OFF):
            supports.append(codes.held if kind == _HELD else codes.off)
        else:
            raise ValueError(f"cube {c}'s support is not stated exactly (a camera frame, not the true state)")
    return RState(tuple(supports), o.held)


def with_goal_supports(obs: np.ndarray, goal) -> np.ndarray:
    """``obs`` (REARRANGE_STATE_DIM,) with its goal replaced by ``goal`` ((N,) support codes of its
    scene: what hindsight relabelling writes); everything the camera saw is unchanged."""
    out = np.array(obs, np.float32)
    o = read_observation(out)
    kind, pointer = _goal_table(Codes(o.num_cubes, o.num_places), tuple(int(c) for c in goal))
    cubes = out[CUBES_START:PLACES_START].reshape(MAX_CUBES, CUBE_TOKEN_DIM)
    idx, f = np.arange(o.num_cubes), CUBE_FIELDS
    cubes[idx, f["goal"]] = 0.0
    cubes[idx, f["goal_at"]] = 0.0
    cubes[idx, f["goal"].start + kind] = 1.0
    has = pointer >= 0
    cubes[idx[has], f["goal_at"].start + pointer[has]] = 1.0
    return out
