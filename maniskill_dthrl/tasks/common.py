"""What both DT-HRL ManiSkill tasks share: the table, the robot, the three cubes, the cameras,
episode initialisation from a backend-agnostic :class:`~policies.tasks.EpisodeConfig`, the
goal-relation evaluation and the dense reward.

The geometry (cube size, slots, colours, spawn region) and the goal relations come from
``policies.geometry``; the sampling of scenes and goals from ``policies.tasks``. Each sub-scene
(``num_envs`` > 1) samples its own episode from ManiSkill's per-scene episode RNG, so CPU and
GPU simulation give the same episodes for the same seeds.
"""

from __future__ import annotations

from typing import Any, Union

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
from mani_skill.utils.structs.types import SceneConfig, SimConfig

from policies import geometry as g
from policies.state import encode_state
from policies.tasks import EpisodeConfig, TaskSpec

_PARKED_Z = -5.0  # unused containers wait far below the floor, out of every camera's view


def yaw_from_quat_wxyz(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) quaternions (w, x, y, z) -> (...,) yaw about world z (rad)."""
    w, x, y, z = q.unbind(-1)
    return torch.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _quat_about_z(yaw: np.ndarray) -> np.ndarray:
    """(n,) yaw -> (n, 4) quaternions (w, x, y, z)."""
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], -1)


class DTHRLTabletopEnv(BaseEnv):
    """Base of the DT-HRL tabletop tasks; subclasses set ``task_spec``."""

    SUPPORTED_ROBOTS = ["panda", "panda_wristcam"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    agent: Panda
    task_spec: TaskSpec

    def __init__(self, *args, robot_uids="panda", robot_init_qpos_noise=0.02, **kwargs):
        self.robot_init_qpos_noise = robot_init_qpos_noise
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    @property
    def _default_sim_config(self):
        # A 5 mm contact offset (ManiSkill's default is 2 cm) keeps a three-cube tower at rest
        # instead of jittering at ~2 cm/s; 20 position iterations hold grasps firmly.
        return SimConfig(scene_config=SceneConfig(contact_offset=0.005, solver_position_iterations=20))

    # ---- cameras -----------------------------------------------------------------------------
    @property
    def _default_sensor_configs(self):
        pose = sapien_utils.look_at(eye=[0.35, 0, 0.55], target=[-0.08, 0, 0.0])
        return [CameraConfig("base_camera", pose, 128, 128, np.pi / 2, 0.01, 100)]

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
        self.cubes = [
            actors.build_cube(
                self.scene, half_size=g.CUBE_HALF_SIZE, color=list(g.CUBE_RGBA[i]), name=f"cube_{name}",
                initial_pose=sapien.Pose(p=[0.0, 0.3 * (i - 1), g.CUBE_HALF_SIZE]),
            )
            for i, name in enumerate(g.CUBE_NAMES)
        ]
        # One kinematic bin per container type; an episode moves three of them into the slots.
        self.containers = {}
        if self.task_spec.has_containers:
            for i, name in enumerate(g.CONTAINER_TYPES[1:]):
                self.containers[i + 1] = self._build_container(name, self._parked_pose(i + 1))
        self.goal_supports = torch.full((self.num_envs, g.NUM_CUBES), g.SUPPORT_ANY, dtype=torch.long, device=self.device)
        self.slot_containers = torch.zeros((self.num_envs, g.NUM_SLOTS), dtype=torch.long, device=self.device)
        self.episode_configs: list[EpisodeConfig] = [None] * self.num_envs

    def _build_container(self, colour: str, pose: sapien.Pose):
        """An open-top bin: a floor and four walls, origin at the floor's centre on the table."""
        builder = self.scene.create_actor_builder()
        material = sapien.render.RenderMaterial(base_color=list(g.CONTAINER_RGBA[colour]))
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
        config = given if isinstance(given, EpisodeConfig) else EpisodeConfig.from_dict(given)
        if config.task != self.task_spec.name:
            raise ValueError(f"episode_config is for task {config.task!r}, this env is {self.task_spec.name!r}")
        return config

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        with torch.device(self.device):
            b = len(env_idx)
            self.table_scene.initialize(env_idx)
            configs = [self._episode_config_for(int(i), options) for i in env_idx.tolist()]
            for i, config in zip(env_idx.tolist(), configs):
                self.episode_configs[i] = config
            cube_xyz = np.stack([c.cube_xyz for c in configs]).astype(np.float32)  # (b, 3, 3)
            cube_q = np.stack([_quat_about_z(c.cube_yaw) for c in configs]).astype(np.float32)  # (b, 3, 4)
            for j, cube in enumerate(self.cubes):
                cube.set_pose(Pose.create_from_pq(p=torch.from_numpy(cube_xyz[:, j]), q=torch.from_numpy(cube_q[:, j])))
            slots = np.stack([c.slot_containers for c in configs])  # (b, 3)
            goals = np.stack([c.goal_supports() for c in configs])  # (b, 3)
            self.slot_containers[env_idx] = torch.as_tensor(slots, dtype=torch.long, device=self.device)
            self.goal_supports[env_idx] = torch.as_tensor(goals, dtype=torch.long, device=self.device)
            for ctype, actor in self.containers.items():
                p = np.tile(np.asarray(self._parked_pose(ctype).p, np.float32), (b, 1))
                for row in range(b):
                    placed = np.flatnonzero(slots[row] == ctype)
                    if len(placed):
                        p[row, :2] = g.SLOT_XY[int(placed[0])]
                        p[row, 2] = 0.0
                q = np.tile(np.array([1, 0, 0, 0], np.float32), (b, 1))
                actor.set_pose(Pose.create_from_pq(p=torch.from_numpy(p), q=torch.from_numpy(q)))

    # ---- state queries (batched) -------------------------------------------------------------
    def cube_positions(self) -> torch.Tensor:
        """(num_envs, 3, 3) cube centres (m)."""
        return torch.stack([c.pose.p for c in self.cubes], 1)

    def cube_yaws(self) -> torch.Tensor:
        """(num_envs, 3) cube yaw (rad)."""
        return torch.stack([yaw_from_quat_wxyz(c.pose.q) for c in self.cubes], 1)

    def cube_grasped(self) -> torch.Tensor:
        """(num_envs, 3) bool, whether the robot grasps each cube.

        Contact forces are those of the last physics step, so right after a reset they may still
        show the previous episode's grasp; fingers opened wider than a cube rule that out.
        """
        closed_enough = self.gripper_opening() < 2 * g.CUBE_HALF_SIZE + 0.02
        return torch.stack([self.agent.is_grasping(c) & closed_enough for c in self.cubes], 1)

    def gripper_opening(self) -> torch.Tensor:
        """(num_envs,) distance between the two fingers (m)."""
        return self.agent.robot.get_qpos()[:, -2:].sum(-1)

    def goal_onehot(self) -> torch.Tensor:
        """(num_envs, 3, 8) float one-hot target support per cube."""
        return torch.nn.functional.one_hot(self.goal_supports, g.NUM_SUPPORT_CODES).float()

    def relations(self) -> torch.Tensor:
        """(num_envs, 3, 8) bool support relations (see ``policies.geometry.relation_matrix``)."""
        return g.relation_matrix(self.cube_positions(), self.slot_containers != g.CONTAINER_NONE)

    def abstract_states(self) -> np.ndarray:
        """(num_envs, STATE_DIM) float32 abstract states (see ``policies.state``)."""
        pos = self.cube_positions().cpu().numpy()
        yaw = self.cube_yaws().cpu().numpy()
        tcp = self.agent.tcp.pose.p.cpu().numpy()
        opening = self.gripper_opening().cpu().numpy()
        grasped = self.cube_grasped().cpu().numpy()
        slots = self.slot_containers.cpu().numpy()
        goals = self.goal_supports.cpu().numpy()
        return np.stack([
            encode_state(
                self.task_spec.task_id, pos[i], yaw[i], tcp[i], float(opening[i]),
                int(np.flatnonzero(grasped[i])[0]) if grasped[i].any() else -1, slots[i], goals[i],
            )
            for i in range(self.num_envs)
        ])

    # ---- evaluation --------------------------------------------------------------------------
    def evaluate(self) -> dict[str, torch.Tensor]:
        satisfied = g.goal_satisfied(self.relations(), self.goal_onehot())  # (b, 3)
        grasped = self.cube_grasped()
        static = torch.stack([c.is_static(lin_thresh=1e-2, ang_thresh=0.5) for c in self.cubes], 1)
        success = satisfied.all(-1) & ~grasped.any(-1) & static.all(-1)
        return {
            "success": success,
            "goals_satisfied": satisfied.sum(-1),
            "cube_satisfied": satisfied,
            "cube_grasped": grasped,
            "cubes_static": static.all(-1),
        }

    def _get_obs_extra(self, info: dict):
        obs = dict(
            tcp_pose=self.agent.tcp.pose.raw_pose,
            goal=self.goal_onehot().flatten(1),
            slot_containers=torch.nn.functional.one_hot(self.slot_containers, g.NUM_CONTAINER_TYPES).float().flatten(1),
        )
        if "state" in self.obs_mode:
            for name, cube in zip(g.CUBE_NAMES, self.cubes):
                obs[f"cube_{name}_pose"] = cube.pose.raw_pose
                obs[f"tcp_to_cube_{name}_pos"] = cube.pose.p - self.agent.tcp.pose.p
        return obs

    # ---- rewards -----------------------------------------------------------------------------
    def _next_cube_and_target(self, satisfied: torch.Tensor):
        """The first cube (in goal order) whose goal is not met, and where it must go.

        Returns (b,) cube index and (b, 3) target centre (m); rows with every goal met get cube 0.
        """
        pos = self.cube_positions()
        b = pos.shape[0]
        goal = self.goal_supports
        needs = (~satisfied) & (goal != g.SUPPORT_ANY)
        # Stacking must proceed bottom-up: rank each cube by its height in the goal tower.
        depth = torch.zeros_like(goal)
        for _ in range(g.NUM_CUBES):
            below = (goal - g.SUPPORT_ON_CUBE).clamp(0, g.NUM_CUBES - 1)
            is_on = (goal >= g.SUPPORT_ON_CUBE) & (goal < g.SUPPORT_IN_SLOT)
            depth = torch.where(is_on, torch.gather(depth, 1, below) + 1, torch.zeros_like(depth))
        rank = torch.where(needs, depth, torch.full_like(depth, 99))
        cube = rank.argmin(-1)
        cube_goal = goal[torch.arange(b), cube]
        slot_xy = torch.tensor(g.SLOT_XY, device=self.device, dtype=pos.dtype)
        target = pos[torch.arange(b), cube].clone()
        target[:, 2] = g.CUBE_HALF_SIZE
        on_cube = (cube_goal >= g.SUPPORT_ON_CUBE) & (cube_goal < g.SUPPORT_IN_SLOT)
        below = (cube_goal - g.SUPPORT_ON_CUBE).clamp(0, g.NUM_CUBES - 1)
        stacked_target = pos[torch.arange(b), below] + torch.tensor([0, 0, 2 * g.CUBE_HALF_SIZE], device=self.device)
        target = torch.where(on_cube[:, None], stacked_target, target)
        in_slot = (cube_goal >= g.SUPPORT_IN_SLOT) & (cube_goal < g.SUPPORT_ANY)
        slot = (cube_goal - g.SUPPORT_IN_SLOT).clamp(0, g.NUM_SLOTS - 1)
        slot_target = torch.cat(
            [slot_xy[slot], torch.full((b, 1), g.CONTAINER_FLOOR_THICKNESS + g.CUBE_HALF_SIZE, device=self.device)], 1
        )
        target = torch.where(in_slot[:, None], slot_target, target)
        return cube, target

    MAX_DENSE_REWARD = 2.0 * g.NUM_CUBES + 3.0

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """Staged: 2 per met goal relation, plus reaching (<=1), grasping (1) and carrying (<=1) for
        the next cube in goal order; the maximum (``MAX_DENSE_REWARD``) on success."""
        satisfied = info["cube_satisfied"]
        b = satisfied.shape[0]
        cube, target = self._next_cube_and_target(satisfied)
        cube_pos = self.cube_positions()[torch.arange(b), cube]
        reach = 1 - torch.tanh(5 * torch.linalg.norm(self.agent.tcp.pose.p - cube_pos, dim=-1))
        grasped = info["cube_grasped"][torch.arange(b), cube].float()
        carry = grasped * (1 - torch.tanh(5 * torch.linalg.norm(target - cube_pos, dim=-1)))
        reward = 2.0 * satisfied.float().sum(-1) + reach + grasped + carry
        return torch.where(info["success"], torch.full_like(reward, self.MAX_DENSE_REWARD), reward)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / self.MAX_DENSE_REWARD
