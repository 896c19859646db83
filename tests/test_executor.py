"""The executor seam (policies.core.executor): the same results from this process, a local pool
and a Ray cluster, a lost Ray node's episodes rerun (none lost, none twice), clear errors."""

import math
import os
import sys

import h5py
import numpy as np
import pytest

from policies.cli import main
from policies.core.executor import WORKER_START_ENV, WORKER_STARTS, Executor, ExecutorNotAvailableError, executor_of


def test_executor_settings_are_checked():
    with pytest.raises(ValueError, match="local, ray"):
        Executor("dask")
    with pytest.raises(ValueError, match="positive"):
        Executor("local", 0)
    with pytest.raises(ValueError, match="--executor ray"):
        Executor("local", 2, address="ray://head:10001")
    assert executor_of(3) == Executor("local", 3) and executor_of(None).in_process
    assert not Executor("ray", 1).in_process  # one Ray worker still runs in Ray


def test_address_without_ray_is_a_usage_error(capsys):
    assert main(["collect", "--episodes", "1", "--address", "auto"]) == 2
    assert "--executor ray" in capsys.readouterr().err


def test_missing_ray_names_the_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(ExecutorNotAvailableError, match=r"\.\[ray\]"):
        list(Executor("ray").map(int, (), math.sqrt, [4.0]))
    out = tmp_path / "never.h5"
    assert main(["collect", "--episodes", "1", "--executor", "ray", "--out", str(out)]) == 2
    assert "pip install" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # refused before any output


@pytest.mark.parametrize("workers", [1, 2])
def test_local_results_and_errors(workers):
    # builtins travel by name: int() as the worker set-up, math.sqrt as the job
    ex = Executor("local", workers)
    assert sorted(ex.map(int, (), math.sqrt, [1.0, 4.0, 9.0])) == [1.0, 2.0, 3.0]
    assert ex.jobs_per_node == {"local": 3}
    with pytest.raises(ValueError, match="math domain error"):  # the job's own exception
        list(ex.map(int, (), math.sqrt, [1.0, -1.0]))


@pytest.mark.parametrize("start", WORKER_STARTS)
def test_workers_start_either_way_with_the_drivers_environment_of_the_moment(start, monkeypatch):
    """spawn (the commands') and forkserver (this suite's, conftest.py): each map's workers read the
    environment as it is when the map starts, though a fork server started by the first map holds
    the environment of then (spawned workers are new interpreters each map: one map shows them)."""
    monkeypatch.setenv(WORKER_START_ENV, start)
    ex = Executor("local", 2)
    for value in ("first",) if start == "spawn" else ("first", "second", None):
        if value is None:
            monkeypatch.delenv("DTHRL_TEST_MARK")
        else:
            monkeypatch.setenv("DTHRL_TEST_MARK", value)
        assert list(ex.map(int, (), os.getenv, ["DTHRL_TEST_MARK"] * 2)) == [value, value]
    monkeypatch.setenv(WORKER_START_ENV, "fork")  # SAPIEN and MuJoCo state must not be forked
    with pytest.raises(ValueError, match="spawn, forkserver"):
        list(ex.map(int, (), math.sqrt, [4.0]))


def _same_episodes(path_a: str, path_b: str) -> None:
    """Every dataset and attribute of every trajectory equal (the files are byte-identical too,
    but this names what differs)."""
    with h5py.File(path_a, "r") as a, h5py.File(path_b, "r") as b:
        assert sorted(a) == sorted(b) and dict(a.attrs) == dict(b.attrs)

        def compare(name, obj):
            other = b[name]
            assert dict(obj.attrs) == dict(other.attrs), name
            if isinstance(obj, h5py.Dataset):
                assert np.array_equal(obj[()], other[()]), name

        a.visititems(compare)


@pytest.mark.sim
@pytest.mark.slow
def test_two_node_ray_cluster_loses_nothing(tmp_path):
    """A 2-node Ray cluster on this machine: an evaluation spread over both nodes gives the
    in-process numbers; a collection whose second node is killed mid-run still holds every
    episode exactly once, identical to the one-process file."""
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install -e '.[ray]')")
    from ray.cluster_utils import Cluster

    from demos.collect import CollectionSpec, collect, record_jobs
    from policies.evaluation.runner import evaluate_checkpoint
    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    second = cluster.add_node(num_cpus=1)
    ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
    try:
        nodes = {n["NodeID"] for n in ray.nodes() if n["Alive"]}
        assert len(nodes) == 2

        on_ray = Executor("ray", 2)
        kwargs = dict(episodes=3, seeds=2, base_seed=4000, progress=False)
        spread = evaluate_checkpoint(SHIPPED_CHECKPOINT, "stack", workers=on_ray, **kwargs)
        here = evaluate_checkpoint(SHIPPED_CHECKPOINT, "stack", workers=1, **kwargs)
        drop = {"seconds", "episodes_per_second"}
        assert {k: v for k, v in spread.to_dict().items() if k not in drop} == \
               {k: v for k, v in here.to_dict().items() if k not in drop}
        assert sum(on_ray.jobs_per_node.values()) == 6 and len(on_ray.jobs_per_node) == 2, on_ray.jobs_per_node

        spec = CollectionSpec("stack", "maniskill", episodes=8, seed=20)
        reference = str(tmp_path / "reference.h5")
        collect(spec, out=reference, workers=1, progress=False)

        killed: dict = {}
        on_ray = Executor("ray", 2)

        def kill_second_node_once_it_has_worked(_episode):
            if not killed and len(on_ray.jobs_per_node) == 2:
                killed["done_before"] = sum(on_ray.jobs_per_node.values())
                cluster.remove_node(second, allow_graceful=False)

        settings = {"kind": "collect", **spec.settings()}
        out = str(tmp_path / "ray.h5")
        report = record_jobs(spec.task, spec.backend, spec.jobs(), spec.behaviour, spec.seed, out, settings,
                             workers=on_ray, progress=False, on_episode=kill_second_node_once_it_has_worked,
                             description=spec.describe())
        assert killed and killed["done_before"] < spec.episodes, "the node was not killed mid-run"
        assert report.episodes == spec.episodes and report.recorded_now == spec.episodes
        with h5py.File(out, "r") as f:
            assert sorted(f) == [f"traj_{i}" for i in range(spec.episodes)]
        _same_episodes(reference, out)
        assert open(reference, "rb").read() == open(out, "rb").read()
    finally:
        ray.shutdown()
        cluster.shutdown()
