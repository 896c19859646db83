"""RearrangeCubes-v1 (the ManiSkill side of ``DTHRL-Rearrange-v0``): every size builds and resets,
a start structure is at rest (no tower falls), success holds exactly at the goal structure, the
family's macro-actions run on the live scene with the true state, and the camera state comes from
the rendered frames (a covered cube unseen, as in the symbolic model)."""

import gymnasium as gym
import numpy as np
import pytest

import maniskill_dthrl  # noqa: F401
from maniskill_dthrl.tasks.common import PERCEPTION_CAMERA_UIDS
from maniskill_dthrl.tasks.rearrange_cubes import start_cube_xyz, support_codes
from policies.core import rearrange as r

pytestmark = pytest.mark.sim  # every test here runs on a live simulator


def make(**kw):
    return gym.make("RearrangeCubes-v1", obs_mode="state", sim_backend="physx_cpu", render_backend="none", **kw)


def hold(env, steps):
    """``steps`` control steps of the default pd_joint_delta_pos controller's zero action (hold still)."""
    for _ in range(steps):
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))


def goal_as_start(episode: r.RearrangeEpisode) -> r.RearrangeEpisode:
    """The episode whose start is its goal: the goal towers, and each free cube alone on the table."""
    named = {c for t in episode.goal.towers for c in t.cubes}
    free = [r.Tower(r.TABLE_BASE, (c,)) for c in range(episode.num_cubes) if c not in named]
    start = r.Structure(episode.num_cubes, episode.num_places, episode.goal.towers + tuple(free))
    return r.RearrangeEpisode(start, episode.goal)


@pytest.mark.parametrize("n", r.NUM_CUBES_RANGE)
def test_every_size_builds_resets_and_rests(n):
    env = make(num_cubes=n)
    env.reset(seed=n)
    sim = env.unwrapped
    assert len(sim.cubes) == n and len(sim.place_markers) == r.default_num_places(n)
    episode = sim.episode_configs[0]
    assert episode.num_cubes == n
    start = sim.cube_positions()[0].numpy()
    np.testing.assert_allclose(start, start_cube_xyz(episode), atol=1e-6)
    hold(env, 10)  # half a second
    now = sim.cube_positions()[0].numpy()
    # No tower falls: every cube where the start put it, down by at most its levels' 1 mm gaps.
    assert np.abs(now[:, :2] - start[:, :2]).max() < 0.003
    assert np.abs(now[:, 2] - start[:, 2]).max() < 0.006
    supports = support_codes(now, np.zeros(n, bool), episode.num_places)
    assert supports == episode.start.supports()
    ev = sim.evaluate()
    assert bool(ev["cubes_static"][0]) and not bool(ev["fail"][0]) and not bool(ev["success"][0])
    env.close()


def test_place_markers_have_no_collision():
    env = make(num_cubes=4)
    env.reset(seed=0)
    for marker in env.unwrapped.place_markers:
        assert not marker._bodies[0].get_collision_shapes()
    env.close()


@pytest.mark.parametrize("n", [4, 10])
def test_success_exactly_at_the_goal_structure(n):
    task = r.get_rearrange_task(n)
    episode = task.sample_episode(np.random.default_rng(n))
    env = make(num_cubes=n)
    env.reset(seed=0, options={"episode_config": goal_as_start(episode).to_dict()})
    hold(env, 10)
    ev = env.unwrapped.evaluate()
    assert bool(ev["success"][0]) and not bool(ev["fail"][0])
    env.reset(seed=0, options={"episode_config": episode.to_dict()})  # the start: not the goal
    hold(env, 10)
    assert not bool(env.unwrapped.evaluate()["success"][0])
    # The goal structure with its top cube moved off to a free spot: not success either.
    top = episode.goal.towers[0].cubes[-1]
    towers = tuple(r.Tower(t.base, t.cubes[:-1]) if top in t.cubes else t for t in goal_as_start(episode).start.towers
                   if t.cubes != (top,))
    towers = tuple(t for t in towers if t.cubes) + (r.Tower(r.TABLE_BASE, (top,)),)
    env.reset(seed=0, options={"episode_config": r.RearrangeEpisode(r.Structure(n, episode.num_places, towers),
                                                                     episode.goal).to_dict()})
    hold(env, 10)
    assert not bool(env.unwrapped.evaluate()["success"][0])
    env.close()


