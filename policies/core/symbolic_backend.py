"""The ``symbolic`` backend: macro-actions applied with the tasks' symbolic model, no physics.

A tool for tests, tuning and screening: it has the spaces, the episode sampling and the failure
contract of the simulator backends (``make_controller("symbolic", task)``, ``gym.make("DTHRL-Stack-v0",
backend="symbolic")``), so a policy, a training loop or a test runs on it unchanged, thousands of
episodes a second. The headline results are evaluations in ManiSkill or robosuite, but they use
it too: tuning scores candidates in it, two HAC online rows train in it, the shipped seeds are
chosen on it (docs/tasks_and_primitives.md, the symbolic backend).

What it does per macro-action: the precondition check every backend uses
(``policies.core.tasks.inapplicable_reason``: a zero-step failure with its reason), then the
intended symbolic effect, with the cubes moved to where the primitive would put them (a picked
cube rises with the TCP to travel height, ``place_on`` sets it on the target cube, ``place_in``
on the bin's floor in the slot, ``put_down`` on the table spot the waypoint pipeline chooses,
``geometry.free_table_spot``). ``failure_probs`` makes primitives fail at random as a real one can:
a failed pick leaves the cube where it was ("grasp missed"), a failed placement drops the cube on
the table ("placement missed"). A successful primitive takes ``NOMINAL_STEPS`` control steps (the
means of the ManiSkill expert's primitives), a failed one its share ``FAILED_STEP_SHARE`` of them.

Episodes: ``reset(seed)`` draws the scene from ``np.random.RandomState(seed)`` exactly as the
ManiSkill task does (the robot's initial-joint noise first, then ``TaskSpec.sample_config``), so a
seed gives the same cubes, bins and goal as in ManiSkill (checked by ``tests/test_symbolic_backend.py``).
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from policies.core import geometry as g
from policies.core.controller import PrimitiveController, PrimitiveResult, checked_failure_probs, failure_stream
from policies.core.macro_actions import PICK, PLACE_IN, PLACE_ON, PUT_DOWN, decode
from policies.core.scene import CONTAINER_KIND_RGBA, CONTAINER_KINDS, CUBE_COLOUR_RGBA, CUBE_COLOURS
from policies.core.tasks import EpisodeConfig, TaskSpec, read_scene

NOMINAL_STEPS = {PICK: 46, PLACE_ON: 50, PLACE_IN: 57, PUT_DOWN: 48}
"""Control steps of a successful primitive: the ManiSkill expert's means (20 episodes, pick 46.3,
place_on 50.2, place_in 56.6; put_down, which the expert never uses, set like place_on)."""
FAILED_STEP_SHARE = 0.75
REST_TCP = (0.0, 0.0, 0.18)
"""TCP position (m, table frame) after a reset: about where the Panda's reset pose puts it in
both simulators."""
OPEN_GRIPPER = 0.08  # m between the fingers, open
CLOSED_ON_CUBE = 2 * g.CUBE_HALF_SIZE  # m between the fingers holding a cube
ROBOT_INIT_QPOS_DIM = 9
"""Numbers of the Panda's initial-joint noise that the ManiSkill task draws before the scene."""
ROBOT_INIT_QPOS_NOISE = 0.02


