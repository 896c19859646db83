"""The ManiSkill3 primitive controller: macro-actions executed on a real SAPIEN/PhysX scene.

The waypoint logic of every primitive is shared with the other backends
(``policies.primitives.waypoints``); this module supplies the ManiSkill side: the task env, reading the TCP,
and executing a waypoint with ManiSkill's ``pd_ee_pose`` controller (absolute TCP pose through
IK, 20 Hz). ManiSkill's world frame is the table frame.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import sapien
import torch
from mani_skill.agents.controllers import PDJointPosController, PDJointPosMimicController
from mani_skill.utils.geometry.rotation_conversions import matrix_to_euler_angles

from maniskill_dthrl import tasks as _tasks  # noqa: F401  (registers the ManiSkill ids)
from maniskill_dthrl.recording import ManiSkillRecorder, replay_env_kwargs
from maniskill_dthrl.tasks.batched import cubes_static
from maniskill_dthrl.tasks.common import PERCEPTION_CAMERA_UIDS
from policies.core import geometry as g
from policies.core.tasks import EpisodeConfig, TaskSpec, task_size_kwargs
from policies.primitives.perception import RGBDFrame, uses_camera
from policies.primitives.waypoints import CLOSED, OPEN, RELEASE, WaypointPrimitiveController, early_stop_or_default

CONTROL_MODES = {"joint": "pd_joint_pos", "ee_pose": "pd_ee_pose"}
"""ManiSkill control mode of each execution path (``policies.core.controller.CONTROL_PATHS``)."""
GRIPPER_ACTION = {OPEN: 1.0, CLOSED: -1.0, RELEASE: 0.5}
"""Gripper action per command (1 fully open, 0.5 about 3 cm per finger), the same in both modes."""
IK_MAX_ITERATIONS = 200
IK_TOLERANCE = 1e-4  # SE(3) error norm (m, rad) below which an IK solution is accepted


def _absolute_joint_targets(controller) -> bool:
    """Whether every part of a ManiSkill agent's ``controller`` sets absolute joint targets
    (``pd_joint_pos``: no delta, no interpolation), so that the same action sets the same targets.
    By exact type: ManiSkill's end-effector controllers subclass the joint one, and theirs solve IK
    from the current joints, so the same action sets other targets."""
    parts = getattr(controller, "controllers", {"": controller}).values()
    return all(type(c) in (PDJointPosController, PDJointPosMimicController) and not c.config.use_delta
               and not c.config.interpolate for c in parts)


def _grasp_rotation(yaw: float) -> np.ndarray:
    """(3, 3) TCP rotation pointing straight down, fingers closing along ``yaw`` (rad)."""
    c, s = float(np.cos(yaw)), float(np.sin(yaw))
    # The columns: closing x approaching (the sums np.cross takes for closing = (c, s, 0),
    # approaching = (0, 0, -1), term by term, so the same bits; np.cross cost ~10x this), closing,
    # approaching.
    cross = (s * -1.0 - 0.0 * 0.0, 0.0 * 0.0 - c * -1.0, c * 0.0 - s * 0.0)
    return np.array([[cross[0], c, 0.0], [cross[1], s, 0.0], [cross[2], 0.0, -1.0]])


class ManiSkillPrimitiveController(WaypointPrimitiveController):
    """Primitive controller over ``StackCubeSequence-v1`` / ``SpatialSort-v1``.

    Args:
        task: the task spec.
        render: build a renderer (needed for ``render()``); off by default for speed.
        sim_backend: ManiSkill simulation backend, "physx_cpu" by default.
        budgets: per-primitive control-step budgets, overriding ``STEP_BUDGETS``.
        exact_resets: rebuild the scene at every reset (on by default; ~17 ms of CPU without a renderer at 3 cubes, 2-core AMD EPYC,
            see ``ManiSkillTabletopEnv._reconfigure``), so that an episode does not depend on
            what ran before it even in its contact dynamics: the same seed and macro-actions
            give bitwise the same episode in every command. With False, resets take ~5 ms and
            give the same initial state, but PhysX keeps contact state across resets, and the
            episode diverges from the exact one at its first contact after a different previous
            episode (see ``ManiSkillTabletopEnv._forget_contacts``).
        record: record every control step in ManiSkill's trajectory format
            (``self.recorder``, a :class:`~maniskill_dthrl.recording.ManiSkillRecorder`).
        approach: the pick primitive's approach, "scripted" (default), "learned" (the shipped
            PPO policy) or the path of one (:mod:`policies.primitives.approach`).
        perception: "state" (default), "camera" or a noisy camera (``PERCEPTION_MODES``,
            ``SENSOR_NOISE``): read the primitives' target cube from the
            RGB-D perception cameras (:mod:`policies.primitives.perception`): the task is made
            with ``perception_cameras=True`` and a renderer (``perception_cameras=False`` in
            ``env_kwargs`` beside it is refused).
        control: "joint" (default: ``pd_joint_pos``, IK once per waypoint knot) or "ee_pose"
            (the old path: ``pd_ee_pose``, IK at every control step).
        failure_probs: injected primitive failures (per primitive name, the probability; e.g.
            ``policies.core.controller.injected_failures(0.1)``), decided by the episode seed.
        inner_loop: "lean" (default) or "legacy" (``policies.core.controller.INNER_LOOPS``; see
            ``_control_step``).
        early_stop: end a primitive's waits as soon as what they wait for holds (via waypoints
            within ``VIA_TOL``, a grasp once the cube is held; ``policies.primitives.waypoints``);
            None (default): on, except with ``record`` (``waypoints.early_stop_or_default``: a
            collection keeps the full waits of the store's demonstrations); measured: a fifth
            fewer control steps, the same success (docs/tasks_and_primitives.md, "Fewer control steps").
        env_kwargs: extra keyword arguments for ``gym.make`` of the ManiSkill task.

    The task's low-level time limit is the ceiling of a macro-level episode at the task's
    macro-step limit (``max_episode_steps``: macro steps x the largest step budget, 2560 control
    steps for 3-cube stacking), above the task's registered limit, so a recorded episode is never
    cut by it; it is recorded with the env's keyword arguments, so a replay makes the same limit.
    """

    backend = "maniskill"

    def __init__(
        self,
        task: TaskSpec,
        render: bool = False,
        sim_backend: str = "physx_cpu",
        budgets: Optional[dict[str, int]] = None,
        exact_resets: bool = True,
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
        self.exact_resets = exact_resets
        self._init_waypoints(budgets, approach, perception, control, failure_probs, inner_loop,
                             early_stop_or_default(early_stop, record))
        kwargs = dict(
            obs_mode="state",
            control_mode=CONTROL_MODES[control],
            sim_backend=sim_backend,
            render_backend="cpu" if render or uses_camera(perception) else "none",
            render_mode="rgb_array" if render else None,
            reward_mode="sparse",
            max_episode_steps=task.max_macro_steps * max(self.budgets.values()),
            **self._task_kwargs(task),
        )
        if uses_camera(perception):
            if not env_kwargs.get("perception_cameras", True):
                raise ValueError("perception='camera' reads the task's perception cameras: "
                                 "perception_cameras=False would leave them out")
            kwargs["perception_cameras"] = True
        kwargs.update(env_kwargs)
        self.env = gym.make(task.maniskill_id, disable_env_checker=True, **kwargs)
        # What a replay makes the task with (and the recorder records): these kwargs less the
        # rendering ones, so that ManiSkill's replay tool can render the recorded episodes.
        self.env_kwargs = replay_env_kwargs(kwargs)
        self.recorder: Optional[ManiSkillRecorder] = None
        if record:
            self.env = self.recorder = ManiSkillRecorder(self.env, self.env_kwargs)
        self.sim = self.env.unwrapped
        # Whether a repeated action may skip set_action (``_repeats_held_targets``): fixed by the
        # control mode, which a rebuild keeps.
        self._targets_stand = _absolute_joint_targets(self.sim.agent.controller)
        self._last_sent: Optional[tuple[np.ndarray, torch.Tensor]] = None  # (action, elapsed steps after it)
        self._last_gripper: Optional[float] = None  # the gripper command whose drive targets stand (lean loop)
        self._state_cache: Optional[tuple[tuple, np.ndarray]] = None  # (scene key, abstract state)
        self._resets = 0
        self._arm_joints: Optional[tuple] = None  # (scene, SAPIEN joints of the arm), lean loop
        self._base = np.asarray(g.ROBOT_BASE_XYZ)
        self._kinematics = None  # (Pinocchio model, TCP link index, arm joint mask), made on first use

    def _task_kwargs(self, task) -> dict:
        """The task's size keyword arguments for ``gym.make`` (a subclass's task family may differ)."""
        return task_size_kwargs(task)

    def _pinocchio(self) -> tuple:
        """(SAPIEN's Pinocchio model of the robot, the TCP's link index, (n_active_joints,) bool
        mask of the arm joints)."""
        if self._kinematics is None:
            robot = self.sim.agent.robot
            model = robot._objs[0].create_pinocchio_model()
            tcp_index = [link.name for link in robot.get_links()].index(self.sim.agent.tcp.name)
            arm = set(self.sim.agent.arm_joint_names)
            self._kinematics = (model, tcp_index, np.array([j.name in arm for j in robot.get_active_joints()]))
        return self._kinematics

    # ---- interface -------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> np.ndarray:
        options = dict(options or {})
        config = options.get("episode_config")
        if isinstance(config, EpisodeConfig):
            options["episode_config"] = config.to_dict()
        if self.exact_resets:
            options["reconfigure"] = True
        self._resets += 1
        self.env.reset(seed=seed, options=options)
        self._begin_episode(seed)
        return self.abstract_state()

    def abstract_state(self) -> np.ndarray:
        # A primitive asks for the state several times between two control steps (preconditions,
        # the held cube, tower levels): read the scene once per (scene, control step).
        key = (self._resets, id(self.sim.scene), int(self.sim._elapsed_steps.sum()))
        if self._state_cache is None or self._state_cache[0] != key:
            self._state_cache = (key, self.sim.abstract_states()[0])
        return self._state_cache[1].copy()

    def evaluate(self) -> dict[str, Any]:
        info = self.sim.evaluate()
        return {k: (bool(v[0]) if v.dtype == torch.bool and v.ndim == 1 else v[0].cpu().numpy()) for k, v in info.items()}

    def render(self) -> np.ndarray:
        frame = self.env.render()
        return np.asarray(frame[0].cpu().numpy() if hasattr(frame, "cpu") else frame[0], dtype=np.uint8)

    def close(self) -> None:
        self.env.close()

    def capture_rgbd(self, rgb: bool = False) -> list[RGBDFrame]:
        """One frame of each perception camera (``PERCEPTION_CAMERA_UIDS`` order).

        On the CPU renderer the frames are read as SAPIEN's NumPy pictures (``_cpu_pictures``),
        the same integers ManiSkill's ``Camera.get_obs`` gives through torch at about a third of
        the cost; the camera parameters are read once per reset (the cameras are fixed)."""
        cameras = [self.sim._sensors.get(uid) for uid in PERCEPTION_CAMERA_UIDS]
        if None in cameras:
            raise RuntimeError("this controller has no perception cameras; pass perception='camera'")
        self.sim.scene.update_render(update_sensors=True, update_human_render_cameras=False)
        cube_ids = tuple(int(cube.per_scene_id[0]) for cube in self.sim.cubes)
        for camera in cameras:  # every picture asked for before any is read: the renderer's queue stays full
            camera.capture()
        read = self._cpu_pictures if self._reads_cpu_pictures(cameras) else self._torch_pictures
        frames = []
        for camera, (intrinsic, cam_to_table) in zip(cameras, self._perception_camera_params(cameras)):
            depth_mm, segmentation, colour = read(camera, rgb)
            frames.append(RGBDFrame(
                # int16 millimetres, truncated: +0.5 mm puts each pixel at the middle of its interval
                depth=(depth_mm.astype(np.float64) + 0.5) / 1000.0,
                segmentation=segmentation.astype(np.int64),
                cube_ids=cube_ids,
                intrinsic=intrinsic.copy(),
                cam_to_table=cam_to_table.copy(),
                rgb=colour,
            ))
        return frames

    def _reads_cpu_pictures(self, cameras) -> bool:
        """Whether the cameras' pictures can be read as NumPy arrays: one CPU scene rendered by
        SAPIEN's own (non-CUDA) renderer with ManiSkill's "minimal" shader, whose
        ``PositionSegmentation`` texture holds (x, y, z) mm and the segment id as int16."""
        scene = self.sim.scene
        return (not scene.gpu_sim_enabled and scene.backend.render_backend != "sapien_cuda"
                and all(c.config.shader_config.shader_pack == "minimal" for c in cameras))

    @staticmethod
    def _cpu_pictures(camera, rgb: bool) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """(depth (H, W) int16 mm, segmentation (H, W) int16, colour (H, W, 3) uint8 or None), as
        ``_torch_pictures`` gives them (the "minimal" shader's transforms: depth is -z), without
        the torch copies and fancy indexing that cost ~40 ms per camera on 2 busy cores."""
        picture = camera.camera._render_cameras[0].get_picture  # the scene's only sub-scene
        position_segmentation = picture("PositionSegmentation")  # (H, W, 4) int16
        colour = picture("Color")[..., :3] if rgb else None
        return -position_segmentation[..., 2], position_segmentation[..., 3], colour

    @staticmethod
    def _torch_pictures(camera, rgb: bool) -> tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """``_cpu_pictures`` through ManiSkill's own ``Camera.get_obs`` (any renderer or shader)."""
        images = camera.get_obs(rgb=rgb, depth=True, position=False, segmentation=True)
        return (images["depth"][0, ..., 0].cpu().numpy(), images["segmentation"][0, ..., 0].cpu().numpy(),
                images["rgb"][0].cpu().numpy() if rgb else None)

    def _perception_camera_params(self, cameras) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per camera: (intrinsic (3, 3) px, cam_to_table (4, 4)), read at the first frame after
        each reset (a reset may rebuild the scene; the cameras do not move within an episode)."""
        key = (self._resets, id(self.sim.scene))
        cached = getattr(self, "_camera_params_cache", None)
        if cached is None or cached[0] != key:
            params = []
            for camera in cameras:
                raw = camera.get_params()
                world_to_camera = np.eye(4)
                world_to_camera[:3] = raw["extrinsic_cv"][0].cpu().numpy()
                params.append((raw["intrinsic_cv"][0].cpu().numpy().astype(np.float64),
                               np.linalg.inv(world_to_camera)))  # ManiSkill's world frame is the table frame
            cached = self._camera_params_cache = (key, params)
        return cached[1]

    @property
    def episode_config(self) -> EpisodeConfig:
        return self.sim.episode_configs[0]

    # ---- hooks of the shared waypoint logic ------------------------------------------------------
    def _tcp_pose(self) -> np.ndarray:
        """(7,) TCP pose (position m, quaternion wxyz), from the task's fast pose read."""
        if self.sim.cpu_shortcuts:
            return self.sim.raw_pose_array([self.sim.agent.tcp])[0, 0].astype(np.float64)
        return self.sim.tcp_pose()[0].cpu().numpy().astype(np.float64)

    def _tcp(self) -> np.ndarray:
        return self._tcp_pose()[:3]

    def _tcp_yaw(self) -> float:
        pose = self._tcp_pose()
        rot = sapien.Pose(pose[:3], pose[3:]).to_transformation_matrix()[:3, :3]
        return float(np.arctan2(rot[1, 1], rot[0, 1]))

    def _joint_positions(self) -> np.ndarray:
        """(n_active_joints,) the robot's joint positions (rad; the fingers' in m)."""
        robot = self.sim.agent.robot
        if not self.sim.gpu_sim_enabled:  # the float32 array ManiSkill's get_qpos wraps, without the tensor
            return robot._objs[0].qpos.astype(np.float64)
        return robot.get_qpos()[0].cpu().numpy().astype(np.float64)

    def _arm_qpos(self) -> np.ndarray:
        return self._joint_positions()[self._pinocchio()[2]]

    def _solve_ik(self, tcp_pos: np.ndarray, yaw: float, seed: np.ndarray) -> Optional[np.ndarray]:
        model, tcp_index, arm = self._pinocchio()
        target = np.eye(4)
        target[:3, :3] = self._tcp_rotation(yaw)
        target[:3, 3] = tcp_pos - self._base  # the robot's root frame: translated, not rotated
        seeds = [np.asarray(seed, dtype=np.float64)]
        if self.tall_tower_stands:
            # Search first from the base joint on the target's bearing: the solution found keeps the
            # forearm above the line from the base to the hand, off a tall tower beside it.
            turned = seeds[0].copy()
            turned[0] = g.bearing_from_robot_base(tcp_pos)
            seeds.insert(0, turned)
        current = self._joint_positions()
        for start in seeds:
            full = current.copy()
            full[arm] = start
            qpos, _, error = model.compute_inverse_kinematics(
                tcp_index, sapien.Pose(target), initial_qpos=full, active_qmask=arm.astype(np.int32),
                max_iterations=IK_MAX_ITERATIONS,
            )
            if np.linalg.norm(error) <= IK_TOLERANCE:
                return np.asarray(qpos)[arm]
        return None

    def _tcp_rotation(self, yaw: float) -> np.ndarray:
        """(3, 3) the TCP rotation that ``_solve_ik`` solves for: pointing straight down, fingers
        closing along ``yaw`` (rad); a subclass may tilt it."""
        return _grasp_rotation(yaw)

    def _send_joints(self, qpos: np.ndarray, gripper: str) -> None:
        action = np.empty(len(qpos) + 1, dtype=np.float32)  # np.append's cast, without its overhead
        action[:-1] = qpos
        action[-1] = GRIPPER_ACTION[gripper]
        self._control_step(action)

    def _control_step(self, action: np.ndarray) -> None:
        """One control step of ``action`` (the control mode's). The primitives read the scene
        themselves and discard what ``env.step`` returns, so without a recorder only the action
        and the physics run (the env's elapsed-step count kept): its ``evaluate``, observation and
        reward were over half of a step's cost. The ``legacy`` inner loop runs ManiSkill's
        ``_step_action`` (the controller's ``set_action``, then the agent's and the env's hooks
        around each physics step); the ``lean`` one, for absolute joint targets, sets the arm's
        drive targets itself (``_set_drive_targets``: ManiSkill's ``set_action`` cost half a
        physics step) and steps the scene, calling only the task's control-step hooks. The same
        physics, bitwise (``tests/test_inner_loop.py``). A recorder on the lean loop records
        the step afterwards (``ManiSkillRecorder.record_stepped``: evaluate, observation and
        reward as ``env.step`` computes them, so the same file); on the legacy loop it gets the
        whole ``env.step``."""
        lean = self.inner_loop == "lean" and self._targets_stand
        if self.recorder is not None and not lean:
            self.env.step(action)
            return
        repeats = self._repeats_held_targets(action)
        if not lean:
            self.sim._step_action(None if repeats else action)
        else:
            if not repeats:
                self._set_drive_targets(action)
            sim = self.sim
            sim._before_control_step()
            for _ in range(sim._sim_steps_per_control):
                sim._before_simulation_step()
                sim.scene.step()
                sim._after_simulation_step()
            sim._after_control_step()
        self.sim._elapsed_steps += 1
        self._last_sent = (action.copy(), self.sim.elapsed_steps.clone())
        if self.recorder is not None:
            self.recorder.record_stepped(action)

    def _set_drive_targets(self, action: np.ndarray) -> None:
        """The drive targets ManiSkill's ``pd_joint_pos`` controllers set for ``action`` (float32
        arm joint positions, rad, then the gripper command): the arm's are the action itself
        (absolute, not normalised), written to SAPIEN's joints as ManiSkill's
        ``set_joint_drive_targets`` writes them on the CPU (one float32 per joint) without its
        per-joint tensor conversions; the gripper's go through its mimic controller's own
        ``set_action`` (normalised, scaled), and only when the command changes."""
        for i, joint in enumerate(self._physx_arm_joints()):
            joint.set_drive_target(action[i:i + 1])
        gripper = float(action[-1])
        if gripper != self._last_gripper or not self._no_step_since_ours():
            controllers = self.sim.agent.controller.controllers
            controllers["gripper"].set_action(torch.from_numpy(action[None, -1:].copy()))
            self._last_gripper = gripper

    def _physx_arm_joints(self) -> list:
        """SAPIEN's joints of the arm controller, in its action order, for the current scene (a
        rebuild makes new ones)."""
        scene = self.sim.scene
        if self._arm_joints is None or self._arm_joints[0] is not scene:
            joints = self.sim.agent.controller.controllers["arm"].joints
            self._arm_joints = (scene, [joint._objs[0] for joint in joints])
        return self._arm_joints[1]

    def _no_step_since_ours(self) -> bool:
        """Whether the drive targets our last control step set still stand (those of
        ``_last_sent``'s action and ``_last_gripper``): a reset, a rebuild or a step not ours
        changes the elapsed-step count."""
        return self._last_sent is not None and bool(torch.equal(self._last_sent[1], self.sim.elapsed_steps))

    def _repeats_held_targets(self, action: np.ndarray) -> bool:
        """Whether ``action`` is the one our last control step sent and the drive targets it set
        still stand, so that ManiSkill's ``set_action`` (about a third of a lean step's cost) would
        set them again to the same values: about half of the steps repeat one (holds, gripper
        waits, a reached waypoint). Only for absolute joint targets (``_absolute_joint_targets``);
        a reset, a rebuild or any step not ours changes the elapsed-step count."""
        # Equal bytes, not np.array_equal (several times dearer per step): stricter only for
        # signed zeros, where the targets are then set again, as env.step sets them.
        return (self._targets_stand and self._no_step_since_ours()
                and self._last_sent[0].tobytes() == np.asarray(action, dtype=self._last_sent[0].dtype).tobytes())

    def _send(self, tcp_pos: np.ndarray, yaw: float, gripper: str) -> None:
        rot = torch.as_tensor(_grasp_rotation(yaw), dtype=torch.float32)
        euler = matrix_to_euler_angles(rot, "XYZ").numpy()
        # pd_ee_pose takes the target in the robot's root frame (translated, not rotated).
        action = np.concatenate([tcp_pos - self._base, euler, [GRIPPER_ACTION[gripper]]]).astype(np.float32)
        self._control_step(action)

    def _cubes_static(self) -> bool:
        # The figure of the task's evaluate(), without the relations and grasp checks it also computes.
        sim = self.sim
        return bool(cubes_static(sim._cube_poses_before, sim.cube_poses(), sim.control_freq).all(-1)[0])
