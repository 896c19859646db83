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
