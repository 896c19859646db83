"""The rearrangement family's ManiSkill primitive controller (``DTHRL-Rearrange-v0``,
``backend="maniskill"``) over ``RearrangeCubes-v1``.

The primitives are the shared waypoint primitives (``policies.primitives.waypoints``) run by the
ManiSkill controller (:class:`~maniskill_dthrl.controller.ManiSkillPrimitiveController`: IK, joint
targets, the lean inner loop); this subclass supplies the family's side: its vocabulary
(pick(i), place_on(j), place_at(k), put_down), its support codes read from the live scene
(``tasks.rearrange_cubes.support_codes``), its preconditions (``rearrange.inapplicable_reason``),
``put_down`` at the nearest free ``TABLE_SPOTS_XY`` spot, and the family's observation.

Observation (``state``): ``"camera"`` (the family's default) reads the two RGB-D perception
cameras (``geometry.PERCEPTION_CAMERA_*``): one frame at the reset and one at the end of every
macro step, refused ones included (as the symbolic model). Each cube's pose is estimated from its
visible top face (``policies.primitives.perception.estimate_cube_poses``; a cube whose top face
is covered is not seen), and ``rearrange_observation.Camera.observe_estimates`` fills the tokens
(seen / known flags, last-seen poses, supports read from the estimates) exactly as the symbolic
camera model does. A noise grade (``perception``) corrupts the rendered frames as in the stacking
tasks' perception (``perception.sense``: depth noise, pixel dropout, a swapped segment label, a
camera pose offset), from the episode seed's sensor stream. ``"true"``: the ``true`` setting of
``Camera`` built from the simulator's poses (a reference), also available as ``true_state()``
beside the camera's. The primitives themselves read the simulator's poses in both settings.

Recording: ``record=True`` records every control step in ManiSkill's own trajectory format, as the
stack/sort controller does (``self.recorder``, a :class:`~maniskill_dthrl.recording.ManiSkillRecorder`):
the recorded ``reset_kwargs`` carry ``options["episode_config"]`` (the episode's structure dict) and
``reconfigure``, so ``mani_skill.trajectory.replay_trajectory`` rebuilds the same start. The
macro-level annotation of a rearrangement demo is ``demos.rearrange``'s; :meth:`camera_metadata`
is what it records of the cameras.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from mani_skill.sensors.camera import parse_camera_configs

from maniskill_dthrl.controller import ManiSkillPrimitiveController
from maniskill_dthrl.tasks.common import yaw_from_quat_wxyz
from maniskill_dthrl.tasks.rearrange_cubes import support_codes
from policies.core.macro_actions import PLACE_AT, PUT_DOWN
from policies.core.rearrange import (
    RearrangeEpisode,
    RearrangeTask,
    load_structure,
)
from policies.core.rearrange_env import rearrange_failure_probs
from policies.core.rearrange_observation import checked_setting
from policies.primitives.rearrange_waypoints import (  # noqa: F401 (the constants: this module's names before)
    MAX_TRAVEL_Z,
    PUT_DOWN_FREE_RADIUS,
    RearrangeWaypointsMixin,
)
from policies.primitives.waypoints import WaypointPrimitiveController


class ManiSkillRearrangeController(RearrangeWaypointsMixin, ManiSkillPrimitiveController):
    """Primitive controller of the rearrangement family over ``RearrangeCubes-v1``.

    Args: task (a :class:`~policies.core.rearrange.RearrangeTask`); state ("camera": the
    perception cameras' estimate, or "true"), perception (the camera's noise grade: "camera"
    noise-free or a ``SENSOR_NOISE`` grade; unused with the true state);
    failure_probs (per primitive; ``place_in``'s rate is read as ``place_at``'s); structure (a
    structure file or episode: every reset starts there); render, budgets (``place_at`` defaults
    to ``put_down``'s), record (ManiSkill's trajectory format, module docstring), approach,
    control, and ManiSkill keyword arguments as
    :class:`~maniskill_dthrl.controller.ManiSkillPrimitiveController`.
    """

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, **kwargs: Any):
        noise = checked_setting(state, perception)
        budgets = {PLACE_AT: {**WaypointPrimitiveController.STEP_BUDGETS, **(budgets or {})}[PUT_DOWN], **(budgets or {})}
        if state == "camera":  # the perception cameras, and a renderer for them
            if not kwargs.get("perception_cameras", True):
                raise ValueError("state='camera' reads the task's perception cameras: perception_cameras=False "
                                 "would leave them out")
            kwargs.update(perception_cameras=True, render_backend="cpu")
        super().__init__(task, render=render, budgets=budgets, record=record, **kwargs)
        self.failure_probs = rearrange_failure_probs(failure_probs)
        self.state_setting, self.observation_perception, self.observation_noise = state, perception, noise
        if isinstance(structure, str):
            structure = load_structure(structure)
        self.structure = None if structure is None else task.checked_episode(structure)
        self.episode: Optional[RearrangeEpisode] = None
        self.goal: tuple[int, ...] = ()
        self._new_observation()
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
        self._new_observation()
        self._scene_cache = None
        self._reachable: dict[tuple, bool] = {}  # put-down spot -> reachable (``_put_down_xy``)
        return super().reset(seed=seed, options=options)

    def camera_metadata(self) -> dict:
        """What a demonstration records of the cameras: the observation setting (``state``,
        ``perception``) and every ManiSkill sensor camera of the task (``uid``, ``width``,
        ``height`` px, ``fov`` rad, ``near``/``far`` m, ``pose``: position m and quaternion wxyz in
        the table frame). The cameras are fixed, so this holds for every frame of an episode."""
        cameras = []
        # A task made without a renderer sets up no sensors: read the task's configurations instead.
        configs = getattr(self.sim, "_sensor_configs", None) or parse_camera_configs(self.sim._default_sensor_configs)
        for uid, config in configs.items():
            pose = config.pose.raw_pose.reshape(-1, 7)[0].cpu().numpy()
            cameras.append({"uid": uid, "width": int(config.width), "height": int(config.height),
                            "fov": None if config.fov is None else float(np.asarray(config.fov).reshape(-1)[0]),
                            "near": float(config.near), "far": float(config.far),
                            "pose": [float(v) for v in pose]})
        return {"state": self.state_setting, "perception": self.observation_perception, "cameras": cameras}

    def _scene(self) -> dict:
        """The live scene, read once per (scene, control step): ``pos`` (N, 3), ``yaw`` (N,) modulo
        pi/2, ``tcp`` (3,), ``opening``, ``held``, ``supports`` (N,) codes, ``obs`` (the true setting's
        observation) and ``frame`` (its split frame): the mixin's dict."""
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
            obs = self.truth.observe(supports, pos, yaw, tcp, opening, held, self.goal)
            self._scene_cache = (key, dict(pos=pos, yaw=yaw, tcp=tcp, opening=opening, held=held,
                                           supports=supports, obs=obs, frame=self.truth.last))
        return self._scene_cache[1]
