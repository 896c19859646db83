"""robosuite (MuJoCo) backend of DT-HRL.

Importing it registers ``StackCubeSequence`` and ``SpatialSort`` in robosuite's registry, the
low-level gymnasium ids ``RobosuiteStackCubeSequence-v0`` / ``RobosuiteSpatialSort-v0`` and the
hierarchical ids (via ``policies``).
"""

import os

# Headless by default: EGL needs no display (set MUJOCO_GL yourself to override).
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402

import policies  # noqa: E402,F401  (registers the hierarchical gym ids)

from .tasks import DTHRLTabletopEnv, SpatialSort, StackCubeSequence  # noqa: E402

for _name in ("StackCubeSequence", "SpatialSort"):
    if f"Robosuite{_name}-v0" not in gym.registry:
        gym.register(id=f"Robosuite{_name}-v0", entry_point="robosuite_dthrl.gym_env:RobosuiteGymEnv", kwargs={"env_name": _name})

__all__ = ["DTHRLTabletopEnv", "SpatialSort", "StackCubeSequence"]
