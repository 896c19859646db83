"""robosuite's ``RearrangeCubes`` (the robosuite side of ``DTHRL-Rearrange-v0``): it builds and
resets to the start structure at N = 3 and 10 and stays at rest, the place markers have no
collision, success holds at the goal structure and not at the start, the family's controller
runs the expert and renders the perception frames, the camera state hides covered cubes and the
expert solves from it, and the gym id passes gymnasium's check."""

import gymnasium as gym
import numpy as np
import pytest

from policies.core import rearrange as r
from policies.core.geometry import CUBE_HALF_SIZE
from policies.core.rearrange_scene import start_cube_xyz, support_codes

pytestmark = pytest.mark.sim  # every test here runs on a live simulator


def make(n):
    """robosuite's ``RearrangeCubes`` of ``n`` cubes; robosuite is imported by the first test that makes one,
    not when ``pytest -m "not sim"`` collects this file."""
    import robosuite

    from robosuite_dthrl.controller import task_env_kwargs

    return robosuite.make("RearrangeCubes", **task_env_kwargs(num_cubes=n))


def hold(env, steps):
    """``steps`` control steps holding the arm's joints where they are (JOINT_POSITION, absolute)."""
    qpos = np.array(env.sim.data.qpos[env.robots[0]._ref_joint_pos_indexes])
    for _ in range(steps):
        env.step(np.r_[qpos, 0.0])


def goal_as_start(episode: r.RearrangeEpisode) -> r.RearrangeEpisode:
    """The episode whose start is its goal: the goal towers, and each free cube alone on the table."""
    named = {c for t in episode.goal.towers for c in t.cubes}
    free = [r.Tower(r.TABLE_BASE, (c,)) for c in range(episode.num_cubes) if c not in named]
    return r.RearrangeEpisode(r.Structure(episode.num_cubes, episode.num_places, episode.goal.towers + tuple(free)),
                              episode.goal)


@pytest.mark.parametrize("n", [3, 10])
def test_builds_resets_and_rests(n):
    from robosuite.environments.base import REGISTERED_ENVS

    env = make(n)
    assert "RearrangeCubes" in REGISTERED_ENVS
    env.rng = np.random.default_rng(n)
    env.reset()
    assert len(env.cubes) == n and len(env.place_markers) == r.default_num_places(n)
    episode = env.episode_config
    start = env.cube_positions()
    np.testing.assert_allclose(start, start_cube_xyz(episode), atol=1e-9)
    hold(env, 10)  # half a second
    now = env.cube_positions()
    assert np.abs(now[:, :2] - start[:, :2]).max() < 0.003
    assert np.abs(now[:, 2] - start[:, 2]).max() < 0.006  # down by at most its levels' 1 mm gaps
    assert support_codes(now, np.zeros(n, bool), episode.num_places) == episode.start.supports() == env.supports()
    ev = env.evaluate()
    assert ev["cubes_static"] and not ev["fail"] and not ev["success"]
    env.close()


def test_place_markers_have_no_collision_and_stand_at_the_places():
    env = make(4)
    env.reset()
    model = env.sim.model
    for k, marker in enumerate(env.place_markers):
        body = model.body_name2id(marker.root_body)
        geoms = [i for i in range(model.ngeom) if model.geom_bodyid[i] == body]
        assert geoms and all(model.geom_contype[i] == 0 and model.geom_conaffinity[i] == 0 for i in geoms)
        np.testing.assert_allclose(env.sim.data.body_xpos[body][:2], r.PLACES_XY[k], atol=1e-9)
    env.close()


def test_success_at_the_goal_structure_not_at_the_start_and_a_lost_cube_fails():
    n = 10
    episode = r.get_rearrange_task(n).sample_episode(np.random.default_rng(n))
    env = make(n)
    env.set_episode_config(goal_as_start(episode).to_dict())
    env.reset()
    hold(env, 10)
    ev = env.evaluate()
    assert ev["success"] and not ev["fail"] and env.reward() == 1.0
    env.set_episode_config(episode)
    env.reset()
    hold(env, 10)
    assert not env.evaluate()["success"]
    env.sim.data.set_joint_qpos(env.cubes[0].joints[0], [0.0, 0.0, -0.5, 1.0, 0.0, 0.0, 0.0])
    env.sim.forward()
    assert env.evaluate()["fail"]
    env.close()


def test_expert_solves_a_small_episode_and_the_controller_renders_perception_frames():
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=4, state="true", disable_env_checker=True)
    record = run_rearrange_episode(env, seed=0)
    assert record.success and not record.primitive_failures
    assert record.macro_steps == record.optimal_steps == 10  # the same episode as ManiSkill's and the symbolic one
    controller = env.unwrapped.controller
    assert controller.execute("place_at(place0)").reason == "not holding a cube"
    frames = controller.capture_rgbd()  # the RGB-D perception's input, which the camera state reads
    assert len(frames) >= 1 and all(f.depth.shape == f.segmentation.shape for f in frames)
    assert len(frames[0].cube_ids) == 4
    seen = set(np.unique(np.concatenate([f.segmentation.ravel() for f in frames])))
    assert seen & set(frames[0].cube_ids)
    env.close()


