"""Demonstrations: native formats written and read back, quality mix, resume, atomic files,
bad input, conversion round trips, and replay with the simulators' own tools."""

import json
import os

import h5py
import numpy as np
import pytest

from demos import native
from demos.collect import CollectionSpec, collect, record_jobs
from demos.convert import cross_simulator, to_dataset
from demos.episodes import Behaviour
from demos.native import DemoFileError, open_demo
from policies.cli import main
from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.tasks import get_task
from policies.data.dataset import load_dataset

# 4 episodes: 1 expert, 1 suboptimal, 2 random (in a seeded order).
MS_SPEC = CollectionSpec("stack", "maniskill", episodes=4, expert_fraction=0.25, suboptimal_fraction=0.25, seed=10)
RS_SPEC = CollectionSpec("sort", "robosuite", episodes=3, expert_fraction=0.34, suboptimal_fraction=0.33, seed=20)


@pytest.fixture(scope="module")
def ms_file(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ms") / "stack.h5")
    collect(MS_SPEC, out=out, progress=False)
    return out


@pytest.fixture(scope="module")
def rs_file(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("rs") / "sort.hdf5")
    collect(RS_SPEC, out=out, progress=False)
    return out


# ---- the mix (no simulator) -------------------------------------------------------------------


def test_quality_mix_is_exact_and_seeded():
    spec = CollectionSpec("stack", episodes=200, expert_fraction=0.05, suboptimal_fraction=0.25, seed=3)
    labels = spec.qualities()
    assert (labels.count("expert"), labels.count("suboptimal"), labels.count("random")) == (10, 50, 140)
    assert labels == CollectionSpec("stack", episodes=200, expert_fraction=0.05, suboptimal_fraction=0.25, seed=3).qualities()
    assert labels != CollectionSpec("stack", episodes=200, expert_fraction=0.05, suboptimal_fraction=0.25, seed=4).qualities()
    assert [j.seed for j in spec.jobs()[:3]] == [3, 4, 5]


@pytest.mark.parametrize("kwargs", [dict(expert_fraction=1.5), dict(expert_fraction=0.6, suboptimal_fraction=0.6),
                                    dict(noise=-0.1), dict(episodes=0), dict(backend="gazebo")])
def test_bad_collection_spec(kwargs):
    with pytest.raises(ValueError):
        CollectionSpec("stack", **kwargs)


def test_behaviours():
    task = get_task("stack")
    from tests.conftest import stack_config

    state = task.initial_state(stack_config(order=(2, 0, 1)))
    expert_first = task.optimal_plan(state)[0]
    rng = np.random.default_rng(0)
    assert all(Behaviour().choose("expert", task, state, rng) == expert_first for _ in range(20))
    assert all(Behaviour(detour_prob=0.0).choose("suboptimal", task, state, rng) == expert_first for _ in range(20))
    detours = [Behaviour(detour_prob=1.0).choose("suboptimal", task, state, rng) for _ in range(300)]
    randoms = [Behaviour().choose("random", task, state, rng) for _ in range(300)]
    for picks in (detours, randoms):
        assert set(picks) == set(range(NUM_MACRO_ACTIONS))  # uniform over the whole vocabulary
    noisy = [Behaviour(noise=1.0).choose("expert", task, state, rng) for _ in range(300)]
    assert set(noisy) == set(range(NUM_MACRO_ACTIONS))


# ---- ManiSkill trajectory format --------------------------------------------------------------


@pytest.mark.sim
def test_maniskill_layout(ms_file):
    with open(native.json_path_of(ms_file)) as f:
        doc = json.load(f)
    assert doc["env_info"]["env_id"] == "maniskill_dthrl:StackCubeSequence-v1"
    assert doc["env_info"]["env_kwargs"]["control_mode"] == "pd_joint_pos"
    assert [e["episode_id"] for e in doc["episodes"]] == [0, 1, 2, 3]
    with h5py.File(ms_file, "r") as f:
        for ep in doc["episodes"]:
            traj = f[f"traj_{ep['episode_id']}"]
            steps = traj["actions"].shape[0]
            assert ep["elapsed_steps"] == steps and ep["episode_seed"] == ep["reset_kwargs"]["seed"]
            assert ep["control_mode"] == "pd_joint_pos" and ep["reset_kwargs"]["options"]["reconfigure"] is True
            assert traj["actions"].shape == (steps, 8) and traj["obs"].shape[0] == steps + 1
            for key in ("terminated", "truncated", "success", "rewards"):
                assert traj[key].shape == (steps,)
            assert traj["env_states/actors/cube_red"].shape == (steps + 1, 13)
            assert traj["env_states/articulations/panda"].shape[0] == steps + 1
            assert bool(traj["success"][-1]) == ep["success"] == bool(traj["macro"].attrs["success"])


@pytest.mark.sim
def test_macro_annotation_matches_the_recording(ms_file):
    demo = open_demo(ms_file)
    assert demo.format == "maniskill" and demo.tasks == ["stack"] and demo.num_episodes == 4
    episodes = list(demo.episodes())
    assert [e.quality for e in episodes] == MS_SPEC.qualities()
    with h5py.File(ms_file, "r") as f:
        for i, e in enumerate(episodes):
            steps = f[f"traj_{i}/actions"].shape[0]
            ends = e.start_step + e.durations
            assert e.start_step[0] == 0
            assert ends[-1] == steps or (ends[-1], steps) == (0, 1)  # an all-inapplicable episode holds 1 step
            assert np.array_equal(e.start_step[1:], ends[:-1])  # macro-actions tile the control steps
            assert e.states.shape == (e.length + 1, 66) and e.rewards[-1] == float(e.success)
            assert not np.any(e.primitive_success[e.durations == 0])  # a zero-step macro-action failed
            assert e.seed == MS_SPEC.seed + i
            # the abstract cube positions are the simulator's at each macro boundary
            cube_xyz = f[f"traj_{i}/env_states/actors/cube_red"][:, :3]
            assert np.allclose(e.states[:, 2:5], cube_xyz[np.r_[e.start_step, steps]], atol=1e-5)
    expert = episodes[MS_SPEC.qualities().index("expert")]
    assert expert.success and expert.length == expert.optimal_plan_length


@pytest.mark.sim
def test_maniskill_replay_tool_reproduces(ms_file):
    from demos.verify import verify_maniskill

    for use_env_states in (False, True):
        report = verify_maniskill(ms_file, use_env_states=use_env_states)
        assert report.episodes == 4 and report.success_flags_equal == 1.0, report
        assert report.max_position_error_m < 1e-3


@pytest.mark.sim
def test_maniskill_dataset_class_loads(ms_file):
    from mani_skill.trajectory.dataset import ManiSkillTrajectoryDataset

    data = ManiSkillTrajectoryDataset(ms_file)
    with h5py.File(ms_file, "r") as f:
        assert len(data) == sum(f[f"traj_{i}/actions"].shape[0] for i in range(4))
    assert data[0]["obs"].shape == (97,) and data[0]["action"].shape == (8,)


# ---- robosuite demo.hdf5 ----------------------------------------------------------------------


@pytest.mark.sim
def test_robosuite_layout(rs_file):
    with h5py.File(rs_file, "r") as f:
        data = f["data"]
        assert data.attrs["env"] == "SpatialSort"
        env_args = json.loads(data.attrs["env_args"])  # what robomimic's get_env_metadata_from_dataset reads
        assert env_args["env_name"] == "SpatialSort" and env_args["type"] == 1
        assert env_args["env_kwargs"]["controller_configs"]["body_parts"]["right"]["input_type"] == "absolute"
        names = sorted(data.keys())
        assert names == ["demo_0", "demo_1", "demo_2"]
        assert data.attrs["total"] == sum(data[n].attrs["num_samples"] for n in names)
        split = [n.decode() for n in f["mask/train"][:]] + [n.decode() for n in f["mask/valid"][:]]
        assert sorted(split) == names
        for n in names:
            demo = data[n]
            steps = demo.attrs["num_samples"]
            assert demo["states"].shape == (steps, demo["final_state"].shape[0])
            assert demo["actions"].shape == (steps, 8) and demo["rewards"].shape == (steps,)
            assert demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0
            assert demo["obs/cube_red_pos"].shape == (steps, 3) and demo["next_obs/cube_red_pos"].shape == (steps, 3)
            assert demo.attrs["model_file"].startswith("<mujoco")
            assert json.loads(demo.attrs["ep_meta"])["episode_config"]["task"] == "sort"
            assert bool(demo["rewards"][-1] > 0) == bool(demo["macro"].attrs["success"])


@pytest.mark.sim
def test_robosuite_states_restore_the_episode(rs_file):
    from demos.verify import verify_robosuite

    report = verify_robosuite(rs_file)
    assert report.episodes == 3 and report.success_flags_equal == 1.0
    assert report.max_position_error_m < 1e-3


@pytest.mark.sim
@pytest.mark.parametrize("backend, suffix", [("maniskill", "h5"), ("robosuite", "hdf5")])
def test_a_five_cube_collection_replays_in_its_simulator(backend, suffix, tmp_path):
    from demos.summary import inspect_file
    from demos.verify import verify_maniskill, verify_robosuite

    spec = CollectionSpec("sort", backend, episodes=2, expert_fraction=0.5, suboptimal_fraction=0.5, seed=3,
                          num_cubes=5, initial_towers=True)
    out = str(tmp_path / f"sort5.{suffix}")
    collect(spec, out=out, progress=False)
    summary = inspect_file(out)
    assert summary["num_cubes"] == [5] and summary["initial_towers"]
    # ManiSkill's replay_trajectory by actions from the recorded env kwargs; robosuite's way: the model XML, every state
    report = verify_maniskill(out) if backend == "maniskill" else verify_robosuite(out)
    assert report.episodes == 2 and report.success_flags_equal == 1.0
    if backend == "robosuite":
        assert report.max_position_error_m < 1e-3
    else:  # into the other simulator: the same scene built there, the same macro-actions, the same outcomes
        crossed = str(tmp_path / "sort5.hdf5")
        assert cross_simulator(out, "robosuite", crossed, progress=False).extra["reproduced"] == 1.0
        assert inspect_file(crossed)["num_cubes"] == [5] and inspect_file(crossed)["initial_towers"]


# ---- conversion -------------------------------------------------------------------------------


@pytest.mark.sim
def test_native_to_dataset_round_trip(ms_file, rs_file, tmp_path):
    out = str(tmp_path / "both.h5")
    report = to_dataset([ms_file, rs_file], out)
    assert report.episodes == 7 and report.tasks == {"stack": 4, "sort": 3}
    data = load_dataset(out)
    originals = list(open_demo(ms_file).episodes()) + list(open_demo(rs_file).episodes())
    for i, (a, b) in enumerate(zip(originals, data.episodes())):
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.durations, b.durations)
        assert np.array_equal(a.primitive_success, b.primitive_success) and np.array_equal(a.rewards, b.rewards)
        assert np.array_equal(a.states, b.states) and np.array_equal(a.goal, data.goal[i])
        assert (a.task, a.quality, a.success, a.optimal_plan_length, a.seed, a.backend) == (
            b.task, b.quality, b.success, b.optimal_plan_length, b.seed, b.backend)
    # datasets merge with native files and with each other
    again = str(tmp_path / "again.h5")
    assert to_dataset([out, ms_file], again).episodes == 11
    assert open_demo(again).tasks == ["sort", "stack"]


