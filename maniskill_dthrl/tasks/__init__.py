"""ManiSkill3 tasks of DT-HRL, registered with ManiSkill's ``register_env`` on import."""

from maniskill_dthrl.tasks.spatial_sort import SpatialSortEnv
from maniskill_dthrl.tasks.stack_cube_sequence import StackCubeSequenceEnv

__all__ = ["SpatialSortEnv", "StackCubeSequenceEnv"]
