"""How a missing piece is made here: a dataset collected and converted (or cut from others), a run
trained alone or side by side, a checkpoint evaluated, the planner run. The simulator-facing functions
are looked up at call time, so a test can replace them."""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import time
from dataclasses import asdict
from typing import Callable, Optional

from experiments.plan import TASK_ORDER, DataSpec, ResultsPlan, RunSpec, demo_path, run_config
from experiments.settings import EvalSetting
from policies.experiments.records import episode_columns, write_atomically
from policies.methods import get_method
from policies.methods.checkpoint import file_sha256, weights_sha256


def write_json(path: str, data) -> None:
    write_atomically(path, json.dumps(data, indent=1))


# ---- datasets ------------------------------------------------------------------------------------

def collection_spec(spec: DataSpec, task: str, plan: ResultsPlan, num_cubes: int = 3):
    from demos.collect import CollectionSpec

    return CollectionSpec(task, spec.backend, episodes=plan.demo_episodes, expert_fraction=spec.expert_fraction,
                          noise=spec.noise, seed=0, failure_rate=spec.failure_rate, num_cubes=num_cubes)


def _check_demo_file(path: str, wanted) -> None:
    import h5py

    with h5py.File(path, "r") as f:
        recorded = json.loads(f.attrs["dthrl"]) if "dthrl" in f.attrs else {}
    defaults = asdict(type(wanted)(wanted.task))  # a setting recorded before it existed had its default
    differ = sorted(k for k, v in asdict(wanted).items() if recorded.get(k, defaults[k]) != v)
    if differ:
        raise ValueError(f"{path} was recorded with other settings ({', '.join(differ)}); move it away to collect "
                         "the demonstrations this run needs")


def ensure_dataset(spec: DataSpec, plan: ResultsPlan, data_dir: str, progress: bool,
                   sources: Optional[dict] = None, members: tuple = ()) -> str:
    """The training dataset of ``spec`` (path), collecting and converting only what is missing; a
    subset is cut from ``sources[spec.source]``, a union converts its ``members``' demonstrations together."""
    from demos.convert import to_dataset

    out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
    if spec.source:
        from policies.data.subsets import write_subset

        source = (sources or {})[spec.source]
        if not os.path.exists(out) or os.path.getmtime(out) < os.path.getmtime(source):
            write_subset(source, out, per_task=spec.per_task, goals=spec.goals)
        return out
    demos = [d for member in (members or (spec,)) for d in _demo_files(member, plan, data_dir, progress)]
    if not os.path.exists(out) or os.path.getmtime(out) < max(os.path.getmtime(d) for d in demos):
        to_dataset(demos, out, overwrite=True, layout=spec.layout)
    return out


def _demo_files(spec: DataSpec, plan: ResultsPlan, data_dir: str, progress: bool) -> list[str]:
    from demos.collect import collect

    demos = []
    for num_cubes in spec.sizes:
        for task in TASK_ORDER:
            path, wanted = demo_path(spec, task, data_dir, num_cubes), collection_spec(spec, task, plan, num_cubes)
            if os.path.exists(path):
                _check_demo_file(path, wanted)
            else:
                os.makedirs(os.path.dirname(path), exist_ok=True)
                collect(wanted, out=path, workers=plan.fan_out(), resume=True, progress=progress)
            demos.append(path)
    return demos


def dataset_contents(path: str, sha: str) -> dict:
    from policies.data.dataset import load_dataset

    d = load_dataset(path)
    return {"sha256": sha, "episodes": len(d), "macro_steps": int(d.length.sum()),
            "expert_share": float((d.quality == 0).mean()), "success_rate": float(d.success.mean())}


def with_earlier_builds(contents: dict, record: Optional[dict]) -> dict:
    """A dataset record's data for a new build, keeping in ``earlier`` the builds of ``record`` (the
    one it replaces, whose file held other bytes): each one's SHA-256, contents and where and when made."""
    if record is None:
        return {**contents, "earlier": []}
    data, made = record["data"], record["provenance"]
    last = {**{k: v for k, v in data.items() if k != "earlier"},
            **{k: made[k] for k in ("cpu", "cores", "created", "commit")}}
    return {**contents, "earlier": data.get("earlier", []) + [last]}


# ---- training ------------------------------------------------------------------------------------

def train_run(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, progress: bool) -> dict:
    """Train ``spec`` into ``folder``, or return the summary of the same run finished before."""
    from policies.evaluation.runner import learning_curve_evaluator

    method = get_method(spec.method)
    cfg = run_config(spec, plan)
    summary_path = os.path.join(folder, "summary.json")
    if os.path.exists(summary_path) and os.path.exists(os.path.join(folder, "ckpt.pt")):
        with open(summary_path) as f:
            summary = json.load(f)
        recorded = asdict(method.recorded_config(summary.get("config", {})))  # a setting added since: what it was
        if (recorded == asdict(cfg) and summary["dataset"] == dataset
                and summary.get("train_backend", "") == spec.train_backend):
            return summary  # finished before: keep its figures (and its training time)
    evaluate_fn = learning_curve_evaluator("maniskill", plan.curve_episodes) if spec.curve else None
    start = time.perf_counter()
    try:
        backend = {"backend": spec.train_backend} if spec.train_backend else {}
        extra = method.train(cfg, folder, dataset, resume=True, progress=progress,
                             evaluate_fn=evaluate_fn, **backend)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    return _write_summary(spec, cfg, dataset, extra, time.perf_counter() - start, folder)