class SymbolicPrimitiveController(PrimitiveController):
    """Primitive controller of the symbolic model.

    Args:
        task: the task spec.
        failure_probs: per primitive name (``"pick"``, ``"place_on"``, ``"place_in"``,
            ``"put_down"``) the probability that an applicable primitive fails; none by default.
        render: accepted for the interface; ``render()`` always draws a top-down picture.
        budgets: accepted for the interface (a symbolic primitive never runs out of steps).
        record: must be False: the symbolic model has no native demo format.
    """

    backend = "symbolic"
    IMAGE_SIZE = 128

    def __init__(self, task: TaskSpec, failure_probs: Optional[dict[str, float]] = None, render: bool = False,
                 budgets: Optional[dict[str, int]] = None, record: bool = False):
        if record:
            raise ValueError("the symbolic backend records nothing (it has no native demo format)")
        self.task = task
        self.failure_probs = checked_failure_probs(failure_probs)
        self._rng = np.random.default_rng()
        self._config: Optional[EpisodeConfig] = None
        self._state: Optional[np.ndarray] = None

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        if seed is None:
            seed = int(np.random.default_rng().integers(2**31))
        scene_rng = np.random.RandomState(seed)
        scene_rng.normal(0.0, ROBOT_INIT_QPOS_NOISE, ROBOT_INIT_QPOS_DIM)  # what ManiSkill draws first
        config = (options or {}).get("episode_config")
        config = self.task.sample_config(scene_rng) if config is None else self.task.checked_config(config)
        self._config = config
        self._rng = failure_stream(seed)
        self._state = self.task.initial_state(config, tcp_pos=REST_TCP, gripper_opening=OPEN_GRIPPER)
        return self.abstract_state()

    def execute(self, action) -> PrimitiveResult:
        action = decode(action, self.task.num_cubes)
        failure = self.precondition_failure(action)
        if failure is not None:
            return failure
        s = read_scene(self._state)
        pos, yaw, held = s.cube_pos.copy(), s.cube_yaw.copy(), s.held
        steps = NOMINAL_STEPS[action.primitive]
        failed = self._rng.random() < self.failure_probs[action.primitive]
        if action.primitive == PICK:
            cube = action.target
            travel_z = self._travel_height(pos)
            if failed:
                self._set(pos, yaw, np.r_[pos[cube, :2], travel_z], -1)
                return PrimitiveResult(False, int(steps * FAILED_STEP_SHARE), "grasp missed", injected=True)
            pos[cube] = np.r_[pos[cube, :2], travel_z]
            self._set(pos, yaw, pos[cube], cube)
            return PrimitiveResult(True, steps)
        if failed or action.primitive == PUT_DOWN:
            spot = g.free_table_spot(pos, held, s.tcp_pos, beside_towers=not self.task.paper_scene)
            if spot is None:
                return PrimitiveResult(False, int(steps * FAILED_STEP_SHARE), "no free spot on the table")
            pos[held] = np.r_[spot, g.CUBE_HALF_SIZE]
        elif action.primitive == PLACE_ON:
            pos[held] = pos[action.target] + np.array([0.0, 0.0, 2 * g.CUBE_HALF_SIZE])
            yaw[held] = yaw[action.target]
        elif action.primitive == PLACE_IN:
            sx, sy = g.slots_xy(self.task.num_cubes)[action.target]
            pos[held] = np.array([sx, sy, g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE])
            yaw[held] = 0.0
        tcp = pos[held] + np.array([0.0, 0.0, 0.06])  # lifted clear after the release
        self._set(pos, yaw, tcp, -1)
        if failed:
            return PrimitiveResult(False, int(steps * FAILED_STEP_SHARE), "placement missed", injected=True)
        return PrimitiveResult(True, steps)

    def abstract_state(self) -> np.ndarray:
        return self._state.copy()

    def evaluate(self) -> dict[str, Any]:
        return {"success": bool(self.task.is_success(self._state))}

    def render(self) -> np.ndarray:
        """(IMAGE_SIZE, IMAGE_SIZE, 3) uint8 top-down picture: the bins' slots, then the cubes
        in their colours, lower cubes first (x up, y to the left, 1 px = 5 mm)."""
        n = self.IMAGE_SIZE
        image = np.full((n, n, 3), 235, dtype=np.uint8)
        s = read_scene(self._state)
        slot_xy = g.slots_xy(self.task.num_cubes)

        def square(xy, half, rgb):
            row, col = int(n / 2 - xy[0] / 0.005), int(n / 2 - xy[1] / 0.005)
            r = max(1, int(half / 0.005))
            image[max(0, row - r):max(0, row + r), max(0, col - r):max(0, col + r)] = rgb

        for k, ctype in enumerate(self._config.slot_containers):
            if ctype != g.CONTAINER_NONE:
                rgba = CONTAINER_KIND_RGBA[CONTAINER_KINDS[ctype]]
                square(slot_xy[k], g.CONTAINER_OUTER_HALF, [int(255 * c) for c in rgba[:3]])
        for i in np.argsort(s.cube_pos[:, 2]):
            square(s.cube_pos[i], g.CUBE_HALF_SIZE, [int(255 * c) for c in CUBE_COLOUR_RGBA[CUBE_COLOURS[i]][:3]])
        return image

    def close(self) -> None:
        pass

    @property
    def episode_config(self) -> EpisodeConfig:
        return self._config

    # ---- helpers ---------------------------------------------------------------------------------
    def _travel_height(self, pos: np.ndarray) -> float:
        """Where a picked cube's centre rises to (m): travel height above the tallest object, plus
        half a cube."""
        top = float(np.max(pos[:, 2])) + g.CUBE_HALF_SIZE
        top = max(top, g.CONTAINER_HEIGHT if self.task.has_containers else 0.0)
        return top + g.TRAVEL_CLEARANCE + g.CUBE_HALF_SIZE

    def _set(self, pos: np.ndarray, yaw: np.ndarray, tcp: np.ndarray, held: int) -> None:
        s = read_scene(self._state)
        self._state = self.task.encode(pos, yaw, tcp, CLOSED_ON_CUBE if held >= 0 else OPEN_GRIPPER, held,
                                       s.slot_containers, s.goal_supports)
