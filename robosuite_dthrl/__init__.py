"""robosuite (MuJoCo) backend of DT-HRL.

Importing it registers ``StackCubeSequence``, ``SpatialSort`` and ``RearrangeCubes`` in robosuite's
registry, the low-level gymnasium ids ``RobosuiteStackCubeSequence-v0`` / ``RobosuiteSpatialSort-v0``
/ ``RobosuiteRearrangeCubes-v0`` and the hierarchical ids (via ``policies``).
"""

import gymnasium as gym

import policies  # noqa: F401  (registers the hierarchical gym ids; sets MUJOCO_GL to EGL by default)
from robosuite_dthrl.tasks import RearrangeCubes, RobosuiteTabletopEnv, SpatialSort, StackCubeSequence

for _name in ("StackCubeSequence", "SpatialSort", "RearrangeCubes"):
    if f"Robosuite{_name}-v0" not in gym.registry:
        gym.register(id=f"Robosuite{_name}-v0", entry_point="robosuite_dthrl.gym_env:RobosuiteGymEnv", kwargs={"env_name": _name})

__all__ = ["RearrangeCubes", "RobosuiteTabletopEnv", "SpatialSort", "StackCubeSequence"]
