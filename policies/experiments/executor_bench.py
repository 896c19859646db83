"""``dthrl bench-executor``: collection throughput on each executor, and what a Ray task costs.

    dthrl bench-executor [--task stack] [--episodes 40] [--json] [--figure F.png]

One mixed-quality collection (``dthrl collect``'s defaults, seeds 0 .. episodes - 1) is recorded
four times into a temporary folder: in this process, on a local pool of 2 processes, and on a
local Ray cluster with 1 and with 2 tasks in flight. Each figure is episodes per second of wall
time for the whole command's work (worker start, simulator set-up, episodes, the assembled file).
A fresh local Ray cluster is started before each Ray run, its start reported on its own (the time
to bring a cluster up, not a per-command cost), so every run starts its own workers and
simulators. The files are checked to be byte-identical. Ray's own cost per task is measured
apart, on jobs that do nothing (``abs`` of a number), with 2 in flight.
"""

from __future__ import annotations

import os
import tempfile
import time

from policies.core.executor import Executor
from policies.data.dataset import file_sha256

EXECUTOR_RUNS = (("local", 1), ("local", 2), ("ray", 1), ("ray", 2))
"""(executor, workers) of the timed collections, in this order."""


def run_executor_bench(task: str = "stack", episodes: int = 40, empty_jobs: int = 500, progress: bool = True) -> dict:
    """The figures of the module docstring, as a dict (``runs``: one entry per
    :data:`EXECUTOR_RUNS`; ``ray_start_s``; ``ray_task_overhead_ms``)."""
    import ray

    from demos.collect import CollectionSpec, collect
    from policies.experiments.records import machine_description

    spec = CollectionSpec(task, "maniskill", episodes=episodes)
    runs, hashes, ray_starts = [], set(), []

    def start_ray() -> None:
        t = time.perf_counter()
        ray.init(include_dashboard=False, log_to_driver=False, configure_logging=False)
        ray_starts.append(time.perf_counter() - t)

    with tempfile.TemporaryDirectory() as tmp:
        for kind, workers in EXECUTOR_RUNS:
            out = os.path.join(tmp, f"{kind}{workers}.h5")
            if kind == "ray":
                start_ray()  # a fresh cluster each time: no worker keeps a simulator from the run before
            try:
                t = time.perf_counter()
                report = collect(spec, out=out, workers=Executor(kind, workers), progress=progress)
                seconds = time.perf_counter() - t
            finally:
                if kind == "ray":
                    ray.shutdown()
            hashes.add(file_sha256(out))
            runs.append({"executor": kind, "workers": workers, "seconds": seconds,
                         "episodes_per_second": report.episodes / seconds})
    start_ray()
    try:
        overhead = Executor("ray", 2)
        list(overhead.map(int, (), abs, range(20)))  # workers started
        t = time.perf_counter()
        list(overhead.map(int, (), abs, range(empty_jobs)))
        per_task_ms = 1000 * (time.perf_counter() - t) / empty_jobs
    finally:
        ray.shutdown()
    base = runs[0]["episodes_per_second"]
    for r in runs:
        r["speedup"] = r["episodes_per_second"] / base
    return {"task": task, "episodes": episodes, "machine": machine_description(), "cpus": os.cpu_count(),
            "identical_files": len(hashes) == 1, "ray_start_s": sum(ray_starts) / len(ray_starts), "ray_task_overhead_ms": per_task_ms,
            "ray_version": ray.__version__, "runs": runs}


def format_executor_bench(result: dict) -> str:
    lines = [f"collection of {result['episodes']} {result['task']} episodes (ManiSkill) on {result['machine']}:",
             "| executor | workers | wall s | episodes/s | vs this process |", "|---|---|---|---|---|"]
    for r in result["runs"]:
        where = "this process" if r["executor"] == "local" and r["workers"] == 1 else r["executor"]
        lines.append(f"| {where} | {r['workers']} | {r['seconds']:.1f} | {r['episodes_per_second']:.2f} | "
                     f"{r['speedup']:.2f}x |")
    lines.append(f"files byte-identical across executors: {'yes' if result['identical_files'] else 'NO'}")
    lines.append(f"Ray {result['ray_version']}: local cluster start {result['ray_start_s']:.1f} s (mean; not in the walls above); "
                 f"{result['ray_task_overhead_ms']:.2f} ms per empty task, 2 in flight")
    return "\n".join(lines)


def plot_executor_bench(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = ["this process" if r["executor"] == "local" and r["workers"] == 1
              else f"{r['executor']}, {r['workers']} worker{'s' if r['workers'] > 1 else ''}" for r in result["runs"]]
    fig, ax = plt.subplots(figsize=(6, 3.2))
    bars = ax.bar(labels, [r["episodes_per_second"] for r in result["runs"]], color=["0.6", "0.4", "C0", "C1"])
    ax.bar_label(bars, fmt="%.2f")
    ax.set_ylim(0, 1.15 * max(r["episodes_per_second"] for r in result["runs"]))
    ax.set_ylabel("episodes / s")
    ax.set_title(f"collection, {result['episodes']} {result['task']} episodes, {result['cpus']} CPUs", fontsize=10)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)

