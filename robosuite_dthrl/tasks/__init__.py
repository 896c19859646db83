"""The DT-HRL tasks as robosuite environments: ``StackCubeSequence``, ``SpatialSort`` and the
rearrangement family's ``RearrangeCubes``, one file per task over the shared base env
:class:`~robosuite_dthrl.tasks.base.RobosuiteTabletopEnv`.

Importing this package registers them in robosuite's registry (robosuite registers every
``ManipulationEnv`` subclass by class name), so that

    import robosuite, robosuite_dthrl
    env = robosuite.make("SpatialSort", robots="Panda", has_renderer=False, use_camera_obs=False)

works like any robosuite environment.
"""

from robosuite_dthrl.tasks.base import (
    PANDA_MOUNT_HEIGHT,
    PERCEPTION_CAMERA_NAMES,
    TABLE_TOP_Z,
    OpenTopBin,
    RobosuiteTabletopEnv,
)
from robosuite_dthrl.tasks.rearrange_cubes import RearrangeCubes
from robosuite_dthrl.tasks.spatial_sort import SpatialSort
from robosuite_dthrl.tasks.stack_cube_sequence import StackCubeSequence

__all__ = [
    "PANDA_MOUNT_HEIGHT",
    "PERCEPTION_CAMERA_NAMES",
    "TABLE_TOP_Z",
    "OpenTopBin",
    "RearrangeCubes",
    "RobosuiteTabletopEnv",
    "SpatialSort",
    "StackCubeSequence",
]
