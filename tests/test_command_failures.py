"""Commands that fail do so fast, in one line, and leave nothing behind: an unreachable Ray
address, a missing or unreadable training dataset."""

import contextlib
import json
import time

import pytest

from policies.cli import main
from policies.cli.common import no_empty_folder_left_on_failure
from policies.core.executor import Executor, ExecutorNotAvailableError, ray_host_and_port

UNREACHABLE = "127.0.0.1:1"  # nothing listens on port 1


def test_ray_addresses_are_read_as_ray_reads_them():
    assert ray_host_and_port("10.0.0.5:6379") == ("10.0.0.5", 6379)
    assert ray_host_and_port("ray://head") == ("head", 10001) and ray_host_and_port("ray://head:123") == ("head", 123)
    assert ray_host_and_port("[::1]:6379") == ("::1", 6379)
    assert all(ray_host_and_port(a) is None for a in ("auto", "local", "ray://", "head"))


def test_unreachable_ray_address_fails_at_once():
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    start = time.perf_counter()
    with pytest.raises(ExecutorNotAvailableError, match=UNREACHABLE):
        Executor("ray", address=UNREACHABLE).require()
    assert time.perf_counter() - start < 30


def test_eval_on_an_unreachable_ray_cluster_says_so_in_one_line(monkeypatch, capfd):
    pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    # Token authentication off, as on a cluster started that way: Ray then retries the address for
    # minutes instead of failing on the missing token first. In this process (a fresh one loads torch
    # again, seconds); capfd: what Ray itself might write to the file descriptors counts too.
    monkeypatch.setenv("RAY_AUTH_MODE", "disabled")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    capfd.readouterr()
    start = time.perf_counter()
    status = main(["eval", "--executor", "ray", "--address", UNREACHABLE, "--backend", "symbolic", "--task", "stack",
                   "--episodes", "1", "--seeds", "1", "--no-progress"])
    assert time.perf_counter() - start < 30
    out, err = capfd.readouterr()
    lines = err.strip().splitlines()
    assert status == 2 and len(lines) == 1 and UNREACHABLE in lines[0], err
    assert out == ""


def test_train_with_a_missing_dataset_creates_nothing(tmp_path, capsys):
    out = tmp_path / "runs" / "goal_pel"
    assert main(["train", "--dataset", str(tmp_path / "missing.h5"), "--out", str(out), "--steps", "1",
                 "--no-progress"]) == 2
    assert "missing.h5" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_train_that_fails_after_making_its_folder_removes_it(tmp_path):
    bad = tmp_path / "bad.h5"
    bad.write_text("not HDF5")
    out = tmp_path / "runs" / "goal_pel"
    with contextlib.suppress(OSError):  # the reader's error: a one-line refusal (2) or an OSError
        main(["train", "--dataset", str(bad), "--out", str(out), "--steps", "1", "--no-progress"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.h5"]


def test_only_the_empty_folders_the_command_made_are_removed(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    out = runs / "a" / "b"
    with pytest.raises(RuntimeError), no_empty_folder_left_on_failure(str(out)):
        out.mkdir(parents=True)
        raise RuntimeError
    assert runs.is_dir() and list(runs.iterdir()) == []  # "runs" was there before
    with pytest.raises(RuntimeError), no_empty_folder_left_on_failure(str(out)):
        out.mkdir(parents=True)
        (out / "history.jsonl").write_text("{}\n")
        raise RuntimeError
    assert (out / "history.jsonl").is_file()  # what a failed run wrote stays (for --resume)
    with no_empty_folder_left_on_failure(str(runs / "c")):
        (runs / "c").mkdir()
    assert (runs / "c").is_dir()  # success keeps its folder, empty or not


def test_a_fixed_size_checkpoint_at_another_size_is_refused_before_any_simulator(monkeypatch, capsys):
    import gymnasium

    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT

    def no_simulator(*args, **kwargs):
        raise AssertionError("a simulator was started")

    monkeypatch.setattr(gymnasium, "make", no_simulator)
    for workers in ("1", "2"):  # in this process, and before any worker starts
        assert main(["eval", "--checkpoint", SHIPPED_CHECKPOINT, "--task", "stack", "--backend", "symbolic",
                     "--num-cubes", "6", "--episodes", "1", "--seeds", "1", "--workers", workers, "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and "mtgc_dt_goal_pel.pt is a fixed-size model: it reads scenes of 3 cubes, not 6" in err
        assert "--checkpoint objects (the shipped object-centric MTGC-DT" in err  # the one that can


def test_the_shipped_object_checkpoint_acts_by_name_in_scenes_of_three_to_six_cubes(capsys):
    for task, sizes in (("stack", (3, 4, 5, 6)), ("sort", (3, 5))):
        for n in sizes:
            assert main(["eval", "--checkpoint", "objects", "--task", task, "--backend", "symbolic", "--num-cubes", str(n),
                         "--episodes", "2", "--seeds", "1", "--seed", "900000", "--json", "--no-progress"]) == 0
            report = json.loads(capsys.readouterr().out)
            assert report["episodes"] == 2 and report["success_rate_mean"] > 0  # it reads the scene: it gets somewhere


def test_a_shipped_name_whose_file_is_missing_is_refused_in_one_line(monkeypatch, capsys):
    import policies.checkpoints as shipped

    monkeypatch.setitem(shipped.SHIPPED_POLICIES, "objects", ("no_such_file.pt", "gone"))
    assert main(["eval", "--checkpoint", "objects", "--task", "stack", "--backend", "symbolic", "--episodes", "1",
                 "--seeds", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "the shipped checkpoint 'objects' (no_such_file.pt) is not in this install" in err
    assert shipped.policy_checkpoint("runs/some/ckpt.pt") == "runs/some/ckpt.pt"  # a path stays a path


@pytest.mark.parametrize("old, new", [(["train-bc", "--dataset", "d.h5"], "dthrl train --method bc"),
                                      (["train-hac", "--mode", "offline"], "dthrl train --method hac_online|hac_offline"),
                                      (["--import", "json", "results", "--store-only"], "dthrl reproduce"),
                                      (["export-approach", "a.zip", "--out", "a.pt"], "dthrl export approach"),
                                      (["compare", "--contenders", "bc"],
                                       "dthrl reproduce --sections main-comparison,settings-with-headroom"),
                                      (["generalize", "--no-robosuite"], "dthrl reproduce --sections generalization")])
def test_an_old_command_name_says_which_command_replaced_it(capsys, old, new):
    assert main(old) == 2
    out = capsys.readouterr()
    assert out.err == f"dthrl: error: there is no command {old[2 if old[0] == '--import' else 0]!r}; did you mean `{new}`?\n"
    assert out.out == ""


def test_export_names_its_kind():
    """``dthrl export CKPT`` (before the kinds) is no longer read as ``export checkpoint CKPT``."""
    with pytest.raises(SystemExit) as caught:
        main(["export", "ckpt.pt", "--out", "small.pt"])
    assert caught.value.code == 2
