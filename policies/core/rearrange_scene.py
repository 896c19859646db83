"""The rearrangement family's scene as the simulators build and read it (NumPy, no simulator):
where a start structure puts each cube, the support codes read back from cube poses, and the
place markers' size. One definition for ``RearrangeCubes-v1`` (ManiSkill) and ``RearrangeCubes``
(robosuite), so both set up and read the same scene."""

from __future__ import annotations

import numpy as np

from policies.core import geometry as g
from policies.core import rearrange as r
from policies.core import rearrange_success as rs
from policies.core.tasks import TOWER_GAP

PLACE_MARKER_HALF = 1.6 * g.CUBE_HALF_SIZE
"""Half the side (m) of a place's square marker: the symbolic backend's picture draws it so."""
PLACE_MARKER_THICKNESS = 0.001
"""m: the markers are flat, visual-only slabs on the table top (no collision)."""
PLACE_MARKER_RGBA = (0.6, 0.6, 0.6, 1.0)


def start_cube_xyz(episode: r.RearrangeEpisode) -> np.ndarray:
    """(N, 3) where each cube of ``episode``'s start stands: a tower's bottom cube at its place's
    centre (``PLACES_XY``) or, for a free-table tower, at the next ``TABLE_SPOTS_XY`` spot in
    tower order (as the symbolic backend puts them), each higher cube on the one below with the
    stacking task's ``TOWER_GAP`` (1 mm) per level to drop through."""
    xyz = np.zeros((episode.num_cubes, 3))
    spot = 0
    for tower in episode.start.towers:
        if tower.base == r.TABLE_BASE:
            x, y = r.TABLE_SPOTS_XY[spot]
            spot += 1
        else:
            x, y = r.PLACES_XY[tower.base]
        for level, cube in enumerate(tower.cubes):
            xyz[cube] = (x, y, g.CUBE_HALF_SIZE * (1 + 2 * level) + TOWER_GAP * level)
    return xyz


def support_codes(cube_pos: np.ndarray, grasped: np.ndarray, num_places: int) -> tuple[int, ...]:
    """(N,) the symbolic support code of each cube read from the scene (NumPy): ``held`` if
    grasped, else the first relation of ``rearrange_success.support_relations`` that holds (the free
    table, a cube, a place), else ``off`` (tilted, or resting on no one thing)."""
    n = len(cube_pos)
    codes = r.Codes(n, num_places)
    rel = rs.support_relations(np.asarray(cube_pos, dtype=np.float64), num_places)[:, :-1]  # drop "any"
    lost = g.cubes_lost(np.asarray(cube_pos, dtype=np.float64))
    out = []
    for c in range(n):
        if grasped[c]:
            out.append(codes.held)
        elif lost[c] or not rel[c].any():
            out.append(codes.off)
        else:
            out.append(int(np.argmax(rel[c])))  # column j is code j: table 0, on cube 1 + j, place 1 + N + k
    return tuple(out)