@pytest.mark.sim
def test_cross_simulator_conversion(ms_file, tmp_path):
    out = str(tmp_path / "stack_in_robosuite.hdf5")
    report = cross_simulator(ms_file, "robosuite", out, count=2, progress=False)
    assert report.episodes == 2 and report.backend == "robosuite"
    source = list(open_demo(ms_file).episodes())[:2]
    converted = open_demo(out)
    for src, dst, meta in zip(source, converted.episodes(), converted.sources()):
        assert meta["backend"] == "maniskill" and meta["reproduced"] == (src.success == dst.success)
        assert dst.backend == "robosuite" and dst.quality == src.quality and dst.seed == src.seed
        n = min(src.length, dst.length)
        assert np.array_equal(src.actions[:n], dst.actions[:n])  # the same macro-actions, replayed
        assert np.allclose(src.states[0, 2:17], dst.states[0, 2:17], atol=1e-5)  # the same initial scene
    assert report.extra["reproduced"] == 1.0
    with pytest.raises(DemoFileError):
        cross_simulator(ms_file, "maniskill", str(tmp_path / "x.h5"))


@pytest.mark.sim
def test_merge_native(ms_file, tmp_path):
    out = str(tmp_path / "twice.h5")
    assert main(["convert", "merge", ms_file, ms_file, "--out", out]) == 0
    with open(native.json_path_of(out)) as f:
        episodes = json.load(f)["episodes"]
    assert [e["episode_id"] for e in episodes] == list(range(8))
    assert [e.actions.tolist() for e in open_demo(out).episodes()][4:] == [e.actions.tolist() for e in open_demo(ms_file).episodes()]


