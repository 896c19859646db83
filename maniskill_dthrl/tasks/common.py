"""What both DT-HRL ManiSkill tasks share: the table, the robot, the cubes, the cameras, episode
initialisation from a backend-agnostic :class:`~policies.core.tasks.EpisodeConfig`, the
goal-relation evaluation and the dense reward, in one base env, :class:`ManiSkillTabletopEnv`.

The geometry (cube size, slots, colours, spawn region, reach) and the goal relations come from
``policies.core.geometry``; the sampling of scenes and goals from ``policies.core.tasks``; what
evaluate, the reward and the initialisation compute from the scene's tensors from
:mod:`maniskill_dthrl.tasks.batched`, one batched torch code path for the CPU and the GPU. Each
sub-scene (``num_envs`` > 1) samples its own episode, robot noise included, from ManiSkill's
per-scene episode RNG, so the GPU simulation's sub-scene i gets the CPU simulation's scene of
seed i (``reset(seed=[...])``, one seed per sub-scene).

CPU shortcuts: on the CPU simulation (one sub-scene) three reads take a NumPy shortcut, each
several times cheaper there than its batched form and each checked against it at every control
step of expert episodes (``tests/test_maniskill_batched.py``): the poses (read from the PhysX
bodies), the grasp check (one pass over the contact list) and the relations (the same
``geometry.relation_matrix`` on NumPy arrays). ``gym.make(..., cpu_shortcuts=False)`` runs the
batched path on the CPU, as the GPU simulation always does.
"""

from __future__ import annotations

import gc
import weakref
from typing import Any

import numpy as np
import sapien
import torch
from mani_skill.agents.robots import Panda
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import GPUMemoryConfig, SceneConfig, SimConfig

from maniskill_dthrl.tasks import batched
from policies.core import geometry as g
from policies.core.reward import STAGED_REWARD_MAX, staged_reward_max
from policies.core.scene import CONTAINER_KIND_RGBA, CONTAINER_KINDS, CUBE_COLOUR_RGBA
from policies.core.tasks import EpisodeConfig, TaskSpec, get_task

PERCEPTION_CAMERA_UIDS = tuple(f"perception_camera_{k}" for k in range(len(g.PERCEPTION_CAMERA_EYES)))
"""The RGB-D cameras of the perception primitive (``perception_cameras=True``), placed as
``geometry.PERCEPTION_CAMERA_*`` says."""

_PARKED_Z = -5.0  # unused containers wait far below the floor, out of every camera's view

_gc_frozen = False
_MATERIAL_HOLDERS: "weakref.WeakSet[ManiSkillTabletopEnv]" = weakref.WeakSet()
"""The renderer-less envs alive that hold a render material (``ManiSkillTabletopEnv._reconfigure``)."""


def freeze_long_lived_objects() -> None:
    """Once per process: ``gc.freeze()``, so that the ``gc.collect()`` in each scene rebuild
    (ManiSkill's ``_clear``) no longer scans the ~335,000 objects alive now (torch, SAPIEN,
    ManiSkill; ~110 ms per rebuild on the CPU). Objects freed by reference counting are freed as
    before; only garbage in reference cycles among the objects alive now is never collected."""
    global _gc_frozen
    if not _gc_frozen:
        gc.freeze()
        _gc_frozen = True


class _ParseOnce:
    """ManiSkill's ``URDFLoader`` for one scene, whose ``parse`` parses each robot file (with the
    loader's settings) once per process and hands the same builders to every later scene.

    Only for scenes without a renderer (``ManiSkillTabletopEnv._load_agent``). Exact: the
    builders are data (link, joint, shape and material records); an articulation ``build()``
    reads them into new PhysX components of its scene and writes back only what it sets the same
    way each time (the link body type, the scene indices, the initial pose that the agent sets
    before each build). The parse itself is not repeatable on one parsed URDF (SAPIEN
    normalises the joint axes in place), hence builders, not parsed URDFs, are kept. Checked
    bitwise against parsing at every rebuild: ``scripts/final_pose_digests.py`` and a
    collection's SHA-256 (per-step states of whole episodes), docs/tasks_and_primitives.md."""

    _parsed: dict = {}  # (file, loader settings) -> URDFLoader.parse's result

    def __init__(self, loader):
        object.__setattr__(self, "_loader", loader)

    def __getattr__(self, name):
        return getattr(self._loader, name)

    def __setattr__(self, name, value):
        setattr(self._loader, name, value)

    @classmethod
    def forget(cls) -> None:
        """Drop every kept parse (and the render materials its builders hold)."""
        cls._parsed.clear()

    def parse(self, urdf_file, srdf_file=None, package_dir=None) -> dict:
        loader = self._loader
        key = (urdf_file, srdf_file, package_dir, loader.name, loader.fix_root_link, loader.scale,
               loader.load_multiple_collisions_from_file, loader.disable_self_collisions)
        if key not in self._parsed:
            self._parsed[key] = loader.parse(urdf_file, srdf_file, package_dir)
        parsed = self._parsed[key]
        for builder in (*parsed["articulation_builders"], *parsed["actor_builders"]):
            builder.set_scene(loader.scene)
        return parsed


