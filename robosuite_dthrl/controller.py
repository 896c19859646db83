"""The robosuite primitive controller: the same macro-actions on a MuJoCo scene.

The waypoint logic is shared with the ManiSkill backend (``policies.primitives.waypoints``); this module
supplies the robosuite side: the task env (``hard_reset=False``, so a reset does not recompile
the model), reading the grip site, inverse kinematics (damped least squares on MuJoCo's site
Jacobian, in a scratch ``MjData``) and executing waypoints with robosuite's JOINT_POSITION
controller in absolute mode (joint targets, 20 Hz), or on the old path with its OSC_POSE
controller in absolute mode (target pose in the world frame, the operational-space law at every
one of the 25 physics substeps of a control step).
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import mujoco
import numpy as np
import robosuite
from robosuite.controllers import load_composite_controller_config
from scipy.spatial.transform import Rotation

from policies.core import geometry as g
from policies.core.tasks import EpisodeConfig, TaskSpec, task_size_kwargs
from policies.primitives.perception import RGBDFrame, intrinsic_from_fovy
from policies.primitives.waypoints import CLOSED, OPEN, RELEASE, WaypointPrimitiveController, early_stop_or_default
from robosuite_dthrl import tasks as _tasks  # noqa: F401  (registers the robosuite envs)
from robosuite_dthrl.recording import RobosuiteRecorder
from robosuite_dthrl.tasks import PERCEPTION_CAMERA_NAMES, TABLE_TOP_Z

POSTURE_KP = 400.0
"""Extra null-space stiffness (1/s^2) pulling the arm towards its reset posture, on top of the
OSC's own 10; passed as the task env's ``posture_kp``, so that it travels in a demo file's
``env_args``. With the hand pointing down the Panda's fifth and seventh joints turn it about
nearly the same axis, and with only the OSC's gain the fifth one drifted by up to 2.5 rad over an
episode until the sixth hit its limit and far reaches failed (40 and 150 were not enough)."""

GRIPPER_LEVEL = {OPEN: -1.0, CLOSED: 1.0, RELEASE: -0.5}
"""Target of robosuite's incremental Panda gripper command (-1 open, 1 closed) per command;
``RELEASE`` stops part way, the fingers ~3 cm from the centre each."""


def absolute_osc_config(robot: str = "Panda") -> dict:
    """robosuite's default composite controller for ``robot`` with its arm's OSC_POSE switched to
    absolute targets in the world frame."""
    config = load_composite_controller_config(robot=robot)
    arm = config["body_parts"]["right"] if "right" in config["body_parts"] else config["body_parts"]["arms"]["right"]
    # Stiffer and over-damped compared with the default (kp 150, damping 1): it settles on a
    # waypoint in ~10 control steps without the slow ±1 cm oscillation of the default gains.
    arm.update(input_type="absolute", input_ref_frame="world", kp=800, damping_ratio=2.0)
    return config


JOINT_KP = 400.0
"""Stiffness (1/s^2: robosuite's JOINT_POSITION controller multiplies by the mass matrix) of the
joint path; critically damped, a waypoint is reached in ~0.2 s (4 control steps)."""
IK_MAX_ITERATIONS = 100
IK_TOLERANCE = (1e-4, 1e-3)  # m, rad: a solution this close to the target pose is accepted
IK_DAMPING = 1e-3  # damped least squares regularisation (m, rad)
IK_POSTURE_GAIN = 0.05  # share of the offset to the rest posture pulled in the Jacobian's null space per iteration


def joint_position_config(robot: str = "Panda", kp: float = JOINT_KP) -> dict:
    """robosuite's default composite controller for ``robot`` with its arm switched to the
    JOINT_POSITION controller taking absolute joint targets (rad), critically damped at ``kp``."""
    config = load_composite_controller_config(robot=robot)
    arm = config["body_parts"]["right"] if "right" in config["body_parts"] else config["body_parts"]["arms"]["right"]
    gripper = arm.get("gripper")
    arm.clear()
    arm.update(
        type="JOINT_POSITION", input_type="absolute", impedance_mode="fixed", kp=kp, damping_ratio=1.0,
        input_max=np.pi * 2, input_min=-np.pi * 2, output_max=np.pi * 2, output_min=-np.pi * 2,
        qpos_limits=None, interpolation=None, gripper=gripper,
    )
    return config


def _contiguous(index) -> slice:
    """``index`` (ascending consecutive integers) as the slice that selects the same entries."""
    index = np.asarray(index)
    if len(index) == 0 or not np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        raise ValueError(f"the lean inner loop needs the arm's joints and actuators in one block, not {index}")
    return slice(int(index[0]), int(index[0]) + len(index))


class _JointPositionLaw:
    """robosuite's JOINT_POSITION control law (absolute input, fixed impedance, no interpolator)
    for one arm controller and MuJoCo model, operation for operation, so that its torques are
    bitwise those of the controller's ``run_controller`` on the same state: PD on the joint error
    through the arm's block of the mass matrix, plus the bias forces, clipped to the actuators'
    range. The block is read from MuJoCo's sparse ``qM`` (``mj_fullM`` only copies its entries
    into place) instead of building the full (nv, nv) matrix at every substep.

    It runs at 24 of the 25 substeps of every control step, so it reads and writes through views
    of one ``MjData``'s buffers (``bind``) and computes in buffers of its own: the same
    operations on the same values as the controller's copies, without allocating."""

    def __init__(self, arm, sim, actuators):
        if (arm.input_type, arm.impedance_mode, arm.interpolator, arm.use_torque_compensation) != (
                "absolute", "fixed", None, True):
            raise ValueError("the lean inner loop reproduces JOINT_POSITION with absolute input, fixed impedance, "
                             "no interpolator and torque compensation only")
        self.arm, self.model = arm, sim.model
        self.qpos_index = np.asarray(arm.qpos_index)
        self.qvel_index = np.asarray(arm.qvel_index)
        self._qpos_slice, self._qvel_slice = _contiguous(self.qpos_index), _contiguous(self.qvel_index)
        self._ctrl_slice = _contiguous(actuators)
        self.kp, self.kd = np.array(arm.kp), arm.kd
        # (-v) kd and v (-kd) are the same IEEE product (only the sign is flipped): one operation less.
        self._negative_kd = -np.asarray(self.kd, dtype=np.float64)
        self.low, self.high = sim.model.actuator_ctrlrange[actuators].T.copy()
        nv = sim.model.nv
        positions = np.ndarray(shape=(nv, nv), dtype=np.float64, order="C")
        # mj_fullM of the entries' own positions (plus one: a zero marks an entry outside the tree).
        mujoco.mj_fullM(sim.model._model, positions, np.arange(1, sim.model.nM + 1, dtype=np.float64))
        block = positions[self.qvel_index, :][:, self.qvel_index]
        if (block == 0).any():
            raise ValueError("the arm's mass-matrix block has a structural zero: not a serial chain")
        self.mass_index = block.astype(np.int64) - 1
        dof = len(self.qvel_index)
        # Fortran order, as robosuite's double fancy index leaves it: BLAS then sums in the same order.
        # It is filled through its flat view in memory order, from the entries' indexes in that order.
        self._mass = np.empty((dof, dof), dtype=np.float64, order="F")
        self._mass_memory = self._mass.reshape(-1, order="F")
        self._mass_memory_index = self.mass_index.ravel(order="F")
        assert np.shares_memory(self._mass_memory, self._mass)
        self._error, self._damping, self._torques = (np.empty(dof) for _ in range(3))
        self.data = None

    def bind(self, data) -> None:
        """Read and write ``data`` (a ``mujoco.MjData``; its buffers never move) from now on."""
        self.data = data
        self._qpos, self._qvel = data.qpos[self._qpos_slice], data.qvel[self._qvel_slice]
        self._bias, self._ctrl, self._qM = data.qfrc_bias[self._qvel_slice], data.ctrl[self._ctrl_slice], data.qM

    def write_torques(self, goal: np.ndarray) -> None:
        """The (7,) clipped torques (N m) towards joint goal ``goal`` (rad) from the bound data after
        ``mj_step1``, written into its ``ctrl`` (the arm's actuators)."""
        error, damping, torques = self._error, self._damping, self._torques
        np.subtract(goal, self._qpos, out=error)
        np.multiply(error, self.kp, out=error)
        np.multiply(self._qvel, self._negative_kd, out=damping)
        np.add(error, damping, out=error)
        self._qM.take(self._mass_memory_index, out=self._mass_memory)
        np.dot(self._mass, error, out=torques)
        np.add(torques, self._bias, out=torques)
        np.maximum(torques, self.low, out=torques)
        np.minimum(torques, self.high, out=self._ctrl)


