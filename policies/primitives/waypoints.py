"""The primitives' waypoint logic, shared by every backend (it sees only the table frame).

A backend subclasses :class:`WaypointPrimitiveController` and supplies small hooks: read the
TCP position and yaw, the arm's joint positions, inverse kinematics of a top-down TCP pose, send
one control step (joint-position targets, or for the old path a TCP pose), tell whether the cubes
are at rest, and the abstract state. Everything else — the three-step pipeline of each primitive —
is here once:

1. **query** the live state (cube poses, TCP, the held cube);
2. **compute waypoints** from it: a travel height above the tallest object, a top-down grasp
   whose fingers close on two faces of the cube (of the two such hand orientations, the one that
   keeps the long hand clear of neighbouring towers, always within 90 degrees of the rest pose
   so the wrist never winds up), release poses that compensate for where the cube actually sits
   in the hand;
3. **execute** them along straight Cartesian segments, waiting for the TCP to settle.

Two execution paths (``control``): ``"joint"`` (the default) solves inverse kinematics once per
``IK_KNOT_SPACING`` along each segment (at least at its end), interpolates the joint targets
between those knots and sends joint-position targets (ManiSkill ``pd_joint_pos``, robosuite's
``JOINT_POSITION``); ``"ee_pose"`` (the old path, kept for comparison and for old files) sends the
interpolated TCP pose at every control step to the simulator's end-effector controller, which
solves IK (ManiSkill ``pd_ee_pose``) or an operational-space law (robosuite ``OSC_POSE``) at every
step or substep. Between knots 5 cm apart, the commanded TCP leaves the straight line by under a
millimetre (``tests/test_joint_path.py``).

A primitive stops at its step budget; preconditions come from ``policies.core.tasks`` (the planner's
own), and the outcome is checked against the intended symbolic effect.
"""

from __future__ import annotations

import os
from abc import abstractmethod
from typing import Callable, Optional

import numpy as np

from policies.core import geometry as g
from policies.core.controller import (
    CONTROL_PATHS,
    INNER_LOOPS,
    PrimitiveController,
    PrimitiveResult,
    checked_failure_probs,
    failure_stream,
)
from policies.core.macro_actions import PICK, PLACE_AT, PLACE_IN, PLACE_ON, PUT_DOWN, MacroAction, decode
from policies.core.state import DecodedState
from policies.core.symbolic import goal_levels
from policies.core.tasks import read_scene, symbolic_state
from policies.primitives import approach as ap
from policies.primitives.approach import ApproachPolicy, load_approach
from policies.primitives.perception import PERCEPTION_MODES, SENSOR_NOISE, RGBDFrame, estimate_cube_position, sense

OPEN, CLOSED, RELEASE = "open", "closed", "release"
"""Gripper commands; ``RELEASE`` opens only part way (~3 cm per finger), clear of bin walls."""

# The Panda hand seen from above: a box ~22 cm long along the finger-closing axis and ~8 cm wide,
# whose underside is ~4.5 cm above the TCP. Used to keep it off neighbouring towers.
SENSOR_STREAM = 0x5E2
"""The second word of the episode's sensor-noise generator seed (the injected failures draw from another)."""
HAND_HALF_LENGTH = 0.11
HAND_HALF_WIDTH = 0.04
HAND_BOTTOM_ABOVE_TCP = 0.045


def nearest_equivalent(angle: float, reference: float, period: float) -> float:
    """The angle congruent to ``angle`` modulo ``period`` that is closest to ``reference``."""
    return reference + (angle - reference + period / 2) % period - period / 2


