"""The rearrangement family's ManiSkill primitive controller (``DTHRL-Rearrange-v0``,
``backend="maniskill"``) over ``RearrangeCubes-v1``.

The primitives are the shared waypoint primitives (``policies.primitives.waypoints``) run by the
ManiSkill controller (:class:`~maniskill_dthrl.controller.ManiSkillPrimitiveController`: IK, joint
targets, the lean inner loop); this subclass supplies the family's side: its vocabulary
(pick(i), place_on(j), place_at(k), put_down), its support codes read from the live scene
(``tasks.rearrange_cubes.support_codes``), its preconditions (``rearrange.inapplicable_reason``),
``put_down`` at the nearest free ``TABLE_SPOTS_XY`` spot, and the family's observation.

Observation: ``state="true"`` only, for now: the (REARRANGE_STATE_DIM,) observation of
``rearrange_observation.Camera`` in its ``true`` setting, built from the simulator's poses. The
camera estimate (occlusion in towers, the RGB-D perception) is not written for ManiSkill yet;
``state="camera"`` (the family's default) raises ``rearrange_env.NotWrittenYetError`` (a
``NotImplementedError`` and a ``BackendNotAvailableError``) saying so.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from maniskill_dthrl.controller import ManiSkillPrimitiveController
from maniskill_dthrl.tasks.common import yaw_from_quat_wxyz
from maniskill_dthrl.tasks.rearrange_cubes import support_codes
from policies.core.macro_actions import PLACE_AT, PUT_DOWN
from policies.core.rearrange import (
    RearrangeEpisode,
    RearrangeTask,
    load_structure,
)
from policies.core.rearrange_env import NotWrittenYetError, rearrange_failure_probs
from policies.core.rearrange_observation import Camera, checked_setting
from policies.primitives.rearrange_waypoints import (  # noqa: F401 (the constants: this module's names before)
    MAX_TRAVEL_Z,
    PUT_DOWN_FREE_RADIUS,
    RearrangeWaypointsMixin,
)
from policies.primitives.waypoints import WaypointPrimitiveController


class ManiSkillRearrangeController(RearrangeWaypointsMixin, ManiSkillPrimitiveController):
    """Primitive controller of the rearrangement family over ``RearrangeCubes-v1``.

    Args: task (a :class:`~policies.core.rearrange.RearrangeTask`); state ("true"; "camera"
    raises ``NotWrittenYetError``), perception (checked, and unused while the state is true);
    failure_probs (per primitive; ``place_in``'s rate is read as ``place_at``'s); structure (a
    structure file or episode: every reset starts there); render, budgets (``place_at`` defaults
    to ``put_down``'s), approach, control, and ManiSkill keyword arguments as
    :class:`~maniskill_dthrl.controller.ManiSkillPrimitiveController`.
    """

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, **kwargs: Any):
        checked_setting(state, perception)
        if state != "true":
            raise NotWrittenYetError(
                "DTHRL-Rearrange-v0 on maniskill has no camera estimate yet (issue 49: the occluding camera model "
                "is the next layer); pass state='true' (the true state, a reference setting) or use backend='symbolic'")
        if record:
            raise NotWrittenYetError("recording rearrangement episodes in ManiSkill's format is not written yet")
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
        self._reachable: dict[tuple, bool] = {}  # put-down spot -> reachable (``_put_down_xy``)
        return super().reset(seed=seed, options=options)

    def _scene(self) -> dict:
        """The live scene, read once per (scene, control step): ``pos`` (N, 3), ``yaw`` (N,) modulo
        pi/2, ``tcp`` (3,), ``opening``, ``held``, ``supports`` (N,) codes, ``obs`` (the observation)."""
        key = (self._resets, id(self.sim.scene), int(self.sim._elapsed_steps.sum()))
        if self._scene_cache is None or self._scene_cache[0] != key:
            sim = self.sim
            poses = sim.cube_poses()[0]
            pos = poses[:, :3].numpy().astype(np.float64)
            yaw4 = 4.0 * yaw_from_quat_wxyz(poses[:, 3:]).numpy().astype(np.float64)
            yaw = np.arctan2(np.sin(yaw4), np.cos(yaw4)) / 4.0
            grasped = sim.cube_grasped()[0].numpy()
            held = int(np.flatnonzero(grasped)[0]) if grasped.any() else -1
            supports = support_codes(pos, grasped, self.task.num_places)
            tcp = sim.tcp_pose()[0, :3].numpy().astype(np.float64)
            opening = float(sim.gripper_opening()[0])
            obs = self.camera.observe(supports, pos, yaw, tcp, opening, held, self.goal)
            self._scene_cache = (key, dict(pos=pos, yaw=yaw, tcp=tcp, opening=opening, held=held,
                                           supports=supports, obs=obs, frame=self.camera.last))
        return self._scene_cache[1]