# ---- safe files -------------------------------------------------------------------------------


class _Crash(Exception):
    pass


@pytest.mark.sim
def test_resume_after_a_crash_gives_the_same_file(ms_file, tmp_path):
    out = str(tmp_path / "stack.h5")
    settings = {"kind": "collect", **MS_SPEC.settings()}
    seen = []

    def crash_after_two(rec):
        seen.append(rec.index)
        if len(seen) == 2:
            raise _Crash()

    with pytest.raises(_Crash):
        record_jobs("stack", "maniskill", MS_SPEC.jobs(), MS_SPEC.behaviour, MS_SPEC.seed, out, settings,
                    progress=False, on_episode=crash_after_two)
    assert not os.path.exists(out) and sorted(native.completed_parts(out + ".parts")) == [0, 1]
    with pytest.raises(DemoFileError, match="--resume"):
        collect(MS_SPEC, out=out, progress=False)
    other = CollectionSpec("stack", "maniskill", episodes=4, expert_fraction=0.25, suboptimal_fraction=0.25, seed=11)
    with pytest.raises(DemoFileError, match="seed"):
        collect(other, out=out, resume=True, progress=False)
    report = collect(MS_SPEC, out=out, resume=True, progress=False)
    assert report.recorded_now == 2 and report.episodes == 4 and not os.path.exists(out + ".parts")
    with h5py.File(out, "r") as a, h5py.File(ms_file, "r") as b:
        for i in range(4):
            for key in ("actions", "obs", "macro/states", "env_states/actors/cube_blue"):
                assert np.array_equal(a[f"traj_{i}/{key}"][:], b[f"traj_{i}/{key}"][:]), (i, key)


