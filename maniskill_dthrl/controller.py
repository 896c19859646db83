"""The ManiSkill3 primitive controller: macro-actions executed on a real SAPIEN/PhysX scene.

Every primitive runs the three-step pipeline of DT-HRL:

1. **query** the live state: cube poses, TCP pose, which cube is held (``env.abstract_states``);
2. **compute waypoints** from it: a safe travel height above the tallest object, a yaw that
   aligns the fingers with the cube's faces (turning the wrist by at most 45 degrees), grasp and
   release heights that compensate for where the cube actually sits in the hand;
3. **execute** them with ManiSkill's ``pd_ee_pose`` controller (absolute TCP pose through IK),
   interpolating straight Cartesian segments and waiting for the TCP to settle.

A primitive stops at its step budget; preconditions come from ``policies.tasks`` (the planner's
own), and the outcome is checked against the intended symbolic effect.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles

from policies import geometry as g
from policies.controller import PrimitiveController, PrimitiveResult
from policies.macro_actions import PICK, PLACE_IN, PLACE_ON, MacroAction, decode
from policies.state import decode_state
from policies.tasks import EpisodeConfig, TaskSpec, symbolic_state

from . import tasks as _tasks  # noqa: F401  (registers the ManiSkill ids)

CONTROL_MODE = "pd_ee_pose"
GRIPPER_OPEN, GRIPPER_CLOSED = 1.0, -1.0
GRIPPER_RELEASE = 0.5
"""Gripper action when letting go: fingers open to ~3 cm each, clear of the bin walls."""


def _grasp_rotation(yaw: float) -> np.ndarray:
    """(3, 3) TCP rotation pointing straight down, fingers closing along ``yaw`` (rad)."""
    c, s = np.cos(yaw), np.sin(yaw)
    closing = np.array([c, s, 0.0])
    approaching = np.array([0.0, 0.0, -1.0])
    return np.stack([np.cross(closing, approaching), closing, approaching], axis=1)


def _nearest_equivalent(angle: float, reference: float, period: float) -> float:
    """The angle congruent to ``angle`` modulo ``period`` that is closest to ``reference``."""
    return reference + (angle - reference + period / 2) % period - period / 2


# The Panda hand seen from above: a box ~22 cm long along the finger-closing axis and ~8 cm wide,
# whose underside is ~4.5 cm above the TCP. Used to keep it off neighbouring towers.
HAND_HALF_LENGTH = 0.11
HAND_HALF_WIDTH = 0.04
HAND_BOTTOM_ABOVE_TCP = 0.045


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


class ManiSkillPrimitiveController(PrimitiveController):
    """Primitive controller over ``StackCubeSequence-v1`` / ``SpatialSort-v1``.

    Args:
        task: the task spec.
        render: build a renderer (needed for ``render()``); off by default for speed.
        sim_backend: ManiSkill simulation backend, "physx_cpu" by default.
        budgets: per-primitive control-step budgets, overriding ``STEP_BUDGETS``.
        env_kwargs: extra keyword arguments for ``gym.make`` of the ManiSkill task.
    """

    backend = "maniskill"
    STEP_BUDGETS = {PICK: 160, PLACE_ON: 160, PLACE_IN: 160, "put_down": 160}
    MAX_SEGMENT_STEP = 0.025  # m per control step (20 Hz) on free moves
    MAX_CARRY_STEP = 0.02  # m per control step while holding a cube
    SETTLE_TOL = 0.004  # m, TCP distance to a waypoint that counts as reached
    SETTLE_STEPS = 12  # extra steps allowed for the TCP to settle on a waypoint
    CLEARANCE = 0.05  # m above the tallest object for travel

    def __init__(
        self,
        task: TaskSpec,
        render: bool = False,
        sim_backend: str = "physx_cpu",
        budgets: Optional[dict[str, int]] = None,
        **env_kwargs: Any,
    ):
        self.task = task
        self.budgets = {**self.STEP_BUDGETS, **(budgets or {})}
        kwargs = dict(
            obs_mode="state",
            control_mode=CONTROL_MODE,
            sim_backend=sim_backend,
            render_backend="cpu" if render else "none",
            render_mode="rgb_array" if render else None,
            reward_mode="sparse",
        )
        kwargs.update(env_kwargs)
        self.env = gym.make(task.maniskill_id, disable_env_checker=True, **kwargs)
        self.sim = self.env.unwrapped
        self._base = np.asarray(g.ROBOT_BASE_XYZ)
        self._budget_left = 0
        self._gripper = GRIPPER_OPEN
        self._rest_yaw = 0.0

    # ---- interface -----------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        options = dict(options or {})
        config = options.get("episode_config")
        if isinstance(config, EpisodeConfig):
            options["episode_config"] = config.to_dict()
        self.env.reset(seed=seed, options=options)
        self._gripper = GRIPPER_OPEN
        self._rest_yaw = self._tcp_yaw()
        return self.abstract_state()

    def abstract_state(self) -> np.ndarray:
        return self.sim.abstract_states()[0]

    def evaluate(self) -> dict[str, Any]:
        info = self.sim.evaluate()
        return {k: (bool(v[0]) if v.dtype == torch.bool and v.ndim == 1 else v[0].cpu().numpy()) for k, v in info.items()}

    def render(self) -> np.ndarray:
        frame = self.env.render()
        return np.asarray(frame[0].cpu().numpy() if hasattr(frame, "cpu") else frame[0], dtype=np.uint8)

    def close(self) -> None:
        self.env.close()

    @property
    def episode_config(self) -> EpisodeConfig:
        return self.sim.episode_configs[0]

    def execute(self, action) -> PrimitiveResult:
        action = decode(action)
        failure = self.precondition_failure(action)
        if failure is not None:
            return failure
        self._budget_left = self.budgets[action.primitive]
        used = lambda: self.budgets[action.primitive] - self._budget_left  # noqa: E731
        try:
            if action.primitive == PICK:
                reason = self._pick(action.target)
            else:
                reason = self._place(action)
        except _BudgetExhausted:
            reason = "step budget exhausted"
        return PrimitiveResult(reason is None, used(), reason)

    # ---- step 1: query -------------------------------------------------------------------------
    def _query(self):
        return decode_state(self.abstract_state())

    def _tcp_yaw(self) -> float:
        """Current finger-closing direction of the TCP in the table plane (rad)."""
        rot = self.sim.agent.tcp.pose.to_transformation_matrix()[0, :3, :3].cpu().numpy()
        return float(np.arctan2(rot[1, 1], rot[0, 1]))

    def _choose_yaw(self, yaw: float, s, tcp_target: np.ndarray, ignore: set) -> float:
        """Of the two hand orientations congruent to ``yaw`` modulo 90 degrees within 90 degrees
        of the rest pose (so the wrist never winds up), the one that keeps the hand clearest of
        other cubes; on a tie the one needing the least wrist rotation."""
        low = self._rest_yaw - np.pi / 2
        first = low + (yaw - low) % (np.pi / 2)
        current = self._tcp_yaw()

        def score(candidate):
            gap = hand_clearance(s.cube_pos, ignore, tcp_target[:2], tcp_target[2], candidate)
            return (min(gap, 0.02), -abs(_nearest_equivalent(candidate, current, 2 * np.pi) - current))

        return max((first, first + np.pi / 2), key=score)

    def _travel_height(self, s, holding: bool) -> float:
        top = float(np.max(s.cube_pos[:, 2])) + g.CUBE_HALF_SIZE
        top = max(top, g.CONTAINER_HEIGHT if self.task.has_containers else 0.0)
        # A held cube hangs ~one half-size below the TCP: add a cube height of room for it.
        return top + self.CLEARANCE + (2 * g.CUBE_HALF_SIZE if holding else 0.0)

    # ---- step 2: waypoints, and the primitives built from them ----------------------------------
    def _pick(self, cube: int) -> Optional[str]:
        s = self._query()
        target = s.cube_pos[cube]
        # The fingers may close along any of the cube's four face normals.
        yaw = self._choose_yaw(float(s.cube_yaw[cube]), s, target, ignore={cube})
        travel_z = self._travel_height(s, holding=False)
        self._set_gripper(GRIPPER_OPEN, steps=0)
        self._lift_to(travel_z, yaw)
        self._move_to(np.r_[target[:2], travel_z], yaw)
        self._move_to(np.r_[target[:2], target[2] + 0.04], yaw)
        self._move_to(target, yaw, tol=0.003)
        self._set_gripper(GRIPPER_CLOSED, steps=6)
        if self._held() != cube:
            self._set_gripper(GRIPPER_OPEN, steps=3)
            self._lift_to(travel_z, yaw)
            return "grasp missed"
        self._lift_to(travel_z, yaw, carrying=True)
        if self._held() != cube:
            return "object dropped while lifting"
        return None

    def _place(self, action: MacroAction) -> Optional[str]:
        s = self._query()
        held = s.held
        tcp_yaw = self._tcp_yaw()
        # Where the held cube sits relative to the TCP (it may have slipped while grasping).
        in_hand = s.cube_pos[held] - s.tcp_pos
        held_rel_yaw = float(s.cube_yaw[held]) - tcp_yaw  # modulo pi/2
        if action.primitive == PLACE_ON:
            support = s.cube_pos[action.target]
            centre = support + np.array([0.0, 0.0, 2 * g.CUBE_HALF_SIZE + 0.004])
            cube_yaw = float(s.cube_yaw[action.target])
            expected = g.SUPPORT_ON_CUBE + action.target
        elif action.primitive == PLACE_IN:
            sx, sy = g.SLOT_XY[action.target]
            centre = np.array([sx, sy, g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE + 0.004])
            cube_yaw = 0.0  # square to the bin's walls
            expected = g.SUPPORT_IN_SLOT + action.target
        else:
            spot = self._free_table_spot(s, held)
            if spot is None:
                return "no free spot on the table"
            centre = np.array([spot[0], spot[1], g.CUBE_HALF_SIZE + 0.004])
            cube_yaw = float(s.cube_yaw[held])
            expected = g.SUPPORT_TABLE
        tcp_target = centre - in_hand
        ignore = {held} | ({action.target} if action.primitive == PLACE_ON else set())
        yaw = self._choose_yaw(cube_yaw - held_rel_yaw, s, tcp_target, ignore)
        travel_z = self._travel_height(s, holding=True)
        self._lift_to(travel_z, tcp_yaw, carrying=True)
        self._move_to(np.r_[tcp_target[:2], travel_z], yaw, carrying=True)
        if self._held() != held:
            return "object dropped while carrying"
        self._move_to(tcp_target, yaw, carrying=True, tol=0.003)
        self._set_gripper(GRIPPER_RELEASE, steps=4)
        self._lift_to(tcp_target[2] + 0.06, yaw)
        self._wait_static(max_steps=10)
        if symbolic_state(self.abstract_state()).supports[held] != expected:
            return "placement missed"
        return None

    def _free_table_spot(self, s, held: int) -> Optional[np.ndarray]:
        """The spawn-region grid point nearest the TCP that is clear of every other cube."""
        (x_lo, x_hi), (y_lo, y_hi) = g.CUBE_SPAWN_X, g.CUBE_SPAWN_Y
        xs, ys = np.meshgrid(np.linspace(x_lo, x_hi, 10), np.linspace(y_lo, y_hi, 21))
        grid = np.stack([xs.ravel(), ys.ravel()], 1)
        others = np.delete(s.cube_pos[:, :2], held, axis=0)
        clear = np.all(np.linalg.norm(grid[:, None] - others[None], axis=-1) >= g.CUBE_MIN_SEPARATION, axis=1)
        if not clear.any():
            return None
        candidates = grid[clear]
        return candidates[np.argmin(np.linalg.norm(candidates - s.tcp_pos[:2], axis=1))]

    # ---- step 3: execution with pd_ee_pose -----------------------------------------------------
    def _held(self) -> int:
        return self._query().held

    def _step(self, tcp_pos: np.ndarray, yaw: float) -> None:
        if self._budget_left <= 0:
            raise _BudgetExhausted
        rot = torch.as_tensor(_grasp_rotation(yaw), dtype=torch.float32)
        euler = matrix_to_euler_angles(rot, "XYZ").numpy()
        action = np.concatenate([tcp_pos - self._base, euler, [self._gripper]]).astype(np.float32)
        self.env.step(action)
        self._budget_left -= 1

    def _tcp(self) -> np.ndarray:
        return self.sim.agent.tcp.pose.p[0].cpu().numpy().astype(np.float64)

    def _move_to(self, goal: np.ndarray, yaw: float, carrying: bool = False, tol: Optional[float] = None) -> None:
        """Straight Cartesian segment to ``goal`` (m), then wait for the TCP to settle."""
        start = self._tcp()
        max_step = self.MAX_CARRY_STEP if carrying else self.MAX_SEGMENT_STEP
        n = max(1, int(np.ceil(np.linalg.norm(goal - start) / max_step)))
        yaw_start = self._tcp_yaw()
        yaw_goal = _nearest_equivalent(yaw, yaw_start, 2 * np.pi)
        for k in range(1, n + 1):
            self._step(start + (goal - start) * k / n, yaw_start + (yaw_goal - yaw_start) * k / n)
        tol = self.SETTLE_TOL if tol is None else tol
        for _ in range(self.SETTLE_STEPS):
            if np.linalg.norm(self._tcp() - goal) <= tol:
                break
            self._step(goal, yaw_goal)

    def _lift_to(self, z: float, yaw: float, carrying: bool = False) -> None:
        here = self._tcp()
        if here[2] < z - self.SETTLE_TOL:
            self._move_to(np.r_[here[:2], z], yaw, carrying=carrying)

    def _set_gripper(self, command: float, steps: int) -> None:
        """Hold the TCP where it is and drive the gripper for ``steps`` control steps."""
        self._gripper = command
        here, yaw = self._tcp(), self._tcp_yaw()
        for _ in range(steps):
            self._step(here, yaw)

    def _wait_static(self, max_steps: int) -> None:
        here, yaw = self._tcp(), self._tcp_yaw()
        for _ in range(max_steps):
            if bool(self.sim.evaluate()["cubes_static"][0]):
                return
            self._step(here, yaw)


class _BudgetExhausted(Exception):
    """Raised inside a primitive when its control-step budget is used up."""
