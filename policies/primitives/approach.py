"""The learned approach primitive: a PPO policy (Stable-Baselines3) that brings the TCP to a point.

The scripted pick primitive approaches its cube along three waypoints (lift to travel height,
travel above the cube, descend to the pre-grasp point 4 cm above it) with straight Cartesian
segments. With ``approach="learned"`` a controller drives the TCP to each of these waypoints with
this policy instead; the grasp itself (the last 4 cm, closing the fingers, lifting) stays
scripted. The waypoints keep the hand above every tower, since the policy sees nothing but its
own TCP and its target.

Everything the policy sees and does is defined here once, for the training env
(:mod:`policies.primitives.approach_env`) and for the controllers of both simulators:

- observation (6,): TCP position and target position, table frame, divided by ``OBS_SCALE``;
- action (4,) in [-1, 1]: TCP position increment (x, y, z) times ``MAX_STEP`` per control step,
  and the gripper (>= 0 open, < 0 closed);
- reward: progress towards the target (+1 per ``MAX_STEP`` of distance gained), a small cost per
  step and per step with the gripper closed, and ``SUCCESS_BONUS`` on reaching it (within
  ``REACH_TOL`` with the gripper open), which ends the episode.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from policies.checkpoints import shipped

OBS_SCALE = 0.25
"""Metres per unit of the observation: the workspace maps to about [-1, 1]."""
MAX_STEP = 0.025
"""TCP increment (m) per control step at |action| = 1: the scripted free-move speed."""
REACH_TOL = 0.004
"""Distance (m) to the target that counts as reached: the scripted waypoint tolerance."""
MAX_REACH_STEPS = 60
"""Control steps one reach may take (the longest workspace diagonal needs ~30)."""
STEP_COST = 0.05
CLOSED_GRIPPER_COST = 0.1
SUCCESS_BONUS = 5.0

TARGET_BOX = ((-0.26, 0.13), (-0.24, 0.24), (0.06, 0.26))
"""Where targets are drawn for training and evaluation (m, table frame): every waypoint of the
pick primitive lies in it (cubes on the table, in bins and on towers; travel heights)."""

SHIPPED_APPROACH = shipped("approach_ppo.zip")
"""The PPO approach policy shipped with the repository (``dthrl train-primitive``)."""

APPROACH_MODES = ("scripted", "learned")


def approach_observation(tcp: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(6,) float32 observation from the (3,) TCP and target positions (m, table frame)."""
    return (np.concatenate([tcp, target]) / OBS_SCALE).astype(np.float32)


def approach_command(tcp: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, bool]:
    """The TCP position to command (m) and whether the gripper is open, for a (4,) action."""
    action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return np.asarray(tcp, dtype=np.float64) + action[:3] * MAX_STEP, bool(action[3] >= 0.0)


def is_reached(tcp: np.ndarray, target: np.ndarray, gripper_open: bool) -> bool:
    """Whether the TCP is within ``REACH_TOL`` of ``target`` with the gripper open."""
    return gripper_open and float(np.linalg.norm(np.asarray(tcp) - target)) <= REACH_TOL


def approach_reward(previous_distance: float, distance: float, gripper_open: bool, reached: bool) -> float:
    """Shaped reward of one control step; distances in metres."""
    reward = (previous_distance - distance) / MAX_STEP - STEP_COST
    if not gripper_open:
        reward -= CLOSED_GRIPPER_COST
    if reached:
        reward += SUCCESS_BONUS
    return float(reward)


def sample_target(rng: np.random.Generator) -> np.ndarray:
    """(3,) target drawn uniformly from ``TARGET_BOX`` (m)."""
    return np.array([rng.uniform(lo, hi) for lo, hi in TARGET_BOX])


class ApproachPolicy:
    """A trained approach policy: (TCP, target) -> action, deterministic.

    Args:
        path: a Stable-Baselines3 PPO ``.zip`` saved by ``dthrl train-primitive``.
    """

    def __init__(self, path: str = SHIPPED_APPROACH):
        if not os.path.isfile(path):
            raise FileNotFoundError(f"no approach policy at {path!r}; train one with `dthrl train-primitive`")
        from stable_baselines3 import PPO

        self.path = path
        self.model = PPO.load(path, device="cpu")
        obs_shape = self.model.observation_space.shape
        act_shape = self.model.action_space.shape
        if obs_shape != (6,) or act_shape != (4,):
            raise ValueError(f"{path!r} is not an approach policy: observation {obs_shape}, action {act_shape}; want (6,), (4,)")

    def act(self, tcp: np.ndarray, target: np.ndarray) -> np.ndarray:
        """(4,) action for the TCP at ``tcp`` heading to ``target`` (m, table frame)."""
        action, _ = self.model.predict(approach_observation(tcp, target), deterministic=True)
        return np.asarray(action, dtype=np.float64)


def load_approach(approach: Optional[str]) -> Optional[ApproachPolicy]:
    """``None``/"scripted" -> None (the scripted approach); "learned" -> the shipped policy;
    any other string -> the policy saved at that path."""
    if approach is None or approach == "scripted":
        return None
    return ApproachPolicy(SHIPPED_APPROACH if approach == "learned" else approach)
