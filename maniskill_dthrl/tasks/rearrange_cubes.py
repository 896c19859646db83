"""RearrangeCubes-v1: rearrange up to 10 cubes from one structure of towers into another (the
task card is the class docstring; the family is ``policies.core.rearrange``)."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import sapien
import torch
from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.scene_builder.table import TableSceneBuilder
from mani_skill.utils.structs.pose import Pose

from maniskill_dthrl.tasks.batched import cubes_static, quat_about_z
from maniskill_dthrl.tasks.common import ManiSkillTabletopEnv, freeze_long_lived_objects
from policies.core import geometry as g
from policies.core import rearrange as r
from policies.core import rearrange_success as rs
from policies.core.rearrange_scene import (  # noqa: F401 (start_cube_xyz, support_codes: this module's names before)
    PLACE_MARKER_HALF,
    PLACE_MARKER_RGBA,
    PLACE_MARKER_THICKNESS,
    start_cube_xyz,
    support_codes,
)
from policies.core.scene import CUBE_COLOUR_RGBA

MAX_EPISODE_STEPS = 2000
"""The registered low-level limit (control steps, 20 Hz: 100 s), for the task used on its own; the
primitive controller sets its own (macro-step limit x the largest step budget)."""


@register_env("RearrangeCubes-v1", max_episode_steps=MAX_EPISODE_STEPS)
class RearrangeCubesEnv(ManiSkillTabletopEnv):
    """**Task description:** N cubes (3-10; colours ``scene.ALL_CUBE_COLOURS[:N]``) stand in towers
    on the table, some on P marked places (4-6, ``rearrange.PLACES_XY``), some on the free table
    (``rearrange.TABLE_SPOTS_XY``); the goal is another structure: ordered towers (bottom first)
    on given places. ``num_cubes=N``, ``num_places=P`` (default ``rearrange.default_num_places``).

    **Supported robots:** ``panda`` (default), ``panda_wristcam``; robot, table, cameras, contact
    offset and CPU shortcuts as ``StackCubeSequence-v1`` (``ManiSkillTabletopEnv``).

    **Places:** flat square visual-only markers (no collision) at ``PLACES_XY[:P]``.

    **Randomizations:** the episode (``rearrange.sample_episode``: start and goal structures) from
    the sub-scene's episode RNG, and the robot's initial joints (small noise);
    ``reset(options={"episode_config": ...})`` sets a given :class:`~policies.core.rearrange.RearrangeEpisode`
    (or its dict) instead. The start's towers stand exactly on their bases, cubes square to the
    table axes, 1 mm apart to drop through (``start_cube_xyz``).

    **Success conditions:** ``rearrange_success.geometric_success`` (every goal tower complete on its base
    within ``STACK_XY_TOL`` / ``REST_Z_TOL`` / ``PLACE_XY_TOL``; nothing grasped) and every cube
    static. **Fail conditions:** a cube lost (``geometry.cubes_lost``). Either ends the episode.

    **Reward:** ``sparse`` (1 on success, -1 on fail), ``dense``/``normalized_dense`` (the family's
    ``rearrange_success.shaped_reward``: (ungrasped cubes on their goal support + success) / (N + 1), in [0, 1]) or ``none``.
    """

    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")

    def __init__(self, *args, robot_uids="panda", robot_init_qpos_noise=0.02, num_cubes=8, num_places=None,
                 perception_cameras=False, cpu_shortcuts=True, **kwargs):
        self.robot_init_qpos_noise = robot_init_qpos_noise
        self.perception_cameras = bool(perception_cameras)
        self._cpu_shortcuts_asked = bool(cpu_shortcuts)
        self.task_spec = r.get_rearrange_task(num_cubes, num_places)
        freeze_long_lived_objects()
        BaseEnv.__init__(self, *args, robot_uids=robot_uids, **kwargs)

    # ---- scene -------------------------------------------------------------------------------
    def _load_scene(self, options: dict):
        self.table_scene = TableSceneBuilder(env=self, robot_init_qpos_noise=self.robot_init_qpos_noise)
        self.table_scene.build()
        n, p = self.task_spec.num_cubes, self.task_spec.num_places
        self.cubes = [
            actors.build_cube(
                self.scene, half_size=g.CUBE_HALF_SIZE, color=list(CUBE_COLOUR_RGBA[r.cube_name(i)]),
                name=f"cube_{r.cube_name(i)}", initial_pose=sapien.Pose(p=[0.5, 0.1 * i - 0.5, g.CUBE_HALF_SIZE]),
            )
            for i in range(n)
        ]
        self.place_markers = []
        for k, (x, y) in enumerate(r.PLACES_XY[:p]):
            builder = self.scene.create_actor_builder()
            builder.add_box_visual(half_size=[PLACE_MARKER_HALF, PLACE_MARKER_HALF, PLACE_MARKER_THICKNESS / 2],
                                   material=sapien.render.RenderMaterial(base_color=list(PLACE_MARKER_RGBA)))
            builder.initial_pose = sapien.Pose(p=[x, y, PLACE_MARKER_THICKNESS / 2])
            self.place_markers.append(builder.build_kinematic(name=f"place_{k}"))
        b = self.num_envs
        codes = self.task_spec.codes
        self._cube_poses_before = torch.zeros((b, n, 7), device=self.device)
        self.goal_supports = torch.full((b, n), codes.any, dtype=torch.long, device=self.device)
        self._goal_onehot = torch.zeros((b, n, codes.any + 1), device=self.device)
        self.episode_configs: list[Optional[r.RearrangeEpisode]] = [None] * b

    # ---- episodes ----------------------------------------------------------------------------
    def _episode_config_for(self, env_index: int, options: dict) -> r.RearrangeEpisode:
        """From ``options["episode_config"]`` (one episode or its dict, or a list with one per
        sub-scene), else sampled from the sub-scene's episode RNG."""
        given = options.get("episode_config")
        if given is None:
            seed = int(self._batched_episode_rng[env_index].randint(2**31 - 1))
            return self.task_spec.sample_episode(np.random.default_rng(seed))
        if isinstance(given, (list, tuple)):
            given = given[env_index]
        return self.task_spec.checked_episode(given)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        """As ``ManiSkillTabletopEnv._initialize_episode``: the robot's seeded pose, the CPU's
        contact reset, then the cubes at the start structure (``start_cube_xyz``)."""
        with torch.device(self.device):
            enhanced, self._enhanced_determinism = self._enhanced_determinism, True
            try:
                self.table_scene.initialize(env_idx)
            finally:
                self._enhanced_determinism = enhanced
            if not self.gpu_sim_enabled:
                self._forget_contacts()
            episodes = [self._episode_config_for(int(i), options) for i in env_idx.tolist()]
            for i, episode in zip(env_idx.tolist(), episodes):
                self.episode_configs[i] = episode
            xyz = torch.as_tensor(np.stack([start_cube_xyz(e) for e in episodes]), dtype=torch.float32)
            quat = quat_about_z(torch.zeros(xyz.shape[:2], dtype=torch.float64)).float()
            for j, cube in enumerate(self.cubes):
                cube.set_pose(Pose.create_from_pq(p=xyz[:, j], q=quat[:, j]))
            goals = torch.as_tensor(np.stack([e.goal_supports for e in episodes]), dtype=torch.long)
            self.goal_supports[env_idx] = goals
            self._goal_onehot[env_idx] = torch.nn.functional.one_hot(goals, self._goal_onehot.shape[-1]).float()
            self._cube_poses_before[env_idx] = self.cube_poses()[env_idx]

    # ---- evaluation --------------------------------------------------------------------------
    def evaluate(self) -> dict[str, torch.Tensor]:
        """``success`` (b,): ``rearrange_success.geometric_success`` of each sub-scene's goal and every cube
        static; ``fail`` (b,): a cube lost; with ``cube_pos`` (b, N, 3), ``cube_grasped``,
        ``cube_lost`` (b, N) and ``cubes_static`` (b,)."""
        poses = self.cube_poses()
        pos = poses[..., :3]
        grasped = self.cube_grasped()
        static = cubes_static(self._cube_poses_before, poses, self.control_freq).all(-1)
        p = self.task_spec.num_places
        goals = self.goal_supports.cpu().numpy()
        geometric = torch.stack([
            torch.as_tensor(rs.geometric_success(pos[i], grasped[i], goals[i], p)) for i in range(self.num_envs)
        ]).to(pos.device)
        lost = g.cubes_lost(pos)
        return {"success": geometric & static, "fail": lost.any(-1), "cube_pos": pos, "cube_grasped": grasped,
                "cube_lost": lost, "cubes_static": static}

    def _get_obs_extra(self, info: dict):
        tcp = self.tcp_pose()
        obs = dict(tcp_pose=tcp, goal=self._goal_onehot.flatten(1))
        if "state" in self.obs_mode:
            cubes = self.cube_poses()
            for j in range(self.task_spec.num_cubes):
                obs[f"cube_{r.cube_name(j)}_pose"] = cubes[:, j]
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_normalized_dense_reward(obs, action, info)

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        """(b,) ``rearrange_success.shaped_reward``: (ungrasped cubes on their goal support + success) / (N + 1), in [0, 1]."""
        goals = self.goal_supports.cpu().numpy()
        return torch.stack([
            rs.shaped_reward(info["cube_pos"][i], info["cube_grasped"][i], goals[i], self.task_spec.num_places, info["success"][i].float())
            for i in range(self.num_envs)]).float()