def _pose_array(poses: list) -> np.ndarray:
    """(1, len(poses), 7) float32 (x, y, z, qw, qx, qy, qz) of ``sapien.Pose`` objects (their
    float32 ``p`` and ``q`` copied as they are)."""
    out = np.empty((1, len(poses), 7), dtype=np.float32)
    for j, pose in enumerate(poses):
        out[0, j, :3] = pose.p
        out[0, j, 3:] = pose.q
    return out


def yaw_from_quat_wxyz(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z) -> (...,) yaw about world z (rad)."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


class ManiSkillTabletopEnv(BaseEnv):
    """Base env of the DT-HRL ManiSkill tasks (a ManiSkill ``BaseEnv``); subclasses set
    ``task_spec`` and register themselves (``stack_cube_sequence.py``, ``spatial_sort.py``).

    Scene: ManiSkill's table with a Panda at ``geometry.ROBOT_BASE_XYZ``, N 4 cm cubes and, for
    tasks with containers, one kinematic open-top bin per container type (those not in the
    episode are parked below the floor). Episodes come from ``task_spec.sample_config`` with each
    sub-scene's episode RNG, or from ``reset(options={"episode_config": ...})``. ``evaluate()``
    checks the goal relations, grasps, rest and lost cubes; the dense reward is
    ``policies.core.reward``'s, in batched torch (:mod:`maniskill_dthrl.tasks.batched`).

    Args (beyond ManiSkill's ``BaseEnv``'s):
        robot_uids: "panda" (default) or "panda_wristcam" (adds ManiSkill's hand camera).
        robot_init_qpos_noise: std of the robot's initial joint noise (rad), as ManiSkill's tasks.
        num_cubes, initial_towers, state_layout: the scene size and start (``policies.core.tasks.get_task``).
        perception_cameras: also build the two 256x256 RGB-D cameras of the perception primitive
            (off by default: one 128x128 ``base_camera``, like ManiSkill's own tasks; the
            primitive controller turns them on for ``perception="camera"``).
        cpu_shortcuts: on the CPU simulation, take the NumPy shortcuts of the module docstring
            (default); False runs the batched path there, as the GPU simulation does.
    """

    SUPPORTED_ROBOTS = ["panda", "panda_wristcam"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: Panda
    task_spec: TaskSpec

    def __init__(self, *args, robot_uids="panda", robot_init_qpos_noise=0.02, num_cubes=g.NUM_CUBES,
                 initial_towers=False, state_layout=None, perception_cameras=False, cpu_shortcuts=True, **kwargs):
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.perception_cameras = bool(perception_cameras)
        self._cpu_shortcuts_asked = bool(cpu_shortcuts)
        # This instance's task: the class's, at the scene size and start asked for.
        self.task_spec = get_task(self.task_spec.name, num_cubes, initial_towers, state_layout)
        self.MAX_DENSE_REWARD = staged_reward_max(self.task_spec.num_cubes)
        freeze_long_lived_objects()
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def cpu_shortcuts(self) -> bool:
        """Whether the NumPy shortcuts are taken: CPU simulation and ``cpu_shortcuts=True``."""
        return self._cpu_shortcuts_asked and not self.gpu_sim_enabled

    def _reconfigure(self, options=dict()):
        """ManiSkill's scene rebuild, over 5x cheaper without a renderer (``render_backend="none"``):
        there, each visual's ``RenderMaterial`` is freed as soon as its actor is built, and SAPIEN
        sets up its render-material state again (~25-60 ms) for the first material made after the
        last one was freed, i.e. for every link, cube and bin. One material held for the env's
        life keeps that state for every rebuild (an exact reset rebuilds the scene each episode).
        It is visual only: the physics is the same, bitwise. (With a renderer the scene's render
        system holds that state anyway; a material alive when that system is made would tie SAPIEN
        to another device, so an env with a renderer makes none and first frees every held one:
        their envs make another at their next rebuild.)"""
        if self.backend.render_device is not None:  # none may be alive while its render system is made
            for env in list(_MATERIAL_HOLDERS):
                env._held_material = None
            _ParseOnce.forget()  # the parsed robots' builders hold some too
        elif getattr(self, "_held_material", None) is None:
            self._held_material = sapien.render.RenderMaterial()
            _MATERIAL_HOLDERS.add(self)
        super()._reconfigure(options)

    def close(self):
        super().close()
        self._held_material = None

    @property
    def _default_sim_config(self):
        # A 5 mm contact offset (ManiSkill's default is 2 cm) keeps a three-cube tower at rest
        # instead of jittering at ~2 cm/s; 20 position iterations hold grasps firmly; bodies
        # never sleep, since whether one slept is state a reset does not restore.
        # GPU buffers, sized as ManiSkill's tasks size them for their object counts: StackCube-v1
        # (2 cubes) keeps the defaults (2^19 contacts, 2^18 patches), TwoRobotStackCube-v1 and
        # PickClutterYCB-v1 (tens of objects) take 2^21 / 2^19. A scene here has up to 6 cubes
        # in towers, bins around some, and two fingers: ~20 touching pairs of up to 4 points
        # each, ~100 contacts per sub-scene, ~10^5 at 1024 sub-scenes; 2^20 contacts and 2^19
        # patches leave ten times that (``scripts/gpu_check.sh`` looks for PhysX's overflow warnings).
        return SimConfig(
            scene_config=SceneConfig(contact_offset=0.005, solver_position_iterations=20, sleep_threshold=0.0),
            gpu_memory_config=GPUMemoryConfig(
                max_rigid_contact_count=2**20, max_rigid_patch_count=2**19, found_lost_pairs_capacity=2**25),
        )

    # ---- cameras -----------------------------------------------------------------------------
    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=[0.35, 0, 0.55], target=[-0.08, 0, 0.0])
        base = [CameraConfig("base_camera", pose, 128, 128, np.pi / 2, 0.01, 100)]
        if not self.perception_cameras:
            return base
        width, height = g.PERCEPTION_CAMERA_SIZE
        return base + [
            CameraConfig(uid, sapien_utils.look_at(eye=list(eye), target=list(g.PERCEPTION_CAMERA_TARGET)),
                         width, height, g.PERCEPTION_CAMERA_FOVY, 0.01, 10)
            for uid, eye in zip(PERCEPTION_CAMERA_UIDS, g.PERCEPTION_CAMERA_EYES)
        ]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at([0.55, 0.55, 0.5], [-0.05, 0.0, 0.05])
        return CameraConfig("render_camera", pose, 512, 512, 1, 0.01, 100)

    # ---- scene -------------------------------------------------------------------------------
    def _load_agent(self, options: dict):
        # Without a renderer, the robot's URDF parsed once per process (``_ParseOnce``): over a
        # third of a rebuild. (Its builders hold render materials, which must not be alive when a
        # render system is made: see ``_reconfigure``.)
        scene = self.scene
        if self.backend.render_device is not None:
            super()._load_agent(options, sapien.Pose(p=list(g.ROBOT_BASE_XYZ)))
            return
        scene.create_urdf_loader = lambda: _ParseOnce(type(scene).create_urdf_loader(scene))
        try:
            super()._load_agent(options, sapien.Pose(p=list(g.ROBOT_BASE_XYZ)))
        finally:
            del scene.create_urdf_loader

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
        self._slot_xy = torch.tensor(self.slot_xy, dtype=torch.float32, device=self.device)  # (S, 2)
        self._container_codes = torch.tensor(list(self.containers), dtype=torch.long, device=self.device)  # (K,)
        self._parked_xyz = torch.tensor([list(self._parked_pose(c).p) for c in self.containers],
                                        dtype=torch.float32, device=self.device).reshape(-1, 3)  # (K, 3)
        self._cube_poses_before = torch.zeros((b, n, 7), device=self.device)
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
        """Set up the episodes of sub-scenes ``env_idx`` (all, or some in a partial reset).

        Each sub-scene draws from its own episode RNG, in this order: the robot's initial joint
        noise (ManiSkill's table scene), then the episode (``TaskSpec.sample_config``): that order
        and those draws are the seeds -> scenes mapping, the same in every backend. The draws are
        host-side NumPy, one sub-scene at a time; everything written to the simulation is batched."""
        with torch.device(self.device):
            b = len(env_idx)
            # Robot noise per sub-scene: ManiSkill's table scene draws it per sub-scene only with
            # enhanced determinism; otherwise all b rows come from sub-scene 0's RNG, which would
            # give sub-scene i of a batch another scene than seed i on its own. For one sub-scene
            # both draw the very same numbers.
            enhanced, self._enhanced_determinism = self._enhanced_determinism, True
            try:
                self.table_scene.initialize(env_idx)  # the robot at its (seeded, noisy) reset pose
            finally:
                self._enhanced_determinism = enhanced
            if not self.gpu_sim_enabled:
                self._forget_contacts()
            configs = [self._episode_config_for(int(i), options) for i in env_idx.tolist()]
            for i, config in zip(env_idx.tolist(), configs):
                self.episode_configs[i] = config
            episode = batched.episode_tensors(configs, self.device)
            for j, cube in enumerate(self.cubes):
                cube.set_pose(Pose.create_from_pq(p=episode["cube_xyz"][:, j], q=episode["cube_quat"][:, j]))
            scene = self.task_spec.scene
            self.slot_containers[env_idx] = episode["slot_containers"]
            self.goal_supports[env_idx] = episode["goal_supports"]
            self._goal_level[env_idx] = episode["goal_levels"]
            self._goal_onehot[env_idx] = torch.nn.functional.one_hot(episode["goal_supports"], scene.num_support_codes).float()
            self._slot_onehot[env_idx] = torch.nn.functional.one_hot(
                episode["slot_containers"], scene.num_container_codes).float().flatten(1)
            if self.containers:
                where = batched.container_positions(episode["slot_containers"], self._container_codes, self._slot_xy,
                                                    self._parked_xyz)  # (b, K, 3)
                upright = torch.tensor([1.0, 0.0, 0.0, 0.0], device=self.device).expand(b, 4)
                for k, actor in enumerate(self.containers.values()):
                    actor.set_pose(Pose.create_from_pq(p=where[:, k], q=upright))
            # Only the sub-scenes reset now: the others keep the poses of their last control step.
            self._cube_poses_before[env_idx] = self.cube_poses()[env_idx]

    # ---- state queries (batched) -------------------------------------------------------------
    def _raw_poses(self, bodies) -> torch.Tensor:
        """(num_envs, len(bodies), 7) float32 poses (x, y, z, qw, qx, qy, qz) of ManiSkill actors or links.

        CPU shortcut: read from the PhysX bodies directly, the same numbers as
        ``body.pose.raw_pose`` without building a batched ``Pose`` per body (which cost more
        than the physics of a control step when evaluate, the observation and the reward each
        asked for every cube's pose)."""
        if not self.cpu_shortcuts:
            return torch.stack([b.pose.raw_pose for b in bodies], 1)
        return torch.from_numpy(_pose_array([b._bodies[0].entity_pose for b in bodies]))

    def raw_pose_array(self, bodies) -> np.ndarray:
        """(1, len(bodies), 7) float32: ``_raw_poses`` as a NumPy array, CPU shortcut only (the
        primitives' own reads, without the torch round trip)."""
        return _pose_array([b._bodies[0].entity_pose for b in bodies])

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

    def cube_grasped(self) -> torch.Tensor:
        """(num_envs, N) bool, whether the robot grasps each cube: ManiSkill's
        ``Panda.is_grasping`` criterion for all cubes from one set of contact queries
        (:func:`~maniskill_dthrl.tasks.batched.grasped_from_finger_forces`); the CPU shortcut
        reads the contact list once instead (``_cube_grasped_cpu``)."""
        fingers = (self.agent.finger1_link, self.agent.finger2_link)
        closed_limit = 2 * g.CUBE_HALF_SIZE + 0.02
        if self.cpu_shortcuts:
            return torch.from_numpy(self._cube_grasped_cpu(fingers, closed_limit))
        opening = self.gripper_opening()
        if not bool((opening < closed_limit).any()):  # every hand open wider than a cube: skip the queries
            return torch.zeros((self.num_envs, len(self.cubes)), dtype=torch.bool, device=self.device)
        forces = torch.stack([
            torch.stack([self.scene.get_pairwise_contact_forces(f, c) for c in self.cubes], 1) for f in fingers
        ])  # (2 fingers, b, N cubes, 3) N
        return batched.grasped_from_finger_forces(forces, self._raw_poses(fingers)[..., 3:], opening, closed_limit)

    def _cube_grasped_cpu(self, fingers, closed_limit: float) -> np.ndarray:
        """(1, N) bool: the CPU shortcut of :meth:`cube_grasped` for the single sub-scene, in NumPy
        and from a single pass over the contact list (the per-pair query and torch's
        per-operation overhead on these tiny arrays made it most of the cost of ``evaluate``)."""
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
        grasped[0] = ((magnitude >= batched.GRASP_MIN_FORCE) & (cosine >= batched.GRASP_MIN_COSINE)).all(0)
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
        if not self.cpu_shortcuts:
            return g.relation_matrix(pos, has_container, self.slot_xy)
        # CPU shortcut: the same predicate on NumPy, several times faster on these tiny arrays.
        return torch.from_numpy(g.relation_matrix(pos.numpy(), has_container.numpy(), self.slot_xy))

    def abstract_states(self) -> np.ndarray:
        """(num_envs, STATE_DIM) float32 abstract states (see ``policies.core.state``)."""
        poses = self.cube_poses()  # one read for the positions and the yaws
        pos = poses[..., :3].cpu().numpy()
        yaw = yaw_from_quat_wxyz(poses[..., 3:]).cpu().numpy()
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
        if self.cpu_shortcuts:
            # Only the rest test reads these (evaluate(), the primitives' static check), a few
            # times an episode: keep SAPIEN's pose copies and make the tensor when it is read.
            self._cube_poses_before = [cube._bodies[0].entity_pose for cube in self.cubes]
        else:
            self._cube_poses_before = self.cube_poses().clone()

    @property
    def _cube_poses_before(self) -> torch.Tensor:
        """(num_envs, N, 7) the cube poses at the start of the current control step (the rest
        test's velocity), made from the kept SAPIEN poses at the first read after a control step."""
        if isinstance(self._poses_before, list):
            self._poses_before = torch.from_numpy(_pose_array(self._poses_before))
        return self._poses_before

    @_cube_poses_before.setter
    def _cube_poses_before(self, poses) -> None:
        """A (num_envs, N, 7) tensor, or (CPU) the list of N ``sapien.Pose`` it is made from."""
        self._poses_before = poses

    def evaluate(self) -> dict[str, torch.Tensor]:
        """``success`` and ``fail`` (ManiSkill ends an episode on either) and what they are made
        of, (num_envs, ...) tensors: see :func:`maniskill_dthrl.tasks.batched.evaluate`."""
        poses = self.cube_poses()
        return batched.evaluate(poses, self._cube_poses_before, self.relations(poses[..., :3]), self.cube_grasped(),
                                self._goal_onehot, self.control_freq)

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
        """(num_envs,) float32 staged reward of ``policies.core.reward`` (in batched torch,
        :func:`maniskill_dthrl.tasks.batched.staged_reward`): 2 per met goal relation, plus
        reaching (<=1), grasping (1) and carrying (<=1) for the next cube in goal order; the
        maximum (``MAX_DENSE_REWARD``, 2 N + 3) on success."""
        return batched.staged_reward(info["cube_pos"], self.tcp_pose()[:, :3], self.goal_supports, info["cube_satisfied"],
                                     info["cube_grasped"], info["success"], self._goal_level)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / self.MAX_DENSE_REWARD
