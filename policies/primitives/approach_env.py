"""The training env of the learned approach primitive (gym id ``DTHRL-Approach-v0``).

One episode is one reach: the TCP starts where the previous reach left it (or at the robot's rest
pose in a new scene), a target is drawn from ``approach.TARGET_BOX``, and the policy moves the TCP
there with ``approach`` actions through the backend's own controller, the same control step the
pick primitive uses (ManiSkill's ``pd_ee_pose`` by default; robosuite's OSC works too). Observation,
action, reward and success are those of :mod:`policies.primitives.approach`. The wrist turns to a random
grasp yaw on the way, as it does in the pick primitive.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np

from policies.core.controller import make_controller
from policies.core.tasks import get_task
from policies.primitives import approach as ap


class ApproachEnv(gym.Env):
    """Reach random targets with the real arm in a real scene.

    Args:
        backend: simulator backend ("maniskill" or "robosuite").
        task: the task whose scene (table, cubes) is loaded.
        scene_every: reaches per scene; then a new scene (and the rest pose) is set up.
        random_start: start every reach from a random point (moved there by the scripted segment,
            not counted), independent of the previous one: for evaluation.
        max_steps: control steps per reach (truncation).
    """

    metadata = {"render_modes": []}

    def __init__(self, backend: str = "maniskill", task: str = "stack", scene_every: int = 20,
                 random_start: bool = False, max_steps: int = ap.MAX_REACH_STEPS):
        extra = {"exact_resets": False} if backend == "maniskill" else {}  # a reach needs no exact scene
        self.controller = make_controller(backend, get_task(task), **extra)
        self.backend = backend
        self.scene_every = scene_every
        self.random_start = random_start
        self.max_steps = max_steps
        bound = 4.0  # the workspace is ~[-1.1, 1] in observation units
        self.observation_space = gym.spaces.Box(-bound, bound, shape=(6,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self._reaches_in_scene: Optional[int] = None
        self.target = np.zeros(3)
        self._yaw = self._goal_yaw = 0.0
        self._steps = 0
        self._distance = 0.0

    @property
    def tcp(self) -> np.ndarray:
        return self.controller.tcp_position()

    def _observation(self) -> np.ndarray:
        return ap.approach_observation(self.tcp, self.target)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = options or {}
        new_scene = options.get("new_scene") or self._reaches_in_scene is None or self._reaches_in_scene >= self.scene_every
        if new_scene:
            self.controller.reset(seed=int(self._rng.integers(2**31)))
            self._reaches_in_scene = 0
        self._reaches_in_scene += 1
        rest_yaw = self.controller.rest_yaw
        if self.random_start:
            self.controller.reach(ap.sample_target(self._rng), rest_yaw, steps=2 * self.max_steps)
        self.target = ap.sample_target(self._rng)
        self._yaw = self.controller._tcp_yaw()
        self._goal_yaw = rest_yaw + self._rng.uniform(-np.pi / 4, np.pi / 4)
        self._steps = 0
        self._distance = float(np.linalg.norm(self.tcp - self.target))
        self.controller.set_step_budget(self.max_steps)
        return self._observation(), {"distance": self._distance}

    def step(self, action):
        self._yaw = self.controller.turn_wrist(self._yaw, self._goal_yaw)
        self.controller.approach_step(np.asarray(action, dtype=np.float64), self._yaw)
        self._steps += 1
        tcp = self.tcp
        distance = float(np.linalg.norm(tcp - self.target))
        gripper_open = self.controller.gripper_open()
        reached = ap.is_reached(tcp, self.target, gripper_open)
        reward = ap.approach_reward(self._distance, distance, gripper_open, reached)
        self._distance = distance
        truncated = not reached and self._steps >= self.max_steps
        info: dict[str, Any] = {"reached": reached, "distance": distance, "is_success": reached}
        return self._observation(), reward, reached, truncated, info

    def scripted_reach(self) -> tuple[bool, int, float]:
        """The scripted segment to this reach's target instead of the policy: (reached, control
        steps, final distance in m)."""
        steps = self.controller.reach(self.target, self._goal_yaw, steps=self.max_steps)
        distance = float(np.linalg.norm(self.tcp - self.target))
        return distance <= ap.REACH_TOL, steps, distance

    def close(self):
        self.controller.close()
