"""ManiSkill3 tasks of DT-HRL, registered with ManiSkill's ``register_env`` on import: one file per
task over the shared base env :class:`~maniskill_dthrl.tasks.common.ManiSkillTabletopEnv`."""

from maniskill_dthrl.tasks.common import ManiSkillTabletopEnv
from maniskill_dthrl.tasks.rearrange_cubes import RearrangeCubesEnv
from maniskill_dthrl.tasks.spatial_sort import SpatialSortEnv
from maniskill_dthrl.tasks.stack_cube_sequence import StackCubeSequenceEnv

__all__ = ["ManiSkillTabletopEnv", "RearrangeCubesEnv", "SpatialSortEnv", "StackCubeSequenceEnv"]
