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
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from maniskill_dthrl.controller import ManiSkillPrimitiveController
from maniskill_dthrl.tasks.common import yaw_from_quat_wxyz
from maniskill_dthrl.tasks.rearrange_cubes import support_codes
from policies.core import geometry as g
from policies.core.controller import PrimitiveResult
from policies.core.macro_actions import PLACE_AT, PLACE_ON, PUT_DOWN, MacroAction
from policies.core.rearrange import (
    MAX_TOWER_HEIGHT,
    TABLE_SPOTS_XY,
    RearrangeEpisode,
    RearrangeTask,
    RState,
    load_structure,
    tower_level,
)
from policies.core.rearrange_env import NotWrittenYetError, rearrange_failure_probs
from policies.core.rearrange_observation import Camera, checked_setting, mask_of
from policies.primitives.perception import estimate_cube_poses, sense
from policies.core.rearrange_planner import planner_for
from policies.core.state import DecodedState
from policies.primitives.waypoints import OPEN, WaypointPrimitiveController

PUT_DOWN_FREE_RADIUS = 0.05
"""m: a table spot is free for ``put_down`` when no other cube's centre lies this close to it in
xy (the spots are 10 cm apart)."""

MAX_TRAVEL_Z = 2 * g.CUBE_HALF_SIZE * MAX_TOWER_HEIGHT + WaypointPrimitiveController.CLEARANCE + 2 * g.CUBE_HALF_SIZE
"""m: the highest travel height of a placement (``_travel_height`` over a tower at the height cap,
holding a cube): 0.29 m."""