def test_a_lost_cube_fails():
    env = make(num_cubes=3)
    env.reset(seed=0)
    sim = env.unwrapped
    import sapien

    sim.cubes[0].set_pose(sapien.Pose(p=[0.0, 0.0, -0.5]))
    assert bool(sim.evaluate()["fail"][0])
    env.close()


# ---- the family's primitive controller (true state) ----------------------------------------------
def test_expert_solves_an_episode_at_4_cubes():
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=4, state="true", disable_env_checker=True)
    record = run_rearrange_episode(env, seed=0)
    assert record.success and not record.primitive_failures
    assert record.macro_steps == record.optimal_steps == 10
    env.close()


def test_make_controller_and_place_at():
    from policies.core.controller import make_controller
    from policies.core.rearrange_observation import REARRANGE_STATE_DIM

    task = r.get_rearrange_task(4)
    controller = make_controller("maniskill", task, state="true")
    # One cube alone on the free table, three in a tower at place 0: pick the lone cube, set it at place 2.
    start = r.Structure(4, 4, (r.Tower(0, (1, 2, 3)), r.Tower(r.TABLE_BASE, (0,))))
    goal = r.Structure(4, 4, (r.Tower(2, (0,)),))
    obs = controller.reset(seed=0, options={"episode_config": r.RearrangeEpisode(start, goal)})
    assert obs.shape == (REARRANGE_STATE_DIM,)
    assert controller.symbolic().supports == start.supports()
    assert controller.optimal_plan_length() == 2
    assert controller.execute("place_at(place2)").reason == "not holding a cube"
    assert controller.execute("pick(green)").reason == "target cube is not clear (another cube rests on it)"
    assert controller.execute("pick(red)").success
    assert controller.symbolic().held == 0
    result = controller.execute("place_at(place2)")
    assert result.success and 0 < result.steps <= controller.budgets["place_at"]
    assert controller.symbolic() == r.RState(r.Structure(4, 4, (r.Tower(0, (1, 2, 3)), r.Tower(2, (0,)))).supports(), -1)
    assert controller.evaluate()["success"]
    controller.close()


def test_put_down_sets_a_cube_on_a_free_reachable_table_spot():
    from policies.core.controller import make_controller

    controller = make_controller("maniskill", r.get_rearrange_task(4), state="true")
    start = r.Structure(4, 4, (r.Tower(3, (0, 1, 2, 3)),))
    goal = r.Structure(4, 4, (r.Tower(0, (3, 2, 1, 0)),))
    controller.reset(seed=0, options={"episode_config": r.RearrangeEpisode(start, goal)})
    assert controller.execute("pick(yellow)").success
    assert controller.execute("put_down(table)").success
    pos = controller._scene()["pos"][3]
    spots = np.asarray(r.TABLE_SPOTS_XY)
    assert np.linalg.norm(spots - pos[:2], axis=1).min() < r.PLACE_XY_TOL
    assert controller.symbolic().supports[3] == r.Codes(4, 4).table
    controller.close()


def test_put_down_keeps_off_spots_out_of_reach_over_a_full_tower():
    """Seed 1011 at 10 cubes: the expert puts a cube down, later builds a 5-cube tower, then
    carries that cube over it. Setting it on the far row's corner (0.15, -0.2), the nearest free
    spot, left it where the arm cannot lift it to that travel height (0.29 m): every later
    place_on failed with no inverse-kinematics solution."""
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=10, state="true", disable_env_checker=True)
    record = run_rearrange_episode(env, seed=1011)
    assert record.success and not record.primitive_failures and record.macro_steps == record.optimal_steps
    env.close()


