"""robosuite (MuJoCo) backend of DT-HRL.

Importing it registers ``StackCubeSequence`` and ``SpatialSort`` in robosuite's registry, and the
hierarchical gym ids (via ``policies``).
"""

import os

# Headless by default: EGL needs no display (set MUJOCO_GL yourself to override).
os.environ.setdefault("MUJOCO_GL", "egl")

import policies  # noqa: E402,F401  (registers the hierarchical gym ids)

from .tasks import DTHRLTabletopEnv, SpatialSort, StackCubeSequence  # noqa: E402

__all__ = ["DTHRLTabletopEnv", "SpatialSort", "StackCubeSequence"]
