"""Rearrangement demonstrations in ManiSkill's native format (``demos.rearrange``): one short
3-cube expert episode is recorded with its macro-level annotation (estimated and true states, the
camera's frame, the sizes and structure), its recorded reset rebuilds the same start, and
ManiSkill's own ``replay_trajectory``, unmodified, replays it by actions and by env states to the
recorded final cube poses."""

import glob
import json
import os
import shutil
import subprocess
import sys

import gymnasium as gym
import h5py
import numpy as np
import pytest

from demos.rearrange import RearrangeDemoSpec

NUM_CUBES, SEED = 3, 0  # seed 0 at 3 cubes: an 8-macro-step plan, 380 control steps
REPLAY_TIMEOUT_S = 900
FINAL_POSITION_TOL_M = 1e-3
"""Final cube positions of a replay against the recording. By actions the replay is the same physics
(bitwise equal on the recording's machine, measured: 0.0); by env states the tool saves each step
taken from the recorded state before it (measured 5.8e-5 m at the end, 2.0e-3 m at the worst step)."""
FINAL_ORIENTATION_TOL = 1e-4
"""1 - |q_recorded . q_replayed| of each cube's final quaternion (the same rotation for q and -q)."""


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from demos.rearrange import collect_rearrange

    out = str(tmp_path_factory.mktemp("rearrange_demo") / "rearrange3.h5")
    report = collect_rearrange(RearrangeDemoSpec(num_cubes=NUM_CUBES, episodes=1, expert_fraction=1.0,
                                                 suboptimal_fraction=0.0, seed=SEED), out)
    assert report.episodes == 1 and report.success_rate == 1.0 and report.qualities == {"expert": 1}
    return out


@pytest.fixture(scope="module")
def camera_demo(tmp_path_factory):
    """The same short expert episode recorded from the camera state (the family's default)."""
    from demos.rearrange import collect_rearrange

    out = str(tmp_path_factory.mktemp("rearrange_camera_demo") / "rearrange3_camera.h5")
    report = collect_rearrange(RearrangeDemoSpec(num_cubes=NUM_CUBES, episodes=1, expert_fraction=1.0,
                                                 suboptimal_fraction=0.0, seed=SEED, state="camera"), out)
    assert report.episodes == 1 and report.success_rate == 1.0
    return out


@pytest.mark.sim
def test_the_camera_state_is_recorded_beside_the_true_state(camera_demo):
    with h5py.File(camera_demo, "r") as f:
        macro = f["traj_0/macro"]
        assert (macro.attrs["state"], macro.attrs["perception"]) == ("camera", "camera")
        observed, true = macro["states"][:], macro["true_states"][:]
        seen = macro["seen"][:]
    from tests.conftest import check_estimate_against_truth

    check_estimate_against_truth(observed, true, NUM_CUBES)
    assert not seen.all()  # the file's camera frame says which cubes were hidden


def _final_cube_poses(traj: h5py.Group) -> dict[str, np.ndarray]:
    actors = traj["env_states/actors"]
    return {name: actors[name][-1, :7] for name in actors if name.startswith("cube_")}


def _replay(path: str, tmp_path, use_env_states: bool) -> str:
    """ManiSkill's replay tool on a copy of ``path`` (its output lands beside its input); the replay's path."""
    folder = tmp_path / ("env_states" if use_env_states else "actions")
    folder.mkdir()
    src = str(folder / os.path.basename(path))
    shutil.copy(path, src)
    shutil.copy(path.replace(".h5", ".json"), src.replace(".h5", ".json"))
    run = subprocess.run([sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path", src,
                          "-b", "physx_cpu", "--save-traj", *(["--use-env-states"] if use_env_states else [])],
                         capture_output=True, text=True, timeout=REPLAY_TIMEOUT_S)
    assert run.returncode == 0, (run.stderr or run.stdout)[-3000:]
    outputs = [p for p in glob.glob(str(folder / "*.h5")) if p != src]
    assert len(outputs) == 1, outputs
    return outputs[0]


