"""robosuite's own playback on a recorded rearrangement episode (``DTHRL-Rearrange-v0``,
``backend="robosuite"``, ``record=True``): a 3-cube expert episode written as a robosuite
``demo.hdf5`` (``robosuite_dthrl.recording.write_demo_file``) and replayed as
``robosuite/scripts/playback_demonstrations_from_hdf5.py`` does it, with robosuite's API and h5py
only (the env from ``env_info``; ``reset()``, ``reset_from_xml_string(model_file)``, ``sim.reset()``,
then the ``states`` one by one, or the ``actions`` from the first state). The replayed states give
back the recorded episode, the per-macro-step supports and true states, and the success."""

import json

import h5py
import numpy as np
import pytest

from policies.core.geometry import PERCEPTION_CAMERA_EYES, PERCEPTION_CAMERA_SIZE
from policies.core.rearrange_observation import REARRANGE_STATE_DIM

pytestmark = pytest.mark.sim  # every test here runs on a live simulator

SCRIPT_KWARGS = dict(has_renderer=False, has_offscreen_renderer=False, ignore_done=True, use_camera_obs=False,
                     reward_shaping=True, control_freq=20)
"""What the playback script passes beside ``**env_info`` (it has has_renderer=True; there is no
screen here)."""
SEED = 2
EP_META_KEYS = ("task", "episode_config", "goal_supports", "robot_init_qpos")


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    """(h5py demo group, file, the episode's record): one expert episode at N = 3."""
    import gymnasium as gym

    from policies.core.rearrange_expert import run_rearrange_episode
    from robosuite_dthrl.recording import write_demo_file

    env = gym.make("DTHRL-Rearrange-v0", backend="robosuite", num_cubes=3, state="true", record=True,
                   disable_env_checker=True)
    record = run_rearrange_episode(env, seed=SEED)
    recorder = env.unwrapped.controller.recorder
    out = str(tmp_path_factory.mktemp("rs_rearrange") / "demo.hdf5")
    write_demo_file(out, recorder.file_metadata(), [recorder.take()])
    env.close()
    f = h5py.File(out, "r")
    yield f["data/demo_0"], f, record
    f.close()


def _script_env(f):
    import robosuite

    import robosuite_dthrl  # noqa: F401  (registers the env names, as any user's script must)

    return robosuite.make(**json.loads(f["data"].attrs["env_info"]), **SCRIPT_KWARGS)


def _load(env, grp):
    """The playback script's episode set-up."""
    env.reset()
    env.reset_from_xml_string(env.edit_model_xml(grp.attrs["model_file"]))
    env.sim.reset()


def test_the_record_holds_each_macro_step(demo):
    grp, f, record = demo
    rec = grp["rearrange"]
    m, steps = record.macro_steps, int(grp.attrs["num_samples"])
    assert record.success and m > 0 and bool(grp.attrs["success"])
    assert rec["action"][()].tolist() == record.actions
    assert rec["start_step"][0] == 0 and rec["end_step"][-1] == steps == grp["states"].shape[0]
    assert (rec["end_step"][()] - rec["start_step"][()]).tolist() == record.durations
    assert rec["frame_step"][()].tolist() == [0] + rec["end_step"][()].tolist()
    assert rec["true_state"].shape == (m + 1, REARRANGE_STATE_DIM)
    np.testing.assert_array_equal(rec["observed_state"][()], rec["true_state"][()])  # state="true": no estimate
    assert rec["true_supports"].shape == (m + 1, 3) and rec["disturbed"].shape == (m, 3)
    assert rec["primitive_success"][()].all() and not rec["injected"][()].any()
    setting = json.loads(rec["setting"][()])
    assert setting["state"] == "true" and setting["num_cubes"] == 3
    assert len(rec["vocabulary"]) == 2 * 3 + setting["num_places"] + 1
    assert rec["vocabulary"][record.actions[0]].decode().startswith("pick(")  # an expert starts with a pick
    assert rec["failure_reason"][()].tolist() == [b""] * m
    cam = rec["camera"]
    c = cam["names"].shape[0]
    assert c >= 1 and cam["intrinsic"].shape == (c, 3, 3) and cam["cam_to_table"].shape == (c, 4, 4)
    assert cam["size"][()].tolist() == list(PERCEPTION_CAMERA_SIZE)
    np.testing.assert_allclose(cam["cam_to_table"][:, :3, 3], PERCEPTION_CAMERA_EYES, atol=1e-6)  # where they stand


def test_playback_by_states(demo):
    """Every recorded state through ``sim.set_state_from_flattened``: the episode comes back from
    the model file, and at each macro step's frame the restored scene has the recorded supports
    and true state (to 1e-4: the model file writes numbers to 6 significant digits, and the TCP,
    read through the arm's kinematic chain, came back 19 micrometres off)."""
    grp, f, _ = demo
    env = _script_env(f)
    try:
        _load(env, grp)
        restored, recorded = env.get_ep_meta(), json.loads(grp.attrs["ep_meta"])
        assert {k: restored[k] for k in EP_META_KEYS} == {k: recorded[k] for k in EP_META_KEYS}
        rec = grp["rearrange"]
        states = np.vstack([grp["states"][()], grp["final_state"][()][None]])
        frames = dict(zip(rec["frame_step"][()].tolist(), range(len(rec["frame_step"]))))
        checked = 0
        for k, state in enumerate(states):
            env.sim.set_state_from_flattened(state)
            env.sim.forward()
            if k in frames:
                i = frames[k]
                assert list(env.supports()) == rec["true_supports"][i].tolist(), f"frame {i}"
                np.testing.assert_allclose(env.abstract_state(), rec["true_state"][i], atol=1e-4, err_msg=f"frame {i}")
                checked += 1
        assert checked == len(frames)
        assert env._check_success()  # the final state: the goal structure stands
    finally:
        env.close()


def test_playback_by_actions(demo):
    """Open-loop actions from the first state reproduce the recorded states (to 1e-4: the model
    loaded from ``model_file`` differs from the recording's in its last digits) and the success."""
    grp, f, _ = demo
    env = _script_env(f)
    try:
        _load(env, grp)
        states = grp["states"][()]
        following = np.vstack([states[1:], grp["final_state"][()][None]])
        env.sim.set_state_from_flattened(states[0])
        env.sim.forward()
        error = 0.0
        for action, expected in zip(grp["actions"][()], following):
            env.step(action)
            error = max(error, float(np.abs(env.sim.get_state().flatten() - expected).max()))
        assert error < 1e-4, f"the replay drifted by {error:.2e}"
        assert env._check_success() and list(env.supports()) == grp["rearrange/true_supports"][-1].tolist()
    finally:
        env.close()