@pytest.mark.sim
def test_finalisation_is_atomic(ms_file, tmp_path, monkeypatch):
    parts = str(tmp_path / "parts")
    os.makedirs(parts)
    with h5py.File(ms_file, "r") as f:  # build two part files from the collected episodes
        for i in range(2):
            with h5py.File(native.part_path(parts, i), "w") as p:
                f.copy(f[f"traj_{i}"], p, name="native")
                f.copy(f[f"traj_{i}/macro"], p, name="macro")
                del p["native/macro"]
                p.attrs["native_meta"], p.attrs["source"] = json.dumps({"episode_seed": i}), json.dumps({})
    meta = {"env_info": open_demo(ms_file).env_info}
    out = str(tmp_path / "out.h5")
    original = native._items_from_parts

    def dies_on_the_second(paths):
        for k, item in enumerate(original(paths)):
            if k == 1:
                raise _Crash()
            yield item

    monkeypatch.setattr(native, "_items_from_parts", dies_on_the_second)
    with pytest.raises(_Crash):
        native.finalize("maniskill", out, [native.part_path(parts, i) for i in range(2)], meta, {})
    assert os.listdir(tmp_path) == ["parts"]  # no output, no temporary, parts untouched
    monkeypatch.setattr(native, "_items_from_parts", original)
    native.finalize("maniskill", out, [native.part_path(parts, i) for i in range(2)], meta, {})
    assert open_demo(out).num_episodes == 2 and os.path.exists(native.json_path_of(out))


