"""The joint control path of the shared waypoint pipeline, in both simulators: inverse kinematics
once per knot, joint targets interpolated between knots, and the old TCP-pose path beside it."""

import numpy as np
import pytest

from policies.core.controller import make_controller

pytestmark = pytest.mark.sim

MOVE = np.array([0.12, -0.15, -0.06])  # m: a long diagonal segment from the reset pose, down and across


def _distance_to_segment(points: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
    d = goal - start
    f = np.clip((points - start) @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (start + f[:, None] * d), axis=1)


@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
@pytest.mark.parametrize("control", ["joint", "ee_pose"])
def test_a_segment_reaches_its_goal_along_a_straight_line(backend, control):
    c = make_controller(backend, "stack", control=control)
    try:
        c.reset(seed=3)
        start, yaw = c.tcp_position(), c._tcp_yaw()
        goal = start + MOVE
        path = []
        c.on_control_step = lambda: path.append(c.tcp_position())
        steps = c.reach(goal, yaw + 0.4, steps=80)
        assert steps < 80 and np.linalg.norm(c.tcp_position() - goal) <= c.SETTLE_TOL
        assert abs(c._tcp_yaw() - (yaw + 0.4)) < 0.02
        # the arm follows the line: it lags behind its targets, but on the joint path not off the
        # line (measured: 3-6 mm at the start of the move); robosuite's OSC swings ~8 mm wide
        off_line = _distance_to_segment(np.array(path), start, goal).max()
        assert off_line < (0.007 if control == "joint" else 0.012)
    finally:
        c.close()


def test_joint_targets_between_knots_stay_on_the_line():
    """The commanded TCP (forward kinematics of each interpolated joint target) is within 1 mm
    of the straight segment, with IK solved only at knots 5 cm apart."""
    from policies.core import geometry as g

    c = make_controller("maniskill", "stack")
    try:
        c.reset(seed=3)
        start, yaw = c.tcp_position(), c._tcp_yaw()
        goal = start + MOVE
        solved = []
        solve = c._solve_ik
        c._solve_ik = lambda *a: solved.append(a[0]) or solve(*a)
        targets = c._segment_qpos(start, goal, yaw, yaw + 0.4, n=12)
        assert len(targets) == 12 and len(solved) == int(np.ceil(np.linalg.norm(MOVE) / c.IK_KNOT_SPACING))
        model, tcp_index, arm = c._pinocchio()
        full = c.sim.agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)
        commanded = []
        for q in targets:
            full[arm] = q
            model.compute_forward_kinematics(full)
            commanded.append(np.asarray(model.get_link_pose(tcp_index).p) + np.asarray(g.ROBOT_BASE_XYZ))
        assert np.linalg.norm(commanded[-1] - goal) < 1e-3
        assert _distance_to_segment(np.array(commanded), start, goal).max() < 1e-3
    finally:
        c.close()


@pytest.mark.parametrize("backend", ["maniskill", "robosuite"])
def test_unreachable_waypoint_fails_the_primitive_without_raising(backend, monkeypatch):
    c = make_controller(backend, "stack")
    try:
        c.reset(seed=0)
        monkeypatch.setattr(c, "_solve_ik", lambda *a: None)
        r = c.execute("pick(red)")
        assert (r.success, r.reason) == (False, "no inverse-kinematics solution for a waypoint")
    finally:
        c.close()
