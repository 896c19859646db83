"""The shared base of the robosuite DT-HRL tasks: table, robot, cubes, bins, perception cameras,
episode initialisation, state queries, success and the staged reward.

Each task is one file over :class:`RobosuiteTabletopEnv` (``stack_cube_sequence.py``,
``spatial_sort.py``); robosuite registers every ``ManipulationEnv`` subclass by class name when
it is defined. Scene geometry, sampling and goal relations come from ``policies.core`` (the same
as the ManiSkill tasks), the staged reward from ``policies.core.reward``; the table frame is
robosuite's world translated up to the table top (``table_offset``).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import BoxObject, CompositeObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.mjcf_utils import add_to_dict
from robosuite.utils.observables import Observable, sensor
from scipy.spatial.transform import Rotation

from policies.core import geometry as g
from policies.core.reward import STAGED_REWARD_MAX, staged_reward
from policies.core.state import encode_state
from policies.core.tasks import STACK, EpisodeConfig, TaskSpec
from policies.primitives.perception import perception_camera_poses

TABLE_TOP_Z = 0.8
"""Height of the table top in robosuite's world (m): the table frame's origin is (0, 0, 0.8)."""
PERCEPTION_CAMERA_NAMES = tuple(f"perception_camera_{k}" for k in range(len(g.PERCEPTION_CAMERA_EYES)))
"""The RGB-D cameras of perception mode, placed as ``geometry.PERCEPTION_CAMERA_*`` says."""
PANDA_MOUNT_HEIGHT = 0.912
"""Height (m) of the Panda's base above the point ``set_base_xpos`` places, on robosuite's
default mount (checked by the tests)."""
_PARKED_Z = -1.0  # unused bins wait below the floor


class OpenTopBin(CompositeObject):
    """A static open-top bin of ``policies.core.geometry``'s size; origin at its bounding-box centre."""

    def __init__(self, name: str, rgba):
        t, h, inner = g.CONTAINER_WALL_THICKNESS, g.CONTAINER_HEIGHT, g.CONTAINER_INNER_HALF
        outer, floor = g.CONTAINER_OUTER_HALF, g.CONTAINER_FLOOR_THICKNESS
        args: dict = {}
        add_to_dict(dic=args, geom_types="box", geom_locations=(0, 0, -h / 2 + floor / 2),
                    geom_quats=(1, 0, 0, 0), geom_sizes=(outer, outer, floor / 2), geom_names="floor", geom_rgbas=rgba)
        for k, (sx, sy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
            add_to_dict(
                dic=args, geom_types="box",
                geom_locations=(sx * (inner + t / 2), sy * (inner + t / 2), 0), geom_quats=(1, 0, 0, 0),
                geom_sizes=(t / 2 if sx else outer, t / 2 if sy else outer, h / 2),
                geom_names=f"wall{k}", geom_rgbas=rgba,
            )
        super().__init__(
            name=name, total_size=(outer, outer, h / 2), locations_relative_to_center=True,
            joints=None, density=1000.0, **args,
        )


class RobosuiteTabletopEnv(ManipulationEnv):
    """Base env of the robosuite DT-HRL tasks (a robosuite ``ManipulationEnv``); subclasses set
    ``task_spec``.

    Scene: robosuite's table arena with its top at ``TABLE_TOP_Z``, a Panda whose base stands at
    ``geometry.ROBOT_BASE_XYZ`` of the table frame, three 4 cm cubes (free joints), for tasks with
    containers one static open-top bin per container type (those not in the episode wait below
    the floor), and the perception cameras. Episodes come from ``task_spec.sample_config(self.rng)``
    at each reset, or from :meth:`set_episode_config` before it.

    Extra arguments beyond robosuite's usual ones:
        table_full_size: (x, y, z) of the table (m).
        reward_shaping: staged reward instead of the sparse one.
    """

    task_spec: TaskSpec = STACK

    def __init__(
        self,
        robots="Panda",
        env_configuration="default",
        controller_configs=None,
        gripper_types="default",
        base_types="default",
        initialization_noise="default",
        table_full_size=(0.8, 1.0, 0.05),
        table_friction=(1.0, 5e-3, 1e-4),
        use_camera_obs=True,
        use_object_obs=True,
        reward_scale=1.0,
        reward_shaping=False,
        has_renderer=False,
        has_offscreen_renderer=True,
        render_camera="frontview",
        render_collision_mesh=False,
        render_visual_mesh=True,
        render_gpu_device_id=-1,
        control_freq=20,
        lite_physics=True,
        horizon=1000,
        ignore_done=False,
        hard_reset=True,
        camera_names="agentview",
        camera_heights=256,
        camera_widths=256,
        camera_depths=False,
        camera_segmentations=None,
        renderer="mjviewer",
        renderer_config=None,
        seed=None,
    ):
        self.table_full_size = table_full_size
        self.table_friction = table_friction
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        self.reward_scale = reward_scale
        self.reward_shaping = reward_shaping
        self.use_object_obs = use_object_obs
        self.episode_config: Optional[EpisodeConfig] = None
        self._next_episode_config: Optional[EpisodeConfig] = None
        super().__init__(
            robots=robots, env_configuration=env_configuration, controller_configs=controller_configs,
            base_types=base_types, gripper_types=gripper_types, initialization_noise=initialization_noise,
            use_camera_obs=use_camera_obs, has_renderer=has_renderer, has_offscreen_renderer=has_offscreen_renderer,
            render_camera=render_camera, render_collision_mesh=render_collision_mesh,
            render_visual_mesh=render_visual_mesh, render_gpu_device_id=render_gpu_device_id,
            control_freq=control_freq, lite_physics=lite_physics, horizon=horizon, ignore_done=ignore_done,
            hard_reset=hard_reset, camera_names=camera_names, camera_heights=camera_heights,
            camera_widths=camera_widths, camera_depths=camera_depths, camera_segmentations=camera_segmentations,
            renderer=renderer, renderer_config=renderer_config, seed=seed,
        )

    # ---- episodes ----------------------------------------------------------------------------
    def set_episode_config(self, config) -> None:
        """Make the next ``reset()`` set up ``config`` (an EpisodeConfig or its dict) instead of sampling."""
        if config is not None and not isinstance(config, EpisodeConfig):
            config = EpisodeConfig.from_dict(config)
        if config is not None and config.task != self.task_spec.name:
            raise ValueError(f"episode_config is for task {config.task!r}, this env is {self.task_spec.name!r}")
        self._next_episode_config = config

    # ---- model -------------------------------------------------------------------------------
    def _load_model(self):
        super()._load_model()
        # The robot base stands where it does in the table frame of policies.core.geometry: at the
        # height of the table top, like ManiSkill's (robosuite's mount would lift it 11 cm higher,
        # and a top-down reach to the far corner of the spawn region would hit a wrist limit).
        bx, by, bz = g.ROBOT_BASE_XYZ
        self.robots[0].robot_model.set_base_xpos([bx, by, TABLE_TOP_Z + bz - PANDA_MOUNT_HEIGHT])
        arena = TableArena(
            table_full_size=self.table_full_size, table_friction=self.table_friction, table_offset=self.table_offset,
        )
        arena.set_origin([0, 0, 0])
        for name, cam_to_table in zip(PERCEPTION_CAMERA_NAMES, perception_camera_poses()):
            # MuJoCo cameras look along their -z axis with y up: OpenCV's axes with y and z flipped.
            rotation = cam_to_table[:3, :3] @ np.diag([1.0, -1.0, -1.0])
            x, y, z, w = Rotation.from_matrix(rotation).as_quat()
            arena.set_camera(name, cam_to_table[:3, 3] + self.table_offset, [w, x, y, z],
                             camera_attribs={"fovy": f"{np.degrees(g.PERCEPTION_CAMERA_FOVY):.6f}"})
        self.cubes = [
            BoxObject(name=f"cube_{name}", size=[g.CUBE_HALF_SIZE] * 3, rgba=list(g.CUBE_RGBA[i]))
            for i, name in enumerate(g.CUBE_NAMES)
        ]
        self.containers = {}
        if self.task_spec.has_containers:
            for ctype, colour in enumerate(g.CONTAINER_TYPES[1:], start=1):
                self.containers[ctype] = OpenTopBin(f"container_{colour}", rgba=list(g.CONTAINER_RGBA[colour]))
        objects = self.cubes + list(self.containers.values())
        self.model = ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[robot.robot_model for robot in self.robots], mujoco_objects=objects,
        )

    def _setup_references(self):
        super()._setup_references()
        # Read cube poses from their free joints, not body_xpos: with lite_physics the latter
        # lag the state by one physics substep (up to mm for a falling cube), and an observation
        # should be a function of the state that a demo file restores.
        self.cube_qpos_start = [self.sim.model.get_joint_qpos_addr(c.joints[0])[0] for c in self.cubes]
        self.container_body_ids = {k: self.sim.model.body_name2id(c.root_body) for k, c in self.containers.items()}
        gripper = self.robots[0].gripper["right"]
        self.finger_qpos_ids = [self.sim.model.get_joint_qpos_addr(j) for j in gripper.joints]

    def _reset_internal(self):
        super()._reset_internal()
        config = self._next_episode_config or self.task_spec.sample_config(self.rng)
        self._next_episode_config = None
        self.episode_config = config
        for cube, xyz, yaw in zip(self.cubes, config.cube_xyz, config.cube_yaw):
            quat_wxyz = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            self.sim.data.set_joint_qpos(cube.joints[0], np.r_[np.asarray(xyz) + self.table_offset, quat_wxyz])
        for ctype, body in self.container_body_ids.items():
            placed = np.flatnonzero(np.asarray(config.slot_containers) == ctype)
            if len(placed):
                x, y = g.SLOT_XY[int(placed[0])]
                pos = [x, y, TABLE_TOP_Z + g.CONTAINER_HEIGHT / 2]
            else:
                pos = [2.0 + ctype, 2.0, _PARKED_Z]
            self.sim.model.body_pos[body] = pos
        self.goal_supports = config.goal_supports()
        self._goal_onehot = np.eye(g.NUM_SUPPORT_CODES, dtype=np.float32)[self.goal_supports]

    # ---- state queries -------------------------------------------------------------------------
    def cube_positions(self) -> np.ndarray:
        """(3, 3) cube centres in the table frame (m)."""
        return np.array([self.sim.data.qpos[a : a + 3] for a in self.cube_qpos_start]) - self.table_offset

    def cube_quats_wxyz(self) -> np.ndarray:
        """(3, 4) cube orientations as (w, x, y, z) quaternions."""
        return np.array([self.sim.data.qpos[a + 3 : a + 7] for a in self.cube_qpos_start])

    def cube_yaws(self) -> np.ndarray:
        """(3,) cube yaw (rad)."""
        w, x, y, z = self.cube_quats_wxyz().T
        return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def tcp_position(self) -> np.ndarray:
        """(3,) grip site in the table frame (m)."""
        return np.array(self.sim.data.site_xpos[self.robots[0].eef_site_id["right"]]) - self.table_offset

    def gripper_opening(self) -> float:
        """Distance between the fingers (m)."""
        q = self.sim.data.qpos[self.finger_qpos_ids]
        return float(q[0] - q[1])

    def cube_grasped(self) -> np.ndarray:
        """(3,) bool: robosuite's grasp check (both finger pads touch the cube) per cube."""
        gripper = self.robots[0].gripper
        return np.array([self._check_grasp(gripper=gripper, object_geoms=c) for c in self.cubes])

    def cubes_static(self) -> bool:
        vel = [self.sim.data.get_joint_qvel(c.joints[0]) for c in self.cubes]
        return all(np.linalg.norm(v[:3]) <= g.STATIC_LIN_SPEED and np.linalg.norm(v[3:]) <= g.STATIC_ANG_SPEED for v in vel)

    def relations(self) -> np.ndarray:
        has = np.asarray(self.episode_config.slot_containers) != g.CONTAINER_NONE
        return g.relation_matrix(self.cube_positions(), has)

    def abstract_state(self) -> np.ndarray:
        """(STATE_DIM,) float32 abstract state (see ``policies.core.state``)."""
        grasped = self.cube_grasped()
        return encode_state(
            self.task_spec.task_id, self.cube_positions(), self.cube_yaws(), self.tcp_position(),
            self.gripper_opening(), int(np.flatnonzero(grasped)[0]) if grasped.any() else -1,
            self.episode_config.slot_containers, self.goal_supports,
        )

    # ---- success and reward ---------------------------------------------------------------------
    def evaluate(self) -> dict:
        """Success and its parts, like the ManiSkill tasks' ``evaluate()``: every goal relation
        holds, no cube is grasped and all cubes are static."""
        satisfied = g.goal_satisfied(self.relations(), self._goal_onehot)
        grasped = self.cube_grasped()
        static = self.cubes_static()
        return {
            "success": bool(satisfied.all() and not grasped.any() and static),
            "goals_satisfied": int(satisfied.sum()),
            "cube_satisfied": satisfied,
            "cube_grasped": grasped,
            "cubes_static": static,
        }

    def _check_success(self) -> bool:
        return self.evaluate()["success"]

    MAX_STAGED_REWARD = STAGED_REWARD_MAX

    def staged_reward(self) -> float:
        """The staged reward of ``policies.core.reward``: 2 per met goal relation, plus reaching
        (<=1), grasping (1) and carrying (<=1) for the next cube in goal order (bottom-up for
        stacking); the maximum (``MAX_STAGED_REWARD``, 9) on success."""
        info = self.evaluate()
        return float(staged_reward(
            cube_pos=self.cube_positions(), tcp_pos=self.tcp_position(), goal_supports=self.goal_supports,
            satisfied=info["cube_satisfied"], grasped=info["cube_grasped"], success=info["success"],
        ))

    def reward(self, action=None) -> float:
        if self.reward_shaping:
            reward = self.staged_reward() / self.MAX_STAGED_REWARD
        else:
            reward = 1.0 if self._check_success() else 0.0
        return reward * (self.reward_scale if self.reward_scale is not None else 1.0)

    # ---- observables ----------------------------------------------------------------------------
    def _setup_observables(self):
        observables = super()._setup_observables()
        if not self.use_object_obs:
            return observables
        modality = "object"
        sensors, names = [], []
        for i, name in enumerate(g.CUBE_NAMES):

            def pos(obs_cache, i=i):
                return self.cube_positions()[i]

            def quat(obs_cache, i=i):
                w, x, y, z = self.cube_quats_wxyz()[i]
                return np.array([x, y, z, w])  # robosuite observes quaternions as (x, y, z, w)

            sensors += [sensor(modality=modality)(pos), sensor(modality=modality)(quat)]
            names += [f"cube_{name}_pos", f"cube_{name}_quat"]

        def goal(obs_cache):
            return self._goal_onehot.reshape(-1)

        def slot_containers(obs_cache):
            return np.eye(g.NUM_CONTAINER_TYPES)[np.asarray(self.episode_config.slot_containers)].reshape(-1)

        sensors += [sensor(modality=modality)(goal), sensor(modality=modality)(slot_containers)]
        names += ["goal", "slot_containers"]
        for name, s in zip(names, sensors):
            observables[name] = Observable(name=name, sensor=s, sampling_rate=self.control_freq)
        return observables