def hand_clearance(cube_pos: np.ndarray, ignore: set, tcp_xy: np.ndarray, tcp_z: float, yaw: float) -> float:
    """Smallest gap (m) between the hand's footprint at ``tcp_xy``/``tcp_z``/``yaw`` and any cube
    not in ``ignore`` that reaches above the hand's underside; +inf when none does."""
    axis = np.array([np.cos(yaw), np.sin(yaw)])
    ortho = np.array([-axis[1], axis[0]])
    cube_radius = g.CUBE_HALF_SIZE * np.sqrt(2)
    gaps = []
    for i, p in enumerate(cube_pos):
        if i in ignore or p[2] + g.CUBE_HALF_SIZE <= tcp_z + HAND_BOTTOM_ABOVE_TCP:
            continue
        d = p[:2] - tcp_xy
        gaps.append(max(abs(d @ axis) - HAND_HALF_LENGTH, abs(d @ ortho) - HAND_HALF_WIDTH) - cube_radius)
    return min(gaps, default=np.inf)


EARLY_STOP_ENV = "DTHRL_EARLY_STOP"
"""Environment variable: "0" (or "1") makes ``early_stop`` default to off (on) in this process and
the workers it starts. ``dthrl reproduce`` sets "0": the record store's records were made with the
full waits (docs/records.md)."""


def early_stop_or_default(early_stop: Optional[bool], record: bool) -> bool:
    """``early_stop`` as a controller was given it, or its default (None): ``EARLY_STOP_ENV`` if
    set, else on, except in a recording controller (``record=True``), which keeps the full waits so
    that a collection makes the demonstrations (and the datasets' SHA-256) of the record store
    again; pass True to record with it (docs/tasks_and_primitives.md, "Fewer control steps")."""
    if early_stop is not None:
        return bool(early_stop)
    if EARLY_STOP_ENV in os.environ:
        return os.environ[EARLY_STOP_ENV] != "0"
    return not record


