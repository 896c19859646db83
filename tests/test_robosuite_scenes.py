"""robosuite scenes of more than three cubes: the env at num_cubes and its episode carried in the
model XML (the record spans several numeric elements); the primitives at five cubes; a MuJoCo whose
box-box collider aborts on stacked cubes refused before anything starts."""

import pytest

pytestmark = pytest.mark.sim


def test_a_five_cube_episode_travels_in_the_model_xml():
    import robosuite

    import robosuite_dthrl  # noqa: F401  (registers the env names)
    from robosuite_dthrl.controller import task_env_kwargs

    kwargs = task_env_kwargs(num_cubes=5, initial_towers=True)
    env = robosuite.make("SpatialSort", **kwargs)
    other = robosuite.make("SpatialSort", **kwargs)
    try:
        env.reset()
        assert len(env.cubes) == 5 and len(env.containers) == 7 and env.abstract_state().shape == (349,)
        meta = env.get_ep_meta()
        assert len(meta["episode_config"]["cube_xyz"]) == 5
        other.reset()
        other.reset_from_xml_string(env.sim.model.get_xml())  # robosuite's playback restores the episode
        assert other.get_ep_meta()["episode_config"] == meta["episode_config"]
        assert other.get_ep_meta()["goal_supports"] == meta["goal_supports"]
    finally:
        env.close()
        other.close()


def test_a_broken_mujoco_is_refused_for_towers(monkeypatch):
    import importlib.metadata

    from policies.core.controller import make_controller
    from policies.core.tasks import get_task

    monkeypatch.setattr(importlib.metadata, "version", lambda package: "3.9.0")
    with pytest.raises(ValueError, match=r"mujoco 3.9.0's box-box collider.*mujoco==3.8.0"):  # before robosuite starts
        make_controller("robosuite", get_task("stack", 5))
    with pytest.raises(ValueError, match="initial_towers=True"):
        make_controller("robosuite", get_task("sort", 3, initial_towers=True))


def test_primitives_and_expert_at_five_cubes_in_towers():
    import gymnasium as gym
    import numpy as np

    from policies.core.tasks import symbolic_state

    env = gym.make("DTHRL-Stack-v0", backend="robosuite", num_cubes=5, initial_towers=True, disable_env_checker=True)
    try:
        obs, info = env.reset(seed=12)  # the top of a 3-cube tower stands where robosuite's default pose holds the fingers
        sym = symbolic_state(obs)
        covered = next(c for c in range(5) if not sym.is_clear(c))
        obs2, _, _, _, step = env.step(covered)  # the failure path: 0 steps, the reason, the scene unchanged
        assert not step["primitive_success"] and step["duration"] == 0 and "not clear" in step["failure_reason"]
        np.testing.assert_array_equal(obs2, obs)
        task, steps = env.unwrapped.task, 0
        while True:  # the success path: every macro-action of the optimal plan succeeds
            obs, _, terminated, truncated, step = env.step(task.optimal_plan(obs)[0])
            steps += 1
            assert step["primitive_success"], step["failure_reason"]
            if terminated or truncated:
                break
        assert terminated and steps == info["optimal_plan_length"] >= 8
    finally:
        env.close()