def test_no_grasp_misses_from_a_flipped_arm_with_injected_failures():
    """Seed 1017 at 8 cubes with 10 % injected failures: seeded only from its last target, the IK
    once turned the base joint the other way (-2.55 rad) for a grasp at (-0.27, -0.3) and the
    grasp missed 28 times in a row (macro-step limit). Every miss now is an injected one."""
    from policies.core.controller import injected_failures
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=8, state="true",
                   failure_probs=injected_failures(0.1), disable_env_checker=True)
    record = run_rearrange_episode(env, seed=1017)
    assert record.success and record.macro_steps <= record.optimal_steps + 2 * len(record.primitive_failures)
    env.close()


@pytest.mark.parametrize("arm_clearance", [False, True])
def test_a_cube_wedged_in_the_part_opened_hand_is_let_go_and_no_pick_knocks_a_tower_over(arm_clearance):
    """Seed 1125 at 10 cubes: a placed cube stayed between the part-opened fingers and rose with
    the hand, 9 placements in a row (and one drop). The release now opens fully when it must.
    At macro step 18, pick(grey) at (0.149, -0.1) behind a 5-cube tower at (0.037, 0) put the
    forearm (panda_link5) through the tower's top cube, upright: the tower fell, 5 cubes moved
    (``info["disturbed"]``), 10 macro steps over the optimum. The collision-aware pick
    (``arm_clearance``, mplib) tilts that grasp and knocks nothing over; without it the tower
    still falls (so this test sees the difference)."""
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=10, state="true", disable_env_checker=True,
                   arm_clearance=arm_clearance)
    record = run_rearrange_episode(env, seed=1125)
    assert record.success and not record.primitive_failures
    if arm_clearance:
        assert not record.disturbances and record.macro_steps == record.optimal_steps
        stats = env.unwrapped.controller.clearance_stats
        assert stats["tilted"] >= 1 and not stats["no clear tilt"]
    else:
        assert [entry.split("(")[0] for entry in record.disturbances] == ["pick"]
        assert record.macro_steps > record.optimal_steps
    env.close()


def test_a_tilted_placement_keeps_off_a_tall_tower():
    """Seed 1098 at 10 cubes: a pick beside a 5-cube tower is tilted (+0.3 rad); the tilted
    place_at that followed, at the shared hand orientation, knocked a 5-cube tower over, and the
    episode hit the macro-step limit. The tilted placement now checks its descent and takes the
    other orientation."""
    from policies.core.rearrange_expert import run_rearrange_episode

    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=10, state="true", disable_env_checker=True)
    record = run_rearrange_episode(env, seed=1098)
    assert record.success and not record.primitive_failures and not record.disturbances
    assert record.macro_steps == record.optimal_steps
    assert env.unwrapped.controller.clearance_stats["tilted placement other yaw"] >= 1
    env.close()


def test_arm_clearance_sees_the_forearm_in_a_tower():
    """mplib's check of a joint configuration against cubes as boxes: the Panda's rest
    configuration with a cube where its forearm is touches it, with the cube 20 cm off it does not."""
    from maniskill_dthrl.arm_clearance import ArmClearance

    env = make(num_cubes=3)
    env.reset(seed=0)
    sim = env.unwrapped
    clearance = ArmClearance(sim.agent.urdf_path)
    qpos = sim.agent.robot.get_qpos()[0].numpy()
    forearm = sim.agent.robot.links_map["panda_link5"].pose.p[0].numpy()
    quat = np.array([1.0, 0.0, 0.0, 0.0])
    clearance.set_cubes(np.array([np.r_[forearm, quat], np.r_[forearm + [0.0, 0.2, 0.0], quat]]))
    touching = clearance.collisions(qpos)
    assert "panda_link5" in {link for link, _ in touching} and {cube for _, cube in touching} == {"cube0"}
    clearance.set_cubes(np.array([np.r_[forearm, quat]]), ignore={0})
    assert clearance.collisions(qpos) == [] and clearance.checks == 2
    env.close()