class WaypointPrimitiveController(PrimitiveController):
    """Primitives as Cartesian waypoints for a top-down parallel gripper.

    Subclasses implement ``abstract_state``, ``_tcp``, ``_tcp_yaw``, ``_cubes_static``, for the
    joint path ``_arm_qpos``, ``_solve_ik`` and ``_send_joints``, for the ee_pose path ``_send``,
    and call ``_begin_episode()`` at the end of ``reset``.
    """

    STEP_BUDGETS = {PICK: 160, PLACE_ON: 160, PLACE_IN: 160, PUT_DOWN: 160}
    """Control steps (20 Hz) a primitive may take before it fails with "step budget exhausted"."""
    MAX_SEGMENT_STEP = 0.025  # m per control step on free moves
    MAX_CARRY_STEP = 0.02  # m per control step while holding a cube
    MAX_YAW_STEP = 0.12  # rad per control step
    SETTLE_TOL = 0.004  # m, TCP distance to a waypoint that counts as reached
    GRASP_TOL = 0.003  # m, the same right before grasping or releasing
    SETTLE_STEPS = 12  # extra steps allowed for the TCP to settle on a waypoint
    SETTLE_SPEED = 0.0015  # m per control step below which the TCP counts as at rest
    CLEARANCE = g.TRAVEL_CLEARANCE  # m above the tallest object for travel
    HAND_MARGIN = 0.01  # m of gap between the hand and other cubes that counts as clear
    CLOSE_STEPS = 6  # control steps to close the gripper on a cube
    RELEASE_STEPS = 4
    REST_STEPS = 10  # control steps at most to wait, after a release, for the cubes to be static
    TALL_REST_STEPS = 40
    """... when the placed cube is the fourth or higher of its tower (only in scenes of more than
    3 cubes): a tower of 5 or 6 sways for a second or two before PhysX lets it rest."""
    TALL_TOWER_CUBES = 4
    """A tower this high (cubes) reaches the forearm: with the hand at a table cube 12-15 cm beside
    it, link 5 of the arm can sweep its top (seen at 5 and 6 cubes). While one stands
    (``tall_tower_stands``), the backends' inverse kinematics keep the base joint on the target's
    bearing (``geometry.bearing_from_robot_base``). 3-cube scenes never build one."""
    RELEASE_GAP = 0.004  # m, a placed cube is let go this far above its resting height
    PRE_GRASP_HEIGHT = 0.04  # m above the cube's centre where the approach ends and the grasp begins
    IK_KNOT_SPACING = 0.05  # m between inverse-kinematics solutions along a segment (joint path)
    VIA_TOL = 0.01
    """With ``early_stop``: m, TCP distance to a via waypoint (one that only leads to the next
    segment: travel height, above the target, the pre-grasp, the lifts) that counts as reached,
    still moving or not; the next segment starts from where the TCP is."""
    MIN_CLOSE_STEPS = 2
    """With ``early_stop``: control steps the gripper closes at least before a grasp may end on the
    cube being held (``CLOSE_STEPS`` at most)."""

    def _init_waypoints(
        self, budgets: Optional[dict[str, int]], approach: Optional[str] = None, perception: str = "state",
        control: str = "joint", failure_probs: Optional[dict[str, float]] = None, inner_loop: str = "lean",
        early_stop: bool = True,
    ) -> None:
        """``approach``: "scripted" (None) or "learned" / a policy path (:mod:`policies.primitives.approach`);
        ``perception``: where the primitives read their target object's position, "state"
        (the simulator) or "camera" (:mod:`policies.primitives.perception`); ``control``: one of
        ``CONTROL_PATHS``; ``failure_probs``: injected failures, per primitive name the
        probability that an applicable one fails on purpose (none by default; see ``execute``);
        ``inner_loop``: one of ``INNER_LOOPS``; ``early_stop``: end waits as soon as what they wait
        for holds (``VIA_TOL``, ``MIN_CLOSE_STEPS``; the backends pass ``early_stop_or_default``'s)."""
        if perception not in PERCEPTION_MODES:
            raise ValueError(f"perception must be one of {PERCEPTION_MODES}, got {perception!r}")
        if control not in CONTROL_PATHS:
            raise ValueError(f"control must be one of {CONTROL_PATHS}, got {control!r}")
        if inner_loop not in INNER_LOOPS:
            raise ValueError(f"inner_loop must be one of {INNER_LOOPS}, got {inner_loop!r}")
        self.control = control
        self.inner_loop = inner_loop
        self.early_stop = bool(early_stop)
        self.failure_probs = checked_failure_probs(failure_probs)
        self._failures = failure_stream(None)
        self.budgets = {**self.STEP_BUDGETS, **(budgets or {})}
        self.approach_policy: Optional[ApproachPolicy] = load_approach(approach)
        self.approach = "scripted" if self.approach_policy is None else "learned"
        self.perception = perception
        self.sensor_noise = SENSOR_NOISE.get(perception)
        self._sensor_rng = np.random.default_rng(0)
        self._budget_left = 0
        self._gripper = OPEN
        self.rest_yaw = 0.0
        """The gripper yaw (rad) at the start of the episode: wrist turns stay within ±90° of it."""
        self._target: Optional[tuple[np.ndarray, float]] = None  # last commanded TCP pose
        self._target_qpos: Optional[np.ndarray] = None  # last commanded arm joint positions (joint path)
        self.on_control_step: Optional[Callable[[], None]] = None
        """Called after every control step (e.g. to grab video frames)."""
        self.tall_tower_stands = False
        """Whether a tower of ``TALL_TOWER_CUBES`` stood when the current primitive began."""

    def _begin_episode(self, seed: Optional[int] = None) -> None:
        """``seed``: the episode's seed, which also decides its injected failures."""
        self._failures = failure_stream(seed)
        self._sensor_rng = np.random.default_rng([0 if seed is None else seed, SENSOR_STREAM])  # its own stream
        self._gripper = OPEN
        self.rest_yaw = self._tcp_yaw()
        self._target = None
        self._target_qpos = None

    # ---- backend hooks ---------------------------------------------------------------------------
    @abstractmethod
    def _tcp(self) -> np.ndarray:
        """(3,) TCP position in the table frame (m)."""

    @abstractmethod
    def _tcp_yaw(self) -> float:
        """Current finger-closing direction of the TCP in the table plane (rad)."""

    def _send(self, tcp_pos: np.ndarray, yaw: float, gripper: str) -> None:
        """ee_pose path: one control step towards a top-down TCP pose (table frame) with a gripper command."""
        raise NotImplementedError(f"the {self.backend} backend has no ee_pose control path")

    def _arm_qpos(self) -> np.ndarray:
        """Joint path: (n_arm_joints,) measured arm joint positions (rad)."""
        raise NotImplementedError(f"the {self.backend} backend has no joint control path")

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        """Joint path: arm joint positions (rad) that put the TCP at ``tcp_pos`` (m, table frame)
        pointing down with its fingers closing along ``yaw`` (rad), found from ``seed``; None if
        the solver does not converge."""
        raise NotImplementedError(f"the {self.backend} backend has no joint control path")

    def _send_joints(self, qpos: np.ndarray, gripper: str) -> None:
        """Joint path: one control step towards arm joint positions ``qpos`` (rad) with a gripper command."""
        raise NotImplementedError(f"the {self.backend} backend has no joint control path")

    @abstractmethod
    def _cubes_static(self) -> bool:
        """Whether every cube is at rest."""

    def capture_rgbd(self, rgb: bool = False) -> list[RGBDFrame]:
        """One frame of each perception camera (``geometry.PERCEPTION_CAMERA_*``), with the colour
        image if ``rgb``; backends with cameras override this."""
        raise NotImplementedError(f"the {self.backend} backend has no perception camera")

    # ---- where the target object is: the simulator's state or the camera ------------------------
    def _object_position(self, cube: int, s: DecodedState) -> np.ndarray:
        """(3,) position (m, table frame) of cube ``cube`` as this controller perceives it."""
        if self.perception == "state":
            return s.cube_pos[cube]
        frames, depth_std = sense(self.capture_rgbd(), self.sensor_noise, self._sensor_rng)
        estimate = estimate_cube_position(frames, cube, depth_std)
        if estimate is None:
            raise _PrimitiveFailure("target not visible to the camera")
        return estimate

    # ---- interface -------------------------------------------------------------------------------
    def execute(self, action) -> PrimitiveResult:
        action = self._decode(action)
        failure = self.precondition_failure(action)
        if failure is not None:
            return failure
        self.tall_tower_stands = int(self._cubes_below().max()) + 1 >= self.TALL_TOWER_CUBES
        budget = self.budgets[action.primitive]
        self._budget_left = budget
        # Injected failures (the stochastic-primitive setting), drawn as the symbolic backend
        # draws them: a failed grasp closes nothing and lifts away empty ("grasp missed"), a
        # failed placement puts the cube down on the table instead ("placement missed").
        injected = bool(self._failures.random() < self.failure_probs[action.primitive])
        try:
            reason = self._pick(action.target, injected) if action.primitive == PICK else self._place(action, injected)
        except _BudgetExhausted:
            reason = "step budget exhausted"
        except _PrimitiveFailure as failure:
            reason = str(failure)
        return PrimitiveResult(reason is None, budget - self._budget_left, reason, injected and reason is not None)

    def hold(self, steps: int) -> None:
        """Hold the TCP still (gripper unchanged) for ``steps`` control steps, e.g. to let a scene
        set up by ``reset(options={"episode_config": ...})`` settle."""
        self._budget_left = steps
        self._hold(steps)

    # ---- step 1: query ---------------------------------------------------------------------------
    def _query(self) -> DecodedState:
        return read_scene(self.abstract_state())

    def _held(self) -> int:
        return self._query().held

    def _decode(self, action) -> MacroAction:
        """``action`` (index, name or :class:`MacroAction`) in the task's vocabulary."""
        return decode(action, self.task.num_cubes)

    def _supports(self) -> tuple:
        """(N,) each cube's support code now, in the task's code order."""
        return symbolic_state(self.abstract_state()).supports

    def _supporting_cube(self, code: int) -> int:
        """The cube a support code rests on, or -1."""
        return self.task.scene.supporting_cube(code)

    def _expected_support(self, primitive: str, target: int) -> int:
        """The support code a placement ``primitive`` at ``target`` should leave the held cube on."""
        scene = self.task.scene
        if primitive == PLACE_ON:
            return scene.on_cube(target)
        if primitive == PLACE_IN:
            return scene.in_slot(target)
        return scene.table

    def _put_down_xy(self, s: DecodedState, held: int) -> Optional[np.ndarray]:
        """(2,) where ``put_down`` sets the held cube (``geometry.free_table_spot``), or None."""
        return g.free_table_spot(s.cube_pos, held, s.tcp_pos, beside_towers=not self.task.paper_scene)

    def _release(self, held: int) -> None:
        """Let go of the placed cube ``held``: open the gripper part way (``RELEASE``)."""
        self._set_gripper(RELEASE, steps=self.RELEASE_STEPS)

    def _cubes_below(self) -> np.ndarray:
        """(N,) how many cubes each cube rests on now, one on another (0 on the table or in a bin)."""
        return goal_levels(self._supports())

    def _tower_base(self, cube: int) -> int:
        """The bottom cube of the tower that ``cube`` is part of (``cube`` itself on the table)."""
        supports = self._supports()
        while (below := self._supporting_cube(supports[cube])) >= 0:
            cube = below
        return cube

    def _travel_height(self, s: DecodedState, holding: bool) -> float:
        top = float(np.max(s.cube_pos[:, 2])) + g.CUBE_HALF_SIZE
        top = max(top, g.CONTAINER_HEIGHT if self.task.has_containers else 0.0)
        # A held cube hangs ~one half-size below the TCP: add a cube height of room for it.
        return top + self.CLEARANCE + (2 * g.CUBE_HALF_SIZE if holding else 0.0)

    # ---- step 2: waypoints, and the primitives built from them -------------------------------------
    def _choose_yaw(self, yaw: float, s: DecodedState, tcp_target: np.ndarray, ignore: set) -> float:
        """Of the two hand orientations congruent to ``yaw`` modulo 90 degrees within 90 degrees
        of the rest pose, the one that keeps the hand clear of other cubes (by ``HAND_MARGIN``);
        when both do (or neither), the one nearer the rest pose: big wrist turns are where arms
        get into awkward joint configurations."""
        low = self.rest_yaw - np.pi / 2
        first = low + (yaw - low) % (np.pi / 2)

        def score(candidate):
            gap = hand_clearance(s.cube_pos, ignore, tcp_target[:2], tcp_target[2], candidate)
            return (min(gap, self.HAND_MARGIN), -abs(candidate - self.rest_yaw))

        return max((first, first + np.pi / 2), key=score)

    def _pick(self, cube: int, injected: bool = False) -> Optional[str]:
        s = self._query()
        target = self._object_position(cube, s)
        yaw = self._choose_yaw(float(s.cube_yaw[cube]), s, target, ignore={cube})
        travel_z = self._travel_height(s, holding=False)
        self._gripper = OPEN
        # The approach phase (scripted or learned), then the scripted grasp.
        here = self._tcp()
        if here[2] < travel_z - self.SETTLE_TOL:
            self._approach_to(np.r_[here[:2], travel_z], yaw, via=True)
        self._approach_to(np.r_[target[:2], travel_z], yaw, via=True)
        self._approach_to(np.r_[target[:2], target[2] + self.PRE_GRASP_HEIGHT], yaw, via=True)
        self._move_to(target, yaw, tol=self.GRASP_TOL)
        if injected or not self.early_stop:
            self._set_gripper(OPEN if injected else CLOSED, steps=self.CLOSE_STEPS)
        else:
            self._close_on(cube)
        if self._held() != cube:
            self._set_gripper(OPEN, steps=3)
            self._lift_to(travel_z, yaw, via=True)
            return "grasp missed"
        self._lift_to(travel_z, yaw, carrying=True, via=True)
        if self._held() != cube:
            return "object dropped while lifting"
        return None

    def _place(self, action: MacroAction, injected: bool = False) -> Optional[str]:
        s = self._query()
        held = s.held
        tcp_yaw = self._tcp_yaw()
        # Where the held cube sits relative to the TCP (it may have slipped while grasping).
        in_hand = s.cube_pos[held] - s.tcp_pos
        held_rel_yaw = float(s.cube_yaw[held]) - tcp_yaw  # modulo pi/2
        primitive = PUT_DOWN if injected else action.primitive  # missed: down on the table, where put_down puts it
        levels = self._cubes_below()
        tall = primitive == PLACE_ON and levels[action.target] + 2 >= self.TALL_TOWER_CUBES  # the placed cube is 4th or higher
        if primitive == PLACE_ON:
            support = self._object_position(action.target, s)
            centre = support + np.array([0.0, 0.0, 2 * g.CUBE_HALF_SIZE + self.RELEASE_GAP])
            if levels[action.target] >= 1 and not self.task.paper_scene:
                # Plumb over the tower's bottom cube, not centred on the cube below: centring level
                # by level adds up each level's millimetres of error (two simulators' towers of 6
                # leaned 14-17 mm apart), against the base each level's error stands alone.
                centre[:2] = self._object_position(self._tower_base(action.target), s)[:2]
            cube_yaw = float(s.cube_yaw[action.target])
        elif primitive == PLACE_IN:
            sx, sy = g.slots_xy(self.task.num_cubes)[action.target]
            centre = np.array([sx, sy, g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE + self.RELEASE_GAP])
            cube_yaw = 0.0  # square to the bin's walls
        elif primitive == PLACE_AT:  # a marked place on the table (``task.places_xy``), as put_down sets a cube
            px, py = self.task.places_xy[action.target]
            centre = np.array([px, py, g.CUBE_HALF_SIZE + self.RELEASE_GAP])
            cube_yaw = 0.0  # square to the place's marker
        else:
            spot = self._put_down_xy(s, held)
            if spot is None:
                return "no free spot on the table"
            centre = np.array([spot[0], spot[1], g.CUBE_HALF_SIZE + self.RELEASE_GAP])
            cube_yaw = float(s.cube_yaw[held])
        expected = self._expected_support(primitive, action.target)
        tcp_target = centre - in_hand
        ignore = {held} | ({action.target} if primitive == PLACE_ON else set())
        yaw = self._choose_yaw(cube_yaw - held_rel_yaw, s, tcp_target, ignore)
        travel_z = self._travel_height(s, holding=True)
        self._lift_to(travel_z, tcp_yaw, carrying=True, via=True)
        self._move_to(np.r_[tcp_target[:2], travel_z], yaw, carrying=True, via=True)
        if self._held() != held:
            return "object dropped while carrying"
        self._move_to(tcp_target, yaw, carrying=True, tol=self.GRASP_TOL)
        self._release(held)
        self._lift_to(tcp_target[2] + 0.06, yaw, via=True)
        self._wait_static(max_steps=self.TALL_REST_STEPS if tall else self.REST_STEPS)
        if self._supports()[held] != expected or injected:
            return "placement missed"
        return None

    # ---- step 3: execution -------------------------------------------------------------------------
    def _step(self, tcp_pos: np.ndarray, yaw: float, qpos: Optional[np.ndarray] = None) -> None:
        """One control step towards the TCP pose (``tcp_pos``, ``yaw``); on the joint path towards
        ``qpos``, the pose's IK solution unless given."""
        if self._budget_left <= 0:
            raise _BudgetExhausted
        if self.control == "joint":
            if qpos is None:
                qpos = self._ik(tcp_pos, yaw, self._qpos_seed())
            self._send_joints(qpos, self._gripper)
            self._target_qpos = qpos
        else:
            self._send(tcp_pos, yaw, self._gripper)
        self._target = (np.asarray(tcp_pos, dtype=np.float64), float(yaw))
        self._budget_left -= 1
        if self.on_control_step is not None:
            self.on_control_step()

    def _qpos_seed(self) -> np.ndarray:
        """Where IK starts: the last joint target (where the arm is heading), else the measured joints."""
        return self._target_qpos if self._target_qpos is not None else self._arm_qpos()

    def _ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> np.ndarray:
        qpos = self._solve_ik(np.asarray(tcp_pos, dtype=np.float64), float(yaw), seed)
        if qpos is None:
            raise _PrimitiveFailure("no inverse-kinematics solution for a waypoint")
        return qpos

    def _segment_qpos(self, start: np.ndarray, goal: np.ndarray, yaw_start: float, yaw_goal: float, n: int) -> list:
        """Joint path: the (n_arm_joints,) targets of the ``n`` control steps of a straight segment,
        IK solved at knots ``IK_KNOT_SPACING`` apart (each seeded with the one before) and
        interpolated linearly in joint space between them."""
        knots = max(1, int(np.ceil(np.linalg.norm(goal - start) / self.IK_KNOT_SPACING)))
        knots = min(knots, n)
        qs = [self._qpos_seed()]
        for k in range(1, knots + 1):
            f = k / knots
            qs.append(self._ik(start + (goal - start) * f, yaw_start + (yaw_goal - yaw_start) * f, qs[-1]))
        targets = []
        for i in range(1, n + 1):
            x = i / n * knots  # position along the knots
            k = min(int(np.floor(x)), knots - 1)
            targets.append(qs[k] + (qs[k + 1] - qs[k]) * (x - k))
        return targets

    def _move_to(self, goal: np.ndarray, yaw: float, carrying: bool = False, tol: Optional[float] = None,
                 via: bool = False) -> None:
        """Straight Cartesian segment to ``goal`` (m), then wait for the TCP to settle; with
        ``early_stop``, a ``via`` waypoint is left as soon as the TCP is within ``VIA_TOL``, and
        the settle test may pass right after the segment (its speed over the segment's last step)."""
        start = self._tcp()
        max_step = self.MAX_CARRY_STEP if carrying else self.MAX_SEGMENT_STEP
        yaw_start = self._tcp_yaw()
        yaw_goal = nearest_equivalent(yaw, yaw_start, 2 * np.pi)
        # Turn the wrist gradually too: a large orientation jump sends an operational-space
        # controller (robosuite's OSC) through wild joint configurations.
        n = max(1, int(np.ceil(max(np.linalg.norm(goal - start) / max_step, abs(yaw_goal - yaw_start) / self.MAX_YAW_STEP))))
        qpos = self._segment_qpos(start, goal, yaw_start, yaw_goal, n) if self.control == "joint" else [None] * n
        previous = None
        for k in range(1, n + 1):
            if k == n and self.early_stop:
                previous = self._tcp()  # where the TCP was one step before the first settle test
            self._step(start + (goal - start) * k / n, yaw_start + (yaw_goal - yaw_start) * k / n, qpos[k - 1])
        goal_qpos = qpos[-1]
        tol = self.SETTLE_TOL if tol is None else tol
        via = via and self.early_stop
        for _ in range(self.SETTLE_STEPS):
            here = self._tcp()
            if via and np.linalg.norm(here - goal) <= self.VIA_TOL:
                break
            # Settled: close to the goal and no longer moving (a lagging arm may pass through).
            slow = previous is not None and np.linalg.norm(here - previous) <= self.SETTLE_SPEED
            if slow and np.linalg.norm(here - goal) <= tol:
                break
            previous = here
            self._step(goal, yaw_goal, goal_qpos)

    def _lift_to(self, z: float, yaw: float, carrying: bool = False, via: bool = False) -> None:
        here = self._tcp()
        if here[2] < z - self.SETTLE_TOL:
            self._move_to(np.r_[here[:2], z], yaw, carrying=carrying, via=via)

    def _approach_to(self, goal: np.ndarray, yaw: float, via: bool = False) -> None:
        """Bring the TCP to ``goal`` (m) turning the wrist to ``yaw``: a scripted segment (a
        ``via`` waypoint of ``_move_to``), or the learned approach policy (which moves the TCP;
        the wrist turns at ``MAX_YAW_STEP``)."""
        if self.approach_policy is None:
            self._move_to(goal, yaw, via=via)
            return
        yaw_now = self._tcp_yaw()
        yaw_goal = nearest_equivalent(yaw, yaw_now, 2 * np.pi)
        # Like a scripted segment that does not settle in time, a reach that runs out of steps
        # hands over where it is: the grasp after it checks the outcome.
        for _ in range(ap.MAX_REACH_STEPS):
            tcp = self._tcp()
            if yaw_now == yaw_goal and ap.is_reached(tcp, goal, self.gripper_open()):
                return
            yaw_now = self.turn_wrist(yaw_now, yaw_goal)
            self.approach_step(self.approach_policy.act(tcp, goal), yaw_now)

    # ---- for the approach primitive's training env (policies.primitives.approach_env) ----------------------
    def tcp_position(self) -> np.ndarray:
        """(3,) TCP position (m, table frame)."""
        return self._tcp()

    def gripper_open(self) -> bool:
        return self._gripper == OPEN

    def turn_wrist(self, yaw: float, goal: float) -> float:
        """The wrist yaw one control step from ``yaw`` towards ``goal`` (rad), at ``MAX_YAW_STEP``."""
        return yaw + float(np.clip(goal - yaw, -self.MAX_YAW_STEP, self.MAX_YAW_STEP))

    def set_step_budget(self, steps: int) -> None:
        """Allow ``steps`` more control steps outside a primitive (``approach_step``, ``reach``)."""
        self._budget_left = steps

    def reach(self, goal: np.ndarray, yaw: float, steps: int) -> int:
        """The scripted segment to ``goal`` (m) within ``steps`` control steps (the gripper open);
        returns the steps it took."""
        self._gripper = OPEN
        self._budget_left = steps
        try:
            self._move_to(goal, yaw)
        except _BudgetExhausted:
            pass
        return steps - self._budget_left

    def approach_step(self, action: np.ndarray, yaw: float) -> None:
        """One control step of an approach action (:func:`policies.primitives.approach.approach_command`)."""
        tcp_target, gripper_open = ap.approach_command(self._tcp(), action)
        self._gripper = OPEN if gripper_open else CLOSED
        self._step(tcp_target, yaw)

    def _hold_pose(self) -> tuple[np.ndarray, float, Optional[np.ndarray]]:
        """The pose to hold still at: the last commanded one (where a lagging arm is still
        heading), or where the TCP is at the start of an episode; with its joint targets on the
        joint path (the measured joints at the start of an episode)."""
        if self._target is not None:
            return (*self._target, self._target_qpos)
        return self._tcp(), self._tcp_yaw(), (self._arm_qpos() if self.control == "joint" else None)

    def _hold(self, steps: int, until: Optional[Callable[[], bool]] = None) -> None:
        """Hold the last commanded pose for ``steps`` control steps, or until ``until()``."""
        here, yaw, qpos = self._hold_pose()
        for _ in range(steps):
            if until is not None and until():
                return
            self._step(here, yaw, qpos)

    def _set_gripper(self, command: str, steps: int) -> None:
        """Hold the TCP still and drive the gripper for ``steps`` control steps."""
        self._gripper = command
        self._hold(steps)

    def _close_on(self, cube: int) -> None:
        """Close the gripper on ``cube`` (``early_stop``): at least ``MIN_CLOSE_STEPS`` control
        steps, then until the cube is held, ``CLOSE_STEPS`` at most. The command stays closed
        afterwards, so the fingers go on squeezing while the arm lifts."""
        self._gripper = CLOSED
        self._hold(self.MIN_CLOSE_STEPS)
        self._hold(self.CLOSE_STEPS - self.MIN_CLOSE_STEPS, until=lambda: self._held() == cube)

    def _wait_static(self, max_steps: int) -> None:
        self._hold(max_steps, until=self._cubes_static)


class _BudgetExhausted(Exception):
    """Raised inside a primitive when its control-step budget is used up."""


class _PrimitiveFailure(Exception):
    """Raised inside a primitive that cannot go on; its message is the failure reason."""