# ---- bad input --------------------------------------------------------------------------------


def _bad_files(tmp_path, ms_file):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    truncated = tmp_path / "cut.h5"
    truncated.write_bytes(open(ms_file, "rb").read()[:4000])
    plain = tmp_path / "plain.h5"
    with h5py.File(plain, "w") as f:
        f.create_group("traj_0").create_dataset("actions", data=np.zeros((3, 7)))
    no_json = tmp_path / "lonely.h5"
    no_json.write_bytes(open(ms_file, "rb").read())
    return {"missing": str(tmp_path / "nope.h5"), "text": str(text), "truncated": str(truncated),
            "unannotated": str(plain), "no json": str(no_json)}


@pytest.mark.sim
def test_bad_input_is_one_line_and_writes_nothing(ms_file, tmp_path, capsys):
    for case, path in _bad_files(tmp_path, ms_file).items():
        for argv in (["inspect", path], ["convert", "dataset", path, "--out", str(tmp_path / "o.h5")]):
            assert main(argv) == 2, case
            err = capsys.readouterr().err.strip()
            assert err.count("\n") == 0 and "error" in err and "Traceback" not in err, (case, err)
        assert not os.path.exists(tmp_path / "o.h5")
    # a file of another task
    assert main(["convert", "dataset", ms_file, "--task", "sort", "--out", str(tmp_path / "o.h5")]) == 2
    assert "not sort" in capsys.readouterr().err and not os.path.exists(tmp_path / "o.h5")
    # an existing output is not replaced without --overwrite
    assert main(["collect", "--episodes", "1", "--out", ms_file]) == 2
    assert "--overwrite" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["collect", "--expert-fraction", "1.5"])


@pytest.mark.sim
def test_inspect_json(ms_file, capsys):
    assert main(["inspect", ms_file, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["format"] == "maniskill" and summary["tasks"] == ["stack"] and summary["episodes"] == 4
    assert summary["qualities"] == {"expert": 1, "suboptimal": 1, "random": 2}
    assert summary["success_by_quality"]["expert"] == 1.0 and summary["mean_macro_steps"] >= 4


@pytest.mark.sim
def test_two_workers_write_the_same_file(ms_file, tmp_path):
    spec = CollectionSpec("stack", "maniskill", episodes=2, expert_fraction=0.25, suboptimal_fraction=0.25, seed=10)
    one, two = str(tmp_path / "one.h5"), str(tmp_path / "two.h5")
    collect(spec, out=one, workers=1, progress=False)
    collect(spec, out=two, workers=2, progress=False)
    with h5py.File(one, "r") as a, h5py.File(two, "r") as b:
        for i in range(2):
            assert np.array_equal(a[f"traj_{i}/actions"][:], b[f"traj_{i}/actions"][:])
            assert np.array_equal(a[f"traj_{i}/macro/states"][:], b[f"traj_{i}/macro/states"][:])


@pytest.mark.sim
def test_an_episode_of_only_inapplicable_actions_still_replays(tmp_path):
    from demos.episodes import EpisodeJob
    from demos.verify import verify_maniskill

    # Episode 67 of `collect --task stack --seed 0` draws 16 inapplicable random macro-actions.
    out = str(tmp_path / "empty.h5")
    record_jobs("stack", "maniskill", [EpisodeJob(67, 67, "random")], Behaviour(), 0, out, {"kind": "test"}, progress=False)
    (episode,) = open_demo(out).episodes()
    assert episode.length == 16 and episode.durations.sum() == 0 and not episode.success
    with h5py.File(out, "r") as f:
        assert f["traj_0/actions"].shape[0] == 1  # one hold step: ManiSkill's tools skip empty trajectories
    report = verify_maniskill(out)
    assert report.episodes == 1 and report.success_flags_equal == 1.0
