"""The task logic of the ManiSkill tasks in batched torch: one code path for the CPU and the GPU
simulation.

Everything ``evaluate()``, the dense reward and the episode initialisation compute is here, as
functions of ``(num_envs, ...)`` tensors on any device, with no simulator call: the env reads its
simulator into tensors and hands them over, and a test can drive the very same functions with the
CPU simulation's tensors, or with many of them stacked into one batch (ManiSkill's CPU backend has
one sub-scene per process). The relation predicates and the goal test are
``policies.core.geometry``'s, which run on NumPy and torch alike; the staged reward is
``policies.core.reward.staged_reward`` written in torch (checked against it in
``tests/test_maniskill_batched.py``).

Units: metres, radians, seconds; poses are (x, y, z, qw, qx, qy, qz) in the table frame.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Sequence

import numpy as np
import torch
from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix

from policies.core import geometry as g
from policies.core.reward import NO_CUBE, staged_reward_max
from policies.core.scene import scene_of
from policies.core.tasks import EpisodeConfig, goal_levels

GRASP_MIN_FORCE = 0.5
"""N: the least push of each finger on a grasped cube (ManiSkill's ``Panda.is_grasping``)."""
GRASP_MAX_ANGLE = math.radians(85)
"""The largest angle between a finger's closing direction and its push on a grasped cube."""
GRASP_MIN_COSINE = math.cos(GRASP_MAX_ANGLE)


# ---- episode initialisation --------------------------------------------------------------------
def quat_about_z(yaw: torch.Tensor) -> torch.Tensor:
    """(...,) yaw (rad) -> (..., 4) quaternions (w, x, y, z) of that turn about z."""
    zero = torch.zeros_like(yaw)
    return torch.stack([torch.cos(yaw / 2), zero, zero, torch.sin(yaw / 2)], -1)


def episode_tensors(configs: Sequence[EpisodeConfig], device) -> dict[str, torch.Tensor]:
    """The per-episode tensors of ``b`` sampled episodes (what ``_initialize_episode`` writes).

    Returns:
        ``cube_xyz`` (b, N, 3) float32 cube centres; ``cube_quat`` (b, N, 4) float32 yaw-only
        orientations (computed in float64 and rounded once, as the scenes have always been set);
        ``slot_containers`` (b, S) long bin code per slot; ``goal_supports`` (b, N) long target
        support per cube; ``goal_levels`` (b, N) long level of each cube in its goal tower.
    """
    goals = np.stack([c.goal_supports() for c in configs])
    as_tensor = lambda a, dtype: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)
    return {
        "cube_xyz": as_tensor(np.stack([c.cube_xyz for c in configs]), torch.float32),
        "cube_quat": quat_about_z(as_tensor(np.stack([c.cube_yaw for c in configs]), torch.float64)).float(),
        "slot_containers": as_tensor(np.stack([c.slot_containers for c in configs]), torch.long),
        "goal_supports": as_tensor(goals, torch.long),
        "goal_levels": as_tensor(np.stack([goal_levels(goal) for goal in goals]), torch.long),
    }


def container_positions(slot_containers: torch.Tensor, codes: torch.Tensor, slot_xy: torch.Tensor,
                        parked_xyz: torch.Tensor) -> torch.Tensor:
    """Where each bin of the pool stands in each episode.

    Args:
        slot_containers: (b, S) long bin code per slot.
        codes: (K,) long the code of each bin of the pool.
        slot_xy: (S, 2) slot centres (m).
        parked_xyz: (K, 3) where each bin waits when its episode does not use it (m).

    Returns:
        (b, K, 3) float: on the table at the centre of the (first) slot holding the bin, else parked.
    """
    placed = slot_containers[:, None, :] == codes[None, :, None]  # (b, K, S)
    slot = placed.int().argmax(-1)  # (b, K): the first slot holding it
    in_slot = torch.cat([slot_xy[slot], torch.zeros_like(slot_xy[slot][..., :1])], -1)
    return torch.where(placed.any(-1)[..., None], in_slot, parked_xyz[None].to(in_slot.dtype))


# ---- evaluation --------------------------------------------------------------------------------
def turn_speeds(quat_before: torch.Tensor, quat_now: torch.Tensor, control_freq: float) -> torch.Tensor:
    """(..., 4), (..., 4) orientations (wxyz) one control step apart -> (...,) turning speed
    (rad/s): the angle between them times the control rate."""
    cosine = (quat_before * quat_now).sum(-1).abs().clamp(max=1.0)
    return 2 * torch.acos(cosine) * control_freq


