"""What both DT-HRL ManiSkill tasks share: the table, the robot, the three cubes, the cameras,
episode initialisation from a backend-agnostic :class:`~policies.core.tasks.EpisodeConfig`, the
goal-relation evaluation and the dense reward (``policies.core.reward``), in one base env,
:class:`ManiSkillTabletopEnv`.

The geometry (cube size, slots, colours, spawn region) and the goal relations come from
``policies.core.geometry``; the sampling of scenes and goals from ``policies.core.tasks``. Each sub-scene
(``num_envs`` > 1) samples its own episode from ManiSkill's per-scene episode RNG, so CPU and
GPU simulation give the same episodes for the same seeds.
"""

from __future__ import annotations

import gc
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.agents.robots import Panda
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.geometry.rotation_conversions import quaternion_to_matrix
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import SceneConfig, SimConfig

from policies.core import geometry as g
from policies.core.reward import STAGED_REWARD_MAX, staged_reward, staged_reward_max
from policies.core.scene import CONTAINER_KIND_RGBA, CONTAINER_KINDS, CUBE_COLOUR_RGBA
from policies.core.tasks import EpisodeConfig, TaskSpec, get_task, goal_levels

MAX_EPISODE_STEPS = 4000
"""Control-step limit of one episode: above the longest macro-level episode (20 macro-actions of at
most 160 steps each), so a recorded episode is never cut by the low-level time limit."""

PERCEPTION_CAMERA_UIDS = tuple(f"perception_camera_{k}" for k in range(len(g.PERCEPTION_CAMERA_EYES)))
"""The RGB-D cameras of perception mode, placed as ``geometry.PERCEPTION_CAMERA_*`` says."""

_PARKED_Z = -5.0  # unused containers wait far below the floor, out of every camera's view

_gc_frozen = False


def _freeze_long_lived_objects() -> None:
    """Once per process: ``gc.freeze()``, so that the ``gc.collect()`` in each scene rebuild
    (ManiSkill's ``_clear``) no longer scans the ~335,000 objects alive now (torch, SAPIEN,
    ManiSkill; ~110 ms per rebuild on the CPU). Objects freed by reference counting are freed as
    before; only garbage in reference cycles among the objects alive now is never collected."""
    global _gc_frozen
    if not _gc_frozen:
        gc.freeze()
        _gc_frozen = True


def yaw_from_quat_wxyz(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z) -> (...,) yaw about world z (rad)."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _quat_about_z(yaw: np.ndarray) -> np.ndarray:
    """(n,) yaw -> (n, 4) quaternions (w, x, y, z)."""
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], -1)


