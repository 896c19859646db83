"""The results pipeline (``dthrl results``) wired end to end at a tiny size, and the peer benchmark."""

import json

import pytest


@pytest.fixture(scope="module")
def tiny_dataset(tmp_path_factory):
    from demos.collect import CollectionSpec, collect
    from demos.convert import to_dataset

    folder = tmp_path_factory.mktemp("results_data")
    demo = str(folder / "stack.h5")
    collect(CollectionSpec("stack", episodes=2, expert_fraction=0.5, suboptimal_fraction=0.5, seed=3), out=demo, progress=False)
    data = str(folder / "data.h5")
    to_dataset([demo], data)
    return data


def test_results_pipeline_writes_tables_and_figures_and_reuses_finished_pieces(tiny_dataset, tmp_path, monkeypatch):
    from policies import evaluate, results, train

    plan = results.ResultsPlan(steps=4, eval_every=4, curve_episodes=1, episodes=1, seeds=1, workers=1, embed_dim=8)
    out = tmp_path / "docs" / "RESULTS.md"
    r = results.run_results(tiny_dataset, None, out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, bench=False,
                            progress=False)
    # three ManiSkill variants with a learning-curve point each, evaluated in ManiSkill; goal_pel also in robosuite
    assert sorted(r["runs"]) == ["maniskill_goal", "maniskill_goal_pel", "maniskill_goal_pel_no_relabel",
                                 "maniskill_goal_pel_no_task_embedding", "maniskill_rtg"]
    assert all([h["step"] for h in r["runs"][f"maniskill_{v}"]["history"]] == [4] for v in ("rtg", "goal", "goal_pel"))
    assert r["runs"]["maniskill_goal_pel_no_relabel"]["train_config"]["relabel"] is False
    assert r["runs"]["maniskill_goal_pel_no_task_embedding"]["train_config"]["task_embedding"] is False
    assert sorted({(e["run"], e["backend"]) for e in r["evaluations"]}) == [
        ("maniskill_goal", "maniskill"), ("maniskill_goal_pel", "maniskill"), ("maniskill_goal_pel", "robosuite"),
        ("maniskill_goal_pel_no_relabel", "maniskill"), ("maniskill_goal_pel_no_task_embedding", "maniskill"),
        ("maniskill_rtg", "maniskill")]
    text = out.read_text()
    for line in ("| `rtg` | stack |", "| `goal_pel` | sort |", "| ManiSkill | robosuite | stack |",
                 "| `goal_pel` without hindsight relabelling | sort |", "| `goal_pel` without the task embedding | stack |",
                 "figures/learning_curves.png", "not installed"):
        assert line in text
    assert (tmp_path / "docs" / "figures" / "learning_curves.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "runs" / "results.json").read_text())
    assert len(saved["evaluations"]) == 12 and saved["evaluations"][0]["report"]["episodes"] == 1

    # a second run trains and evaluates nothing again ...
    def refuse(*args, **kwargs):
        raise AssertionError("should have been cached")

    monkeypatch.setattr(train, "train", refuse)
    monkeypatch.setattr(evaluate, "evaluate_checkpoint", refuse)
    again = results.run_results(tiny_dataset, None, out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan,
                                bench=False, progress=False)
    assert [e["report"] for e in again["evaluations"]] == [e["report"] for e in r["evaluations"]]
    # ... but other evaluation settings are not served from the cache
    plan.seeds = 2
    with pytest.raises(AssertionError, match="cached"):
        results.run_results(tiny_dataset, None, out=str(out), runs_dir=str(tmp_path / "runs"), plan=plan, bench=False,
                            progress=False)


def test_a_finished_training_run_is_not_repeated(tiny_dataset, tmp_path, monkeypatch):
    from policies import results, train

    plan = results.ResultsPlan(steps=2, eval_every=2, curve_episodes=1, embed_dim=8)
    spec = results.RunSpec("maniskill_goal", "maniskill", "goal", curve=False)
    first = results._train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False)
    assert first["steps"] == 2
    monkeypatch.setattr(train, "train", lambda *a, **k: (_ for _ in ()).throw(AssertionError("retrained")))
    assert results._train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False) == first
    plan.steps = 3  # longer training continues the run
    with pytest.raises(AssertionError, match="retrained"):
        results._train_run(spec, tiny_dataset, plan, str(tmp_path / "run"), progress=False)


def test_model_bench_needs_the_peer_and_says_how_to_install_it(tiny_dataset, monkeypatch):
    from policies import model_bench

    monkeypatch.setattr(model_bench, "peer_version", lambda: None)
    with pytest.raises(ValueError, match=r"pip install -e '.\[peer\]'"):
        model_bench.run_model_bench(tiny_dataset)


def test_model_bench_against_the_peer(tiny_dataset):
    pytest.importorskip("transformers")
    from policies.model_bench import BenchSettings, format_model_bench, run_model_bench

    r = run_model_bench(tiny_dataset, BenchSettings(embed_dim=16, heads=2, layers=1, batch_size=4, train_steps=3,
                                                   warmup=1, context=2, decisions=5), progress=False)
    assert set(r["models"]) == {"ours_rtg", "ours_goal_pel", "peer", "peer_gpt2_dropout"}
    for m in r["models"].values():
        assert m["train"]["tokens_per_second"] > 0 and m["latency"]["median_ms"] > 0 and m["throughput_vs_peer"] > 0
    assert r["models"]["peer"]["throughput_vs_peer"] == 1.0
    # ours computes fewer positions for the same episodes (packed rows), the peer pads every row
    assert r["models"]["ours_rtg"]["positions_per_batch"] < r["models"]["peer"]["positions_per_batch"]
    assert "peer" in format_model_bench(r)


def test_eval_writes_videos_of_the_evaluated_episodes(tmp_path, capsys):
    import imageio.v2 as imageio

    from policies.cli import main

    assert main(["eval", "--task", "stack", "--episodes", "1", "--seeds", "1", "--json", "--no-progress",
                 "--video", str(tmp_path), "--video-episodes", "1"]) == 0
    report = json.loads(capsys.readouterr().out)
    videos = sorted(tmp_path.glob("*.mp4"))
    assert [v.name for v in videos] == [f"stack_maniskill_seed100000_{'success' if report['success_rate_mean'] else 'failure'}.mp4"]
    reader = imageio.get_reader(str(videos[0]))
    frames = reader.count_frames()
    assert frames > 20 and reader.get_data(0).shape == (512, 512, 3)