def test_a_tilted_grasp_keeps_the_closing_axis_level():
    from maniskill_dthrl.controller import _grasp_rotation
    from maniskill_dthrl.rearrange_controller import tilt_at, tilted

    upright = _grasp_rotation(0.3)
    leaning = tilted(upright, 0.5)
    np.testing.assert_allclose(leaning[:, 1], upright[:, 1])  # the fingers still close along 0.3 rad, level
    assert np.isclose(leaning[2, 2], -np.cos(0.5))  # the approach axis leans 0.5 rad from straight down
    np.testing.assert_allclose(leaning.T @ leaning, np.eye(3), atol=1e-12)
    assert tilted(upright, 0.0) is not upright and np.array_equal(tilted(upright, 0.0), upright)
    assert [tilt_at(z, 0.4, 0.1, 0.3) for z in (0.05, 0.1, 0.2, 0.3, 0.4)] == pytest.approx([0.4, 0.4, 0.2, 0.0, 0.0])


def test_expert_command_writes_a_video_of_its_first_episode(tmp_path, capsys):
    import imageio.v2 as imageio

    from policies.cli import main

    assert main(["expert", "--task", "rearrange", "--backend", "maniskill", "--state", "true", "--num-cubes", "3",
                 "--episodes", "1", "--no-progress", "--video", str(tmp_path), "--video-speed", "5"]) == 0
    (video,) = tmp_path.glob("rearrange_n3_maniskill_seed0_success.mp4")
    assert f"video: {video}" in capsys.readouterr().out
    reader = imageio.get_reader(video)
    frames = reader.count_frames()
    assert reader.get_meta_data()["fps"] == 10 and frames > 10  # a frame every 10 control steps, not one still


# ---- the camera state: the perception cameras' estimate ------------------------------------------
@pytest.fixture(scope="module")
def camera_env():
    """One 8-cube env in the family's default, ``state="camera"`` (a renderer and the two
    perception cameras), shared: the first frame of a process costs seconds."""
    env = gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=8, disable_env_checker=True)
    yield env
    env.close()


def symbolic_seen(supports, n):
    """The symbolic model's occlusion: every cube that no other cube rests on."""
    below = np.asarray(supports) - 1
    seen = np.ones(n, bool)
    seen[below[(below >= 0) & (below < n)]] = False
    return seen


@pytest.mark.parametrize("base", [r.TABLE_BASE, 1])
def test_a_cube_inside_a_tower_is_unseen_in_the_rendered_frames(base):
    """A 3-cube tower, on the free table's first spot (-0.27, -0.3), which both cameras see from a
    corner, and on place 1: only the top cube's top face is seen. From the corner, the covered
    cubes show their top edges on two side faces (an L-shaped strip that ``MIN_TOP_SPREAD`` alone
    accepted); ``MIN_TOP_AREA`` rejects it."""
    from policies.core.controller import make_controller
    from policies.core.rearrange_observation import read_observation
    from policies.primitives.perception import estimate_cube_poses

    controller = make_controller("maniskill", r.get_rearrange_task(3, 4))
    start = r.Structure(3, 4, (r.Tower(base, (0, 1, 2)),))
    goal = r.Structure(3, 4, (r.Tower(2, (2, 1, 0)),))
    obs = read_observation(controller.reset(seed=0, options={"episode_config": r.RearrangeEpisode(start, goal)}))
    _, _, seen = estimate_cube_poses(controller.capture_rgbd(), 3)
    assert seen.tolist() == obs.seen.tolist() == obs.known.tolist() == [False, False, True]
    truth = read_observation(controller.true_state())
    assert truth.seen.all()
    assert np.abs(obs.pos[2] - truth.pos[2]).max() < 0.003 and not obs.pos[:2].any()
    controller.close()


