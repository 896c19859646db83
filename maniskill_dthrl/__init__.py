"""ManiSkill3 (SAPIEN) backend of DT-HRL.

Importing it registers ``StackCubeSequence-v1`` and ``SpatialSort-v1`` with ManiSkill (and so
with Gymnasium), and the hierarchical ids ``DTHRL-Stack-v0`` / ``DTHRL-Sort-v0`` via ``policies``.
"""

import policies  # noqa: F401  (registers the hierarchical gym ids)
from maniskill_dthrl.tasks import ManiSkillTabletopEnv, SpatialSortEnv, StackCubeSequenceEnv

__all__ = ["ManiSkillTabletopEnv", "SpatialSortEnv", "StackCubeSequenceEnv"]
