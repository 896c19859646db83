"""The expert and the command line: the symbolic optimal plan against what the expert executes."""

import json

import pytest

from policies.cli import main
from policies.core.expert import run_expert


@pytest.mark.sim
@pytest.mark.parametrize("task", ["stack", "sort"])
def test_expert_matches_the_optimal_plan(task):
    report, records = run_expert(task, "maniskill", episodes=3, seed=100, progress=False)
    assert report.success_rate == 1.0, report.failures
    for r in records:
        assert r.success and r.macro_steps == r.optimal_steps
        assert len(r.durations) == r.macro_steps and all(d > 0 for d in r.durations)
    assert report.mean_macro_steps == report.mean_optimal_steps


@pytest.mark.sim
def test_cli_expert_json(capsys):
    assert main(["expert", "--task", "sort", "--episodes", "1", "--seed", "3", "--json", "--no-progress"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"success_rate", "mean_macro_steps", "mean_optimal_steps", "episodes", "failures"} <= set(out)
    assert out["episodes"] == 1


@pytest.mark.parametrize("argv", [["expert", "--episodes", "0"], ["expert", "--backend", "pybullet"], ["expert", "--task", "juggle"]])
def test_cli_bad_input(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


@pytest.mark.sim
def test_bench_reports_every_figure():
    from policies.experiments.bench import format_bench, run_bench

    result = run_bench(steps=20, expert_episodes=1, repeats=1, progress=False, full=True, eval_episodes=1)
    for mode in ("pd_joint_delta_pos", "pd_ee_pose", "pd_joint_pos"):
        table = result["maniskill"][mode]
        assert table["StackCube-v1"] > 0 and table["StackCubeSequence-v1/native_ratio"] > 0
        assert table["StackCubeSequence-v1@6/native_ratio"] > 0
    assert result["robosuite"]["joint_position_absolute"]["StackCubeSequence@6/native_ratio"] > 0
    assert set(result["robosuite"]) == {"osc_pose_delta", "osc_pose_absolute", "joint_position_absolute"}
    for backend in ("maniskill", "robosuite"):
        for task in ("stack", "sort"):
            entry = result["expert"][backend][task]
            for path in ("ee_pose", "joint"):
                e = entry[path]
                # the share is the rates' ratio; not bounded by 1: the raw rate here is 20 noisy steps
                raw = result["raw_physics"][backend][task]
                assert e["episodes"] == 1 and e["raw_physics_share"] == e["control_steps_per_second"] / raw > 0
            assert entry["speedup"] == entry["joint"]["episodes_per_second"] / entry["ee_pose"]["episodes_per_second"]
        assert result["raw_physics"][backend]["stack"] > 0
        for scene in ("stack@3", "stack@6"):  # the expert on both inner loops, at 3 cubes and the largest
            entry = result["inner_loop"][backend][scene]
            for loop in ("lean", "legacy"):
                e = entry[loop]
                assert e["episodes"] == 1, entry
                assert e["raw_physics_share"] == e["control_steps_per_second"] / entry["raw_physics"]
                assert 0 < e["physics_time_share"] < 1
            assert entry["lean"]["success_rate"] == entry["legacy"]["success_rate"], entry  # the same physics
            assert entry["speedup"] == entry["lean"]["control_steps_per_second"] / entry["legacy"]["control_steps_per_second"]
    for task in ("stack", "sort"):
        entry = result["eval_inner_loop"][task]
        assert entry["lean"]["episodes"] == entry["legacy"]["episodes"] == 1
        assert entry["lean"]["success_rate"] == entry["legacy"]["success_rate"]  # the same physics, the same episodes
    for scene in ("N=3", "N=10"):  # the rearrangement expert at the family's smallest and largest scene
        entry = result["rearrange"][scene]
        e = entry["true"]
        assert e["episodes"] == 1 and e["raw_physics_share"] == e["control_steps_per_second"] / entry["raw_physics"] > 0
    text = format_bench(result)
    assert result["min_native_ratio"] > 0 and "speedup" in text and "lean vs legacy inner loop" in text
    assert "rearrangement (DTHRL-Rearrange-v0)" in text


@pytest.mark.sim
def test_bench_by_default_measures_the_joint_path_at_three_cubes_only():
    from policies.experiments.bench import format_bench, run_bench

    result = run_bench(steps=10, expert_episodes=1, repeats=2, progress=False, eval_episodes=1)
    assert list(result["maniskill"]) == ["pd_joint_pos"] and list(result["robosuite"]) == ["joint_position_absolute"]
    assert not any("@" in name for name in result["maniskill"]["pd_joint_pos"])  # no larger scenes
    assert result["expert"]["maniskill"]["stack"]["joint"]["episodes"] == 1  # the expert once per path, not per repeat
    assert "1 rounds" in format_bench(result) and result["min_expert_speedup_robosuite"] > 0


@pytest.mark.sim
def test_a_worker_that_cannot_start_fails_the_run_instead_of_hanging(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_text("x")
    with pytest.raises(ValueError, match="weights-only"):
        run_expert("stack", "maniskill", episodes=2, workers=2, progress=False, approach=str(bad))
