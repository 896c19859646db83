"""robosuite's own playback on our demo files: a ``demo.hdf5`` from ``dthrl collect`` replayed as
``robosuite/scripts/playback_demonstrations_from_hdf5.py`` does it, with robosuite's API and h5py
only (the env from the file's ``env_info`` / ``env_args``; per demo ``reset()``,
``reset_from_xml_string(model_file)``, ``sim.reset()``, then the ``states`` one by one, or the
``actions`` from the first state), restores each episode's success, goal and ``ep_meta``; and
``set_ep_meta(ep_meta)`` before ``reset()`` reproduces an episode bit for bit."""

import json

import h5py
import numpy as np
import pytest
from conftest import load_robosuite_playback_episode, replay_robosuite_actions

SCRIPT_KWARGS = dict(has_renderer=False, has_offscreen_renderer=False, ignore_done=True, use_camera_obs=False,
                     reward_shaping=True, control_freq=20)
"""What the playback script passes beside ``**env_info`` (it has has_renderer=True: no display here)."""
EP_META_KEYS = ("task", "episode_config", "goal_supports", "robot_init_qpos")
SEEDS = {"stack": 30, "sort": 40}


# ---- without a simulator -------------------------------------------------------------------------


def test_file_metadata_fits_robosuites_scripts():
    from robosuite_dthrl.controller import task_env_kwargs
    from robosuite_dthrl.recording import PLAYBACK_KWARGS, env_metadata

    kwargs = task_env_kwargs()
    meta = env_metadata("SpatialSort", kwargs)
    env_info = meta["env_info"]  # the playback script: robosuite.make(**env_info, has_renderer=True, ...)
    assert env_info["env_name"] == "SpatialSort" and not set(env_info) & set(SCRIPT_KWARGS)
    assert set(PLAYBACK_KWARGS) == set(SCRIPT_KWARGS)
    assert meta["env_args"] == {"env_name": "SpatialSort", "type": 1, "env_kwargs": kwargs}  # robomimic's
    # the controller that recorded the actions travels too: joint targets by default, OSC on the old path
    arm = meta["env_args"]["env_kwargs"]["controller_configs"]["body_parts"]["right"]
    assert (arm["type"], arm["input_type"]) == ("JOINT_POSITION", "absolute") and kwargs["posture_kp"] == 0
    old = task_env_kwargs(control="ee_pose")
    assert old["controller_configs"]["body_parts"]["right"]["type"] == "OSC_POSE" and old["posture_kp"] > 0


def test_episode_record_round_trip():
    from robosuite_dthrl.tasks.base import EPISODE_RECORD_SIZE, decode_episode_record, encode_episode_record

    meta = {"task": "sort", "episode_config": {"cube_xyz": [[0.1 / 3, -2e-17, 0.02]]}, "robot_init_qpos": [np.pi]}
    data = encode_episode_record(meta)
    assert data.shape == (EPISODE_RECORD_SIZE,) and data.max() < 2**16 and np.array_equal(data, np.rint(data))
    assert decode_episode_record(data) == meta  # exact: the XML writer prints integers below 2**16 exactly
    assert decode_episode_record(np.zeros(EPISODE_RECORD_SIZE)) is None
    with pytest.raises(ValueError, match="exceeds"):
        encode_episode_record({"x": "y" * 2 * EPISODE_RECORD_SIZE})


# ---- on a live simulator ---------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["stack", "sort"])
def demo_file(request, tmp_path_factory):
    """(h5py file, env) per task: 3 expert episodes, and the env made as the playback script makes it."""
    import robosuite

    import robosuite_dthrl  # noqa: F401  (registers the env names, as any user's script must)
    from demos.collect import CollectionSpec, collect

    task = request.param
    out = str(tmp_path_factory.mktemp(f"rs_{task}") / "demo.hdf5")
    collect(CollectionSpec(task, backend="robosuite", episodes=2, expert_fraction=1.0, suboptimal_fraction=0.0,
                           seed=SEEDS[task]), out=out, progress=False)
    f = h5py.File(out, "r")
    env = robosuite.make(**json.loads(f["data"].attrs["env_info"]), **SCRIPT_KWARGS)
    yield f, env
    env.close()
    f.close()


def _demos(f):
    return [f["data"][n] for n in sorted(f["data"].keys(), key=lambda n: int(n.split("_")[1]))]


