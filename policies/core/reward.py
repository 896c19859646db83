"""The staged (dense) reward of the DT-HRL tasks, written once for every backend.

The tasks' own reward is sparse (1 on success). For low-level learning in the simulators, both
backends also offer a staged reward: ManiSkill's ``dense`` / ``normalized_dense`` reward modes
(``maniskill_dthrl.tasks.common``) and robosuite's ``reward_shaping=True``
(``robosuite_dthrl.tasks.base``). Both compute it here, from the state they read from their
simulator, in the table frame of :mod:`policies.core.geometry`.

Stages (the maximum, ``staged_reward_max(N)`` = 2 N + 3, 9 for 3 cubes, is given on success and
only then):

1. **relations**: 2 per cube whose goal relation holds (``SUPPORT_ANY`` goals always hold);
2. for the **next cube**, the first cube in goal order whose goal does not hold yet (bottom-up
   for a goal tower: lowest level first, ties by cube index; none when every goal holds):

   - **reach** ``1 - tanh(5 d)``, ``d`` the TCP's distance to the cube's centre (m): in (0, 1];
   - **grasp** 1 while the cube is grasped;
   - **carry** ``1 - tanh(5 d)`` while it is grasped, ``d`` the distance from the cube's centre to
     where it must go: on the table where it lies, at resting height; on a cube: one cube height
     above that cube's centre; in a slot: the slot's centre, resting on the bin floor.

So a reward in [0, 2N + 3) when the task is not solved, exactly 2N + 3 when it is. Everything is computed
in float64 with NumPy; a backend casts the result to its own type.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.scene import scene_of
from policies.core.tasks import goal_levels


def staged_reward_max(num_cubes: int = g.NUM_CUBES) -> float:
    """The staged reward on success for ``num_cubes`` cubes (2 N + 3); ``staged_reward`` divided
    by it lies in [0, 1]."""
    return 2.0 * num_cubes + 3.0


STAGED_REWARD_MAX = staged_reward_max()
"""The 3-cube scene's (9.0)."""

NO_CUBE = -1
"""What :func:`next_cube` returns for an episode whose every goal relation holds."""


def next_cube(goal_supports: np.ndarray, satisfied: np.ndarray, levels: Optional[np.ndarray] = None) -> np.ndarray:
    """The first cube in goal order whose goal relation does not hold.

    Args:
        goal_supports: (..., N) int target support code per cube (``policies.core.scene``).
        satisfied: (..., N) bool, whether each cube's goal relation holds.
        levels: (..., N) int level of each cube in its goal tower (:func:`policies.core.tasks.goal_levels`);
            computed from ``goal_supports`` when not given.

    Returns:
        (...,) int64 cube index, ``NO_CUBE`` (-1) where every goal holds. Lower levels come
        first (a tower is built bottom-up), then lower cube indices.
    """
    goal = np.asarray(goal_supports, dtype=np.int64)
    if levels is None:
        levels = np.apply_along_axis(goal_levels, -1, goal) if goal.size else np.zeros_like(goal)
    needs = ~np.asarray(satisfied, dtype=bool) & (goal != scene_of(goal.shape[-1]).any)
    rank = np.where(needs, np.asarray(levels, dtype=np.int64), np.iinfo(np.int64).max)
    cube = rank.argmin(-1)  # the first index among equal ranks
    return np.where(needs.any(-1), cube, NO_CUBE)


def goal_target(goal_code: np.ndarray, cube: np.ndarray, cube_pos: np.ndarray) -> np.ndarray:
    """Where cube ``cube``, with goal support ``goal_code``, must end up.

    Args:
        goal_code: (B,) int goal support code of the cube.
        cube: (B,) int index of the cube (0..N-1).
        cube_pos: (B, N, 3) cube centres in the table frame (m).

    Returns:
        (B, 3) float64 target centre (m): on a cube, one cube height above that cube's centre; in
        a slot, the slot's centre at resting height on the bin floor; otherwise (on the table, or
        no requirement) where the cube lies, at resting height on the table.
    """
    rows = np.arange(len(cube))
    target = cube_pos[rows, cube].copy()
    target[:, 2] = g.CUBE_HALF_SIZE
    scene = scene_of(cube_pos.shape[1])
    first_slot = scene.in_slot(0)
    on_cube = (scene.on_cube(0) <= goal_code) & (goal_code < first_slot)
    below = np.clip(goal_code - scene.on_cube(0), 0, scene.num_cubes - 1)
    target[on_cube] = cube_pos[rows, below][on_cube] + [0, 0, 2 * g.CUBE_HALF_SIZE]
    in_slot = (first_slot <= goal_code) & (goal_code < scene.any)
    slot = np.clip(goal_code - first_slot, 0, scene.num_slots - 1)
    slot_xy = np.asarray(g.slots_xy(scene.num_slots), dtype=np.float64)[slot]
    target[in_slot, :2] = slot_xy[in_slot]
    target[in_slot, 2] = g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE
    return target


def staged_reward(
    cube_pos: np.ndarray,
    tcp_pos: np.ndarray,
    goal_supports: np.ndarray,
    satisfied: np.ndarray,
    grasped: np.ndarray,
    success: np.ndarray,
    levels: Optional[np.ndarray] = None,
) -> np.ndarray:
    """The staged reward (see the module docstring), for one episode or a batch.

    Args:
        cube_pos: (..., N, 3) cube centres in the table frame (m).
        tcp_pos: (..., 3) TCP (grip site) position in the table frame (m).
        goal_supports: (..., N) int target support code per cube.
        satisfied: (..., N) bool, whether each cube's goal relation holds
            (``geometry.goal_satisfied``).
        grasped: (..., N) bool, whether the robot grasps each cube.
        success: (...) bool, the task's success (relations, nothing grasped, cubes static).
        levels: (..., N) goal-tower levels, if the caller has them (see :func:`next_cube`).

    Returns:
        (...) float64 reward in [0, ``staged_reward_max(N)``].
    """
    pos = np.asarray(cube_pos, dtype=np.float64)
    batch, n = pos.shape[:-2], pos.shape[-2]
    pos = pos.reshape(-1, n, 3)
    tcp = np.asarray(tcp_pos, dtype=np.float64).reshape(-1, 3)
    goal = np.asarray(goal_supports, dtype=np.int64).reshape(-1, n)
    met = np.asarray(satisfied, dtype=bool).reshape(-1, n)
    held = np.asarray(grasped, dtype=bool).reshape(-1, n)
    done = np.asarray(success, dtype=bool).reshape(-1)
    lv = None if levels is None else np.asarray(levels, dtype=np.int64).reshape(-1, n)

    cube = next_cube(goal, met, lv)
    pending = cube != NO_CUBE
    cube = np.where(pending, cube, 0)  # any index: the terms below are masked out
    rows = np.arange(len(cube))
    here = pos[rows, cube]
    target = goal_target(goal[rows, cube], cube, pos)
    reach = 1 - np.tanh(5 * np.linalg.norm(tcp - here, axis=-1))
    carry = 1 - np.tanh(5 * np.linalg.norm(target - here, axis=-1))
    holding = pending & held[rows, cube]

    reward = 2.0 * met.sum(-1)
    reward = np.where(pending, reward + reach, reward)
    reward = np.where(holding, reward + (1 + carry), reward)  # grasp + carry
    reward = np.where(done, staged_reward_max(n), reward)
    return reward.reshape(batch)
