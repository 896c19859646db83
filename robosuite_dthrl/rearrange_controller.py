"""The rearrangement family's robosuite primitive controller (``DTHRL-Rearrange-v0``,
``backend="robosuite"``) over the robosuite task ``RearrangeCubes``.

The robosuite side is :class:`~robosuite_dthrl.controller.RobosuitePrimitiveController` (its IK on
MuJoCo's site Jacobian, joint targets, the lean inner loop, the perception cameras); the family's
side is the shared :class:`~policies.primitives.rearrange_waypoints.RearrangeWaypointsMixin`,
the same as in ManiSkill (vocabulary, support codes from the live poses, preconditions from
``rearrange.inapplicable_reason``, ``put_down``'s reachable spot, the full release, the travel
height). This module reads the live scene for it (``_scene``) and picks the episode of a seed.

Observation: ``state="true"``: ``rearrange_observation.Camera`` in its ``true`` setting, built from
MuJoCo's poses. ``state="camera"`` (the family's default) raises
``rearrange_env.NotWrittenYetError``: the camera estimate is not written for robosuite yet. Its
input is there: ``capture_rgbd()`` renders the perception cameras' RGB-D frames
(``policies.primitives.perception.RGBDFrame``) of this scene, as for the stacking tasks.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from policies.core.macro_actions import PLACE_AT, PUT_DOWN
from policies.core.rearrange import RearrangeEpisode, RearrangeTask, load_structure
from policies.core.rearrange_env import NotWrittenYetError, rearrange_failure_probs
from policies.core.rearrange_observation import Camera, checked_setting
from policies.core.rearrange_scene import support_codes
from policies.primitives.rearrange_waypoints import RearrangeWaypointsMixin
from policies.primitives.waypoints import WaypointPrimitiveController
from robosuite_dthrl.controller import RobosuitePrimitiveController


class RobosuiteRearrangeController(RearrangeWaypointsMixin, RobosuitePrimitiveController):
    """Primitive controller of the rearrangement family over robosuite's ``RearrangeCubes``.

    Args: task (a :class:`~policies.core.rearrange.RearrangeTask`); state ("true"; "camera"
    raises ``NotWrittenYetError``), perception (the observation's noise grade: checked, and
    unused while the state is true); failure_probs (per primitive; ``place_in``'s rate is read as
    ``place_at``'s); structure (a structure file or episode: every reset starts there); render,
    budgets (``place_at`` defaults to ``put_down``'s), approach, control, and robosuite keyword
    arguments as :class:`~robosuite_dthrl.controller.RobosuitePrimitiveController`.
    """

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, **kwargs: Any):
        checked_setting(state, perception)
        if state != "true":
            raise NotWrittenYetError(
                "DTHRL-Rearrange-v0 on robosuite has no camera estimate yet (issue 49: it is being written); "
                "pass state='true' (the true state, a reference setting) or use backend='symbolic'")
        if record:
            raise NotWrittenYetError("recording rearrangement episodes in robosuite's format is not written yet")
        budgets = {PLACE_AT: {**WaypointPrimitiveController.STEP_BUDGETS, **(budgets or {})}[PUT_DOWN], **(budgets or {})}
        super().__init__(task, render=render, budgets=budgets, **kwargs)
        self.failure_probs = rearrange_failure_probs(failure_probs)
        self.state_setting, self.observation_perception = state, perception
        if isinstance(structure, str):
            structure = load_structure(structure)
        self.structure = None if structure is None else task.checked_episode(structure)
        self.episode: Optional[RearrangeEpisode] = None
        self.goal: tuple[int, ...] = ()
        self.camera = Camera(task.num_cubes, task.num_places, "true")
        self._scene_cache: Optional[tuple[tuple, dict]] = None
        self._resets = 0
        self._reachable: dict[tuple, bool] = {}

    def _task_kwargs(self, task) -> dict:
        return {"num_cubes": task.num_cubes, "num_places": task.num_places}

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        """The episode of ``seed`` (the symbolic backend's: ``task.sample_episode`` from
        ``default_rng([seed, 0])``), ``options["episode_config"]`` or the structure given."""
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31))
        options = dict(options or {})
        episode = options.get("episode_config")
        if episode is not None:
            episode = self.task.checked_episode(episode)
        else:
            episode = self.structure or self.task.sample_episode(np.random.default_rng([seed, 0]))
        options["episode_config"] = episode.to_dict()
        self.episode, self.goal = episode, episode.goal_supports
        self.camera = Camera(self.task.num_cubes, self.task.num_places, "true")
        self._scene_cache = None
        self._resets += 1
        self._reachable = {}  # put-down spot -> reachable (``_put_down_xy``)
        return super().reset(seed=seed, options=options)

    def _scene(self) -> dict:
        """The live scene, read once per (reset, control step): the mixin's dict
        (``rearrange_waypoints`` module docstring), from MuJoCo's state."""
        env = self.env
        key = (self._resets, env.timestep)
        if self._scene_cache is None or self._scene_cache[0] != key:
            pos = env.cube_positions()
            yaw4 = 4.0 * env.cube_yaws()
            yaw = np.arctan2(np.sin(yaw4), np.cos(yaw4)) / 4.0
            grasped = env.cube_grasped()
            held = int(np.flatnonzero(grasped)[0]) if grasped.any() else -1
            supports = support_codes(pos, grasped, self.task.num_places)
            tcp = env.tcp_position()
            opening = env.gripper_opening()
            obs = self.camera.observe(supports, pos, yaw, tcp, opening, held, self.goal)
            self._scene_cache = (key, dict(pos=pos, yaw=yaw, tcp=tcp, opening=opening, held=held,
                                           supports=supports, obs=obs, frame=self.camera.last))
        return self._scene_cache[1]