def _grasp_rotation(yaw: float) -> np.ndarray:
    """(3, 3) grip-site rotation pointing down, fingers closing along ``yaw`` (rad).

    robosuite's Panda grip site closes its fingers along its x axis and approaches along z."""
    closing = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    approaching = np.array([0.0, 0.0, -1.0])
    return np.stack([closing, np.cross(approaching, closing), approaching], axis=1)


def task_env_kwargs(render: bool = False, control: str = "joint", **kwargs: Any) -> dict[str, Any]:
    """The ``robosuite.make`` keyword arguments of a task env set up for the primitives (absolute
    joint targets, or for ``control="ee_pose"`` absolute OSC with the posture term; no hard
    resets); ``kwargs`` override them."""
    joint = control == "joint"
    options = dict(
        robots="Panda",
        controller_configs=joint_position_config("Panda") if joint else absolute_osc_config("Panda"),
        posture_kp=0.0 if joint else POSTURE_KP,  # joint targets hold the posture themselves
        has_renderer=False,
        has_offscreen_renderer=render,
        use_camera_obs=False,
        control_freq=20,
        hard_reset=False,
        horizon=100000,
        ignore_done=True,
        render_camera="frontview",
    )
    options.update(kwargs)
    return options


class RobosuitePrimitiveController(WaypointPrimitiveController):
    """Primitive controller over robosuite's ``StackCubeSequence`` / ``SpatialSort``.

    Args:
        task: the task spec.
        render: create the offscreen renderer (needed for ``render()``).
        budgets: per-primitive control-step budgets, overriding ``STEP_BUDGETS``.
        record: record every control step in robosuite's demo layout (``self.recorder``, a
            :class:`~robosuite_dthrl.recording.RobosuiteRecorder`).
        approach: the pick primitive's approach, "scripted" (default), "learned" (the shipped
            PPO policy, trained in ManiSkill) or the path of one (:mod:`policies.primitives.approach`).
        perception: "state" (default), "camera" or a noisy camera (``PERCEPTION_MODES``,
            ``SENSOR_NOISE``): read the primitives' target cube from the
            RGB-D perception cameras (:mod:`policies.primitives.perception`, rendered with MuJoCo's renderer).
        control: "joint" (default: JOINT_POSITION, IK once per waypoint knot) or "ee_pose" (the
            old path: absolute OSC_POSE).
        failure_probs: injected primitive failures (per primitive name, the probability; e.g.
            ``policies.core.controller.injected_failures(0.1)``), decided by the episode seed.
        inner_loop: "lean" (default) or "legacy" (``policies.core.controller.INNER_LOOPS``; see
            ``_lean_control_step``).
        early_stop: end a primitive's waits as soon as what they wait for holds (via waypoints
            within ``VIA_TOL``, a grasp once the cube is held; ``policies.primitives.waypoints``);
            None (default): on, except with ``record`` (``waypoints.early_stop_or_default``: a
            collection keeps the full waits of the store's demonstrations); measured: a fifth
            fewer control steps, the same success (docs/tasks_and_primitives.md, "Fewer control steps").
        env_kwargs: extra keyword arguments for ``robosuite.make``.
    """

    backend = "robosuite"
    RENDER_SIZE = 512
    CLOSE_STEPS = 10  # the Panda gripper command moves 0.2 per step from -1 (open) to +1 (closed)
    RELEASE_STEPS = 9

    def __init__(
        self,
        task: TaskSpec,
        render: bool = False,
        budgets: Optional[dict[str, int]] = None,
        record: bool = False,
        approach: Optional[str] = None,
        perception: str = "state",
        control: str = "joint",
        failure_probs: Optional[dict[str, float]] = None,
        inner_loop: str = "lean",
        early_stop: Optional[bool] = None,
        **env_kwargs: Any,
    ):
        self.task = task
        self._init_waypoints(budgets, approach, perception, control, failure_probs, inner_loop,
                             early_stop_or_default(early_stop, record))
        self._camera_renderer = None
        self._render = render
        self.env_kwargs = task_env_kwargs(render, control, **self._task_kwargs(task), **env_kwargs)
        self.env = robosuite.make(task.robosuite_name, **self.env_kwargs)
        self.recorder: Optional[RobosuiteRecorder] = (
            RobosuiteRecorder(self.env, task.robosuite_name, self.env_kwargs) if record else None
        )
        self._site = self.env.robots[0].eef_site_id["right"]
        self._table = np.array([0.0, 0.0, TABLE_TOP_Z])
        self._ik_data = None  # a scratch MjData for inverse kinematics, made on first use
        self._joint_law: Optional[_JointPositionLaw] = None  # the arm's control law for the lean loop
        self._rest_qpos: Optional[np.ndarray] = None

    def _task_kwargs(self, task) -> dict:
        """The task's size keyword arguments for ``robosuite.make`` (a subclass's task family may differ)."""
        return task_size_kwargs(task)

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        options = options or {}
        if seed is not None:
            # robosuite draws every reset from env.rng: reseeding it makes the episode a function of the seed.
            self.env.rng = np.random.default_rng(seed)
        config = options.get("episode_config")
        self.env.set_episode_config(config.to_dict() if isinstance(config, EpisodeConfig) else config)
        obs = self.env.reset()
        if self.recorder is not None:
            self.recorder.start(obs, seed, self.env.episode_config.to_dict())
        self._rest_qpos = self._arm_qpos()
        self._begin_episode(seed)
        return self.abstract_state()

    def abstract_state(self) -> np.ndarray:
        return self.env.abstract_state()

    def evaluate(self) -> dict[str, Any]:
        return self.env.evaluate()

    def render(self) -> np.ndarray:
        if not self._render:
            raise RuntimeError("this controller was made without a renderer; pass render=True")
        frame = self.env.sim.render(camera_name="frontview", width=self.RENDER_SIZE, height=self.RENDER_SIZE)
        return np.ascontiguousarray(frame[::-1])  # MuJoCo renders bottom-up

    def close(self) -> None:
        if self._camera_renderer is not None:
            self._camera_renderer.close()
            self._camera_renderer = None
        self.env.close()

    def capture_rgbd(self, rgb: bool = False) -> list[RGBDFrame]:
        model, data = self.env.sim.model._model, self.env.sim.data._data
        width, height = g.PERCEPTION_CAMERA_SIZE
        if self._camera_renderer is None:
            self._camera_renderer = mujoco.Renderer(model, height=height, width=width)
        renderer = self._camera_renderer
        # Segmentation id of a pixel: the body of the geom seen there (-1: no geom).
        cube_ids = tuple(int(model.body(cube.root_body).id) for cube in self.env.cubes)
        frames = []
        for name in PERCEPTION_CAMERA_NAMES:
            intrinsic, cam_to_table = self._perception_camera_geometry(name)
            renderer.update_scene(data, camera=name)
            colour = renderer.render().copy() if rgb else None
            renderer.enable_depth_rendering()
            depth = renderer.render().astype(np.float64)  # metres along the optical axis
            renderer.disable_depth_rendering()
            renderer.enable_segmentation_rendering()
            objects = renderer.render()
            renderer.disable_segmentation_rendering()
            is_geom = objects[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
            segmentation = np.where(is_geom, model.geom_bodyid[np.clip(objects[..., 0], 0, None)], -1)
            frames.append(RGBDFrame(
                depth=depth, segmentation=segmentation, cube_ids=cube_ids,
                intrinsic=intrinsic, cam_to_table=cam_to_table, rgb=colour,
            ))
        return frames

    def _perception_camera_geometry(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(intrinsic (3, 3) in pixels at ``geometry.PERCEPTION_CAMERA_SIZE``, cam_to_table (4, 4)
        in OpenCV's camera axes, m) of perception camera ``name``, as the live model has it."""
        model, data = self.env.sim.model._model, self.env.sim.data._data
        width, height = g.PERCEPTION_CAMERA_SIZE
        camera = model.camera(name)
        cam_to_table = np.eye(4)
        # MuJoCo's camera axes (y up, looking along -z) -> OpenCV's (y down, looking along z).
        cam_to_table[:3, :3] = data.cam_xmat[camera.id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        cam_to_table[:3, 3] = data.cam_xpos[camera.id] - self._table
        return intrinsic_from_fovy(np.radians(model.cam_fovy[camera.id]), width, height), cam_to_table

    def perception_camera_metadata(self) -> dict[str, np.ndarray]:
        """What a recorded RGB-D frame of the perception cameras would need to be read (the
        cameras are fixed in the world): ``names`` (C,) bytes, ``size`` (2,) (width, height) pixels,
        ``intrinsic`` (C, 3, 3) pixels, ``cam_to_table`` (C, 4, 4) m (OpenCV's camera axes)."""
        geometry = [self._perception_camera_geometry(name) for name in PERCEPTION_CAMERA_NAMES]
        return {"names": np.array([n.encode() for n in PERCEPTION_CAMERA_NAMES], dtype="S"),
                "size": np.array(g.PERCEPTION_CAMERA_SIZE, dtype=np.int64),
                "intrinsic": np.stack([k for k, _ in geometry]), "cam_to_table": np.stack([t for _, t in geometry])}

    @property
    def episode_config(self) -> EpisodeConfig:
        return self.env.episode_config

    # ---- hooks of the shared waypoint logic ------------------------------------------------------
    def _site_rotation(self) -> np.ndarray:
        return self.env.sim.data.site_xmat[self._site].reshape(3, 3)

    def _tcp(self) -> np.ndarray:
        return np.array(self.env.sim.data.site_xpos[self._site]) - self._table

    def _tcp_yaw(self) -> float:
        rot = self._site_rotation()
        return float(np.arctan2(rot[1, 0], rot[0, 0]))

    def _gripper_command(self, gripper: str) -> float:
        """The Panda gripper integrates the sign of its command, 0.2 per step, into its
        ``current_action`` (-c, +c) with c = +1 closed: the command that steers c to ``gripper``'s level."""
        level = self.env.robots[0].gripper["right"].current_action
        error = GRIPPER_LEVEL[gripper] - (float(level[-1]) if level is not None else 0.0)
        return 0.0 if abs(error) < 0.1 else float(np.sign(error))

    def _send(self, tcp_pos: np.ndarray, yaw: float, gripper: str) -> None:
        rotvec = Rotation.from_matrix(_grasp_rotation(yaw)).as_rotvec()
        (self.recorder or self.env).step(np.concatenate([tcp_pos + self._table, rotvec, [self._gripper_command(gripper)]]))

    def _send_joints(self, qpos: np.ndarray, gripper: str) -> None:
        action = np.append(qpos, self._gripper_command(gripper))
        if self.inner_loop == "legacy" or (self.recorder is not None and self.env.has_renderer):
            (self.recorder or self.env).step(action)  # an on-screen viewer is updated inside env.step
        elif self.recorder is not None:
            self.recorder.record_stepped(action, self._lean_control_step)
        else:
            self._lean_control_step(action)

    def _lean_control_step(self, action: np.ndarray, after_substep: Optional[Callable[[], None]] = None) -> None:
        """One control step of joint targets ``action`` (rad, then the gripper command) with what
        the physics needs only. robosuite's ``env.step`` runs, at each of its 25 physics
        substeps, the robot's whole composite controller (reference frames, the full mass
        matrix) and every observable, and at its end the reward and the observation; the
        primitives read none of them (they read the scene). Here the first substep sets the goals
        (the arm's absolute joint goal, as JOINT_POSITION's ``set_goal`` keeps it; the gripper's
        integrated command through robosuite's gripper controller, which then stays in ``ctrl``:
        it is constant within a control step), and at every substep the arm's torques follow
        robosuite's JOINT_POSITION law on the fresh state (``_JointPositionLaw``), as its
        controller computes them there. The exception is the first control step after a reset,
        where robosuite's arm controller computes from the state it read when it was made, not
        the fresh one (docs/tasks_and_primitives.md): there robosuite's own controllers run. The same physics,
        bitwise (``tests/test_inner_loop.py``); the env's step count and clock advance as in
        ``env.step``. Not updated: the robot's proprioceptive history (``recent_qpos``,
        ``recent_torques``, ...), which only observations read. Needs ``lite_physics`` (our tasks' default).

        ``after_substep`` runs after each physics substep, where ``env.step`` updates its
        observables (the recorder passes ``env._update_observables``)."""
        env = self.env
        if env.done:
            raise ValueError("executing action in terminated episode")
        if not env.lite_physics:
            raise ValueError("the lean inner loop needs a robosuite env made with lite_physics=True")
        sim, robot = env.sim, env.robots[0]
        arm, gripper = robot.part_controllers["right"], robot.part_controllers["right_gripper"]
        arm_actuators = robot._ref_actuators_indexes_dict["right"]
        gripper_actuators = robot._ref_actuators_indexes_dict["right_gripper"]
        law = self._joint_law
        if law is None or law.model is not sim.model or law.arm is not arm:
            law = self._joint_law = _JointPositionLaw(arm, sim, arm_actuators)
        model, data = sim.model._model, sim.data._data  # MuJoCo's own: robosuite's bindings cost a lookup each
        if law.data is not data:
            law.bind(data)
        composite = robot.composite_controller
        arm_start, arm_end = composite._action_split_indexes["right"]
        gripper_start, gripper_end = composite._action_split_indexes["right_gripper"]
        step1, step2, write_torques = mujoco.mj_step1, mujoco.mj_step2, law.write_torques
        env.timestep += 1
        step1(model, data)
        ctrl_range = sim.model.actuator_ctrlrange
        if arm.new_update:
            # The first substep sets the goals as robosuite's composite set_goal does: the arm's,
            # absolute, is the action itself (a view of it, as set_goal keeps it); the gripper's goes
            # through its own controller, which integrates it, and stays in ctrl for the control step.
            # The arm's controller would read the state afresh (it was stepped since it last read it),
            # so the law's torques are its own.
            arm.goal_qpos = action[arm_start:arm_end]
            gripper.set_goal(composite.grippers["right_gripper"].format_action(action[gripper_start:gripper_end]))
            goal = np.array(arm.goal_qpos)
            write_torques(goal)
        else:
            # The first control step after a reset: the arm's controller runs on the state it read
            # when it was made, which robosuite's own controllers reproduce.
            composite.set_goal(action)
            data.ctrl[arm_actuators] = np.clip(arm.run_controller(), law.low, law.high)
            goal = np.array(arm.goal_qpos)
        data.ctrl[gripper_actuators] = np.clip(
            gripper.run_controller(), ctrl_range[gripper_actuators, 0], ctrl_range[gripper_actuators, 1])
        arm.new_update = True  # as its run_controller leaves it: robosuite's next update reads the state afresh
        step2(model, data)
        if after_substep is not None:
            after_substep()
        for _ in range(int(env.control_timestep / env.model_timestep) - 1):
            step1(model, data)
            write_torques(goal)
            step2(model, data)
            if after_substep is not None:
                after_substep()
        env.cur_time += env.control_timestep
        env.done = (env.timestep >= env.horizon) and not env.ignore_done

    def _arm_qpos(self) -> np.ndarray:
        return np.array(self.env.sim.data.qpos[self.env.robots[0]._ref_joint_pos_indexes])

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        """Damped least squares on the grip site's Jacobian in a scratch copy of the state (the
        simulation is not touched), with a pull towards the episode's rest posture in the
        Jacobian's null space: the Panda's fifth and seventh joints turn a downward hand about
        nearly the same axis, and without it they wind up against each other over an episode."""
        model = self.env.sim.model._model
        robot = self.env.robots[0]
        if self._ik_data is None:
            self._ik_data = mujoco.MjData(model)
        data = self._ik_data
        data.qpos[:] = self.env.sim.data.qpos
        qpos_ids, dof_ids = robot._ref_joint_pos_indexes, robot._ref_joint_vel_indexes
        low, high = model.jnt_range[robot._ref_joint_indexes].T
        target_pos, target_rot = tcp_pos + self._table, _grasp_rotation(yaw)
        q = np.array(seed, dtype=np.float64)
        posture = self._rest_qpos
        if self.tall_tower_stands:  # pull the base joint towards the target's bearing: the forearm stays off the tower
            posture = posture.copy()
            posture[0] = g.bearing_from_robot_base(tcp_pos)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        for _ in range(IK_MAX_ITERATIONS):
            data.qpos[qpos_ids] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            pos_error = target_pos - data.site_xpos[self._site]
            rot = data.site_xmat[self._site].reshape(3, 3)
            rot_error = Rotation.from_matrix(target_rot @ rot.T).as_rotvec()
            if np.linalg.norm(pos_error) < IK_TOLERANCE[0] and np.linalg.norm(rot_error) < IK_TOLERANCE[1]:
                return q
            mujoco.mj_jacSite(model, data, jacp, jacr, self._site)
            jac = np.vstack([jacp[:, dof_ids], jacr[:, dof_ids]])  # (6, 7)
            inverse = jac.T @ np.linalg.inv(jac @ jac.T + IK_DAMPING**2 * np.eye(6))
            step = inverse @ np.r_[pos_error, rot_error]
            step += (np.eye(len(q)) - inverse @ jac) @ (IK_POSTURE_GAIN * (posture - q))
            q = np.clip(q + step, low, high)
        return None

    def _cubes_static(self) -> bool:
        return self.env.cubes_static()