class ManiSkillRearrangeController(ManiSkillPrimitiveController):
    """Primitive controller of the rearrangement family over ``RearrangeCubes-v1``.

    Args: task (a :class:`~policies.core.rearrange.RearrangeTask`); state ("camera": the
    perception cameras' estimate, or "true"), perception (the camera's noise grade: "camera"
    noise-free or a ``SENSOR_NOISE`` grade; unused with the true state);
    failure_probs (per primitive; ``place_in``'s rate is read as ``place_at``'s); structure (a
    structure file or episode: every reset starts there); render, budgets (``place_at`` defaults
    to ``put_down``'s), approach, control, and ManiSkill keyword arguments as
    :class:`~maniskill_dthrl.controller.ManiSkillPrimitiveController`.
    """

    def __init__(self, task: RearrangeTask, state: str = "camera", perception: str = "camera",
                 failure_probs: Optional[dict] = None, structure=None, render: bool = False,
                 budgets: Optional[dict] = None, record: bool = False, **kwargs: Any):
        noise = checked_setting(state, perception)
        if record:
            raise NotWrittenYetError("recording rearrangement episodes in ManiSkill's format is not written yet")
        budgets = {PLACE_AT: {**WaypointPrimitiveController.STEP_BUDGETS, **(budgets or {})}[PUT_DOWN], **(budgets or {})}
        if state == "camera":  # the perception cameras, and a renderer for them
            if not kwargs.get("perception_cameras", True):
                raise ValueError("state='camera' reads the task's perception cameras: perception_cameras=False "
                                 "would leave them out")
            kwargs.update(perception_cameras=True, render_backend="cpu")
        super().__init__(task, render=render, budgets=budgets, **kwargs)
        self.failure_probs = rearrange_failure_probs(failure_probs)
        self.state_setting, self.observation_perception, self.observation_noise = state, perception, noise
        if isinstance(structure, str):
            structure = load_structure(structure)
        self.structure = None if structure is None else task.checked_episode(structure)
        self.episode: Optional[RearrangeEpisode] = None
        self.goal: tuple[int, ...] = ()
        self.truth = Camera(task.num_cubes, task.num_places, "true")
        self.camera = Camera(task.num_cubes, task.num_places, state)
        self._obs: Optional[np.ndarray] = None  # the camera's last frame (state="camera")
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
        self.camera = Camera(self.task.num_cubes, self.task.num_places, self.state_setting)
        self._scene_cache = None
        self._reachable: dict[tuple, bool] = {}  # put-down spot -> reachable (``_put_down_xy``)
        self._obs = None  # the reset's frame: taken when the base class's reset asks for the state
        return super().reset(seed=seed, options=options)

    def execute(self, action) -> PrimitiveResult:
        """The macro-action, then a camera frame (a refused one too: a frame per macro step)."""
        result = super().execute(action)
        self._frame()
        return result

    def _frame(self) -> None:
        """The camera setting's observation now: one frame of the perception cameras, through the
        noise grade (``perception.sense``, the episode seed's sensor stream), each cube's pose
        from its visible top face, the tokens filled by ``Camera.observe_estimates``."""
        if self.state_setting != "camera":
            return
        s = self._scene()
        frames, depth_std = sense(self.capture_rgbd(), self.observation_noise, self._sensor_rng)
        pos, yaw, seen = estimate_cube_poses(frames, self.task.num_cubes, depth_std)
        self._obs = self.camera.observe_estimates(pos, yaw, seen, s["tcp"], s["opening"], s["held"], self.goal)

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
            true = self.truth.observe(supports, pos, yaw, tcp, opening, held, self.goal)
            self._scene_cache = (key, dict(pos=pos, yaw=yaw, tcp=tcp, opening=opening, held=held,
                                           supports=supports, true=true, true_frame=self.truth.last))
        return self._scene_cache[1]

    def abstract_state(self) -> np.ndarray:
        """The observation of the state setting: the camera's last frame (taken at the reset and
        at the end of each macro step), or the truth now."""
        if self.state_setting == "camera":
            if self._obs is None:
                self._frame()
            return self._obs.copy()
        return self.true_state()

    def true_state(self) -> np.ndarray:
        """The observation of the ``true`` setting now, from the simulator's poses (a reference
        beside the camera's estimate)."""
        return self._scene()["true"].copy()

    def action_mask(self) -> np.ndarray:
        """The preconditions as the observation shows them (``mask_of`` its split frame)."""
        return mask_of(self.camera.last if self.state_setting == "camera" else self._scene()["true_frame"])

    def symbolic(self) -> RState:
        """The live scene's symbolic state (support codes read from the poses, the grasped cube)."""
        s = self._scene()
        return RState(s["supports"], s["held"])

    def optimal_plan_length(self) -> int:
        """Macro-steps of an optimal plan from the live scene (``rearrange_planner.MovePlanner``)."""
        return planner_for(self.task.codes, self.goal).plan_length(self.symbolic())

    @property
    def episode_config(self) -> Optional[RearrangeEpisode]:
        return self.episode

    def precondition_failure(self, action) -> Optional[PrimitiveResult]:
        reason = self.task.inapplicable_reason(self.symbolic(), self._decode(action))
        return None if reason is None else PrimitiveResult(False, 0, reason)

    # ---- the family's hooks of the shared waypoint primitives ------------------------------------
    def _decode(self, action) -> MacroAction:
        return self.task.decode(action)

    def _query(self) -> DecodedState:
        s = self._scene()
        n = self.task.num_cubes
        return DecodedState(self.task.task_id, s["pos"].copy(), s["yaw"].copy(), s["tcp"].copy(), s["opening"],
                            s["held"], np.zeros(0, dtype=np.int64), np.zeros((n, 0)))

    def _supports(self) -> tuple:
        return self._scene()["supports"]

    def _supporting_cube(self, code: int) -> int:
        return self.task.codes.cube_of(code)

    def _cubes_below(self) -> np.ndarray:
        supports, codes = self._supports(), self.task.codes
        return np.array([tower_level(supports, c, codes) for c in range(len(supports))], dtype=np.int64)

    def _expected_support(self, primitive: str, target: int) -> int:
        codes = self.task.codes
        if primitive == PLACE_ON:
            return codes.on_cube(target)
        if primitive == PLACE_AT:
            return codes.at_place(target)
        return codes.table

    def _put_down_xy(self, s: DecodedState, held: int) -> Optional[np.ndarray]:
        """The free ``TABLE_SPOTS_XY`` spot nearest the TCP (the symbolic backend's rule) that the
        arm reaches, now and later: inverse kinematics at the release height and at the highest
        travel height a placement can need (``MAX_TRAVEL_Z``: over a 5-cube tower, holding a
        cube), for both hand yaws the placement may choose. The far row's corners, (0.15, ±0.2),
        about 0.79 m from the base, fail it: a cube set there could not be lifted over a 5-cube
        tower later. None if no spot is free and reachable."""
        others = np.delete(s.cube_pos[:, :2], held, axis=0)
        spots = np.asarray(TABLE_SPOTS_XY)
        free = np.all(np.linalg.norm(spots[:, None] - others[None], axis=-1) > PUT_DOWN_FREE_RADIUS, axis=1)
        candidates = spots[free]
        travel_z = max(self._travel_height(s, holding=True), MAX_TRAVEL_Z)
        release_z = s.tcp_pos[2] - s.cube_pos[held, 2] + g.CUBE_HALF_SIZE + self.RELEASE_GAP
        low = self.rest_yaw - np.pi / 2
        first = low + (self._tcp_yaw() - low) % (np.pi / 2)
        seed = self._qpos_seed()
        for xy in candidates[np.argsort(np.linalg.norm(candidates - s.tcp_pos[:2], axis=1), kind="stable")]:
            key = tuple(np.round(xy, 3))
            if key not in self._reachable:  # once per spot and episode (the yaws and heights change by mm)
                self._reachable[key] = all(self._solve_ik(np.r_[xy, z], yaw, seed) is not None
                                           for z in (travel_z, release_z) for yaw in (first, first + np.pi / 2))
            if self._reachable[key]:
                return xy
        return None

    def _release(self, held: int) -> None:
        """The shared release (part way open), then, if the cube still hangs between the fingers,
        the gripper fully open before the hand lifts. Seed 1125 at 10 cubes: a cube stayed wedged
        in the part-opened hand and rose with it, 9 placements in a row "missed"."""
        super()._release(held)
        if self._held() == held:
            self._set_gripper(OPEN, steps=self.RELEASE_STEPS)

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        """The ManiSkill controller's IK, always searching first from the base joint on the
        target's bearing (the shared rule does so only while a tall tower stands). Seeded only
        from the last target, a grasp at the near row's corner (-0.27, -0.3) once converged to a
        configuration with the base joint turned the other way (-2.55 rad); the arm could not
        follow it down, closed 10 cm off the cube, and missed that grasp 28 times in a row
        (seed 1017, 8 cubes, ``--failure-rate 0.1``)."""
        stands, self.tall_tower_stands = self.tall_tower_stands, True
        try:
            return super()._solve_ik(tcp_pos, yaw, seed)
        finally:
            self.tall_tower_stands = stands

    def _travel_height(self, s: DecodedState, holding: bool) -> float:
        """Above the tallest cube other than the held one (which hangs from the TCP: counting it
        would raise the height again at every retry of a placement), as the shared rule."""
        if s.held < 0:
            return super()._travel_height(s, holding)
        others = np.delete(s.cube_pos[:, 2], s.held)
        top = float(np.max(others, initial=g.CUBE_HALF_SIZE)) + g.CUBE_HALF_SIZE
        return top + self.CLEARANCE + (2 * g.CUBE_HALF_SIZE if holding else 0.0)
