"""The shared base of the robosuite DT-HRL tasks: table, robot, cubes, bins, perception cameras,
episode initialisation, state queries, success and the staged reward.

Each task is one file over :class:`RobosuiteTabletopEnv` (``stack_cube_sequence.py``,
``spatial_sort.py``); robosuite registers every ``ManipulationEnv`` subclass by class name when
it is defined. Scene geometry, sampling and goal relations come from ``policies.core`` (the same
as the ManiSkill tasks), the staged reward from ``policies.core.reward``; the table frame is
robosuite's world translated up to the table top (``table_offset``).

Episode metadata follows robosuite's conventions: ``get_ep_meta()`` returns the episode's
configuration and goal, ``set_ep_meta(meta)`` makes the following resets reproduce that episode
(until ``unset_ep_meta()``), and the compiled model carries the same record (the MuJoCo
``<custom><numeric name="dthrl_episode">`` element, see :data:`EPISODE_RECORD`), so that a
``model_file`` saved with ``sim.model.get_xml()`` and loaded with ``reset_from_xml_string``
restores the episode on its own, as robosuite's ``playback_demonstrations_from_hdf5.py`` expects.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from typing import Any, Optional

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.objects import BoxObject, CompositeObject
from robosuite.models.tasks import ManipulationTask
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices
from robosuite.utils.mjcf_utils import add_to_dict
from robosuite.utils.observables import Observable, sensor
from scipy.spatial.transform import Rotation

from policies.core import geometry as g
from policies.core.reward import STAGED_REWARD_MAX, staged_reward, staged_reward_max
from policies.core.scene import CONTAINER_KIND_RGBA, CONTAINER_KINDS, CUBE_COLOUR_RGBA
from policies.core.tasks import STACK, EpisodeConfig, TaskSpec, get_task
from policies.primitives.perception import perception_camera_poses

TABLE_TOP_Z = 0.8
"""Height of the table top in robosuite's world (m): the table frame's origin is (0, 0, 0.8)."""
PERCEPTION_CAMERA_NAMES = tuple(f"perception_camera_{k}" for k in range(len(g.PERCEPTION_CAMERA_EYES)))
"""The RGB-D cameras of perception mode, placed as ``geometry.PERCEPTION_CAMERA_*`` says."""
PANDA_MOUNT_HEIGHT = 0.912
"""Height (m) of the Panda's base above the point ``set_base_xpos`` places, on robosuite's
default mount (checked by the tests)."""
TOWER_START_QPOS = (0.0, -0.036, 0.0, -2.536, 0.0, 2.5, np.pi / 4)
"""The Panda's joint positions (rad) at reset in scenes that start in towers. robosuite's default
pose holds the TCP ~9 cm above the table at x = -0.16 m, inside the spawn region, where the open
fingers meet a 3-cube tower (12 cm) and knock its top cube off; this one holds it ~19 cm up, like
ManiSkill's rest pose (18 cm). Table starts keep robosuite's default, so their episodes are unchanged."""
_PARKED_Z = -1.0  # unused bins wait below the floor
EPISODE_RECORD = "dthrl_episode"
"""Name of the MuJoCo ``<custom><numeric>`` element in which the model carries its episode: the
UTF-8 bytes of the JSON of :meth:`RobosuiteTabletopEnv.episode_meta` (task, episode_config,
goal_supports, robot_init_qpos), two bytes per number (big-endian, so each number is an integer
below 65536, which MuJoCo's XML writer prints exactly), padded with zeros. A numeric element
because the episode is drawn after the model is compiled (robosuite's reset order is
``_load_model``, ``_initialize_sim``, ``_reset_internal``) and MuJoCo's ``mj_saveLastXML``, behind
``sim.model.get_xml()``, writes back numeric data as it is at save time (text data it does not)."""
EPISODE_RECORD_SIZE = 500
"""Numbers in :data:`EPISODE_RECORD` (MuJoCo's maximum): room for 1000 bytes of JSON (an episode
takes about 600)."""
EPISODE_RECORD_PARTS = {3: 1}
"""How many numeric elements carry the record, by scene size (``dthrl_episode``, then
``dthrl_episode_2``, ...): one for 3 cubes (as always), three beyond (a 6-cube episode takes about
1,400 bytes)."""
EPISODE_META_KEYS = ("task", "episode_config", "goal_supports", "robot_init_qpos")
"""The keys this env adds to robosuite's ``get_ep_meta()``."""


def encode_episode_record(meta: dict, size: int = EPISODE_RECORD_SIZE) -> np.ndarray:
    """(size,) float64: ``meta`` as the numbers of an :data:`EPISODE_RECORD` element."""
    raw = json.dumps(meta, separators=(",", ":")).encode()
    if len(raw) > 2 * size:
        raise ValueError(f"an episode record of {len(raw)} bytes exceeds {EPISODE_RECORD} ({2 * size})")
    return np.frombuffer(raw + b"\0" * (2 * size - len(raw)), dtype=">u2").astype(np.float64)


def decode_episode_record(data) -> Optional[dict]:
    """The dict that :func:`encode_episode_record` encoded in ``data``; None for an empty record."""
    raw = np.rint(np.asarray(data)).astype(">u2").tobytes().rstrip(b"\0")
    return json.loads(raw.decode()) if raw else None


def add_posture_control(arm, joint_kp: float) -> None:
    """Add null-space posture torques, pulling the joints towards the controller's
    ``initial_joint``, to one OSC arm controller instance (robosuite fixes the gain of its own
    at 10)."""
    osc_torques = arm.run_controller

    def run_controller():
        torques = osc_torques()
        *_, nullspace = opspace_matrices(arm.mass_matrix, arm.J_full, arm.J_pos, arm.J_ori)
        return torques + nullspace_torques(
            arm.mass_matrix, nullspace, arm.initial_joint, arm.joint_pos, arm.joint_vel, joint_kp=joint_kp
        )

    arm.run_controller = run_controller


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
        posture_kp=0.0,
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
        num_cubes=g.NUM_CUBES,
        initial_towers=False,
        state_layout=None,
    ):
        self.task_spec = self._sized_task_spec(num_cubes, initial_towers, state_layout)
        self.MAX_STAGED_REWARD = staged_reward_max(self.task_spec.num_cubes)
        self.table_full_size = table_full_size
        self.table_friction = table_friction
        self.table_offset = np.array((0.0, 0.0, TABLE_TOP_Z))
        self.reward_scale = reward_scale
        self.reward_shaping = reward_shaping
        self.use_object_obs = use_object_obs
        self.posture_kp = float(posture_kp)
        self.episode_config: Optional[EpisodeConfig] = None
        self.robot_init_qpos: Optional[np.ndarray] = None
        self._next_episode_config: Optional[EpisodeConfig] = None
        self._xml_episode: Optional[dict] = None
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

    def _sized_task_spec(self, num_cubes: int, initial_towers: bool, state_layout) -> TaskSpec:
        """This instance's task: the class's, at the scene size and start asked for."""
        return get_task(self.task_spec.name, num_cubes, initial_towers, state_layout)

    # ---- episodes ----------------------------------------------------------------------------
    def _checked_episode(self, config):
        """``config`` (an episode or its dict) checked against this task: an ``EpisodeConfig``."""
        return self.task_spec.checked_config(config)

    def _sample_episode(self):
        """A new episode from robosuite's ``self.rng``."""
        return self.task_spec.sample_config(self.rng)

    def set_episode_config(self, config) -> None:
        """Make the next ``reset()`` set up ``config`` (an EpisodeConfig or its dict) instead of sampling."""
        self._next_episode_config = None if config is None else self._checked_episode(config)

    def episode_meta(self) -> dict[str, Any]:
        """This episode as plain JSON data: ``task``, ``episode_config``
        (``EpisodeConfig.to_dict()``: initial cube centres in the table frame (m) and yaws (rad),
        the container type per slot, the stacking order), ``goal_supports`` (the target support
        code per cube, ``policies.core.geometry.SUPPORT_*``) and ``robot_init_qpos`` (the arm's
        joint positions after the reset, initialization noise included (rad))."""
        config = self.episode_config
        return {
            "task": config.task,
            "episode_config": config.to_dict(),
            "goal_supports": [int(s) for s in self.goal_supports],
            "robot_init_qpos": [float(q) for q in self.robot_init_qpos],
        }

    def get_ep_meta(self) -> dict:
        """robosuite's episode metadata (whatever ``set_ep_meta`` stored) updated with this
        episode's :meth:`episode_meta`."""
        meta = super().get_ep_meta()
        if self.episode_config is not None:
            meta.update(self.episode_meta())
        return meta

    def set_ep_meta(self, meta) -> None:
        """Store robosuite's episode metadata (a dict, or its JSON as demo files hold it): from the
        next reset on, until ``unset_ep_meta()``, an ``episode_config`` in it is set up instead of
        sampling, and a ``robot_init_qpos`` replaces the initialization noise."""
        meta = json.loads(meta) if isinstance(meta, (str, bytes)) else dict(meta or {})
        if meta.get("episode_config") is not None:
            self._checked_episode(meta["episode_config"])
        super().set_ep_meta(meta)

    def _take_episode(self) -> tuple[Optional[EpisodeConfig], Optional[np.ndarray]]:
        """The (config, robot joint positions) the reset under way must reproduce, (None, None)
        to sample; consumes the one-reset sources."""
        explicit, from_xml = self._next_episode_config, self._xml_episode
        self._next_episode_config = self._xml_episode = None
        if explicit is not None:
            return explicit, None
        meta = from_xml if from_xml is not None else self._ep_meta
        if meta.get("episode_config") is None:
            return None, None
        qpos = meta.get("robot_init_qpos")
        return self._checked_episode(meta["episode_config"]), None if qpos is None else np.asarray(qpos, float)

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
        objects = self._task_objects()
        self.model = ManipulationTask(
            mujoco_arena=arena, mujoco_robots=[robot.robot_model for robot in self.robots], mujoco_objects=objects,
        )
        custom = self.model.root.find("custom")
        if custom is None:
            custom = ET.SubElement(self.model.root, "custom")
        for name in self._record_names():
            ET.SubElement(custom, "numeric", name=name, size=str(EPISODE_RECORD_SIZE))

    def _task_objects(self) -> list:
        """Build the task's objects (``self.cubes``, ``self.containers``) and return all of them."""
        scene = self.task_spec.scene
        self.cubes = [
            BoxObject(name=f"cube_{name}", size=[g.CUBE_HALF_SIZE] * 3, rgba=list(CUBE_COLOUR_RGBA[name]))
            for name in scene.cube_names
        ]
        self.containers = {}
        if self.task_spec.has_containers:
            for ctype in scene.container_pool():
                colour = CONTAINER_KINDS[ctype]
                self.containers[ctype] = OpenTopBin(f"container_{colour}", rgba=list(CONTAINER_KIND_RGBA[colour]))
        return self.cubes + list(self.containers.values())

    def _record_names(self) -> list[str]:
        parts = EPISODE_RECORD_PARTS.get(self.task_spec.num_cubes, 3)
        return [EPISODE_RECORD] + [f"{EPISODE_RECORD}_{k}" for k in range(2, parts + 1)]

    def _initialize_sim(self, xml_string=None):
        super()._initialize_sim(xml_string)
        # A model loaded from XML (reset_from_xml_string) brings its episode: the reset that
        # follows sets it up instead of sampling one.
        self._xml_episode = self._read_episode_record() if xml_string else None

    def _read_episode_record(self) -> Optional[dict]:
        """The episode record of the compiled model, None if it has none (or an empty one)."""
        try:
            data = [self.sim.model._model.numeric(name).data for name in self._record_names()]
        except KeyError:
            return None
        return decode_episode_record(np.concatenate(data))

    def _write_episode_record(self) -> None:
        try:
            parts = [self.sim.model._model.numeric(name).data for name in self._record_names()]
        except KeyError:  # a model loaded from an XML without one
            return
        record = encode_episode_record(self.episode_meta(), sum(len(d) for d in parts))
        for k, data in enumerate(parts):
            data[:] = record[k * EPISODE_RECORD_SIZE:(k + 1) * EPISODE_RECORD_SIZE]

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
        config, robot_qpos = self._take_episode()
        robot = self.robots[0]
        init_qpos, noise = robot.init_qpos, robot.initialization_noise
        if robot_qpos is not None:
            # robosuite's robot reset, from the recorded joint positions without noise
            robot.init_qpos, robot.initialization_noise = robot_qpos, {"type": "gaussian", "magnitude": 0.0}
        elif self._starts_in_towers():
            robot.init_qpos = np.array(TOWER_START_QPOS)  # with robosuite's noise, as the default pose
        try:
            super()._reset_internal()
        finally:
            robot.init_qpos, robot.initialization_noise = init_qpos, noise
        if self.posture_kp > 0:
            # robosuite builds new controllers at every reset: extend this episode's arm controller.
            add_posture_control(robot.part_controllers["right"], self.posture_kp)
        self.robot_init_qpos = np.array(self.sim.data.qpos[robot._ref_joint_pos_indexes])
        if config is None:
            config = self._sample_episode()
        self.episode_config = config
        self._set_up_episode(config)
        self._write_episode_record()

    def _starts_in_towers(self) -> bool:
        """Whether the episodes start with cubes in towers (the robot then resets to ``TOWER_START_QPOS``)."""
        return self.task_spec.initial_towers

    def _set_up_episode(self, config) -> None:
        """Put the objects where episode ``config`` says and set its goal (``goal_supports``)."""
        for cube, xyz, yaw in zip(self.cubes, config.cube_xyz, config.cube_yaw):
            quat_wxyz = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
            self.sim.data.set_joint_qpos(cube.joints[0], np.r_[np.asarray(xyz) + self.table_offset, quat_wxyz])
        for ctype, body in self.container_body_ids.items():
            placed = np.flatnonzero(np.asarray(config.slot_containers) == ctype)
            if len(placed):
                x, y = g.slots_xy(self.task_spec.num_cubes)[int(placed[0])]
                pos = [x, y, TABLE_TOP_Z + g.CONTAINER_HEIGHT / 2]
            else:
                pos = [2.0 + ctype, 2.0, _PARKED_Z]
            self.sim.model.body_pos[body] = pos
        self.goal_supports = config.goal_supports()
        self._goal_onehot = np.eye(self.task_spec.scene.num_support_codes, dtype=np.float32)[self.goal_supports]

    # ---- state queries -------------------------------------------------------------------------
    def cube_positions(self) -> np.ndarray:
        """(N, 3) cube centres in the table frame (m)."""
        return np.array([self.sim.data.qpos[a : a + 3] for a in self.cube_qpos_start]) - self.table_offset

    def cube_quats_wxyz(self) -> np.ndarray:
        """(N, 4) cube orientations as (w, x, y, z) quaternions."""
        return np.array([self.sim.data.qpos[a + 3 : a + 7] for a in self.cube_qpos_start])

    def cube_yaws(self) -> np.ndarray:
        """(N,) cube yaw (rad)."""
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
        """(N,) bool: robosuite's grasp check (both finger pads touch the cube) per cube."""
        gripper = self.robots[0].gripper
        return np.array([self._check_grasp(gripper=gripper, object_geoms=c) for c in self.cubes])

    def cubes_static(self) -> bool:
        vel = [self.sim.data.get_joint_qvel(c.joints[0]) for c in self.cubes]
        return all(np.linalg.norm(v[:3]) <= g.STATIC_LIN_SPEED and np.linalg.norm(v[3:]) <= g.STATIC_ANG_SPEED for v in vel)

    def relations(self) -> np.ndarray:
        has = np.asarray(self.episode_config.slot_containers) != g.CONTAINER_NONE
        return g.relation_matrix(self.cube_positions(), has, g.slots_xy(self.task_spec.num_cubes))

    def abstract_state(self) -> np.ndarray:
        """The abstract state in the task's layout (``policies.core.state``, or the object-centric
        ``policies.core.objects`` for other sizes)."""
        grasped = self.cube_grasped()
        return self.task_spec.encode(
            self.cube_positions(), self.cube_yaws(), self.tcp_position(),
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
        """``evaluate()["success"]``, with the contact queries of the grasp check skipped when a
        goal relation does not hold (the reward asks at every control step)."""
        if not g.goal_satisfied(self.relations(), self._goal_onehot).all():
            return False
        return self.evaluate()["success"]

    MAX_STAGED_REWARD = STAGED_REWARD_MAX
    """The 3-cube scene's; each instance sets its own (``staged_reward_max(N)``)."""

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
        for i, name in enumerate(self.task_spec.scene.cube_names):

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
            codes = self.task_spec.scene.num_container_codes
            return np.eye(codes)[np.asarray(self.episode_config.slot_containers)].reshape(-1)

        sensors += [sensor(modality=modality)(goal), sensor(modality=modality)(slot_containers)]
        names += ["goal", "slot_containers"]
        for name, s in zip(names, sensors):
            observables[name] = Observable(name=name, sensor=s, sampling_rate=self.control_freq)
        return observables