@pytest.mark.sim
def test_the_recording_holds_the_macro_annotation(demo):
    from demos.episodes import read_macro_group
    from demos.native import open_demo
    from policies.core.macro_actions import vocabulary
    from policies.core.rearrange import Codes, episode_from_dict
    from policies.core.rearrange_observation import REARRANGE_STATE_DIM

    info = open_demo(demo)
    assert (info.format, info.tasks, info.num_episodes) == ("maniskill", ["rearrange"], 1)
    assert info.env_info["env_id"] == "maniskill_dthrl:RearrangeCubes-v1"
    with open(demo.replace(".h5", ".json")) as f:
        entry = json.load(f)["episodes"][0]
    with h5py.File(demo, "r") as f:
        traj = f["traj_0"]
        macro = traj["macro"]
        a = macro.attrs
        m = int(macro["actions"].shape[0])
        assert (a["task"], a["quality"], bool(a["success"]), bool(a["fail"])) == ("rearrange", "expert", True, False)
        assert (int(a["num_cubes"]), int(a["num_places"]), a["state"], a["perception"]) == (NUM_CUBES, 4, "true", "camera")
        assert m == int(a["optimal_plan_length"]) == 8  # the expert on the true state is optimal
        # the structure: the same episode as the one the replay resets to
        episode = episode_from_dict(json.loads(a["episode_config"]))
        assert json.loads(a["episode_config"]) == entry["reset_kwargs"]["options"]["episode_config"]
        assert entry["info"]["macro_steps"] == m and entry["elapsed_steps"] == traj["actions"].shape[0]
        # estimated and true observations at every macro step (the same in the true setting), the camera's frame
        assert macro["states"].shape == macro["true_states"].shape == (m + 1, REARRANGE_STATE_DIM)
        assert np.array_equal(macro["states"][:], macro["true_states"][:])
        assert macro["seen"].shape == macro["known"].shape == (m + 1, NUM_CUBES) and macro["seen"][:].all()
        assert tuple(macro["true_supports"][0]) == episode.start.supports()
        named = np.array(episode.goal_supports) != Codes(NUM_CUBES, 4).any  # the cubes the goal places
        assert np.array_equal(macro["true_supports"][-1][named], np.array(episode.goal_supports)[named])
        assert (macro["true_held"][:] >= -1).all() and macro["true_held"][-1] == -1
        names = vocabulary(NUM_CUBES, num_places=4)
        assert [n.decode() for n in macro["action_names"][:]] == [names[i].name for i in macro["actions"][:]]
        # the macro steps tile the control steps of traj_0
        start, end = macro["start_step"][:], macro["end_step"][:]
        assert start[0] == 0 and np.array_equal(start[1:], end[:-1]) and end[-1] == traj["actions"].shape[0]
        assert macro["primitive_success"][:].all() and not macro["injected"][:].any()
        camera = json.loads(a["camera"])
        assert [c["uid"] for c in camera["cameras"]] == ["base_camera"] and len(camera["cameras"][0]["pose"]) == 7
        assert read_macro_group(macro).length == m  # the shared reader takes it


@pytest.mark.sim
def test_the_recorded_reset_rebuilds_the_start(demo):
    """What the replay tool does at an episode's start, in process: ``gym.make(env_id, **env_kwargs)``
    and ``reset(seed, **reset_kwargs)`` give the recorded first env state, bitwise; without the
    recorded structure the task samples another start."""
    import maniskill_dthrl  # noqa: F401

    with open(demo.replace(".h5", ".json")) as f:
        doc = json.load(f)
    env_id = doc["env_info"]["env_id"].split(":", 1)[1]
    reset_kwargs = dict(doc["episodes"][0]["reset_kwargs"])
    env = gym.make(env_id, render_backend="none", **doc["env_info"]["env_kwargs"])
    try:
        with h5py.File(demo, "r") as f:
            recorded = {name: f[f"traj_0/env_states/actors/{name}"][0] for name in f["traj_0/env_states/actors"]}
            qpos = f["traj_0/env_states/articulations/panda"][0]
        env.reset(**reset_kwargs)
        state = env.unwrapped.get_state_dict()
        for name, value in recorded.items():
            assert np.array_equal(state["actors"][name][0].numpy(), value), name
        assert np.array_equal(state["articulations"]["panda"][0].numpy(), qpos)
        options = {k: v for k, v in reset_kwargs["options"].items() if k != "episode_config"}
        env.reset(seed=reset_kwargs["seed"], options=options)
        cubes = [n for n in recorded if n.startswith("cube_")]
        sampled = env.unwrapped.get_state_dict()["actors"]
        assert any(not np.array_equal(sampled[n][0, :3].numpy(), recorded[n][:3]) for n in cubes)
    finally:
        env.close()