class ManiSkillTabletopEnv(BaseEnv):
    """Base env of the DT-HRL ManiSkill tasks (a ManiSkill ``BaseEnv``); subclasses set
    ``task_spec`` and register themselves (``stack_cube_sequence.py``, ``spatial_sort.py``).

    Scene: ManiSkill's table with a Panda at ``geometry.ROBOT_BASE_XYZ``, three 4 cm cubes and,
    for tasks with containers, one kinematic open-top bin per container type (those not in the
    episode are parked below the floor). Episodes come from ``task_spec.sample_config`` with each
    sub-scene's episode RNG, or from ``reset(options={"episode_config": ...})``. ``evaluate()``
    checks the goal relations, grasps and rest; the dense reward is ``policies.core.reward``'s.
    """

    SUPPORTED_ROBOTS = ["panda", "panda_wristcam"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: Panda
    task_spec: TaskSpec

    def __init__(self, *args, robot_uids="panda", robot_init_qpos_noise=0.02, num_cubes=g.NUM_CUBES,
                 initial_towers=False, state_layout=None, **kwargs):
        self.robot_init_qpos_noise = robot_init_qpos_noise
        # This instance's task: the class's, at the scene size and start asked for.
        self.task_spec = get_task(self.task_spec.name, num_cubes, initial_towers, state_layout)
        self.MAX_DENSE_REWARD = staged_reward_max(self.task_spec.num_cubes)
        _freeze_long_lived_objects()
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    def _reconfigure(self, options=dict()):
        """ManiSkill's scene rebuild, ~5x cheaper without a renderer (``render_backend="none"``):
        there, each visual's ``RenderMaterial`` is freed as soon as its actor is built, and SAPIEN
        sets up its render-material state again (~24 ms) for the first material made after the
        last one was freed, i.e. for every link, cube and bin. One material held for the rebuild
        keeps that state for it. (With a renderer the scene's render system holds it anyway; a
        material made before that system exists would tie SAPIEN to another device, so none is made.)"""
        held = sapien.render.RenderMaterial() if self.backend.render_device is None else None
        try:
            super()._reconfigure(options)
        finally:
            del held

    @property
    def _default_sim_config(self):
        # A 5 mm contact offset (ManiSkill's default is 2 cm) keeps a three-cube tower at rest
        # instead of jittering at ~2 cm/s; 20 position iterations hold grasps firmly; bodies
        # never sleep, since whether one slept is state a reset does not restore.
        return SimConfig(scene_config=SceneConfig(contact_offset=0.005, solver_position_iterations=20, sleep_threshold=0.0))

    # ---- cameras -----------------------------------------------------------------------------
    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=[0.35, 0, 0.55], target=[-0.08, 0, 0.0])
        width, height = g.PERCEPTION_CAMERA_SIZE
        perception = [
            CameraConfig(uid, sapien_utils.look_at(eye=list(eye), target=list(g.PERCEPTION_CAMERA_TARGET)),
                         width, height, g.PERCEPTION_CAMERA_FOVY, 0.01, 10)
            for uid, eye in zip(PERCEPTION_CAMERA_UIDS, g.PERCEPTION_CAMERA_EYES)
        ]
        return [CameraConfig("base_camera", pose, 128, 128, np.pi / 2, 0.01, 100), *perception]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at([0.55, 0.55, 0.5], [-0.05, 0.0, 0.05])
        return CameraConfig("render_camera", pose, 512, 512, 1, 0.01, 100)

    # ---- scene -------------------------------------------------------------------------------
    def _load_agent(self, options: dict):
        super()._load_agent(options, sapien.Pose(p=list(g.ROBOT_BASE_XYZ)))

    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(env=self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        scene = self.task_spec.scene
        self.cubes = [
            actors.build_cube(
                self.scene, half_size=g.CUBE_HALF_SIZE, color=list(CUBE_COLOUR_RGBA[name]), name=f"cube_{name}",
                initial_pose=sapien.Pose(p=[0.0, 0.3 * (i - 1), g.CUBE_HALF_SIZE]),
            )
            for i, name in enumerate(scene.cube_names)
        ]
        # One kinematic bin per container type of the pool; an episode moves N of them into the slots.
        self.containers = {}
        if self.task_spec.has_containers:
            for code in scene.container_pool():
                self.containers[code] = self._build_container(CONTAINER_KINDS[code], self._parked_pose(code))
        # Per-episode goal tensors, set at each reset and read at every step.
        b, n = self.num_envs, scene.num_cubes
        self.slot_xy = g.slots_xy(scene.num_slots)
        self.goal_supports = torch.full((b, n), scene.any, dtype=torch.long, device=self.device)
        self.slot_containers = torch.zeros((b, scene.num_slots), dtype=torch.long, device=self.device)
        self._goal_onehot = torch.zeros((b, n, scene.num_support_codes), device=self.device)
        self._slot_onehot = torch.zeros((b, scene.num_slots * scene.num_container_codes), device=self.device)
        self._goal_level = torch.zeros((b, n), dtype=torch.long, device=self.device)
        self.episode_configs: list[EpisodeConfig] = [None] * self.num_envs

    def _build_container(self, colour: str, pose: sapien.Pose):
        """An open-top bin: a floor and four walls, origin at the floor's centre on the table."""
        builder = self.scene.create_actor_builder()
        material = sapien.render.RenderMaterial(base_color=list(CONTAINER_KIND_RGBA[colour]))
        t, h, inner = g.CONTAINER_WALL_THICKNESS, g.CONTAINER_HEIGHT, g.CONTAINER_INNER_HALF
        outer = g.CONTAINER_OUTER_HALF
        floor_half = g.CONTAINER_FLOOR_THICKNESS / 2
        boxes = [(sapien.Pose(p=[0, 0, floor_half]), [outer, outer, floor_half])]
        for sx, sy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            centre = [sx * (inner + t / 2), sy * (inner + t / 2), h / 2]
            half = [t / 2 if sx else outer, t / 2 if sy else outer, h / 2]
            boxes.append((sapien.Pose(p=centre), half))
        for box_pose, half in boxes:
            builder.add_box_collision(pose=box_pose, half_size=half)
            builder.add_box_visual(pose=box_pose, half_size=half, material=material)
        builder.initial_pose = pose
        return builder.build_kinematic(name=f"container_{colour}")

    @staticmethod
    def _parked_pose(ctype: int) -> sapien.Pose:
        return sapien.Pose(p=[2.0 + ctype, 2.0, _PARKED_Z])

    # ---- episodes ----------------------------------------------------------------------------
    def _episode_config_for(self, env_index: int, options: dict) -> EpisodeConfig:
        """The episode of sub-scene ``env_index``: from ``options["episode_config"]`` (one config,
        a dict, or a list with one per sub-scene) or sampled from its episode RNG."""
        given = options.get("episode_config")
        if given is None:
            return self.task_spec.sample_config(self._batched_episode_rng[env_index])
        if isinstance(given, (list, tuple)):
            given = given[env_index]
        return self.task_spec.checked_config(given)

    def _forget_contacts(self) -> None:
        """CPU only: make the episode independent of how the previous one ended.

        PhysX keeps contact caches and solver state from the last step, so without this a grasp
        could come out differently after a different previous episode, and the same seed would
        not give the same episode step for step. One physics step with the cubes and the robot
        parked far apart (and the robot's drives aimed at its reset pose) clears what it can:
        repeating an episode then repeats it exactly. After a *different* previous episode the
        episode still diverges at its first contact (PhysX state we cannot reach: measured with
        the expert, identical states up to the first grasp, then centimetres apart; removing and
        re-adding every entity does not help either); a reset with ``options={"reconfigure":
        True}`` rebuilds the scene and is exact (~60 ms without a renderer, see ``_reconfigure``).
        """
        robot = self.agent.robot
        qpos, pose = robot.get_qpos().clone(), robot.pose
        robot.set_joint_drive_targets(qpos, joints=robot.get_active_joints())
        for j, cube in enumerate(self.cubes):
            cube.set_pose(sapien.Pose(p=[10.0 + j, 10.0, 10.0]))
        robot.set_pose(sapien.Pose(p=[-10.0, -10.0, 10.0]))
        self.scene.px.step()
        robot.set_pose(pose)
        robot.set_qpos(qpos)
        self._clear_sim_state()

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.table_scene.initialize(env_idx)  # the robot at its (seeded, noisy) reset pose
            if not self.gpu_sim_enabled:
                self._forget_contacts()
            configs = [self._episode_config_for(int(i), options) for i in env_idx.tolist()]
            for i, config in zip(env_idx.tolist(), configs):
                self.episode_configs[i] = config
            cube_xyz = np.stack([c.cube_xyz for c in configs]).astype(np.float32)  # (b, N, 3)
            cube_q = np.stack([_quat_about_z(c.cube_yaw) for c in configs]).astype(np.float32)  # (b, N, 4)
            for j, cube in enumerate(self.cubes):
                cube.set_pose(Pose.create_from_pq(p=torch.from_numpy(cube_xyz[:, j]), q=torch.from_numpy(cube_q[:, j])))
            slots = np.stack([c.slot_containers for c in configs])  # (b, N)
            goals = np.stack([c.goal_supports() for c in configs])  # (b, N)
            self.slot_containers[env_idx] = torch.as_tensor(slots, dtype=torch.long, device=self.device)
            self.goal_supports[env_idx] = torch.as_tensor(goals, dtype=torch.long, device=self.device)
            scene = self.task_spec.scene
            self._goal_onehot[env_idx] = torch.nn.functional.one_hot(
                self.goal_supports[env_idx], scene.num_support_codes).float()
            self._slot_onehot[env_idx] = torch.nn.functional.one_hot(
                self.slot_containers[env_idx], scene.num_container_codes).float().flatten(1)
            levels = np.stack([goal_levels(goal) for goal in goals])
            self._goal_level[env_idx] = torch.as_tensor(levels, dtype=torch.long, device=self.device)
            self._cube_poses_before = self.cube_poses().clone()
            for ctype, actor in self.containers.items():
                p = np.tile(np.asarray(self._parked_pose(ctype).p, np.float32), (b, 1))
                for row in range(b):
                    placed = np.flatnonzero(slots[row] == ctype)
                    if len(placed):
                        p[row, :2] = self.slot_xy[int(placed[0])]
                        p[row, 2] = 0.0
                q = np.tile(np.array([1, 0, 0, 0], np.float32), (b, 1))
                actor.set_pose(Pose.create_from_pq(p=torch.from_numpy(p), q=torch.from_numpy(q)))

    # ---- state queries (batched) -------------------------------------------------------------
    def _raw_poses(self, bodies) -> torch.Tensor:
        """(num_envs, len(bodies), 7) float32 poses (x, y, z, qw, qx, qy, qz) of ManiSkill actors or links.

        On the CPU (one sub-scene) read from the PhysX bodies directly: the same numbers as
        ``body.pose.raw_pose``, without building a batched ``Pose`` per body, which cost more
        than the physics of a control step when evaluate, the observation and the reward each
        asked for every cube's pose."""
        if self.gpu_sim_enabled:
            return torch.stack([b.pose.raw_pose for b in bodies], 1)
        poses = [b._bodies[0].entity_pose for b in bodies]
        return torch.from_numpy(np.array([[[*p.p, *p.q] for p in poses]], dtype=np.float32))

    def cube_poses(self) -> torch.Tensor:
        """(num_envs, 3, 7) cube poses (position m, quaternion wxyz)."""
        return self._raw_poses(self.cubes)

    def tcp_pose(self) -> torch.Tensor:
        """(num_envs, 7) TCP pose (position m, quaternion wxyz)."""
        return self._raw_poses([self.agent.tcp])[:, 0]

    def cube_positions(self) -> torch.Tensor:
        """(num_envs, 3, 3) cube centres (m)."""
        return self.cube_poses()[..., :3]

    def cube_yaws(self) -> torch.Tensor:
        """(num_envs, 3) cube yaw (rad)."""
        return yaw_from_quat_wxyz(self.cube_poses()[..., 3:])

    def _cube_turn_speeds(self) -> torch.Tensor:
        """(num_envs, N) how fast each cube turned over the last control step (rad/s): the angle
        between its orientations before and after, times the control rate."""
        before, now = self._cube_poses_before[..., 3:], self.cube_poses()[..., 3:]
        cosine = (before * now).sum(-1).abs().clamp(max=1.0)
        return 2 * torch.acos(cosine) * self.control_freq

    GRASP_MIN_FORCE = 0.5  # N, as Panda.is_grasping
    GRASP_MAX_ANGLE = np.deg2rad(85)  # between a finger's opening direction and its contact force

    def cube_grasped(self) -> torch.Tensor:
        """(num_envs, 3) bool, whether the robot grasps each cube.

        The criterion of ManiSkill's ``Panda.is_grasping`` (both fingers push on the cube with at
        least 0.5 N, within 85 degrees of their closing direction), evaluated for all three cubes
        from one contact query: it runs at every control step, where the per-cube call was the
        largest cost of a step. Contact forces are those of the last physics step, so right
        after a reset they may still show the previous episode's grasp; fingers opened wider
        than a cube rule that out (and skip the query).
        """
        fingers = (self.agent.finger1_link, self.agent.finger2_link)
        closed_limit = 2 * g.CUBE_HALF_SIZE + 0.02
        min_cosine = float(np.cos(self.GRASP_MAX_ANGLE))
        if not self.gpu_sim_enabled:
            return torch.from_numpy(self._cube_grasped_cpu(fingers, closed_limit, min_cosine))
        closed_enough = self.gripper_opening() < closed_limit
        if not bool(closed_enough.any()):
            return torch.zeros((self.num_envs, len(self.cubes)), dtype=torch.bool, device=self.device)
        forces = torch.stack([
            torch.stack([self.scene.get_pairwise_contact_forces(f, c) for c in self.cubes], 1) for f in fingers
        ])  # (2 fingers, b, 3 cubes, 3) N
        finger_rot = quaternion_to_matrix(self._raw_poses(fingers)[..., 3:])  # (b, 2, 3, 3)
        opening_dirs = torch.stack([finger_rot[:, 0, :, 1], -finger_rot[:, 1, :, 1]])[:, :, None, :]  # (2, b, 1, 3)
        magnitude = torch.linalg.norm(forces, dim=-1)
        cosine = (forces * opening_dirs).sum(-1) / magnitude.clamp_min(1e-9)
        pushing = (magnitude >= self.GRASP_MIN_FORCE) & (cosine >= min_cosine)
        return pushing.all(0) & closed_enough[:, None]

    def _cube_grasped_cpu(self, fingers, closed_limit: float, min_cosine: float) -> np.ndarray:
        """(1, 3) bool: :meth:`cube_grasped` for the CPU's single sub-scene, in NumPy and from a
        single pass over the contact list (the per-pair query and torch's per-operation overhead
        on these tiny arrays made it most of the cost of ``evaluate``)."""
        grasped = np.zeros((1, len(self.cubes)), dtype=bool)
        if float(self.agent.robot._objs[0].get_qpos()[-2:].sum()) >= closed_limit:
            return grasped
        finger_ids = {f._bodies[0].entity: i for i, f in enumerate(fingers)}
        cube_ids = {c._bodies[0].entity: j for j, c in enumerate(self.cubes)}
        impulses = np.zeros((2, len(self.cubes), 3))
        for contact in self.scene.px.get_contacts():
            e0, e1 = contact.bodies[0].entity, contact.bodies[1].entity
            if e0 in finger_ids and e1 in cube_ids:
                f, c, sign = finger_ids[e0], cube_ids[e1], 1.0
            elif e1 in finger_ids and e0 in cube_ids:
                f, c, sign = finger_ids[e1], cube_ids[e0], -1.0
            else:
                continue
            for point in contact.points:
                impulses[f, c] += sign * np.asarray(point.impulse)
        if not impulses.any():
            return grasped
        forces = impulses / self.scene.px.timestep  # (2 fingers, 3 cubes, 3) N
        opening_dirs = np.stack([f._bodies[0].entity_pose.to_transformation_matrix()[:3, 1] for f in fingers])
        opening_dirs[1] *= -1
        magnitude = np.linalg.norm(forces, axis=-1)
        cosine = (forces * opening_dirs[:, None]).sum(-1) / np.maximum(magnitude, 1e-9)
        grasped[0] = ((magnitude >= self.GRASP_MIN_FORCE) & (cosine >= min_cosine)).all(0)
        return grasped

    def gripper_opening(self) -> torch.Tensor:
        """(num_envs,) distance between the two fingers (m)."""
        return self.agent.robot.get_qpos()[:, -2:].sum(-1)

    def goal_onehot(self) -> torch.Tensor:
        """(num_envs, 3, 8) float one-hot target support per cube."""
        return self._goal_onehot

    def relations(self, cube_pos: torch.Tensor = None) -> torch.Tensor:
        """(num_envs, N, 2N + 2) bool support relations (see ``policies.core.geometry.relation_matrix``)."""
        pos = self.cube_positions() if cube_pos is None else cube_pos
        has_container = self.slot_containers != g.CONTAINER_NONE
        if self.gpu_sim_enabled:
            return g.relation_matrix(pos, has_container, self.slot_xy)
        # CPU: the same predicate on NumPy, several times faster on these tiny arrays.
        return torch.from_numpy(g.relation_matrix(pos.numpy(), has_container.numpy(), self.slot_xy))

    def abstract_states(self) -> np.ndarray:
        """(num_envs, STATE_DIM) float32 abstract states (see ``policies.core.state``)."""
        pos = self.cube_positions().cpu().numpy()
        yaw = self.cube_yaws().cpu().numpy()
        tcp = self.tcp_pose()[:, :3].cpu().numpy()
        opening = self.gripper_opening().cpu().numpy()
        grasped = self.cube_grasped().cpu().numpy()
        slots = self.slot_containers.cpu().numpy()
        goals = self.goal_supports.cpu().numpy()
        return np.stack([
            self.task_spec.encode(
                pos[i], yaw[i], tcp[i], float(opening[i]),
                int(np.flatnonzero(grasped[i])[0]) if grasped[i].any() else -1, slots[i], goals[i],
            )
            for i in range(self.num_envs)
        ])

    # ---- evaluation --------------------------------------------------------------------------
    def _before_control_step(self):
        self._cube_poses_before = self.cube_poses().clone()

    @property
    def _cube_pos_before(self) -> torch.Tensor:
        return self._cube_poses_before[..., :3]

    def evaluate(self) -> dict[str, torch.Tensor]:
        pos = self.cube_positions()
        satisfied = g.goal_satisfied(self.relations(pos), self._goal_onehot)  # (b, N)
        grasped = self.cube_grasped()
        # Speeds from the motion over the last control step: PhysX's TGS solver reports ~1.5 cm/s of
        # velocity for the cubes of a tower that does not move at all (unless they sleep, which we
        # disable for determinism), and up to ~0.6 rad/s of turning for those of a 6-cube tower,
        # so reported velocities cannot tell "static".
        speed = torch.linalg.norm(pos - self._cube_pos_before, dim=-1) * self.control_freq
        static = (speed <= g.STATIC_LIN_SPEED) & (self._cube_turn_speeds() <= g.STATIC_ANG_SPEED)
        success = satisfied.all(-1) & ~grasped.any(-1) & static.all(-1)
        return {
            "success": success,
            "cube_pos": pos,
            "goals_satisfied": satisfied.sum(-1),
            "cube_satisfied": satisfied,
            "cube_grasped": grasped,
            "cubes_static": static.all(-1),
        }

    def _get_obs_extra(self, info: dict):
        tcp = self.tcp_pose()
        obs = dict(
            tcp_pose=tcp,
            goal=self._goal_onehot.flatten(1),
            slot_containers=self._slot_onehot,
        )
        if "state" in self.obs_mode:
            cubes = self.cube_poses()
            for j, name in enumerate(self.task_spec.scene.cube_names):
                obs[f"cube_{name}_pose"] = cubes[:, j]
                obs[f"tcp_to_cube_{name}_pos"] = cubes[:, j, :3] - tcp[:, :3]
        return obs

    # ---- rewards -----------------------------------------------------------------------------
    MAX_DENSE_REWARD = STAGED_REWARD_MAX
    """The 3-cube scene's; each instance sets its own (``staged_reward_max(N)``)."""

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """(num_envs,) float32 staged reward of ``policies.core.reward``: 2 per met goal relation,
        plus reaching (<=1), grasping (1) and carrying (<=1) for the next cube in goal order; the
        maximum (``MAX_DENSE_REWARD``, 9) on success."""
        reward = staged_reward(
            cube_pos=info["cube_pos"].cpu().numpy(),
            tcp_pos=self.tcp_pose()[:, :3].cpu().numpy(),
            goal_supports=self.goal_supports.cpu().numpy(),
            satisfied=info["cube_satisfied"].cpu().numpy(),
            grasped=info["cube_grasped"].cpu().numpy(),
            success=info["success"].cpu().numpy(),
            levels=self._goal_level.cpu().numpy(),
        )
        return torch.as_tensor(reward, dtype=torch.float32, device=self.device)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / self.MAX_DENSE_REWARD
