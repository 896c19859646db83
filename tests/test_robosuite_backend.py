"""The robosuite backend: registration, the tasks as robosuite envs, seeding, success detection,
the primitives' success and failure paths, the gym views, and parity with ManiSkill."""

import json

import gymnasium as gym
import numpy as np
import pytest
from conftest import in_slot_xyz, sort_config, stack_config, table_xyz, tower_xyz
from gymnasium.utils.env_checker import check_env

from policies import STATE_DIM
from policies.core import geometry as g
from policies.core.tasks import symbolic_state

pytestmark = pytest.mark.sim  # every test here runs on a live simulator

HEADLESS = dict(robots="Panda", has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)


def make_robosuite(*args, **kwargs):
    """``robosuite.make`` with this project's tasks registered, imported by the first test that makes
    an env and not when ``pytest -m "not sim"`` collects this file (about 1 s of CPU)."""
    import robosuite

    import robosuite_dthrl  # noqa: F401

    return robosuite.make(*args, **kwargs)


def supports(c):
    return symbolic_state(c.abstract_state()).supports


def test_registered_in_robosuites_registry():
    from robosuite.environments.base import REGISTERED_ENVS

    env = make_robosuite("SpatialSort", **HEADLESS, seed=3)
    assert {"StackCubeSequence", "SpatialSort"} <= set(REGISTERED_ENVS)
    obs = env.reset()
    for key in ("cube_red_pos", "cube_blue_quat", "goal", "slot_containers", "object-state", "robot0_proprio-state"):
        assert key in obs
    assert obs["goal"].shape == (3 * g.NUM_SUPPORT_CODES,)
    # cubes rest on the table top, in the table frame; the robot base stands where ManiSkill's does
    np.testing.assert_allclose(obs["cube_red_pos"][2], g.CUBE_HALF_SIZE, atol=2e-3)
    base = env.sim.data.body_xpos[env.sim.model.body_name2id("robot0_base")] - env.table_offset
    np.testing.assert_allclose(base, g.ROBOT_BASE_XYZ, atol=1e-6)
    env.close()


def test_camera_observations_render_offscreen():
    env = make_robosuite(
        "StackCubeSequence", robots="Panda", has_renderer=False, has_offscreen_renderer=True,
        use_camera_obs=True, camera_names="agentview", camera_heights=64, camera_widths=64,
    )
    image = env.reset()["agentview_image"]
    assert image.shape == (64, 64, 3) and image.std() > 1.0
    env.close()


def test_staged_reward_through_robosuites_reward():
    from policies.core.reward import STAGED_REWARD_MAX

    env = make_robosuite("StackCubeSequence", **HEADLESS, reward_shaping=True, reward_scale=2.0)
    env.set_episode_config(stack_config(order=(2, 0, 1)))
    env.reset()
    assert 2.0 < env.staged_reward() < 3.0  # the bottom cube lies on the table: 2, plus reaching for the next
    assert env.reward() == pytest.approx(2.0 * env.staged_reward() / STAGED_REWARD_MAX)
    env.set_episode_config(stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((2, 0, 1))))
    env.reset()
    # the tower settles in a few control steps; how many differs across CPUs (CI needed more than 3)
    for _ in range(30):
        env.step(np.zeros(env.action_dim))
        if env.cubes_static():
            break
    assert env.cubes_static(), "the placed tower did not come to rest in 30 control steps"
    assert env.staged_reward() == STAGED_REWARD_MAX == env.MAX_STAGED_REWARD and env.reward() == 2.0
    env.close()


def test_recorder_interface():
    from policies.core.recording import EpisodeRecorder
    from policies.core.tasks import SORT
    from robosuite_dthrl.controller import RobosuitePrimitiveController

    c = RobosuitePrimitiveController(SORT, record=True)
    assert isinstance(c.recorder, EpisodeRecorder)
    meta = c.recorder.file_metadata()
    assert meta["env"] == "SpatialSort" and meta["env_args"]["env_kwargs"] == c.env_kwargs
    c.reset(seed=0)
    c.hold(2)
    arrays, attrs = c.recorder.take(truncated_at_end=True)
    assert c.recorder.num_steps == 2 and arrays["actions"].shape == (2, 8) and arrays["dones"].tolist() == [0, 1]
    assert attrs["num_samples"] == 2 and attrs["ep_meta"] == {**c.env.get_ep_meta(), "seed": 0}
    assert attrs["ep_meta"]["episode_config"] == c.episode_config.to_dict()
    c.close()


EP_META_KEYS = ("task", "episode_config", "goal_supports", "robot_init_qpos")