@pytest.mark.sim
def test_env_args_make_the_same_env(demo_file):
    import robosuite

    f, env = demo_file
    args = json.loads(f["data"].attrs["env_args"])  # robomimic's way to the env
    other = robosuite.make(args["env_name"], **args["env_kwargs"])
    assert type(other) is type(env) and other.posture_kp == env.posture_kp
    for made in (other, env):
        arm = made.robots[0].part_controllers["right"]
        assert (type(arm).__name__, arm.input_type) == ("JointPositionController", "absolute")
    other.close()


@pytest.mark.sim
def test_playback_by_states(demo_file):
    f, env = demo_file
    for grp in _demos(f):
        recorded = json.loads(grp.attrs["ep_meta"])
        load_robosuite_playback_episode(env, grp)
        restored = env.get_ep_meta()
        assert {k: restored[k] for k in EP_META_KEYS} == {k: recorded[k] for k in EP_META_KEYS}, grp.name
        for state in grp["states"][()]:
            env.sim.set_state_from_flattened(state)
            env.sim.forward()
        # the script ends on the last recorded state (before the last action)
        assert env._check_success() == bool(grp["macro"].attrs["success"]), grp.name
        obs = env._get_observations(force_update=True)
        for key in ("goal", "slot_containers", "cube_red_pos", "cube_blue_quat"):
            np.testing.assert_array_equal(obs[key], grp[f"obs/{key}"][-1], err_msg=f"{grp.name} {key}")


@pytest.mark.sim
def test_playback_by_actions(demo_file):
    """Open-loop actions from the first state reproduce the recorded states and success (to about a
    micrometre: ``sim.model.get_xml()`` writes the model's numbers to 6 significant digits, so the
    model loaded from ``model_file`` differs from the recording's in the last digits)."""
    f, env = demo_file
    for grp in _demos(f):
        error = replay_robosuite_actions(env, grp)
        assert error < 1e-4, f"{grp.name}: the replay drifted by {error:.2e}"
        assert env._check_success() == bool(grp["macro"].attrs["success"]), grp.name


@pytest.mark.sim
def test_set_ep_meta_reproduces_the_recording_exactly(demo_file):
    """``set_ep_meta`` before ``reset()`` (robosuite's other convention, no model file): the reset
    is the recorded first state, and the actions then give the recorded states exactly. (A fresh
    env: with hard_reset=False one that has loaded a model file keeps that model, whose numbers
    the XML rounded.)"""
    import robosuite

    f, _ = demo_file
    grp = _demos(f)[0]
    states = grp["states"][()]
    following = np.vstack([states[1:], grp["final_state"][()][None]])
    args = json.loads(f["data"].attrs["env_args"])
    env = robosuite.make(args["env_name"], **args["env_kwargs"])
    env.set_ep_meta(json.loads(grp.attrs["ep_meta"]))
    try:
        env.reset()
        np.testing.assert_array_equal(env.sim.get_state().flatten(), states[0])
        for t, (action, expected) in enumerate(zip(grp["actions"][()], following)):
            env.step(action)
            np.testing.assert_array_equal(env.sim.get_state().flatten(), expected, err_msg=f"step {t}")
        assert env._check_success() == bool(grp["macro"].attrs["success"])
    finally:
        env.close()


@pytest.mark.sim
def test_old_path_files_still_play_back(tmp_path):
    """A file recorded on the old control path (absolute OSC_POSE) plays back by actions with the
    env its ``env_args`` make, as before the joint path existed."""
    import robosuite

    import robosuite_dthrl  # noqa: F401
    from demos.collect import CollectionSpec, collect

    out = str(tmp_path / "demo.hdf5")
    collect(CollectionSpec("stack", backend="robosuite", episodes=1, expert_fraction=1.0, suboptimal_fraction=0.0,
                           seed=SEEDS["stack"], control="ee_pose"), out=out, progress=False)
    with h5py.File(out, "r") as f:
        args = json.loads(f["data"].attrs["env_args"])
        assert args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["type"] == "OSC_POSE"
        env = robosuite.make(args["env_name"], **args["env_kwargs"])
        try:
            grp = _demos(f)[0]
            assert grp["actions"].shape[1] == 7 and bool(grp["macro"].attrs["success"])
            env.set_ep_meta(json.loads(grp.attrs["ep_meta"]))
            env.reset()
            for action in grp["actions"][()]:
                env.step(action)
            np.testing.assert_allclose(env.sim.get_state().flatten(), grp["final_state"][()], atol=1e-9)
            assert env._check_success()
        finally:
            env.close()