def _write_summary(spec: RunSpec, cfg, dataset: Optional[str], extra: dict, seconds: float, folder: str) -> dict:
    extra = dict(extra)
    extra.setdefault("history", [])
    if "seconds" in extra:  # the method's own training time (HAC: without its learning-curve episodes)
        extra["train_seconds"] = extra.pop("seconds")
    summary = {**extra, "name": spec.name, "method": spec.method, "variant": spec.variant, "dataset": dataset,
               "train_backend": spec.train_backend,
               "dataset_backend": spec.backend, "seconds": seconds, "config": asdict(cfg)}
    write_json(os.path.join(folder, "summary.json"), summary)
    return summary


def _train_alone(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, threads: int) -> dict:
    import torch

    torch.set_num_threads(threads)
    return train_run(spec, dataset, plan, folder, progress=False)


def train_side_by_side(specs: list[RunSpec], datasets: dict, plan: ResultsPlan, folder_of: Callable[[str], str],
                       progress: bool, finished: Callable[[RunSpec], object]) -> None:
    """Train ``specs`` into ``folder_of(name)``, ``plan.train_processes`` at a time, each process an
    equal share of the cores' torch threads (1.56x one after the other for the fixed MTGC-DT on 2 cores:
    docs/mtgc_dt.md); ``finished(spec)`` as each ends. Each summary notes ``side_by_side`` (the compute
    estimate divides by it); a failure is raised once the others finished."""
    processes = min(plan.train_processes, len(specs))
    threads = max(1, (os.cpu_count() or 1) // processes)
    if progress:
        print(f"[reproduce] training {len(specs)} runs side by side, {processes} at a time, {threads} torch "
              f"thread{'s' if threads > 1 else ''} each: {', '.join(s.name for s in specs)}", flush=True)
    with concurrent.futures.ProcessPoolExecutor(processes, mp_context=multiprocessing.get_context("spawn")) as pool:
        jobs = {pool.submit(_train_alone, s, datasets.get(s.dataset), plan, folder_of(s.name), threads): s
                for s in specs}
        failures = []
        for job in concurrent.futures.as_completed(jobs):
            if job.exception() is not None:
                failures.append(job.exception())
                continue
            path = os.path.join(folder_of(jobs[job].name), "summary.json")
            with open(path) as f:
                summary = json.load(f)
            write_json(path, {**summary, "side_by_side": processes})
            finished(jobs[job])
    if failures:
        raise failures[0]


def trained_record_data(summary: dict, checkpoint: str, dataset_sha256: Optional[str]) -> dict:
    return {"summary": summary, "checkpoint_sha256": file_sha256(checkpoint), "weights_sha256": weights_sha256(checkpoint),
            "dataset_sha256": dataset_sha256}


# ---- evaluation ----------------------------------------------------------------------------------

def evaluate_cell(checkpoint: str, task: str, backend: str, setting: EvalSetting, plan: ResultsPlan,
                  size: tuple[int, int, int], progress: bool) -> dict:
    """An eval record's data: ``checkpoint`` on ``task`` in ``backend`` at ``setting`` on ``size``."""
    from policies.evaluation.runner import evaluate_checkpoint

    seeds, episodes, base_seed = size
    start = time.perf_counter()
    report = evaluate_checkpoint(checkpoint, task, backend, episodes=episodes, seeds=seeds, base_seed=base_seed,
                                 workers=plan.fan_out(seeds * episodes), progress=progress,
                                 temperature=setting.temperature, goals=setting.goals,
                                 controller_kwargs=setting.controller_kwargs(),
                                 skip_refused=setting.decoding == "skip_refused")
    return {"episodes": episode_columns(report.runs), "seconds": time.perf_counter() - start,
            "checkpoint_sha256": file_sha256(checkpoint), "weights_sha256": weights_sha256(checkpoint)}


def run_planner(task: str, setting: EvalSetting, plan: ResultsPlan, size: tuple[int, int, int], progress: bool) -> dict:
    """A planner record's data: the BFS expert in ManiSkill on ``setting``'s episodes of ``size``."""
    from policies.core.expert import run_expert
    from policies.evaluation.runner import episode_seeds

    count, episodes, base = size
    seeds = [s for run in episode_seeds(task, count, episodes, base, setting.goals) for s in run]
    report, episodes_run = run_expert(task, "maniskill", seeds=seeds, progress=progress,
                                      workers=plan.fan_out(len(seeds)), **setting.controller_kwargs())
    columns = {c: [getattr(e, c) for e in episodes_run]
               for c in ("seed", "success", "macro_steps", "optimal_steps", "low_level_steps", "failure")}
    return {"report": report.to_dict(), "episodes": columns}


# ---- the long-horizon study (issue 51): each piece through `dthrl`'s own parser and calls ---------