def _episode(env):
    """What identifies an episode: our ep_meta keys, and the scene the observations show."""
    obs = env._get_observations(force_update=True)
    meta = env.get_ep_meta()
    return {k: meta[k] for k in EP_META_KEYS}, {k: obs[k].tolist() for k in ("goal", "slot_containers", "cube_red_pos", "robot0_joint_pos")}


@pytest.mark.parametrize("hard_reset", [True, False])
def test_ep_meta_reproduces_the_episode(hard_reset):
    env = make_robosuite("SpatialSort", **HEADLESS, hard_reset=hard_reset, seed=1)
    env.reset()
    first = _episode(env)
    meta = env.get_ep_meta()
    assert meta["episode_config"]["task"] == "sort" and len(meta["robot_init_qpos"]) == 7
    assert json.loads(json.dumps(meta)) == meta  # plain JSON data
    env.reset()
    assert _episode(env) != first  # a new episode is sampled
    env.set_ep_meta(json.dumps(meta))  # as a demo file holds it
    env.reset()
    assert _episode(env) == first
    env.reset()
    assert _episode(env) == first  # until unset, like robosuite's own ep_meta
    env.unset_ep_meta()
    env.reset()
    assert _episode(env) != first
    with pytest.raises(ValueError, match="task"):
        env.set_ep_meta({"episode_config": stack_config().to_dict()})
    env.close()


@pytest.mark.parametrize("hard_reset", [True, False])
def test_model_xml_alone_restores_the_episode(hard_reset):
    source = make_robosuite("SpatialSort", **HEADLESS, hard_reset=False, seed=2)
    source.reset()
    source.reset()  # a second episode on the same compiled model: its record must follow
    recorded, xml = _episode(source), source.sim.model.get_xml()
    source.close()
    env = make_robosuite("SpatialSort", **HEADLESS, hard_reset=hard_reset, seed=3)
    env.reset()
    assert _episode(env) != recorded
    env.reset_from_xml_string(env.edit_model_xml(xml))
    assert _episode(env) == recorded
    env.sim.reset()
    assert env.get_ep_meta()["episode_config"] == recorded[0]["episode_config"]
    env.reset()  # the next reset samples again (a rebuilt model, or the loaded one with hard_reset=False)
    again = _episode(env)
    assert again != recorded
    env.reset_from_xml_string(env.sim.model.get_xml())  # the record follows the episode
    assert _episode(env) == again
    env.close()


def test_robosuites_data_collection_wrapper_keeps_the_episode(tmp_path):
    """robosuite's DataCollectionWrapper resets, reloads the model XML with the ep_meta it read and
    restores the state: the episode (goal, bins, cubes) must survive, and the model.xml and
    ep_meta.json it writes must restore it."""
    import glob

    from robosuite.wrappers import DataCollectionWrapper

    env = DataCollectionWrapper(make_robosuite("SpatialSort", **HEADLESS, hard_reset=False), str(tmp_path))
    env.reset()
    meta = {k: env.env.get_ep_meta()[k] for k in EP_META_KEYS}
    obs = env.env._get_observations(force_update=True)
    np.testing.assert_allclose(obs["cube_red_pos"], meta["episode_config"]["cube_xyz"][0], atol=1e-12)  # the saved state
    env.step(np.zeros(env.env.action_dim))  # the first step writes the episode folder
    (folder,) = glob.glob(str(tmp_path / "ep_*"))
    with open(f"{folder}/ep_meta.json") as f:
        written = json.load(f)
    assert {k: written[k] for k in EP_META_KEYS} == meta
    with open(f"{folder}/model.xml") as f:
        xml = f.read()
    env.close()
    other = make_robosuite("SpatialSort", **HEADLESS, hard_reset=False)
    other.reset_from_xml_string(other.edit_model_xml(xml))
    assert _episode(other)[0] == meta
    other.close()


def test_seeding_and_no_hard_reset(rs_sort):
    sim = rs_sort.env.sim
    a = rs_sort.reset(seed=7)
    b = rs_sort.reset(seed=8)
    c = rs_sort.reset(seed=7)
    np.testing.assert_array_equal(a, c)
    assert not np.allclose(a, b)
    assert rs_sort.env.sim is sim  # hard_reset=False: resets do not recompile the model


