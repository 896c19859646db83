"""ManiSkill scenes of more than three cubes: the native envs with num_cubes, the primitives'
success and failure paths at five cubes (test_demos: a collection ManiSkill's own replay reproduces)."""

import gymnasium as gym
import numpy as np
import pytest

import policies  # noqa: F401  (registers the DT-HRL ids)
from policies.core.scene import scene_of
from policies.core.tasks import read_scene, symbolic_state

pytestmark = pytest.mark.sim


@pytest.mark.parametrize("env_id, n", [("StackCubeSequence-v1", 6), ("SpatialSort-v1", 5)])
def test_native_env_builds_the_scene(env_id, n):
    import maniskill_dthrl  # noqa: F401  (registers the ManiSkill ids)

    env = gym.make(env_id, num_cubes=n, initial_towers=True, obs_mode="state", render_backend="none",
                   disable_env_checker=True)
    try:
        env.reset(seed=1)
        sim = env.unwrapped
        assert len(sim.cubes) == n and sim.task_spec.num_cubes == n
        info = sim.evaluate()
        assert info["cube_pos"].shape == (1, n, 3) and not bool(info["success"][0])
        state = sim.abstract_states()[0]
        supports = symbolic_state(state).supports
        assert any(scene_of(n).supporting_cube(c) >= 0 for c in supports)  # a tower stands at the start
        if sim.task_spec.has_containers:
            assert len(sim.containers) == n + 2  # every cube colour and the two distractors
    finally:
        env.close()


@pytest.mark.parametrize("gym_id, n", [("DTHRL-Stack-v0", 6), ("DTHRL-Sort-v0", 5)])
def test_the_largest_scenes_pass_check_env(gym_id, n):
    from gymnasium.utils.env_checker import check_env

    for towers in (False, True):
        env = gym.make(gym_id, num_cubes=n, initial_towers=towers, disable_env_checker=True)
        try:
            check_env(env.unwrapped, skip_render_check=True)
            assert env.observation_space.shape == (349,) and env.action_space.n == 3 * n + 1
        finally:
            env.close()


@pytest.fixture(scope="module")
def five_cube_env():
    env = gym.make("DTHRL-Stack-v0", num_cubes=5, initial_towers=True, disable_env_checker=True)
    yield env
    env.close()


def test_primitives_at_five_cubes(five_cube_env):
    env, scene = five_cube_env, scene_of(5)
    obs, info = env.reset(seed=2)
    sym = symbolic_state(obs)
    covered = next(c for c in range(5) if not sym.is_clear(c))
    clear = [c for c in range(5) if sym.is_clear(c) and c != covered]
    # the failure path: a covered cube cannot be picked (0 steps, the reason, the scene unchanged)
    obs2, _, _, _, step = env.step(covered)
    assert not step["primitive_success"] and step["duration"] == 0 and "not clear" in step["failure_reason"]
    np.testing.assert_array_equal(obs2, obs)
    # the success path: pick a clear cube, set it on another clear one
    _, _, _, _, step = env.step(clear[0])
    assert step["primitive_success"] and symbolic_state(env.unwrapped.controller.abstract_state()).held == clear[0]
    target = next(c for c in clear[1:])
    obs3, _, _, _, step = env.step(5 + target)  # place_on(target)
    assert step["primitive_success"], step["failure_reason"]
    assert symbolic_state(obs3).supports[clear[0]] == scene.on_cube(target)


def test_sorting_primitives_at_five_cubes():
    env, scene = gym.make("DTHRL-Sort-v0", num_cubes=5, initial_towers=True, disable_env_checker=True), scene_of(5)
    pick, place_on, place_in, put_down = 0, 5, 10, 15  # vocabulary(5): pick i, place_on i, place_in slot j, put_down

    def step(action, succeeds, reason=None):
        before = env.unwrapped.controller.abstract_state()
        obs, _, _, _, info = env.step(action)
        assert info["primitive_success"] == succeeds, (info["macro_action"], info["failure_reason"])
        if reason is not None:  # a refused macro-action: 0 control steps, the reason, the scene unchanged
            assert reason in info["failure_reason"] and info["duration"] == 0
            np.testing.assert_array_equal(obs, before)
        return symbolic_state(obs)

    try:
        obs, _ = env.reset(seed=4)
        sym = symbolic_state(obs)
        step(place_in + 0, False, "not holding a cube")
        covered = next(c for c in range(5) if not sym.is_clear(c))
        cube = next(c for c in range(5) if sym.is_clear(c) and c != covered)
        sym = step(pick + cube, True)
        assert sym.held == cube
        step(place_on + covered, False, "not clear")
        sym = step(place_in + 4, True)  # the last slot, 32 cm to the side
        assert sym.supports[cube] == scene.in_slot(4) and sym.held == -1
        other = next(c for c in range(5) if sym.is_clear(c) and sym.supports[c] != scene.in_slot(4))
        step(pick + other, True)
        step(place_in + 4, False, "already occupied")
        sym = step(put_down, True)
        assert sym.supports[other] == scene.table and sym.held == -1
    finally:
        env.close()


def test_expert_at_five_cubes_in_towers(five_cube_env):
    env = five_cube_env
    obs, info = env.reset(seed=5)
    task = env.unwrapped.task
    steps = 0
    while True:
        obs, reward, terminated, truncated, step = env.step(task.optimal_plan(obs)[0])
        steps += 1
        if terminated or truncated:
            break
    assert terminated and step["success"] and steps == info["optimal_plan_length"] >= 8
    assert env.unwrapped.controller.tall_tower_stands  # the last placement began on a tower of 4: IK kept the arm off it


def test_a_tall_tower_is_built_plumb_over_its_base(five_cube_env):
    # A 3-tower leaning 8 mm per level (+y): the fourth cube goes over the bottom cube, not 8 mm
    # beyond the one below it, so levels' errors do not add up.
    from policies.core.macro_actions import decode
    from policies.core.tasks import EpisodeConfig

    env = five_cube_env
    base = np.array([-0.14, -0.06])
    xyz = [[*base, 0.02], [base[0], base[1] + 0.008, 0.06], [base[0], base[1] + 0.016, 0.10],
           [-0.14, 0.12, 0.02], [-0.22, 0.22, 0.02]]
    config = EpisodeConfig("stack", np.array(xyz), np.zeros(5), np.zeros(5, dtype=np.int64), np.arange(5))
    obs, _ = env.reset(seed=0, options={"episode_config": config})
    for name in ("pick(yellow)", "place_on(blue)"):
        obs, _, _, _, info = env.step(decode(name, 5).index)
        assert info["primitive_success"], (name, info["failure_reason"])
    state = env.unwrapped.controller.abstract_state()
    sym, cube_pos = symbolic_state(state), read_scene(state).cube_pos
    assert sym.supports[3] == scene_of(5).on_cube(2)
    assert np.linalg.norm(cube_pos[3, :2] - cube_pos[0, :2]) < 0.006, cube_pos[:4]
