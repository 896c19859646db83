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
from conftest import load_robosuite_playback_episode, replay_robosuite_actions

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
        load_robosuite_playback_episode(env, grp)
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
        error = replay_robosuite_actions(env, grp)
        assert error < 1e-4, f"the replay drifted by {error:.2e}"
        assert env._check_success() and list(env.supports()) == grp["rearrange/true_supports"][-1].tolist()
    finally:
        env.close()


# ---- the camera state (the family's default), recorded by the collection (demos.rearrange) --------

@pytest.fixture(scope="module")
def camera_demo(tmp_path_factory):
    """(h5py demo group, file, path): one expert episode at N = 3 from the camera state, collected
    as ``dthrl collect --task rearrange --backend robosuite`` does (``demos.rearrange``)."""
    from demos.rearrange import RearrangeDemoSpec, collect_rearrange

    out = str(tmp_path_factory.mktemp("rs_rearrange_camera") / "rearrange3.hdf5")
    report = collect_rearrange(RearrangeDemoSpec(num_cubes=3, episodes=1, expert_fraction=1.0, suboptimal_fraction=0.0,
                                                 seed=0, state="camera", backend="robosuite"), out)
    assert report.episodes == 1 and report.success_rate == 1.0
    f = h5py.File(out, "r")
    yield f["data/demo_0"], f, out
    f.close()


def test_the_camera_state_is_recorded_beside_the_true_state(camera_demo):
    from tests.conftest import check_estimate_against_truth

    grp, f, _ = camera_demo
    rec, macro = grp["rearrange"], grp["macro"]
    assert json.loads(rec["setting"][()])["state"] == "camera" and macro.attrs["state"] == "camera"
    observed, true = rec["observed_state"][()], rec["true_state"][()]
    check_estimate_against_truth(observed, true, 3)
    # the macro annotation (what dthrl inspect and convert read) holds the same two observations
    np.testing.assert_array_equal(macro["states"][()], observed)
    np.testing.assert_array_equal(macro["true_states"][()], true)
    assert macro["start_step"][()].tolist() == rec["start_step"][()].tolist()
    camera = json.loads(macro.attrs["camera"])
    assert camera["cameras"]["names"] == [n.decode() for n in rec["camera/names"][()]]


def test_playback_of_the_camera_demo(camera_demo):
    """robosuite's playback, by states (the project's ``dthrl verify``, which does it the script's
    way) and by actions: the recorded cube positions, supports and success come back. By actions the
    full state is not held to 1e-4 as at seed 2 above: at seed 0 (true state or camera alike) the
    replayed state departs from the recording by up to 0.2 in some coordinate from control step 32
    on (measured), while the cubes end within 0.1 mm of the recording; so the cubes are compared,
    to 1 mm as in ManiSkill's test."""
    from demos.verify import verify_robosuite
    from policies.core.rearrange import cube_name

    grp, f, path = camera_demo
    report = verify_robosuite(path)
    assert report.episodes == 1 and report.success_flags_equal == 1.0 and report.goals_equal == 1.0
    assert report.max_position_error_m < 1e-4
    by_actions = verify_robosuite(path, use_actions=True)  # dthrl verify --use-actions: every step's cubes
    assert (by_actions.mode, by_actions.success_flags_equal, by_actions.goals_equal) == ("actions", 1.0, 1.0)
    assert by_actions.max_position_error_m < 1e-3
    env = _script_env(f)
    try:
        load_robosuite_playback_episode(env, grp)
        states = grp["states"][()]
        env.sim.set_state_from_flattened(states[0])
        env.sim.forward()
        for action in grp["actions"][()]:
            env.step(action)
        recorded = np.stack([grp[f"next_obs/cube_{cube_name(i)}_pos"][-1] for i in range(3)])
        error = float(np.abs(env.cube_positions() - recorded).max())
        assert error < 1e-3, f"the replayed cubes ended {error * 1e3:.2f} mm from the recording"
        assert env._check_success() and list(env.supports()) == grp["rearrange/true_supports"][-1].tolist()
    finally:
        env.close()