def test_success_detection(rs_stack, rs_sort):
    rs_stack.reset(seed=0, options={"episode_config": stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((2, 0, 1)))})
    rs_stack.hold(3)
    assert rs_stack.evaluate()["success"] and rs_stack.env._check_success()
    rs_stack.reset(seed=0, options={"episode_config": stack_config(order=(2, 0, 1), cube_xyz=tower_xyz((0, 2, 1)))})
    assert not rs_stack.evaluate()["success"]
    xyz = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    xyz[1] = in_slot_xyz(0)
    rs_sort.reset(seed=0, options={"episode_config": sort_config(slots=(2, 5, 4), cube_xyz=xyz)})
    rs_sort.hold(3)
    assert rs_sort.evaluate()["success"], "only green has a bin (black and brown are distractors)"
    xyz[1] = in_slot_xyz(1)
    rs_sort.reset(seed=0, options={"episode_config": sort_config(slots=(2, 5, 4), cube_xyz=xyz)})
    rs_sort.hold(3)
    assert not rs_sort.evaluate()["success"]


def test_pick_place_on_and_failures(rs_stack):
    c = rs_stack
    c.reset(seed=0, options={"episode_config": stack_config()})
    assert c.execute("place_on(red)").reason == "not holding a cube"
    r = c.execute("pick(blue)")
    assert r.success and 0 < r.steps <= c.budgets["pick"]
    assert c.execute("pick(red)").reason == "already holding a cube"
    assert c.execute("place_in(slot0)").reason == "this task has no containers"
    r = c.execute("place_on(red)")
    assert r.success, r.reason
    assert supports(c)[2] == g.SUPPORT_ON_CUBE + 0
    assert "not clear" in c.execute("pick(red)").reason


def test_put_down_and_place_in(rs_sort):
    c = rs_sort
    xyz = table_xyz((-0.15, -0.15), (-0.15, 0.0), (-0.15, 0.15))
    xyz[2] = in_slot_xyz(2)
    c.reset(seed=0, options={"episode_config": sort_config(slots=(1, 4, 3), cube_xyz=xyz)})
    assert c.execute("pick(red)").success
    assert c.execute("place_in(slot2)").reason == "slot is already occupied"
    assert c.execute("put_down(table)").success and supports(c)[0] == g.SUPPORT_TABLE
    assert c.execute("pick(red)").success
    r = c.execute("place_in(slot0)")
    assert r.success, r.reason
    assert c.evaluate()["success"]


def test_grasp_missed_placement_missed_and_budget(rs_stack, monkeypatch):
    c = rs_stack
    c.reset(seed=0, options={"episode_config": stack_config()})
    real_query = c._query

    def shifted(dy):
        def query():
            s = real_query()
            s.cube_pos[0, 1] += dy
            return s
        return query

    monkeypatch.setattr(c, "_query", shifted(0.08))
    r = c.execute("pick(red)")
    assert not r.success and r.reason == "grasp missed"
    monkeypatch.setattr(c, "_query", real_query)
    assert c.execute("pick(green)").success
    monkeypatch.setattr(c, "_query", shifted(0.10))
    r = c.execute("place_on(red)")
    assert not r.success and r.reason == "placement missed"
    monkeypatch.setattr(c, "_query", real_query)
    c.budgets["pick"] = 5
    try:
        r = c.execute("pick(blue)")
        assert (r.success, r.steps, r.reason) == (False, 5, "step budget exhausted")
    finally:
        c.budgets["pick"] = c.STEP_BUDGETS["pick"]


@pytest.mark.parametrize("gym_id", ["DTHRL-Stack-v0", "DTHRL-Sort-v0"])
def test_hierarchical_env_over_robosuite(gym_id):
    env = gym.make(gym_id, backend="robosuite")
    assert env.observation_space.shape == (STATE_DIM,) and env.action_space.n == 10
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=4)
    assert info["optimal_plan_length"] in (2, 4, 6)
    env.close()


def test_low_level_gym_env():
    import robosuite_dthrl  # noqa: F401  registers the low-level ids

    env = gym.make("RobosuiteSpatialSort-v0")
    check_env(env.unwrapped, skip_render_check=True)
    a, _ = env.reset(seed=2)
    b, _ = env.reset(seed=2)
    np.testing.assert_array_equal(a, b)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == env.observation_space.shape and reward == 0.0 and not terminated
    env.close()


@pytest.mark.parametrize("task", ["stack", "sort"])
def test_parity_with_maniskill(task):
    from policies.experiments.parity import run_parity

    report, records = run_parity(task, episodes=2, seed=10, progress=False)
    assert report.both_succeeded == 1.0, records
    assert report.max_error <= 0.01


def test_cli_expert_on_robosuite(capsys):
    import json

    from policies.cli import main

    assert main(["expert", "--task", "stack", "--backend", "robosuite", "--episodes", "1", "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == "robosuite" and out["success_rate"] == 1.0