@pytest.mark.sim
@pytest.mark.slow
@pytest.mark.parametrize("use_env_states", [False, True], ids=["by_actions", "by_env_states"])
@pytest.mark.parametrize("state", ["true", "camera"])
def test_replay_trajectory_reproduces_the_final_cube_poses(state, use_env_states, tmp_path, request):
    demo = request.getfixturevalue("demo" if state == "true" else "camera_demo")
    replayed = _replay(demo, tmp_path, use_env_states)
    with h5py.File(demo, "r") as rec, h5py.File(replayed, "r") as rep:
        assert list(rep.keys()) == ["traj_0"]
        assert np.array_equal(rep["traj_0/actions"][:], rec["traj_0/actions"][:])
        assert bool(rep["traj_0/success"][-1]) and bool(rec["traj_0/success"][-1])
        want, got = _final_cube_poses(rec["traj_0"]), _final_cube_poses(rep["traj_0"])
    assert sorted(got) == sorted(want) == ["cube_blue", "cube_green", "cube_red"]
    for name in want:
        assert np.abs(got[name][:3] - want[name][:3]).max() <= FINAL_POSITION_TOL_M, name
        assert 1.0 - abs(float(np.dot(got[name][3:], want[name][3:]))) <= FINAL_ORIENTATION_TOL, name


def test_bad_specs_are_refused_in_one_line():
    with pytest.raises(ValueError, match="num_cubes"):
        RearrangeDemoSpec(num_cubes=11)
    with pytest.raises(ValueError, match="native format"):
        RearrangeDemoSpec(backend="symbolic")
    with pytest.raises(ValueError, match="exceed 1"):
        RearrangeDemoSpec(expert_fraction=0.8, suboptimal_fraction=0.5)


def test_the_quality_mix_is_exact_and_seeded():
    spec = RearrangeDemoSpec(episodes=10, expert_fraction=0.3, suboptimal_fraction=0.3, seed=4)
    labels = spec.qualities()
    assert sorted(labels) == ["expert"] * 3 + ["random"] * 4 + ["suboptimal"] * 3
    assert labels == RearrangeDemoSpec(episodes=10, expert_fraction=0.3, suboptimal_fraction=0.3, seed=4).qualities()
    assert [j.seed for j in spec.jobs()] == list(range(4, 14))


def test_random_and_detour_steps_do_not_ask_the_expert():
    from demos.rearrange import RearrangeBehaviour

    class Expert:
        asked = 0

        def act(self, obs):
            Expert.asked += 1
            return 7

    rng = np.random.default_rng(0)
    picks = [RearrangeBehaviour(0.3).choose("random", Expert(), None, 11, rng) for _ in range(200)]
    assert Expert.asked == 0 and set(picks) == set(range(11))
    assert {RearrangeBehaviour(0.0).choose("expert", Expert(), None, 11, rng) for _ in range(20)} == {7}
    detoured = [RearrangeBehaviour(0.3).choose("suboptimal", Expert(), None, 11, rng) for _ in range(1000)]
    asked = Expert.asked - 20
    assert 600 < asked < 800 and detoured.count(7) >= asked  # about 70 % ask the expert; the rest are random
