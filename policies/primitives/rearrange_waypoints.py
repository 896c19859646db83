"""The rearrangement family's side of the shared waypoint primitives, for every simulator.

:class:`RearrangeWaypointsMixin` goes before a backend's primitive controller in the bases of the
family's controller (``maniskill_dthrl.rearrange_controller``, ``robosuite_dthrl.rearrange_controller``):

    class ManiSkillRearrangeController(RearrangeWaypointsMixin, ManiSkillPrimitiveController): ...

It supplies the family hooks of :class:`~policies.primitives.waypoints.WaypointPrimitiveController`
(``_decode``, ``_supports``, ``_supporting_cube``, ``_expected_support``, ``_put_down_xy``,
``_release``) and the family's interface (the live symbolic state, preconditions from
``rearrange.inapplicable_reason``, the optimal plan length, the observation), all read from one
dict of the live scene that the backend's ``_scene()`` returns (the backend reads the poses; the
rest is here once):

    pos (N, 3) cube centres (m, table frame), yaw (N,) modulo pi/2, tcp (3,), opening (m),
    held (cube index or -1), supports (N,) codes (``rearrange_scene.support_codes``),
    obs (REARRANGE_STATE_DIM,) the observation, frame (the camera's split frame, for the mask).

The backend also sets ``self.task``, ``self.goal`` and ``self.episode`` and, at each reset,
``self._reachable = {}`` (``_put_down_xy``'s memory).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from policies.core import geometry as g
from policies.core.controller import PrimitiveResult
from policies.core.macro_actions import PLACE_AT, PLACE_ON, MacroAction
from policies.core.rearrange import MAX_TOWER_HEIGHT, TABLE_SPOTS_XY, RearrangeEpisode, RState, tower_level
from policies.core.rearrange_observation import mask_of
from policies.core.rearrange_planner import planner_for
from policies.core.state import DecodedState
from policies.primitives.waypoints import OPEN, WaypointPrimitiveController

PUT_DOWN_FREE_RADIUS = 0.05
"""m: a table spot is free for ``put_down`` when no other cube's centre lies this close to it in
xy (the spots are 10 cm apart)."""

MAX_TRAVEL_Z = 2 * g.CUBE_HALF_SIZE * MAX_TOWER_HEIGHT + WaypointPrimitiveController.CLEARANCE + 2 * g.CUBE_HALF_SIZE
"""m: the highest travel height of a placement (``_travel_height`` over a tower at the height cap,
holding a cube): 0.29 m."""


class RearrangeWaypointsMixin:
    """The family's hooks and interface over a backend's ``_scene()`` (module docstring)."""

    def _scene(self) -> dict:
        raise NotImplementedError

    # ---- interface -------------------------------------------------------------------------------
    def abstract_state(self) -> np.ndarray:
        return self._scene()["obs"].copy()

    def true_state(self) -> np.ndarray:
        """The observation of the ``true`` setting (here the same as ``abstract_state``)."""
        return self.abstract_state()

    def action_mask(self) -> np.ndarray:
        return mask_of(self._scene()["frame"])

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
        the gripper fully open before the hand lifts. Seed 1125 at 10 cubes (ManiSkill): a cube
        stayed wedged in the part-opened hand and rose with it, 9 placements in a row "missed"."""
        super()._release(held)
        if self._held() == held:
            self._set_gripper(OPEN, steps=self.RELEASE_STEPS)

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        """The backend's IK, always searching first from the base joint on the target's bearing
        (the shared rule does so only while a tall tower stands). Seeded only from the last
        target, a ManiSkill grasp at the near row's corner (-0.27, -0.3) once converged to a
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
