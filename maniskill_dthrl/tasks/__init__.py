"""ManiSkill3 tasks of DT-HRL, registered with ManiSkill's ``register_env`` on import."""

from .spatial_sort import SpatialSortEnv
from .stack_cube_sequence import StackCubeSequenceEnv

__all__ = ["SpatialSortEnv", "StackCubeSequenceEnv"]
