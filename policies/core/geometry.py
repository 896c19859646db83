"""Scene geometry shared by every backend: the one source of truth for sizes, places and colours.

Frame: the *table frame*. Origin at the centre of the table's top surface, z up, x pointing away
from the robot, units in metres. The robot base sits at ``ROBOT_BASE_XYZ``. ManiSkill's tabletop
world frame is this frame as is; other backends translate their world into it.

The relation predicates at the bottom are written with plain arithmetic so that the same code
runs on NumPy arrays (symbolic success, planning) and on batched torch tensors (ManiSkill's
``evaluate()``): no task logic is written twice.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from policies.core.scene import CONTAINER_KIND_RGBA, CONTAINER_KINDS, CUBE_COLOUR_RGBA, CUBE_COLOURS, DISTRACTOR_KINDS, scene_of

# ---- robot ---------------------------------------------------------------------------------
ROBOT_BASE_XYZ = (-0.615, 0.0, 0.0)
"""Robot base position in the table frame (m)."""


def bearing_from_robot_base(xy) -> float:
    """Direction (rad, about z from the table's x axis) of the point ``xy`` (m) seen from the
    robot base: the base joint angle that turns the arm towards it."""
    return float(np.arctan2(xy[1] - ROBOT_BASE_XYZ[1], xy[0] - ROBOT_BASE_XYZ[0]))

# ---- cubes ---------------------------------------------------------------------------------
NUM_CUBES = 3
"""The 3-cube scene's size (the default; other sizes: ``policies.core.scene``)."""
CUBE_HALF_SIZE = 0.02
"""Half the edge length of every cube (m): 4 cm cubes."""
CUBE_NAMES = CUBE_COLOURS[:NUM_CUBES]
CUBE_RGBA = tuple(CUBE_COLOUR_RGBA[name] for name in CUBE_NAMES)
CUBE_SPAWN_X = (-0.22, -0.04)
CUBE_SPAWN_Y = (-0.20, 0.20)
"""Region (m) where cube centres are sampled at reset, and where ``put_down`` looks for room."""
CUBE_MIN_SEPARATION = 0.10
"""Minimum centre-to-centre xy distance between cubes at reset (m): room for open fingers."""
WIDE_SPAWN_X = (-0.25, -0.04)
WIDE_SPAWN_Y = (-0.28, 0.28)
"""The spawn region (m) of scenes with more than 3 cubes: room for 6 cubes 10 cm apart and for
``put_down`` beside them (3 x 6 spots on a 10 cm grid)."""


def spawn_region(num_cubes: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """((x_lo, x_hi), (y_lo, y_hi)) where a scene of ``num_cubes`` cubes samples them and where
    ``put_down`` looks for room: ``CUBE_SPAWN_*`` for 3 cubes, the wide region beyond."""
    return (CUBE_SPAWN_X, CUBE_SPAWN_Y) if num_cubes <= NUM_CUBES else (WIDE_SPAWN_X, WIDE_SPAWN_Y)

# ---- slots and containers ------------------------------------------------------------------
NUM_SLOTS = 3
SLOT_PITCH = 0.16
"""Distance (m) between neighbouring slot centres: a bin's outer width (0.126 m) and a gap."""
SLOT_X = 0.07
SLOT_XY = ((SLOT_X, -SLOT_PITCH), (SLOT_X, 0.0), (SLOT_X, SLOT_PITCH))
"""Fixed slot centres (m) where the 3-cube scene's containers stand."""
CONTAINER_INNER_HALF = 0.055
"""Half the inner width of an open-top bin (m): an 11 cm square floor."""
CONTAINER_WALL_THICKNESS = 0.008
CONTAINER_FLOOR_THICKNESS = 0.005
CONTAINER_HEIGHT = 0.035
"""Height of the bin walls above the table, floor included (m)."""
CONTAINER_OUTER_HALF = CONTAINER_INNER_HALF + CONTAINER_WALL_THICKNESS


def slots_xy(num_slots: int) -> tuple[tuple[float, float], ...]:
    """(S, 2) slot centres (m) of a scene with ``num_slots`` slots: one row at ``SLOT_X``,
    ``SLOT_PITCH`` apart, centred on y = 0 (``SLOT_XY`` for 3; y up to +-0.32 m for 5)."""
    offset = (num_slots - 1) / 2
    return tuple((SLOT_X, round(SLOT_PITCH * (k - offset), 6) + 0.0) for k in range(num_slots))

# Container types. Code 0 means "no container in this slot" (the stacking task).
CONTAINER_NONE = 0
CONTAINER_TYPES = CONTAINER_KINDS[:6]
"""The 3-cube scene's container codes (a prefix of ``scene.CONTAINER_KINDS``)."""
NUM_CONTAINER_TYPES = len(CONTAINER_TYPES)
CONTAINER_RGBA = {kind: CONTAINER_KIND_RGBA[kind] for kind in CONTAINER_TYPES[1:]}
DISTRACTOR_CONTAINERS = DISTRACTOR_KINDS


TRAVEL_CLEARANCE = 0.05
"""Height (m) above the tallest object at which the primitives carry the TCP between places."""


PUT_DOWN_GRID_PITCH = 0.02
"""Spacing (m) of the grid of candidate spots ``put_down`` searches."""


PUT_DOWN_BESIDE_RADII = (0.11, 0.15, 0.19, 0.23)
PUT_DOWN_BESIDE_BEARINGS = (np.pi / 2, -np.pi / 2, np.pi / 4, -np.pi / 4, 3 * np.pi / 4, -3 * np.pi / 4, 0.0, np.pi)
"""Where ``put_down`` sets a cube lifted off a tower: the first of these offsets from the TCP
(radius in m, bearing in rad from +x; nearest first, +y before -y), moved into the spawn region,
that lies ``CUBE_MIN_SEPARATION`` from every other cube."""


def free_table_spot(cube_pos: np.ndarray, exclude: int, near_xy: np.ndarray,
                    beside_towers: bool = True) -> Optional[np.ndarray]:
    """(2,) where ``put_down`` sets cube ``exclude`` held above ``near_xy`` (the TCP), at least
    ``CUBE_MIN_SEPARATION`` from every other cube of ``cube_pos`` (n, 3) and inside the scene's
    spawn region; None if there is no such spot.

    Above free table: the point of a 2 cm grid over the spawn region (10 x 21 points for 3
    cubes) nearest ``near_xy``. Above a tower (another cube under the TCP) every free grid point
    lies on a ring around the tower, near-equidistant from the TCP, so the nearest one would
    hinge on millimetres (two simulators chose points 20 cm apart): the spot is instead the first
    free one of the fixed offsets ``PUT_DOWN_BESIDE_*`` from the TCP, which moves with the TCP by
    millimetres only; the grid rule if none is free. ``beside_towers=False``: the grid rule
    everywhere (the paper's scene, ``TaskSpec.paper_scene``, whose recorded data predate this)."""
    region = spawn_region(len(cube_pos))
    others = np.delete(np.asarray(cube_pos)[:, :2], exclude, axis=0)
    near_xy = np.asarray(near_xy, dtype=np.float64)[:2]

    def free(points: np.ndarray) -> np.ndarray:  # (k, 2) -> (k,) bool
        return np.all(np.linalg.norm(points[:, None] - others[None], axis=-1) >= CUBE_MIN_SEPARATION, axis=1)

    if beside_towers and len(others) and np.min(np.linalg.norm(others - near_xy, axis=1)) <= STACK_XY_TOL:
        radii, bearings = np.meshgrid(PUT_DOWN_BESIDE_RADII, PUT_DOWN_BESIDE_BEARINGS, indexing="ij")
        beside = near_xy + np.stack([np.cos(bearings), np.sin(bearings)], -1).reshape(-1, 2) * radii.reshape(-1, 1)
        # Into the region, not rejected outside it: towers stand at its edge, and a hand there a
        # millimetre in or out would decide between offsets again.
        beside = np.clip(beside, [lo for lo, _ in region], [hi for _, hi in region])
        ok = free(beside)
        if ok.any():
            return beside[np.argmax(ok)]
    (x_lo, x_hi), (y_lo, y_hi) = region
    nx, ny = (int(round((hi - lo) / PUT_DOWN_GRID_PITCH)) + 1 for lo, hi in ((x_lo, x_hi), (y_lo, y_hi)))
    xs, ys = np.meshgrid(np.linspace(x_lo, x_hi, nx), np.linspace(y_lo, y_hi, ny))
    grid = np.stack([xs.ravel(), ys.ravel()], 1)
    clear = free(grid)
    if not clear.any():
        return None
    candidates = grid[clear]
    return candidates[np.argmin(np.linalg.norm(candidates - near_xy, axis=1))]


def container_for_cube(cube: int) -> int:
    """Container type code that matches cube ``cube`` (0 red, 1 green, 2 blue)."""
    return scene_of(NUM_CUBES).container_for_cube(cube)


# ---- the perception camera (RGB-D + segmentation), the same in every backend ---------------
PERCEPTION_CAMERA_EYES = ((-0.08, 0.75, 0.55), (-0.08, -0.75, 0.55))
PERCEPTION_CAMERA_TARGET = (-0.08, 0.0, 0.0)
"""Where the perception cameras sit and what they look at (m, table frame): one on each side of
the table, 36 degrees above it. A camera in front of the table (facing the robot) has the hand
between itself and the cubes at the hand's rest pose and above the bins; from one side a tower or
the hand can hide a cube, and then the other side sees it."""
PERCEPTION_CAMERA_FOVY = 0.8
"""Vertical field of view of each (rad)."""
PERCEPTION_CAMERA_SIZE = (256, 256)
"""(width, height) in pixels: ~3 mm per pixel on the table, ~80 pixels on a cube's top face."""


# ---- relation tolerances -------------------------------------------------------------------
STACK_XY_TOL = float(np.hypot(CUBE_HALF_SIZE, CUBE_HALF_SIZE)) + 0.005
"""Max xy offset (m) between two cubes for the upper one to count as resting on the lower one."""
REST_Z_TOL = 0.01
"""Max deviation (m) from the resting height for on-table / on-cube / in-bin relations."""
STATIC_LIN_SPEED = 1e-2
"""A cube moving slower than this (m/s) counts as static (StackCube-v1's threshold)."""
STATIC_ANG_SPEED = 0.5
"""... and turning slower than this (rad/s)."""
TABLE_EXTENT_XY = ((-0.35, 0.25), (-0.35, 0.35))
"""Part of the table (m) on which a cube counts as lying on the table (and not off its edge)."""
ROBOT_REACH = 0.855
"""The Panda's maximum reach (m, Franka's datasheet), taken horizontally from the robot base: a
cube farther away can never be picked again. The primitives' top-down grasp reaches about 0.80 m
at cube height; every place of the tasks (spawn regions, the outer corners of 5 slots' bins) lies
within 0.85 m."""

# ---- support codes: one vocabulary for relations, goals and the symbolic state -------------
# The 3-cube scene's codes (``policies.core.scene.Scene`` defines them for every size).
_THREE = scene_of(NUM_CUBES)
SUPPORT_TABLE = _THREE.table  # 0
SUPPORT_ON_CUBE = _THREE.on_cube(0)  # 1 + j: resting on cube j
SUPPORT_IN_SLOT = _THREE.in_slot(0)  # 4 + k: inside the container in slot k
SUPPORT_ANY = _THREE.any  # 7: goal only, "no requirement"
NUM_SUPPORT_CODES = _THREE.num_support_codes  # 8: the size of a goal one-hot
SUPPORT_HELD = _THREE.held  # symbolic state only
SUPPORT_OFF = _THREE.off  # symbolic state only: fallen, tilted or off the table
support_name = _THREE.support_name
"""Readable name of a support code, e.g. ``on(green)`` or ``in(slot2)``."""


def _stack(xs, axis):
    """``np.stack`` or ``torch.stack`` along ``axis``, whichever matches the inputs."""
    if isinstance(xs[0], np.ndarray):
        return np.stack(xs, axis)
    import torch  # only reached with torch inputs, so never at import time

    return torch.stack(xs, axis)


def relation_matrix(cube_pos, slot_has_container, slot_xy=SLOT_XY):
    """Which support relations hold for each cube, in the goal one-hot's code order.

    Args:
        cube_pos: (..., N cubes, 3) cube centre positions in the table frame (m).
        slot_has_container: (..., S slots) bool, whether a bin stands in each slot.
        slot_xy: (S, 2) the slot centres (m): ``SLOT_XY`` for the 3-cube scene, ``slots_xy(N)``.

    Returns:
        (..., N cubes, 1 + N + S + 1) bool: [on table, on cube 0..N-1, in slot 0..S-1, any
        (always true)], the support codes of ``policies.core.scene``. A cube never rests on itself.
    """
    half = CUBE_HALF_SIZE
    x, y, z = cube_pos[..., 0], cube_pos[..., 1], cube_pos[..., 2]

    in_slot = []
    for k, (sx, sy) in enumerate(slot_xy):
        inside = (
            (abs(x - sx) <= CONTAINER_INNER_HALF)
            & (abs(y - sy) <= CONTAINER_INNER_HALF)
            & (abs(z - (CONTAINER_FLOOR_THICKNESS + half)) <= REST_Z_TOL)
        )
        in_slot.append(inside & slot_has_container[..., k : k + 1])
    in_any_slot = in_slot[0]
    for inside in in_slot[1:]:
        in_any_slot = in_any_slot | inside

    (x_lo, x_hi), (y_lo, y_hi) = TABLE_EXTENT_XY
    on_table = (
        (abs(z - half) <= REST_Z_TOL)
        & (x >= x_lo) & (x <= x_hi) & (y >= y_lo) & (y <= y_hi)
        & ~in_any_slot
    )

    on_cube = []
    for j in range(cube_pos.shape[-2]):
        d = cube_pos - cube_pos[..., j : j + 1, :]
        resting = (
            ((d[..., 0] ** 2 + d[..., 1] ** 2) ** 0.5 <= STACK_XY_TOL)
            & (abs(d[..., 2] - 2 * half) <= REST_Z_TOL)
        )
        on_cube.append(resting)
    always = abs(z) >= 0  # all true, with the right type and shape
    return _stack([on_table, *on_cube, *in_slot, always], -1)


def cubes_lost(cube_pos):
    """Which cubes are out of play for good: fallen off the table (centre below its top surface)
    or lying beyond ``ROBOT_REACH`` from the robot base. Plain arithmetic, like
    :func:`relation_matrix`: NumPy arrays or batched torch tensors.

    Args:
        cube_pos: (..., N, 3) cube centres in the table frame (m).

    Returns:
        (..., N) bool.
    """
    dx, dy = cube_pos[..., 0] - ROBOT_BASE_XYZ[0], cube_pos[..., 1] - ROBOT_BASE_XYZ[1]
    return (cube_pos[..., 2] < 0) | ((dx**2 + dy**2) ** 0.5 > ROBOT_REACH)


def goal_satisfied(relations, goal_onehot):
    """Per-cube goal satisfaction.

    Args:
        relations: (..., N, C) bool from :func:`relation_matrix`.
        goal_onehot: (..., N, C) 0/1 target support per cube (the "any" code = no requirement).

    Returns:
        (..., N) bool.
    """
    return (relations * goal_onehot).sum(-1) > 0
