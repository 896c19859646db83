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

Collision-aware picks near tall towers (``arm_clearance``, on by default; the environment variable
``DTHRL_ARM_CLEARANCE=0`` or ``arm_clearance=False`` switches it off): when a tower of
``NEAR_TOWER_CUBES`` or more stands within ``NEAR_TOWER_RADIUS`` of the cube to pick (a test on
positions), the arm configurations of the grasp, the pre-grasp and the travel height above the
cube are checked against the other cubes with mplib (:class:`~maniskill_dthrl.arm_clearance.ArmClearance`).
If a link touches one, the pick tilts the hand about the fingers' closing axis by the smallest of
``GRASP_TILTS`` (at the shared pick's yaw, then at the other hand orientation) whose
configurations are clear: upright at the travel height, leaning gradually to the full tilt at the
pre-grasp (``tilt_at``). The placement that follows leans the same way from its release height
down, so the cube, grasped level, is set down level; a tilted ``place_on`` / ``place_at`` checks
its descent the same way and takes the other hand orientation if the shared one touches a cube
(``_clear_placement_yaw``). If no tilt is
clear, the pick goes on upright, as without the check. Elsewhere (no tall tower near, 3-cube
scenes always) nothing changes: the same joint targets, bitwise.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from typing import Any, Optional

import numpy as np
from mani_skill.sensors.camera import parse_camera_configs

from maniskill_dthrl.controller import ManiSkillPrimitiveController
from maniskill_dthrl.tasks.common import yaw_from_quat_wxyz
from maniskill_dthrl.tasks.rearrange_cubes import support_codes
from policies.core import geometry as g
from policies.core.macro_actions import PLACE_AT, PLACE_ON, MacroAction
from policies.core.rearrange import (
    RearrangeTask,
)
from policies.core.rearrange_observation import checked_setting
from policies.primitives.rearrange_waypoints import (  # noqa: F401 (the constants: this module's names before)
    MAX_TRAVEL_Z,
    PUT_DOWN_FREE_RADIUS,
    RearrangeWaypointsMixin,
)
from policies.primitives.waypoints import WaypointPrimitiveController

ARM_CLEARANCE_ENV = "DTHRL_ARM_CLEARANCE"
"""Environment variable: "0" switches the collision-aware picks off (the default of ``arm_clearance``)."""
NEAR_TOWER_CUBES = WaypointPrimitiveController.TALL_TOWER_CUBES
"""A tower this high (cubes; its top 16 cm up) near the target makes a pick check its arm."""
NEAR_TOWER_RADIUS = 0.3
"""m, xy distance from the target cube within which such a tower counts as near (the forearm
reaches about this far back from the hand)."""
GRASP_TILTS = (0.3, -0.3, 0.5, -0.5, 0.7, -0.7)
"""rad about the fingers' closing axis, in the order a blocked pick tries them (smallest first)."""


ARM_LINK_PREFIX = "panda_link"
"""mplib's names of the arm's links (``panda_link0``-``panda_link8``; the hand and fingers are others)."""


def tilt_at(z: float, tilt: float, full_tilt_z: float, upright_z: float) -> float:
    """The hand's tilt (rad) at TCP height ``z`` (m) under a tilt plan: ``tilt`` at and below
    ``full_tilt_z``, none at and above ``upright_z``, linear between."""
    if upright_z <= full_tilt_z:
        return tilt
    return tilt * float(np.clip((upright_z - z) / (upright_z - full_tilt_z), 0.0, 1.0))


def tilted(rotation: np.ndarray, tilt: float) -> np.ndarray:
    """(3, 3) ``rotation`` (a TCP frame whose y axis is the fingers' closing axis) turned by
    ``tilt`` (rad) about that axis: the approach axis leans, the closing axis stays level."""
    c, s = np.cos(tilt), np.sin(tilt)
    return rotation @ np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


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
                 budgets: Optional[dict] = None, record: bool = False, arm_clearance: Optional[bool] = None,
                 **kwargs: Any):
        noise = checked_setting(state, perception)
        if state == "camera":  # the perception cameras, and a renderer for them
            if not kwargs.get("perception_cameras", True):
                raise ValueError("state='camera' reads the task's perception cameras: perception_cameras=False "
                                 "would leave them out")
            kwargs.update(perception_cameras=True, render_backend="cpu")
        super().__init__(task, render=render, budgets=self.family_budgets(budgets), record=record, **kwargs)
        self._init_family(task, state, perception, noise, failure_probs, structure)
        if arm_clearance is None:
            arm_clearance = os.environ.get(ARM_CLEARANCE_ENV, "1") != "0"
        self.arm_clearance = bool(arm_clearance)
        self._clearance = None  # the ``arm_clearance.ArmClearance``, made on the first check
        self._tilt = 0.0  # rad, the hand's tilt about the closing axis now (``_tcp_rotation``)
        self._tilt_plan: Optional[tuple] = None  # ``tilt_at``'s (tilt, full_tilt_z, upright_z), or None: upright
        self._pick_yaw: Optional[float] = None  # the next pick's yaw when ``_clear_grasp`` chose it
        self._held_tilt = (-1, 0.0)  # (cube, tilt): the cube the last pick grasped, and its tilt (rad)
        self.clearance_stats: Counter = Counter()
        """Over the controller's life: ``checked`` picks (a tall tower near), ``upright clear``,
        ``tilted`` (and ``tilt <rad>``), ``no clear tilt``, ``configurations`` checked, ``seconds`` spent."""

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        """The episode of ``seed``, ``options["episode_config"]`` or the structure given
        (``_start_episode``), upright (no tilt planned)."""
        seed, options = self._start_episode(seed, options)
        self._tilt, self._tilt_plan, self._pick_yaw, self._held_tilt = 0.0, None, None, (-1, 0.0)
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

    # ---- collision-aware picks near tall towers ----------------------------------------------------
    def _tcp_rotation(self, yaw: float) -> np.ndarray:
        rotation = super()._tcp_rotation(yaw)
        return rotation if self._tilt == 0.0 else tilted(rotation, self._tilt)

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        """The family's IK, with the hand tilted as the tilt plan says at the height ``tcp_pos[2]``
        (``tilt_at``; upright without a plan)."""
        self._tilt = 0.0 if self._tilt_plan is None else tilt_at(tcp_pos[2], *self._tilt_plan)
        try:
            return super()._solve_ik(tcp_pos, yaw, seed)
        finally:
            self._tilt = 0.0

    def _choose_yaw(self, yaw: float, s, tcp_target: np.ndarray, ignore: set) -> float:
        if self._pick_yaw is not None:  # the pick's yaw, chosen with its tilt (``_clear_grasp``)
            chosen, self._pick_yaw = self._pick_yaw, None
            return chosen
        return super()._choose_yaw(yaw, s, tcp_target, ignore)

    def _pick(self, cube: int, injected: bool = False) -> Optional[str]:
        """The shared pick; near a tall tower (``_tall_tower_near``) with the yaw and tilt that
        keep the arm off the other cubes (``_clear_grasp``)."""
        self._tilt_plan, self._pick_yaw, self._held_tilt = None, None, (-1, 0.0)
        if self.arm_clearance:
            grasp = self._clear_grasp(cube)
            if grasp is not None:
                self._pick_yaw, tilt, self._tilt_plan = grasp
                self._held_tilt = (cube, tilt)
        return super()._pick(cube, injected)

    def _place(self, action, injected: bool = False) -> Optional[str]:
        """The shared placement; a cube picked tilted is set down with the same tilt (so level),
        upright at the travel height and tilted fully from the release height down."""
        self._tilt_plan = None
        cube, tilt = self._held_tilt
        s = self._query()
        if tilt != 0.0 and s.held == cube:
            action = self._decode(action)
            self._tilt_plan = (tilt, self._release_tcp_z(action, s, injected), self._travel_height(s, holding=True))
            self._pick_yaw = self._clear_placement_yaw(action, s, injected)
        try:
            return super()._place(action, injected)
        finally:
            self._pick_yaw = None

    def _clear_placement_yaw(self, action: MacroAction, s, injected: bool) -> Optional[float]:
        """For a tilted placement: the hand yaw (the shared choice, else the other orientation)
        whose descent configurations under the tilt plan keep the arm and hand (not the fingers)
        off the cubes other than the held one and the target tower; None to let the shared
        placement choose (its choice is clear, neither is, or the release spot is its own:
        put_down, or an injected miss)."""
        if injected or action.primitive not in (PLACE_ON, PLACE_AT):
            return None
        held = s.held
        in_hand = s.cube_pos[held] - s.tcp_pos
        ignore = {held}
        if action.primitive == PLACE_ON:
            base = self._tower_base(action.target)
            xy = s.cube_pos[base, :2]
            supports = self._supports()
            ignore |= {c for c in range(len(supports)) if self._tower_base(c) == base and c != held}
            cube_yaw = float(s.cube_yaw[action.target])
        else:
            xy = np.asarray(self.task.places_xy[action.target], dtype=np.float64)
            cube_yaw = 0.0
        tcp_xy = xy - in_hand[:2]
        stats = self.clearance_stats
        started = time.perf_counter()
        self._clearance.set_cubes(self.sim.cube_poses()[0].numpy(), ignore=ignore)
        held_rel_yaw = float(s.cube_yaw[held]) - self._tcp_yaw()
        target = np.r_[tcp_xy, self._tilt_plan[1]]
        yaw = super()._choose_yaw(cube_yaw - held_rel_yaw, s, target, ignore | {action.target})
        other_yaw = self._other_hand_yaw(yaw)
        chosen = None
        for candidate in (yaw, other_yaw):
            if self._placement_clear(target, candidate):
                chosen = None if candidate == yaw else candidate
                stats["tilted placement clear" if candidate == yaw else "tilted placement other yaw"] += 1
                break
        else:
            stats["tilted placement no clear yaw"] += 1
        stats["seconds"] += time.perf_counter() - started
        return chosen

    def _placement_clear(self, release: np.ndarray, yaw: float) -> bool:
        """Whether the arm and hand (not the fingers) touch no cube at a tilted placement's
        travel height, half way down and release over ``release`` (m) at ``yaw`` (rad)."""
        _, full_tilt_z, travel_z = self._tilt_plan
        return self._poses_clear(release, yaw, (travel_z, (travel_z + full_tilt_z) / 2, full_tilt_z),
                                 lambda link: "finger" not in link)

    def _poses_clear(self, xy: np.ndarray, yaw: float, heights: tuple, counts) -> bool:
        """Whether the arm, solved by the controller's IK at each of ``heights`` (m) over ``xy``
        with the hand along ``yaw`` (rad), each from the one before (as a segment's knots are),
        touches no cube with a link that ``counts(link name)``; the fingers stay as they are."""
        seed = self._qpos_seed()
        fingers = self._joint_positions()[~self._pinocchio()[2]]
        for z in heights:
            qpos = self._solve_ik(np.r_[xy[:2], z], yaw, seed)
            if qpos is None:
                return False
            if any(counts(link) for link, _ in self._clearance.collisions(np.r_[qpos, fingers])):
                return False
            seed = qpos
        return True

    def _release_tcp_z(self, action: MacroAction, s, injected: bool) -> float:
        """m, the TCP height at which the shared placement ``action`` releases the held cube."""
        in_hand_z = s.cube_pos[s.held, 2] - s.tcp_pos[2]
        base_z = 0.0
        if action.primitive == PLACE_ON and not injected:
            base_z = float(s.cube_pos[action.target, 2]) + g.CUBE_HALF_SIZE
        return base_z + g.CUBE_HALF_SIZE + self.RELEASE_GAP - in_hand_z

    def _other_hand_yaw(self, yaw: float) -> float:
        """rad, the other of the two hand orientations ``_choose_yaw`` picks ``yaw`` from (90 degrees
        apart, within 90 degrees of the rest pose)."""
        return yaw + np.pi / 2 if yaw + np.pi / 2 < self.rest_yaw + np.pi / 2 else yaw - np.pi / 2

    def _tall_tower_near(self, cube: int, pos: np.ndarray) -> bool:
        """Whether a cube other than ``cube`` tops a tower of ``NEAR_TOWER_CUBES`` or more within
        ``NEAR_TOWER_RADIUS`` (xy) of it; ``pos`` (N, 3) cube centres (m)."""
        top_z = (2 * NEAR_TOWER_CUBES - 1) * g.CUBE_HALF_SIZE - 0.005  # such a tower's top cube's centre, less slack
        tall = pos[:, 2] >= top_z
        tall[cube] = False
        return bool(np.any(np.linalg.norm(pos[tall, :2] - pos[cube, :2], axis=1) < NEAR_TOWER_RADIUS))

    def _clear_grasp(self, cube: int) -> Optional[tuple[float, float, tuple]]:
        """(yaw, tilt, tilt plan) of the pick of ``cube`` when a tall tower is near and the upright
        grasp's arm touches a cube: the first of ``GRASP_TILTS`` (at the shared pick's yaw, then
        at the other hand orientation) whose pick configurations are clear
        (``_configurations_clear``); None to pick as the shared pick does (no tower near, the
        upright arm clear, or no tilt clear: counted in ``clearance_stats``)."""
        s = self._query()
        if not self._tall_tower_near(cube, s.cube_pos):
            return None
        started = time.perf_counter()
        stats = self.clearance_stats
        stats["checked"] += 1
        if self._clearance is None:
            from maniskill_dthrl.arm_clearance import ArmClearance  # mplib: imported (seconds) only when needed

            self._clearance = ArmClearance(self.sim.agent.urdf_path, self._base)
        clearance = self._clearance
        checks_before = clearance.checks
        clearance.set_cubes(self.sim.cube_poses()[0].numpy(), ignore={cube})
        target = self._object_position(cube, s)
        yaw = super()._choose_yaw(float(s.cube_yaw[cube]), s, target, ignore={cube})  # as the shared pick chooses it
        other_yaw = self._other_hand_yaw(yaw)
        travel_z = self._travel_height(s, holding=False)
        full_tilt_z = target[2] + self.PRE_GRASP_HEIGHT
        chosen = None
        candidates = [(yaw, 0.0)] + [(y, t) for t in GRASP_TILTS for y in (yaw, other_yaw)]
        for candidate_yaw, tilt in candidates:
            plan = (tilt, full_tilt_z, travel_z)
            if self._configurations_clear(target, candidate_yaw, plan, arm_only=tilt == 0.0):
                if tilt != 0.0:
                    chosen = (candidate_yaw, tilt, plan)
                    stats["tilted"] += 1
                    stats[f"tilt {tilt:+.1f}{' other yaw' if candidate_yaw != yaw else ''}"] += 1
                else:
                    stats["upright clear"] += 1
                break
        else:
            stats["no clear tilt"] += 1
        stats["configurations"] += clearance.checks - checks_before
        stats["seconds"] += time.perf_counter() - started
        return chosen

    def _configurations_clear(self, target: np.ndarray, yaw: float, plan: tuple, arm_only: bool) -> bool:
        """Whether the arm at the pick's waypoints over ``target`` (m) with fingers along ``yaw``
        (rad) and the tilt ``plan`` (``tilt_at``'s arguments) touches no cube: the travel height,
        half way down, the pre-grasp and the grasp, each solved by the controller's IK from the one
        before (as the segments' knots are). ``arm_only``: count only the arm's links (the upright
        hand's clearance is the shared yaw choice's business: its open fingers pass within the
        check's margin of a neighbour at a table spot and touch nothing)."""
        saved, self._tilt_plan = self._tilt_plan, plan
        try:
            _, full_tilt_z, travel_z = plan
            return self._poses_clear(target, yaw, (travel_z, (travel_z + full_tilt_z) / 2, full_tilt_z, target[2]),
                                     lambda link: not arm_only or link.startswith(ARM_LINK_PREFIX))
        finally:
            self._tilt_plan = saved