def cubes_static(pose_before: torch.Tensor, pose_now: torch.Tensor, control_freq: float) -> torch.Tensor:
    """(b, N, 7), (b, N, 7) cube poses one control step apart -> (b, N) bool, whether each cube is
    static: it moved under ``STATIC_LIN_SPEED`` and turned under ``STATIC_ANG_SPEED``.

    From the motion over the step, not PhysX's velocities: its TGS solver reports ~1.5 cm/s for
    the cubes of a tower that does not move at all (unless they sleep, which the tasks disable
    for determinism), and up to ~0.6 rad/s of turning for those of a 6-cube tower."""
    speed = torch.linalg.norm(pose_now[..., :3] - pose_before[..., :3], dim=-1) * control_freq
    turning = turn_speeds(pose_before[..., 3:], pose_now[..., 3:], control_freq)
    return (speed <= g.STATIC_LIN_SPEED) & (turning <= g.STATIC_ANG_SPEED)


def grasped_from_finger_forces(finger_forces: torch.Tensor, finger_quat: torch.Tensor,
                               gripper_opening: torch.Tensor, closed_limit: float) -> torch.Tensor:
    """Which cube each robot grasps, by ManiSkill's ``Panda.is_grasping`` criterion for all cubes
    at once: both fingers push on the cube with at least ``GRASP_MIN_FORCE``, within
    ``GRASP_MAX_ANGLE`` of their closing direction, and the fingers are closer than ``closed_limit``
    (contact forces are the last physics step's, so right after a reset they may still show the
    previous episode's grasp; fingers opened wider than a cube rule that out).

    Args:
        finger_forces: (2 fingers, b, N cubes, 3) contact force of each finger on each cube (N).
        finger_quat: (b, 2, 4) the fingers' orientations (wxyz).
        gripper_opening: (b,) distance between the fingers (m).
        closed_limit: opening (m) at or above which nothing counts as grasped.

    Returns:
        (b, N) bool.
    """
    finger_rot = quaternion_to_matrix(finger_quat)  # (b, 2, 3, 3)
    closing_dirs = torch.stack([finger_rot[:, 0, :, 1], -finger_rot[:, 1, :, 1]])[:, :, None, :]  # (2, b, 1, 3)
    magnitude = torch.linalg.norm(finger_forces, dim=-1)
    cosine = (finger_forces * closing_dirs).sum(-1) / magnitude.clamp_min(1e-9)
    pushing = (magnitude >= GRASP_MIN_FORCE) & (cosine >= GRASP_MIN_COSINE)
    return pushing.all(0) & (gripper_opening < closed_limit)[:, None]


def evaluate(cube_pose: torch.Tensor, cube_pose_before: torch.Tensor, relations: torch.Tensor,
             grasped: torch.Tensor, goal_onehot: torch.Tensor, control_freq: float) -> dict[str, torch.Tensor]:
    """The tasks' ``evaluate()`` from the scene's tensors.

    Args:
        cube_pose: (b, N, 7) cube poses now; ``cube_pose_before`` the same one control step ago.
        relations: (b, N, 2N + 2) bool support relations (``geometry.relation_matrix``).
        grasped: (b, N) bool, whether the robot grasps each cube.
        goal_onehot: (b, N, 2N + 2) float one-hot target support per cube.
        control_freq: control steps per second.

    Returns:
        ``success`` (b,) bool: every goal relation holds, no cube is grasped, every cube is static;
        ``fail`` (b,) bool: a cube is lost for good (``geometry.cubes_lost``: off the table or out
        of the robot's reach); ``cube_pos`` (b, N, 3); ``goals_satisfied`` (b,) long;
        ``cube_satisfied``, ``cube_grasped``, ``cube_lost`` (b, N) bool; ``cubes_static`` (b,) bool.
    """
    pos = cube_pose[..., :3]
    satisfied = g.goal_satisfied(relations, goal_onehot)
    static = cubes_static(cube_pose_before, cube_pose, control_freq)
    lost = g.cubes_lost(pos)
    return {
        "success": satisfied.all(-1) & ~grasped.any(-1) & static.all(-1),
        "fail": lost.any(-1),
        "cube_pos": pos,
        "goals_satisfied": satisfied.sum(-1),
        "cube_satisfied": satisfied,
        "cube_grasped": grasped,
        "cube_lost": lost,
        "cubes_static": static.all(-1),
    }


