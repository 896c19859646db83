"""The ManiSkill3 tasks as ManiSkill tasks: registration and time limits, observation and reward
modes, cameras, GPU memory settings, seeding, and success and fail detection on real physics
(scenes set up through ``episode_config``)."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import in_slot_xyz, sort_config, stack_config, table_xyz, tower_xyz

import maniskill_dthrl  # noqa: F401
from policies.core import geometry as g

pytestmark = pytest.mark.sim  # every test here runs on a live simulator

IDS = ["StackCubeSequence-v1", "SpatialSort-v1"]


def make(env_id, **kw):
    kw.setdefault("obs_mode", "state")
    kw.setdefault("render_backend", "none")
    return gym.make(env_id, sim_backend="physx_cpu", **kw)


def test_registered_with_maniskill_and_gymnasium():
    from mani_skill.utils.registration import REGISTERED_ENVS

    for env_id in IDS:
        assert env_id in REGISTERED_ENVS and env_id in gym.registry
    assert "DTHRL-Stack-v0" in gym.registry and "DTHRL-Sort-v0" in gym.registry
    env = gym.make("StackCubeSequence-v1")  # ManiSkill's defaults, as a user would type it
    obs, _ = env.reset(seed=0)
    assert obs.shape[0] == 1
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_obs_and_reward_modes(env_id):
    env = make(env_id, obs_mode="state_dict", reward_mode="normalized_dense")
    obs, _ = env.reset(seed=1)
    assert obs["extra"]["goal"].shape == (1, 3 * g.NUM_SUPPORT_CODES)
    assert obs["extra"]["slot_containers"].shape == (1, 3 * g.NUM_CONTAINER_TYPES)
    assert "cube_red_pose" in obs["extra"]
    _, reward, _, _, info = env.step(env.action_space.sample())
    assert 0.0 <= float(reward) <= 1.0 and "success" in info
    env.close()
    env = make(env_id, obs_mode="state", reward_mode="sparse")
    obs, _ = env.reset(seed=1)
    assert obs.ndim == 2 and obs.shape[0] == 1
    _, reward, *_ = env.step(env.action_space.sample())
    assert float(reward) == 0.0
    env.close()


def test_camera_observation_and_human_render():
    env = make("SpatialSort-v1", obs_mode="rgb", render_backend="cpu", render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert list(obs["sensor_data"]) == ["base_camera"]  # one camera, as ManiSkill's own tasks
    rgb = obs["sensor_data"]["base_camera"]["rgb"]
    assert rgb.shape == (1, 128, 128, 3) and rgb.dtype == torch.uint8
    frame = env.render()
    assert frame.shape == (1, 512, 512, 3)
    assert float(frame.float().std()) > 1.0  # a real image, not a blank
    env.close()


def test_perception_cameras_only_on_request():
    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from maniskill_dthrl.tasks.common import PERCEPTION_CAMERA_UIDS
    from policies.core.tasks import STACK

    env = make("StackCubeSequence-v1", obs_mode="rgbd", render_backend="cpu", perception_cameras=True)
    obs, _ = env.reset(seed=0)
    assert sorted(obs["sensor_data"]) == sorted(["base_camera", *PERCEPTION_CAMERA_UIDS])
    assert obs["sensor_data"][PERCEPTION_CAMERA_UIDS[0]]["depth"].shape == (1, *g.PERCEPTION_CAMERA_SIZE[::-1], 1)
    env.close()
    with pytest.raises(ValueError, match="perception_cameras=False"):
        ManiSkillPrimitiveController(STACK, perception="camera", perception_cameras=False)


def test_gpu_memory_and_time_limits():
    from mani_skill.utils.structs.types import GPUMemoryConfig

    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from maniskill_dthrl.recording import env_info
    from policies.core.tasks import STACK

    defaults = GPUMemoryConfig()
    for env_id, limit in zip(IDS, (400, 600)):
        env = make(env_id)
        memory = env.unwrapped.sim_config.gpu_memory_config
        assert memory.max_rigid_contact_count == 2**20 > defaults.max_rigid_contact_count
        assert memory.max_rigid_patch_count == 2**19 > defaults.max_rigid_patch_count
        assert env_info(env, {})["max_episode_steps"] == limit  # the registered low-level limit
        env.close()
    # The primitive controller's: a macro-level episode's ceiling, recorded so that a replay makes it too.
    c = ManiSkillPrimitiveController(STACK, exact_resets=False)
    assert env_info(c.env, {})["max_episode_steps"] == c.env_kwargs["max_episode_steps"] == 16 * 160
    c.close()


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    env = make(env_id)
    env.reset(seed=5)
    a = env.unwrapped.abstract_states()
    env.reset(seed=6)
    b = env.unwrapped.abstract_states()
    env.reset(seed=5)
    c = env.unwrapped.abstract_states()
    np.testing.assert_array_equal(a, c)
    assert not np.allclose(a, b)
    env.close()


def _settle(env, steps=5):
    # Hold the arm still while the scene settles (zero joint deltas, gripper open).
    for _ in range(steps):
        env.step(torch.zeros(env.action_space.shape))


def _success_after_reset(env, config):
    env.reset(seed=0, options={"episode_config": config.to_dict()})
    _settle(env)
    return bool(env.unwrapped.evaluate()["success"][0])


def test_stack_success_detection():
    env = make("StackCubeSequence-v1", control_mode="pd_joint_delta_pos")
    assert _success_after_reset(env, stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((2, 0, 1))))
    assert not _success_after_reset(env, stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((0, 2, 1))))
    assert not _success_after_reset(env, stack_config(order=(2, 0, 1)))
    env.close()


def test_sort_success_detection_with_distractors():
    env = make("SpatialSort-v1", control_mode="pd_joint_delta_pos")
    # green bin in slot 0, black (distractor) in slot 1, brown (distractor) in slot 2
    xyz = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    xyz[1] = in_slot_xyz(0)
    assert _success_after_reset(env, sort_config(slots=(2, 5, 4), cube_xyz=xyz)), "only green has a bin"
    xyz[1] = in_slot_xyz(1)  # green cube in the black distractor
    assert not _success_after_reset(env, sort_config(slots=(2, 5, 4), cube_xyz=xyz))
    assert not _success_after_reset(env, sort_config(slots=(1, 2, 3)))
    # the containers of the episode stand in their slots; the others are parked out of the scene
    env.reset(seed=0, options={"episode_config": sort_config(slots=(2, 5, 4)).to_dict()})
    containers = env.unwrapped.containers
    np.testing.assert_allclose(containers[2].pose.p[0, :2].numpy(), g.SLOT_XY[0], atol=1e-6)
    assert float(containers[1].pose.p[0, 2]) < -1.0
    env.close()


def test_fail_ends_the_episode():
    """A cube off the table or out of the robot's reach is lost for good: ``fail``, which ends the
    episode (terminated) with the sparse reward -1; a scene at rest fails nothing."""
    env = make("StackCubeSequence-v1", control_mode="pd_joint_delta_pos", reward_mode="sparse")
    xyz = table_xyz(*((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15)))
    env.reset(seed=0, options={"episode_config": stack_config(cube_xyz=xyz).to_dict()})
    _, reward, terminated, _, info = env.step(torch.zeros(env.action_space.shape))
    assert not info["fail"][0] and not terminated[0] and float(reward[0]) == 0.0
    # out of reach on the table; within reach but past the table's back edge (x < -0.74 m), where it falls
    for lost_xyz in ([0.30, 0.50, g.CUBE_HALF_SIZE], [-0.80, 0.30, g.CUBE_HALF_SIZE]):
        xyz[1] = lost_xyz
        env.reset(seed=0, options={"episode_config": stack_config(cube_xyz=xyz).to_dict()})
        for _ in range(10):
            _, reward, terminated, _, info = env.step(torch.zeros(env.action_space.shape))
        assert info["cube_lost"][0].tolist() == [False, True, False], lost_xyz
        assert info["fail"][0] and terminated[0] and float(reward[0]) == -1.0
    env.close()


def test_a_lost_cube_is_beyond_the_primitives_grasp():
    """``geometry.ROBOT_REACH`` (what ``fail`` calls out of reach) lies beyond every top-down grasp
    at cube height the primitives' inverse kinematics finds (they reach ~0.80 m)."""
    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from policies.core.tasks import STACK

    c = ManiSkillPrimitiveController(STACK, exact_resets=False)
    c.reset(seed=0)
    base = np.asarray(g.ROBOT_BASE_XYZ)
    for bearing in (0.0, 0.5, 1.0):
        direction = np.array([np.cos(bearing), np.sin(bearing), 0.0])
        near, far = base + 0.75 * direction, base + g.ROBOT_REACH * direction
        near[2] = far[2] = g.CUBE_HALF_SIZE
        assert c._solve_ik(near, bearing, c._arm_qpos()) is not None, bearing
        assert c._solve_ik(far, bearing, c._arm_qpos()) is None, bearing
    c.close()


