"""``RearrangeCubes``: rearrange up to 10 cubes from one structure of towers into another, as a
robosuite environment (the task card is the class docstring; the same task as
``maniskill_dthrl.tasks.rearrange_cubes``, ``RearrangeCubes-v1``; the family is ``policies.core.rearrange``)."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.objects import BoxObject
from robosuite.utils.mjcf_utils import array_to_string
from robosuite.utils.observables import Observable, sensor

from policies.core import geometry as g
from policies.core import rearrange as r
from policies.core import rearrange_success as rs
from policies.core.rearrange_observation import Camera
from policies.core.rearrange_scene import (
    PLACE_MARKER_HALF,
    PLACE_MARKER_RGBA,
    PLACE_MARKER_THICKNESS,
    start_cube_xyz,
    support_codes,
)
from policies.core.scene import CUBE_COLOUR_RGBA
from robosuite_dthrl.tasks.base import RobosuiteTabletopEnv


class RearrangeCubes(RobosuiteTabletopEnv):
    """**Task description:** N cubes (3-10; colours ``scene.ALL_CUBE_COLOURS[:N]``) stand in towers
    on the table, some on P marked places (4-6, ``rearrange.PLACES_XY``), some on the free table
    (``rearrange.TABLE_SPOTS_XY``); the goal is another structure: ordered towers (bottom first)
    on given places. ``num_cubes=N``, ``num_places=P`` (default ``rearrange.default_num_places``).

    **Scene:** the base env's table, Panda (reset to ``TOWER_START_QPOS``: the scene starts in
    towers), perception cameras and 4 cm cubes; each place a flat square marker
    (``rearrange_scene.PLACE_MARKER_*``), a visual-only geom (no collision) on the table top.

    **Episode initialisation:** the episode (start and goal structures) from
    ``rearrange.sample_episode`` with robosuite's ``env.rng``, or the one given to
    ``set_episode_config`` (a :class:`~policies.core.rearrange.RearrangeEpisode` or its dict)
    before the reset; the start's towers stand exactly on their bases, cubes square to the table
    axes, 1 mm apart to drop through (``rearrange_scene.start_cube_xyz``, as in ManiSkill).
    ``get_ep_meta()``, ``set_ep_meta()`` and the model's episode record work as in the base env.

    **Success conditions:** ``rearrange_success.geometric_success`` (every goal tower complete on its
    base; nothing grasped, robosuite's grasp check) and every cube static. **Fail:** a cube lost
    (``geometry.cubes_lost``), in ``evaluate()["fail"]``.

    **Reward:** sparse: 1 on success, else 0 (times ``reward_scale``); with ``reward_shaping=True``
    ``rearrange_success.shaped_reward``: (ungrasped cubes on their goal support + success) / (N + 1), 1
    exactly on success.
    """

    task_spec = r.get_rearrange_task(8)

    def __init__(self, *args: Any, num_cubes: int = 8, num_places: Optional[int] = None, **kwargs: Any):
        self._num_places = num_places
        super().__init__(*args, num_cubes=num_cubes, **kwargs)

    def _sized_task_spec(self, num_cubes: int, initial_towers: bool, state_layout) -> r.RearrangeTask:
        return r.get_rearrange_task(num_cubes, self._num_places)

    # ---- scene -------------------------------------------------------------------------------
    def _task_objects(self) -> list:
        n, p = self.task_spec.num_cubes, self.task_spec.num_places
        self.cubes = [
            BoxObject(name=f"cube_{r.cube_name(i)}", size=[g.CUBE_HALF_SIZE] * 3, rgba=list(CUBE_COLOUR_RGBA[r.cube_name(i)]))
            for i in range(n)
        ]
        self.containers = {}
        self.place_markers = []
        for k, (x, y) in enumerate(r.PLACES_XY[:p]):
            marker = BoxObject(name=f"place_{k}", size=[PLACE_MARKER_HALF, PLACE_MARKER_HALF, PLACE_MARKER_THICKNESS / 2],
                               rgba=list(PLACE_MARKER_RGBA), obj_type="visual", joints=None)
            marker.get_obj().set("pos", array_to_string(np.array([x, y, PLACE_MARKER_THICKNESS / 2]) + self.table_offset))
            self.place_markers.append(marker)
        return self.cubes + self.place_markers

    # ---- episodes ----------------------------------------------------------------------------
    def _checked_episode(self, config) -> r.RearrangeEpisode:
        return self.task_spec.checked_episode(config)

    def _sample_episode(self) -> r.RearrangeEpisode:
        return self.task_spec.sample_episode(self.rng)

    def _starts_in_towers(self) -> bool:
        return True

    def _set_up_episode(self, episode: r.RearrangeEpisode) -> None:
        for cube, xyz in zip(self.cubes, start_cube_xyz(episode)):
            self.sim.data.set_joint_qpos(cube.joints[0], np.r_[xyz + self.table_offset, 1.0, 0.0, 0.0, 0.0])
        self.goal_supports = np.array(episode.goal_supports, dtype=np.int64)
        self._goal_onehot = np.eye(self.task_spec.codes.any + 1, dtype=np.float32)[self.goal_supports]

    def episode_meta(self) -> dict[str, Any]:
        """This episode as plain JSON data: ``task`` ("rearrange"), ``episode_config``
        (``RearrangeEpisode.to_dict()``), ``goal_supports`` (the family's codes) and
        ``robot_init_qpos`` (rad)."""
        return {
            "task": self.task_spec.name,
            "episode_config": self.episode_config.to_dict(),
            "goal_supports": [int(s) for s in self.goal_supports],
            "robot_init_qpos": [float(q) for q in self.robot_init_qpos],
        }

    # ---- state queries -------------------------------------------------------------------------
    def supports(self) -> tuple[int, ...]:
        """(N,) each cube's support code read from the poses (``rearrange_scene.support_codes``)."""
        return support_codes(self.cube_positions(), self.cube_grasped(), self.task_spec.num_places)

    def abstract_state(self) -> np.ndarray:
        """(REARRANGE_STATE_DIM,) the family's observation in its ``true`` setting."""
        grasped = self.cube_grasped()
        pos = self.cube_positions()
        held = int(np.flatnonzero(grasped)[0]) if grasped.any() else -1
        camera = Camera(self.task_spec.num_cubes, self.task_spec.num_places, "true")
        return camera.observe(support_codes(pos, grasped, self.task_spec.num_places), pos, self.cube_yaws(),
                              self.tcp_position(), self.gripper_opening(), held, tuple(self.goal_supports))

    # ---- success and reward ---------------------------------------------------------------------
    def evaluate(self) -> dict:
        """``success``: ``rearrange_success.geometric_success`` and every cube static; ``fail``: a cube
        lost; with ``cube_grasped``, ``cube_lost`` (N,) and ``cubes_static``."""
        pos = self.cube_positions()
        grasped = self.cube_grasped()
        static = self.cubes_static()
        geometric = bool(rs.geometric_success(pos, grasped, self.goal_supports, self.task_spec.num_places))
        lost = g.cubes_lost(pos)
        return {"success": geometric and static, "fail": bool(lost.any()), "cube_grasped": grasped,
                "cube_lost": lost, "cubes_static": static}

    def _check_success(self) -> bool:
        return self.evaluate()["success"]

    def reward(self, action=None) -> float:
        success = self._check_success()
        if self.reward_shaping:
            reward = float(rs.shaped_reward(self.cube_positions(), self.cube_grasped(), self.goal_supports,
                                           self.task_spec.num_places, success))
        else:
            reward = 1.0 if success else 0.0
        return reward * (self.reward_scale if self.reward_scale is not None else 1.0)

    def staged_reward(self) -> float:
        raise NotImplementedError("RearrangeCubes has no staged reward; reward_shaping=True gives rearrange_success.shaped_reward")

    # ---- observables ----------------------------------------------------------------------------
    def _setup_observables(self):
        observables = ManipulationEnv._setup_observables(self)
        if not self.use_object_obs:
            return observables
        sensors, names = [], []
        for i in range(self.task_spec.num_cubes):

            def pos(obs_cache, i=i):
                return self.cube_positions()[i]

            def quat(obs_cache, i=i):
                w, x, y, z = self.cube_quats_wxyz()[i]
                return np.array([x, y, z, w])  # robosuite observes quaternions as (x, y, z, w)

            sensors += [sensor(modality="object")(pos), sensor(modality="object")(quat)]
            names += [f"cube_{r.cube_name(i)}_pos", f"cube_{r.cube_name(i)}_quat"]

        def goal(obs_cache):
            return self._goal_onehot.reshape(-1)

        sensors.append(sensor(modality="object")(goal))
        names.append("goal")
        for name, s in zip(names, sensors):
            observables[name] = Observable(name=name, sensor=s, sampling_rate=self.control_freq)
        return observables
