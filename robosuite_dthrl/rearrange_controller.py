"""The rearrangement family's robosuite primitive controller (``DTHRL-Rearrange-v0``,
``backend="robosuite"``) over the robosuite task ``RearrangeCubes``.

The robosuite side is :class:`~robosuite_dthrl.controller.RobosuitePrimitiveController` (its IK on
MuJoCo's site Jacobian, joint targets, the lean inner loop, the perception cameras); the family's
side is the shared :class:`~policies.primitives.rearrange_waypoints.RearrangeWaypointsMixin`,
the same as in ManiSkill (vocabulary, support codes from the live poses, preconditions from
``rearrange.inapplicable_reason``, ``put_down``'s reachable spot, the full release, the travel
height). This module reads the live scene for it (``_scene``) and picks the episode of a seed.

Observation (``state``): ``"camera"`` (the family's default), the mixin's camera state, as in
ManiSkill: ``capture_rgbd()`` renders the two perception cameras' RGB-D and segmentation frames
(``policies.primitives.perception.RGBDFrame``, MuJoCo's renderer, as for the stacking tasks) at
the reset and after every macro step, and each cube's pose is estimated from its visible top
face. ``"true"``: ``rearrange_observation.Camera`` in its ``true`` setting, built from MuJoCo's
poses (also ``true_state()`` beside the camera's).

Recording: ``record=True`` records every control step in robosuite's ``demo.hdf5`` layout, as the
other robosuite tasks do, and each macro step's record beside it (the action, its control-step
range, success, injected, the cubes it disturbed, the observation given and the true one after it,
the supports, the perception cameras): :class:`~robosuite_dthrl.recording.RearrangeRecorder`;
``robosuite_dthrl.recording.write_demo_file`` writes the episodes taken from it.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from policies.core.controller import PrimitiveResult
from policies.core.rearrange import RearrangeTask, disturbed_cubes
from policies.core.rearrange_observation import checked_setting
from policies.core.rearrange_scene import support_codes
from policies.primitives.rearrange_waypoints import RearrangeWaypointsMixin
from policies.primitives.waypoints import early_stop_or_default
from robosuite_dthrl.controller import RobosuitePrimitiveController
from robosuite_dthrl.recording import RearrangeRecorder


class RobosuiteRearrangeController(RearrangeWaypointsMixin, RobosuitePrimitiveController):
    """Primitive controller of the rearrangement family over robosuite's ``RearrangeCubes``.

    Args: task (a :class:`~policies.core.rearrange.RearrangeTask`); state ("camera": the
    perception cameras' estimate, or "true"), perception (the camera's noise grade: "camera"
    noise-free or a ``SENSOR_NOISE`` grade; unused with the true state); failure_probs (per
    primitive; ``place_in``'s rate is read as ``place_at``'s); structure (a structure file or
    episode: every reset starts there); record (module docstring); render, budgets (``place_at`` defaults to ``put_down``'s),
    approach, control, and robosuite keyword arguments as :class:`~robosuite_dthrl.controller.RobosuitePrimitiveController`.
    """

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, **kwargs: Any):
        noise = checked_setting(state, perception)
        # The family records with its own recorder, not the base's: the base is told of the recording
        # only through early_stop, whose default keeps the full waits when recording.
        kwargs["early_stop"] = early_stop_or_default(kwargs.get("early_stop"), record)
        super().__init__(task, render=render, budgets=self.family_budgets(budgets), **kwargs)
        if record:  # the family's recorder: robosuite's demo layout plus each macro step's record
            self.recorder = RearrangeRecorder(self.env, task.robosuite_name, self.env_kwargs, setting={
                "state": state, "perception": perception, "num_cubes": task.num_cubes, "num_places": task.num_places,
                "vocabulary": [a.name for a in task.vocabulary], "camera": self.perception_camera_metadata()})
        self._init_family(task, state, perception, noise, failure_probs, structure)
        self._resets = 0

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        """The episode of ``seed``, ``options["episode_config"]`` or the structure given
        (``_start_episode``); when recording, the first observation goes into the record."""
        seed, options = self._start_episode(seed, options)
        self._resets += 1
        obs = super().reset(seed=seed, options=options)
        if self.recorder is not None:
            self.recorder.observe(obs, self.true_state(), self.symbolic().supports)
        return obs

    def execute(self, action) -> PrimitiveResult:
        """The shared primitive; when recording, its macro step goes into the recorder's record
        (``RearrangeRecorder``) with the observation after it."""
        if self.recorder is None:
            return super().execute(action)
        macro = self._decode(action)
        before, start = self.symbolic(), self.recorder.num_steps
        result = super().execute(macro)
        after = self.symbolic()
        self.recorder.macro_step(macro.index, start, result.success, result.injected, result.reason,
                                 disturbed_cubes(before, after, macro))
        self.recorder.observe(self.abstract_state(), self.true_state(), after.supports)
        return result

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
            obs = self.truth.observe(supports, pos, yaw, tcp, opening, held, self.goal)
            self._scene_cache = (key, dict(pos=pos, yaw=yaw, tcp=tcp, opening=opening, held=held,
                                           supports=supports, obs=obs, frame=self.truth.last))
        return self._scene_cache[1]