def test_dense_reward_is_the_core_staged_reward():
    from policies.core.reward import STAGED_REWARD_MAX, staged_reward

    env = make("StackCubeSequence-v1", control_mode="pd_joint_delta_pos", reward_mode="dense")
    env.reset(seed=0, options={"episode_config": stack_config(order=(2, 0, 1)).to_dict()})
    _, reward, _, _, info = env.step(torch.zeros(env.action_space.shape))
    sim = env.unwrapped
    expected = staged_reward(info["cube_pos"].numpy(), sim.agent.tcp.pose.p.numpy(), sim.goal_supports.numpy(),
                             info["cube_satisfied"].numpy(), info["cube_grasped"].numpy(), info["success"].numpy())
    assert reward.dtype == torch.float32 and float(reward[0]) == pytest.approx(float(expected[0]), abs=1e-6)
    assert 2.0 < float(reward[0]) < 3.0  # the bottom cube lies on the table: 2, plus reaching for the next
    env.reset(seed=0, options={"episode_config": stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((2, 0, 1))).to_dict()})
    _settle(env)
    _, reward, *_ = env.step(torch.zeros(env.action_space.shape))
    assert float(reward[0]) == STAGED_REWARD_MAX == sim.MAX_DENSE_REWARD
    env.close()


def test_recorder_interface():
    from maniskill_dthrl.controller import ManiSkillPrimitiveController
    from policies.core.recording import EpisodeRecorder
    from policies.core.tasks import STACK

    c = ManiSkillPrimitiveController(STACK, record=True, exact_resets=False)
    assert isinstance(c.recorder, EpisodeRecorder)
    meta = c.recorder.file_metadata()
    assert meta["env_info"]["env_id"] == "maniskill_dthrl:StackCubeSequence-v1"
    assert meta["env_info"]["env_kwargs"] == c.env_kwargs and meta["env_info"]["max_episode_steps"] == 16 * 160
    c.reset(seed=0)
    c.hold(2)
    arrays, episode = c.recorder.take(truncated_at_end=True)
    assert c.recorder.num_steps == 2 and arrays["actions"].shape == (2, 8) and arrays["truncated"].tolist() == [False, True]
    assert arrays["fail"].tolist() == [False, False] and episode["fail"] is False
    assert episode["episode_seed"] == 0 and episode["elapsed_steps"] == 2
    c.close()


def test_episode_config_for_the_wrong_task_is_rejected():
    env = make("SpatialSort-v1")
    with pytest.raises(ValueError, match="episode_config is for task 'stack'"):
        env.reset(seed=0, options={"episode_config": stack_config().to_dict()})
    env.close()
