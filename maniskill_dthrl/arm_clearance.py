"""Collision checks of Panda arm configurations against the cubes, with ManiSkill's own motion
planner (mplib 0.1.1, installed with ManiSkill).

The waypoint primitives move the TCP along straight Cartesian segments and solve inverse
kinematics at knots; nothing there looks at the arm's links. Beside a tall tower that is not
enough: at seed 1125 with 10 cubes, a pick at (0.149, -0.1), just behind a 5-cube tower at
(0.037, 0), put the forearm (``panda_link5``) through the tower's top cube while the hand stood at
the vertical grasp, and the tower fell. :class:`ArmClearance` holds mplib's model of the robot
(its URDF and SRDF, so the links' convex collision meshes and the self-collision pairs ManiSkill
ships) and the cubes as exact boxes (FCL ``Box`` objects), and answers which links of a joint
configuration touch which cube. One check costs about a millisecond or two on one core; the
controller asks only when a tall tower stands near its target
(``rearrange_controller.ManiSkillRearrangeController``).
"""

from __future__ import annotations

from typing import Iterable

import mplib
import numpy as np
from mplib.pymp.collision_detection import fcl

from policies.core import geometry as g

CUBE_OBJECT_PREFIX = "cube"
"""Name of cube ``i``'s collision object in mplib's planning world: ``cube{i}``."""


class ArmClearance:
    """mplib's collision model of the robot among the cubes.

    Args:
        urdf_path: the robot's URDF (ManiSkill's ``agent.urdf_path``); its SRDF (same stem) gives
            the pairs of links that may touch each other.
        base_xyz: (3,) the robot base's position in the table frame (m); the base is not rotated.
        margin: m added to each cube's side, so that a link passing closer than half of it counts
            as a collision too (the arm lags its targets by millimetres, and contact starts at
            ManiSkill's 5 mm contact offset).
    """

    def __init__(self, urdf_path: str, base_xyz=g.ROBOT_BASE_XYZ, margin: float = 0.01):
        self.planner = mplib.Planner(urdf=urdf_path, srdf=urdf_path.replace(".urdf", ".srdf"),
                                     move_group="panda_hand_tcp")
        self.base = np.asarray(base_xyz, dtype=np.float64)
        self.margin = float(margin)
        self._objects: list[str] = []
        self.checks = 0
        """How many configurations ``collisions`` has checked (for the report of its cost)."""

    def set_cubes(self, poses: np.ndarray, ignore: Iterable[int] = ()) -> None:
        """The obstacles: (N, 7) cube poses (position m in the table frame, quaternion wxyz), all
        but the cubes in ``ignore`` (e.g. the one the hand is about to grasp)."""
        for name in self._objects:
            self.planner.remove_normal_object(name)
        self._objects = []
        side = 2 * g.CUBE_HALF_SIZE + self.margin
        skip = set(ignore)
        for i, pose in enumerate(np.asarray(poses, dtype=np.float64)):
            if i in skip:
                continue
            name = f"{CUBE_OBJECT_PREFIX}{i}"
            box = fcl.CollisionObject(fcl.Box(side, side, side), pose[:3] - self.base, pose[3:7])
            self.planner.set_normal_object(name, box)
            self._objects.append(name)

    def collisions(self, qpos: np.ndarray) -> list[tuple[str, str]]:
        """(robot link, cube object) pairs in contact at the robot's joint positions ``qpos``
        ((9,): the 7 arm joints (rad), then the 2 fingers (m)); empty when clear."""
        self.checks += 1
        results = self.planner.check_for_env_collision(qpos=np.asarray(qpos, dtype=np.float64))
        return [(r.link_name1, r.link_name2) if r.object_name1 == "robot" else (r.link_name2, r.link_name1)
                for r in results]