def test_camera_agrees_with_the_symbolic_occlusion_and_is_deterministic(camera_env):
    """At the start of seeds 0-4 (8 cubes, tuning seeds), the cubes the cameras see are exactly
    those no cube rests on, and seen cubes' estimates lie within 1 cm of the truth. The same seed
    gives the same observation, bitwise."""
    from policies.core.rearrange_observation import read_observation

    controller = camera_env.unwrapped.controller
    for seed in range(5):
        obs, _ = camera_env.reset(seed=seed)
        o, truth = read_observation(obs), read_observation(controller.true_state())
        assert o.seen.tolist() == symbolic_seen(controller.symbolic().supports, 8).tolist(), seed
        assert np.abs(o.pos - truth.pos)[o.seen].max() < 0.01  # seed 0: 5.5 mm (docs/rearrange.md)
    again, _ = camera_env.reset(seed=4)
    assert np.array_equal(again, obs)


def test_expert_solves_an_episode_from_the_camera_with_a_frame_per_macro_step(camera_env):
    from policies.core.rearrange_expert import run_rearrange_episode
    from policies.core.rearrange_observation import read_observation

    controller = camera_env.unwrapped.controller
    frames = []
    capture = controller.capture_rgbd
    controller.capture_rgbd = lambda *a, **k: frames.append(1) or capture(*a, **k)
    try:
        record = run_rearrange_episode(camera_env, seed=0)
        assert record.success and not record.primitive_failures
        assert len(frames) == record.macro_steps + 1  # the reset's, then one per macro step
        frames.clear()
        put_down = camera_env.action_space.n - 1
        assert camera_env.unwrapped.task.decode(put_down).primitive == "put_down"
        _, _, _, _, info = camera_env.step(put_down)
        assert not info["primitive_success"] and info["duration"] == 0
        assert len(frames) == 1  # a refused step (nothing held) takes a frame too
    finally:
        del controller.capture_rgbd
    o = read_observation(controller.abstract_state())
    assert o.seen.sum() >= 1 and o.held == -1


def test_fast_capture_gives_the_frames_of_maniskills_camera_api_bitwise(camera_env):
    """``capture_rgbd`` reads SAPIEN's NumPy pictures and camera parameters cached per reset (its
    cheap path); ManiSkill's ``Camera.get_obs`` / ``get_params`` give the same frames, bitwise,
    colour included. After a second reset the cache is read afresh."""
    controller = camera_env.unwrapped.controller
    for seed in (3, 4):
        camera_env.reset(seed=seed)  # may rebuild the scene, sensors included
        cameras = [controller.sim._sensors[uid] for uid in PERCEPTION_CAMERA_UIDS]
        assert controller._reads_cpu_pictures(cameras)  # the cheap path is the one under test
        frames = controller.capture_rgbd(rgb=True)
        for frame, camera in zip(frames, cameras):
            images = camera.get_obs(rgb=True, depth=True, position=False, segmentation=True)
            params = camera.get_params()
            world_to_camera = np.eye(4)
            world_to_camera[:3] = params["extrinsic_cv"][0].cpu().numpy()
            depth = (images["depth"][0, ..., 0].cpu().numpy().astype(np.float64) + 0.5) / 1000.0
            for ours, theirs in ((frame.depth, depth),
                                 (frame.segmentation, images["segmentation"][0, ..., 0].cpu().numpy().astype(np.int64)),
                                 (frame.rgb, images["rgb"][0].cpu().numpy()),
                                 (frame.intrinsic, params["intrinsic_cv"][0].cpu().numpy().astype(np.float64)),
                                 (frame.cam_to_table, np.linalg.inv(world_to_camera))):
                assert ours.dtype == theirs.dtype and ours.shape == theirs.shape
                assert ours.tobytes() == theirs.tobytes()
            assert set(np.unique(frame.segmentation)) & set(frame.cube_ids)  # some cube is in view
        assert controller._camera_params_cache[0][0] == controller._resets
    # the torch path (any renderer) gives the same frames too
    slow = [controller._torch_pictures(c, True) for c in cameras]
    fast = [controller._cpu_pictures(c, True) for c in cameras]
    for a, b in zip(slow, fast):
        for x, y in zip(a, b):
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes()