def test_gym_make_and_check_env():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=3, state="true")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs) and info["optimal_plan_length"] > 0
    assert info["action_mask"].tolist() == env.unwrapped.action_masks().tolist()
    env.close()
    import robosuite_dthrl  # noqa: F401  registers the low-level ids (the backend above has loaded it too)

    low = gym.make("RobosuiteRearrangeCubes-v0", num_cubes=3)  # the low-level view, as the other robosuite tasks
    check_env(low.unwrapped, skip_render_check=True)
    low.close()


def test_camera_state_hides_a_cube_inside_a_tower_and_the_expert_solves_from_it():
    """The family's default, ``state="camera"``, from MuJoCo's rendered perception frames (the
    mixin's code, as in ManiSkill): in a 3-cube tower on the free table's first spot and on
    place 1 only the top cube is seen, and
    its estimate lies within 3 mm of the truth; the expert then solves seed 0 at N = 4 from the
    camera, with one frame at the reset and one per macro step."""
    from policies.core.rearrange_expert import run_rearrange_episode
    from policies.core.rearrange_observation import read_observation

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=3, disable_env_checker=True)
    controller = env.unwrapped.controller
    for base in (r.TABLE_BASE, 1):  # the free table's first spot, seen from a corner, and place 1
        start = r.Structure(3, 4, (r.Tower(base, (0, 1, 2)),))
        goal = r.Structure(3, 4, (r.Tower(2, (2, 1, 0)),))
        obs, _ = env.reset(seed=0, options={"episode_config": r.RearrangeEpisode(start, goal)})
        o, truth = read_observation(obs), read_observation(controller.true_state())
        assert o.seen.tolist() == o.known.tolist() == [False, False, True] and truth.seen.all(), base
        assert np.abs(o.pos[2] - truth.pos[2]).max() < 0.003 and not o.pos[:2].any()
    env.close()

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=4, disable_env_checker=True)
    controller = env.unwrapped.controller
    frames = []
    capture = controller.capture_rgbd
    controller.capture_rgbd = lambda *a, **k: frames.append(1) or capture(*a, **k)
    record = run_rearrange_episode(env, seed=0)
    assert record.success and not record.primitive_failures
    assert len(frames) == record.macro_steps + 1  # the reset's, then one per macro step
    env.close()


def test_injected_and_physical_failures_and_disturbed_cubes_are_told_apart():
    """``info["injected"]`` only for a failure ``failure_probs`` caused; a failure of the physics
    (here a pick out of control steps) is not injected; a cube that another primitive moves (here
    pushed off its tower by hand during a pick) is in ``info["disturbed"]`` and fails nothing.
    Seed 4 at N = 3 starts with cube 1 on cube 0 (at place 3) and cube 2 alone at place 1."""
    from policies.core.rearrange_env import rearrange_failure_probs

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=3, state="true",
                   failure_probs={"pick": 1.0}, disable_env_checker=True)
    controller = env.unwrapped.controller
    codes = r.get_rearrange_task(3).codes
    env.reset(seed=4)
    assert controller.symbolic().supports == (codes.at_place(3), codes.on_cube(0), codes.at_place(1))
    pick = {a.name: a.index for a in env.unwrapped.task.vocabulary}
    _, _, _, _, info = env.step(pick["pick(" + r.cube_name(2) + ")"])
    assert (info["primitive_success"], info["injected"], info["failure_reason"]) == (False, True, "grasp missed")
    assert info["disturbed"] == () and controller.symbolic().supports[2] == codes.at_place(1)

    controller.failure_probs = rearrange_failure_probs(None)
    budgets = dict(controller.budgets)
    controller.budgets = {**budgets, "pick": 3}
    _, _, _, _, info = env.step(pick["pick(" + r.cube_name(2) + ")"])
    assert (info["primitive_success"], info["injected"], info["failure_reason"]) == (False, False, "step budget exhausted")

    controller.budgets = budgets
    sim, rs_env = controller.env.sim, controller.env
    spots = np.array(r.TABLE_SPOTS_XY)
    spot = spots[np.argmax(np.linalg.norm(spots[:, None] - rs_env.cube_positions()[None, :, :2], axis=-1).min(1))]
    pushed = []

    def push_cube_1_off_its_tower():
        if not pushed:
            joint = rs_env.cubes[1].joints[0]
            sim.data.set_joint_qpos(joint, np.r_[np.r_[spot, CUBE_HALF_SIZE] + rs_env.table_offset, 1.0, 0.0, 0.0, 0.0])
            sim.data.set_joint_qvel(joint, np.zeros(6))
            sim.forward()
            pushed.append(True)

    controller.on_control_step = push_cube_1_off_its_tower
    _, _, _, _, info = env.step(pick["pick(" + r.cube_name(2) + ")"])
    controller.on_control_step = None
    assert pushed and info["primitive_success"] and not info["injected"]
    assert info["disturbed"] == (1,) and controller.symbolic().supports[1] == codes.table
    env.close()