# ---- the staged reward (policies.core.reward, in torch) ----------------------------------------
@lru_cache(maxsize=None)
def _goal_constants(num_cubes: int, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """((S, 2) slot centres, (3,) one cube height up) of a scene size, made once per device
    rather than copied to it at every step."""
    slot_xy = torch.tensor(g.slots_xy(scene_of(num_cubes).num_slots), dtype=dtype, device=device)
    return slot_xy, torch.tensor([0.0, 0.0, 2 * g.CUBE_HALF_SIZE], dtype=dtype, device=device)


def next_cube(goal_supports: torch.Tensor, satisfied: torch.Tensor, levels: torch.Tensor) -> torch.Tensor:
    """(b, N) goals, (b, N) bool met, (b, N) goal-tower levels -> (b,) long index of the first
    cube in goal order (lowest level, then lowest index) whose goal does not hold; ``NO_CUBE``
    where every goal holds. ``policies.core.reward.next_cube``."""
    needs = ~satisfied & (goal_supports != scene_of(goal_supports.shape[-1]).any)
    rank = torch.where(needs, levels, torch.iinfo(torch.long).max)
    return torch.where(needs.any(-1), rank.argmin(-1), NO_CUBE)  # argmin: the first of equal ranks


def goal_target(goal_code: torch.Tensor, cube: torch.Tensor, cube_pos: torch.Tensor) -> torch.Tensor:
    """(b,) goal code of cube ``cube`` (b,), cube centres (b, N, 3) -> (b, 3) where that cube must
    end up: one cube height above the cube it goes on; the slot's centre on the bin floor; else
    where it lies, at resting height on the table. ``policies.core.reward.goal_target``."""
    scene = scene_of(cube_pos.shape[1])
    rows = torch.arange(len(cube), device=cube.device)
    here = cube_pos[rows, cube]
    on_table = torch.cat([here[:, :2], torch.full_like(here[:, 2:], g.CUBE_HALF_SIZE)], -1)
    first_slot = scene.in_slot(0)
    slot_xy, one_cube_up = _goal_constants(scene.num_cubes, cube_pos.dtype, cube_pos.device)
    below = (goal_code - scene.on_cube(0)).clamp(0, scene.num_cubes - 1)
    on_cube = cube_pos[rows, below] + one_cube_up
    slot = (goal_code - first_slot).clamp(0, scene.num_slots - 1)
    in_slot = torch.cat([slot_xy[slot], torch.full_like(here[:, 2:], g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE)], -1)
    goes_on_cube = ((scene.on_cube(0) <= goal_code) & (goal_code < first_slot))[:, None]
    goes_in_slot = ((first_slot <= goal_code) & (goal_code < scene.any))[:, None]
    return torch.where(goes_on_cube, on_cube, torch.where(goes_in_slot, in_slot, on_table))


def staged_reward(cube_pos: torch.Tensor, tcp_pos: torch.Tensor, goal_supports: torch.Tensor,
                  satisfied: torch.Tensor, grasped: torch.Tensor, success: torch.Tensor,
                  levels: torch.Tensor) -> torch.Tensor:
    """The staged reward of ``policies.core.reward`` (see there), batched in torch.

    Args:
        cube_pos: (b, N, 3) cube centres (m); tcp_pos: (b, 3) TCP position (m).
        goal_supports: (b, N) long target support per cube; levels: (b, N) long goal-tower levels.
        satisfied, grasped: (b, N) bool; success: (b,) bool.

    Returns:
        (b,) reward in [0, 2 N + 3], in ``cube_pos``'s dtype: 2 per met goal relation, then for the
        next cube in goal order reach ``1 - tanh(5 d)``, grasp 1 and carry ``1 - tanh(5 d)``;
        2 N + 3 on success.
    """
    cube = next_cube(goal_supports, satisfied, levels)
    pending = cube != NO_CUBE
    cube = torch.where(pending, cube, 0)  # any index: the terms below are masked out
    rows = torch.arange(len(cube), device=cube.device)
    here = cube_pos[rows, cube]
    target = goal_target(goal_supports[rows, cube], cube, cube_pos)
    reach = 1 - torch.tanh(5 * torch.linalg.norm(tcp_pos - here, dim=-1))
    carry = 1 - torch.tanh(5 * torch.linalg.norm(target - here, dim=-1))
    holding = pending & grasped[rows, cube]
    reward = 2.0 * satisfied.sum(-1).to(cube_pos.dtype)
    reward = torch.where(pending, reward + reach, reward)
    reward = torch.where(holding, reward + (1 + carry), reward)  # grasp + carry
    return torch.where(success, staged_reward_max(cube_pos.shape[1]), reward)
