"""The reproduce pipeline (``run_reproduce``; its steps: the package docstring): collect the data,
train the runs, evaluate them, run the peer benchmark, then write the figures and RESULTS.md.

Every piece is cached under the runs folder: a dataset is collected and converted only where
missing, a training run is reused only for the same config and dataset (``train_run``), an
evaluation only for the same checkpoint bytes and settings. The simulator-facing functions
(``demos.collect.collect``, ``policies.evaluation.runner.evaluate_checkpoint``, each method's
``train``) are looked up at call time, so a test can replace them."""

from __future__ import annotations

import datetime
import json
import os
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Optional

from policies.experiments.reproduce.figures import (
    plot_comparison,
    plot_dthrl_vs_hac,
    plot_generalization,
    plot_headroom,
    plot_learning_curves,
    plot_robustness,
    plot_seeded_curves,
)
from policies.experiments.reproduce.generalization import generalization_datasets, run_generalization
from policies.experiments.reproduce.plan import (
    EVAL_OPTIONS,
    TASK_ORDER,
    DataSpec,
    ResultsPlan,
    RunSpec,
    demo_path,
    headroom_settings,
    plan_datasets,
    plan_evaluations,
    plan_runs,
    run_config,
)
from policies.experiments.reproduce.report import (
    machine_description,
    software_description,
    write_comparison_markdown,
    write_generalization_markdown,
    write_markdown,
)
from policies.experiments.reproduce.seeded import (
    OURS,
    run_hac_online,
    run_headroom_setting,
    run_seeded_comparison,
    run_seeded_curves,
)
from policies.methods import get_method
from policies.methods.checkpoint import file_sha256

SAMPLED_SETTINGS = {"seeded_sampled": 1.0}
"""Evaluation settings whose actions are sampled at this temperature (the others are greedy)."""


# ---- data ----------------------------------------------------------------------------------------

def _collection(spec: DataSpec, task: str, plan: ResultsPlan, num_cubes: int = 3):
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
                   sources: Optional[dict] = None) -> str:
    """The training dataset of ``spec`` (path), collecting and converting only what is missing; a
    subset (``spec.source``) is cut from the dataset ``sources[spec.source]``."""
    from demos.collect import collect
    from demos.convert import to_dataset

    if spec.source:
        from policies.data.subsets import write_subset

        source = (sources or {})[spec.source]
        out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
        if not os.path.exists(out) or os.path.getmtime(out) < os.path.getmtime(source):
            write_subset(source, out, per_task=spec.per_task, goals=spec.goals)
        return out
    demos = []
    for num_cubes in spec.sizes:
        for task in TASK_ORDER:
            path, wanted = demo_path(spec, task, data_dir, num_cubes), _collection(spec, task, plan, num_cubes)
            if os.path.exists(path):
                _check_demo_file(path, wanted)
            else:
                os.makedirs(os.path.dirname(path), exist_ok=True)
                collect(wanted, out=path, workers=plan.fan_out(), resume=True, progress=progress)
            demos.append(path)
    out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
    if not os.path.exists(out) or os.path.getmtime(out) < max(os.path.getmtime(d) for d in demos):
        to_dataset(demos, out, overwrite=True, layout=spec.layout)
    return out


# ---- training and evaluation ---------------------------------------------------------------------

def train_run(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, progress: bool) -> dict:
    """Train ``spec`` into ``folder`` (``ckpt.pt``, ``summary.json``), or return the summary of the
    same run finished before."""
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
    extra = dict(extra)
    extra.setdefault("history", [])
    if "seconds" in extra:  # the method's own training time (HAC: without its learning-curve episodes)
        extra["train_seconds"] = extra.pop("seconds")
    summary = {**extra, "name": spec.name, "method": spec.method, "variant": spec.variant, "dataset": dataset,
               "train_backend": spec.train_backend,
               "dataset_backend": spec.backend, "seconds": time.perf_counter() - start, "config": asdict(cfg)}
    with open(summary_path, "w") as f:
        json.dump(summary, f, indent=1)
    return summary


def _eval_path(runs_dir: str, run: str, backend: str, task: str, plan: ResultsPlan, setting: str) -> str:
    seeds, episodes, base = plan.eval_size(setting)
    suffix = "" if plan.eval_size(setting) == plan.eval_size("final") else f"__{seeds}x{episodes}_{base}"
    if setting in SAMPLED_SETTINGS:
        suffix += f"__T{SAMPLED_SETTINGS[setting]:g}"
    suffix += _options_suffix(setting)
    return os.path.join(runs_dir, "eval", f"{run}__{backend}__{task}{suffix}.json")


def _options_suffix(setting: str) -> str:
    return "".join(f"__{k}_{v}" for k, v in sorted(EVAL_OPTIONS.get(setting, {}).items()))


def _eval_options(setting: str) -> tuple[Optional[str], dict]:
    """(goal split, env kwargs) of an evaluation setting (``plan.EVAL_OPTIONS``)."""
    from policies.core.controller import injected_failures

    options = EVAL_OPTIONS.get(setting, {})
    rate = options.get("failure_rate", 0.0)
    kwargs = {"failure_probs": injected_failures(rate)} if rate else {}
    if "num_cubes" in options:
        kwargs["num_cubes"] = options["num_cubes"]
    return options.get("goals"), kwargs


def _cached_eval(checkpoint: str, backend: str, task: str, plan: ResultsPlan, path: str, progress: bool,
                 setting: str = "final") -> dict:
    from policies.evaluation.runner import evaluate_checkpoint

    seeds, episodes, base_seed = plan.eval_size(setting)
    temperature = SAMPLED_SETTINGS.get(setting, 0.0)
    key = {"checkpoint_sha256": file_sha256(checkpoint), "backend": backend, "task": task,
           "episodes": episodes, "seeds": seeds, "base_seed": base_seed}
    if temperature:
        key["temperature"] = temperature
    key.update(EVAL_OPTIONS.get(setting, {}))
    goals, controller_kwargs = _eval_options(setting)
    if os.path.exists(path):
        with open(path) as f:
            cached = json.load(f)
        if cached.get("key") == key:
            return cached
    start = time.perf_counter()
    report = evaluate_checkpoint(checkpoint, task, backend, episodes=episodes, seeds=seeds, base_seed=base_seed,
                                 workers=plan.fan_out(seeds * episodes), progress=progress, temperature=temperature, goals=goals,
                                 controller_kwargs=controller_kwargs)
    entry = {"key": key, "report": report.to_dict(), "seconds": time.perf_counter() - start}
    _write_json(path, entry)
    return entry


def _write_json(path: str, data) -> None:
    """``data`` to ``path`` in one move (never half-written)."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, path)


def _cached_bench(dataset: str, path: str, progress: bool) -> Optional[dict]:
    from policies.experiments.model_bench import peer_version, run_model_bench

    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    if peer_version() is None:
        return None
    result = run_model_bench(dataset, progress=progress)
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    return result


@dataclass
class _Collector:
    """Trains and evaluates runs for ``run_reproduce``, recording every piece."""

    plan: ResultsPlan
    runs_dir: str
    datasets: dict
    progress: bool
    trained: dict = field(default_factory=dict)
    evaluations: list = field(default_factory=list)

    def train(self, spec: RunSpec) -> dict:
        if spec.name not in self.trained:
            self.trained[spec.name] = train_run(spec, self.datasets.get(spec.dataset), self.plan,
                                                os.path.join(self.runs_dir, "train", spec.name), self.progress)
        return self.trained[spec.name]

    def evaluate(self, run: str, backend: str, setting: str, tasks: tuple = TASK_ORDER) -> list[dict]:
        """The reports of ``run`` in ``backend`` at ``setting`` on ``tasks`` (default both; cached)."""
        reports = []
        for task in tasks:
            done = next((e for e in self.evaluations if (e["run"], e["backend"], e["task"], e["setting"]) ==
                         (run, backend, task, setting)), None)
            if done is None:
                entry = _cached_eval(os.path.join(self.runs_dir, "train", run, "ckpt.pt"), backend, task, self.plan,
                                     _eval_path(self.runs_dir, run, backend, task, self.plan, setting), self.progress,
                                     setting)
                done = {"run": run, "backend": backend, "task": task, "setting": setting, **entry}
                self.evaluations.append(done)
            reports.append(done["report"])
        return reports

    def planner(self, task: str, setting: str) -> dict:
        """The planner (BFS expert) in ManiSkill on ``setting``'s evaluation episodes (run k,
        episode i: seed base + 1000 k + i), its report as a dict (cached)."""
        from policies.core.expert import run_expert
        from policies.evaluation.runner import episode_seeds

        count, episodes, base = self.plan.eval_size(setting)
        path = os.path.join(self.runs_dir, "eval", f"planner__maniskill__{task}__{count}x{episodes}_{base}"
                                                   f"{_options_suffix(setting)}.json")
        if os.path.exists(path):
            with open(path) as f:
                return json.load(f)
        goals, controller_kwargs = _eval_options(setting)
        seeds = [s for run in episode_seeds(task, count, episodes, base, goals) for s in run]
        report, _ = run_expert(task, "maniskill", seeds=seeds, progress=self.progress,
                               workers=self.plan.fan_out(len(seeds)), **controller_kwargs)
        _write_json(path, report.to_dict())
        return report.to_dict()


def _run_headroom(c: _Collector, plan: ResultsPlan, seeded: dict, data_dir: str) -> dict:
    """Every setting with headroom of ``plan`` (its dataset made where missing, added to
    ``c.datasets``), keyed by setting."""
    headroom = {}
    for setting in headroom_settings(plan):
        c.datasets[setting.data.name] = ensure_dataset(setting.data, plan, data_dir, c.progress, c.datasets)
        headroom[setting.key] = run_headroom_setting(c, plan, seeded, setting)
    return headroom


def _run_generalization(c: _Collector, plan: ResultsPlan, seeded: dict, data_dir: str, robosuite: bool) -> dict:
    """The generalization section (its mixture made where missing, added to ``c.datasets``)."""
    for spec in generalization_datasets(plan):
        c.datasets[spec.name] = ensure_dataset(spec, plan, data_dir, c.progress, c.datasets)
    return run_generalization(c, plan, seeded, robosuite)


def _dataset_summaries(specs: list[DataSpec], datasets: dict) -> dict:
    """Per dataset spec: what it was made with and what it holds (``datasets``: name -> path)."""
    from policies.data.dataset import load_dataset

    out = {}
    for spec in specs:
        d = load_dataset(datasets[spec.name])
        out[spec.name] = {
            "path": datasets[spec.name], "backend": spec.backend, "expert_fraction": spec.expert_fraction,
            "noise": spec.noise, "failure_rate": spec.failure_rate, "source": spec.source, "per_task": spec.per_task,
            "goals": spec.goals, "episodes": len(d), "macro_steps": int(d.length.sum()),
            "expert_share": float((d.quality == 0).mean()), "success_rate": float(d.success.mean()),
            "sha256": file_sha256(datasets[spec.name]),  # another machine's physics builds another file
        }
    return out


# ---- the whole run -------------------------------------------------------------------------------

def run_reproduce(
    out: str = "docs/RESULTS.md",
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    bench: bool = True,
    progress: bool = True,
) -> dict:
    """Every step of the package docstring (``policies.experiments.reproduce``); returns the
    collected figures (also in ``runs_dir/results.json``)."""
    plan = plan or ResultsPlan()
    data_dir = plan.data_dir or runs_dir
    started = time.perf_counter()
    os.makedirs(os.path.join(runs_dir, "eval"), exist_ok=True)
    data_specs = plan_datasets(plan, robosuite)
    datasets: dict[str, str] = {}
    for spec in data_specs:  # the main datasets now, the robustness ones when they are needed
        if not spec.label:
            datasets[spec.name] = ensure_dataset(spec, plan, data_dir, progress)
    c = _Collector(plan, runs_dir, datasets, progress)

    # 2. MTGC-DT variants and ablations, each evaluated as soon as it is trained
    runs = plan_runs(robosuite)
    for i, spec in enumerate(runs):
        c.train(spec)
        for name, backend in plan_evaluations(runs[: i + 1]):
            c.evaluate(name, backend, "final")

    # 3-4. the main comparison: every contender tuned alike, trained with several seeds, fresh evaluation seeds
    seeded = run_seeded_comparison(c, plan, progress)
    curves = run_seeded_curves(c, plan, seeded)

    # 3b. the settings with headroom: every contender's chosen candidate on each setting's data
    headroom = _run_headroom(c, plan, seeded, data_dir)
    generalization = _run_generalization(c, plan, seeded, data_dir, robosuite)
    run_hac_online(c, plan, seeded)  # last: hours in ManiSkill per seed

    # 5. robustness to the data: goal_pel (default config) on each mix
    robustness = {"maniskill": "maniskill_goal_pel"}
    for spec in data_specs:
        if spec.label:
            datasets[spec.name] = ensure_dataset(spec, plan, data_dir, progress)
            robustness[spec.name] = c.train(RunSpec(f"{spec.name}_goal_pel", spec.name))["name"]
    for run in robustness.values():
        c.evaluate(run, "maniskill", "compare")

    bench_result = _cached_bench(datasets["maniskill"], os.path.join(runs_dir, "model_bench.json"), progress) if bench else None
    data_summary = _dataset_summaries(data_specs + [s.data for s in headroom_settings(plan)]
                                      + generalization_datasets(plan), datasets)
    results = {
        "generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine_description(), "software": software_description(), "plan": asdict(plan),
        "datasets": data_summary, "runs": c.trained, "evaluations": c.evaluations, "model_bench": bench_result,
        "seeded": seeded, "curves": curves, "headroom": headroom, "generalization": generalization,
        "robustness": robustness,
        "seconds": time.perf_counter() - started, "runs_dir": runs_dir,
    }
    with open(os.path.join(runs_dir, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    figures_dir = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    figures = {
        "learning_curves": plot_learning_curves(c.trained, os.path.join(figures_dir, "learning_curves.png")),
        "dthrl_vs_hac": plot_dthrl_vs_hac(results, os.path.join(figures_dir, "dthrl_vs_hac.png")),
        "seeded_curves": plot_seeded_curves(results, os.path.join(figures_dir, "seeded_curves.png")),
        "comparison": plot_comparison(results, os.path.join(figures_dir, "comparison.png")),
        "headroom": plot_headroom(results, os.path.join(figures_dir, "headroom.png")),
        "generalization": plot_generalization(results, os.path.join(figures_dir, "generalization.png")),
        "robustness": plot_robustness(results, os.path.join(figures_dir, "robustness.png")),
    }
    write_markdown(results, out, figures)
    return results


def run_comparison(
    out: str,
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    contenders: Optional[list[str]] = None,
    progress: bool = True,
    command: str = "dthrl compare",
    hac_online: bool = False,
) -> dict:
    """The main comparison (``seeded``) of ``contenders`` (None: all) and the settings with
    headroom ``plan.headroom``, nothing else of reproduce: the same cached pieces in the same
    ``runs_dir`` (a later ``dthrl reproduce`` there reuses them), its own report ``out`` (and
    its JSON beside it) with ``<name>_comparison.png`` and ``<name>_headroom.png`` in ``figures/``
    beside it (``name``: the report's file name, lower case). ``hac_online``: also HAC online, as
    reproduce runs it (hours in ManiSkill; resumable)."""
    plan = plan or ResultsPlan()
    data_dir = plan.data_dir or runs_dir
    started = time.perf_counter()
    os.makedirs(os.path.join(runs_dir, "eval"), exist_ok=True)
    base = plan_datasets(plan, have_robosuite=False)[0]  # the ManiSkill base mix
    datasets = {base.name: ensure_dataset(base, plan, data_dir, progress)}
    c = _Collector(plan, runs_dir, datasets, progress)
    seeded = run_seeded_comparison(c, plan, progress, keys=contenders)
    curves = run_seeded_curves(c, plan, seeded)
    headroom = _run_headroom(c, plan, seeded, data_dir)
    if hac_online:
        run_hac_online(c, plan, seeded)
    data_summary = _dataset_summaries([base] + [s.data for s in headroom_settings(plan)], datasets)
    results = {
        "generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "command": command,
        "machine": machine_description(), "software": software_description(), "plan": asdict(plan),
        "datasets": data_summary, "runs": c.trained, "evaluations": c.evaluations, "seeded": seeded, "curves": curves,
        "headroom": headroom, "seconds": time.perf_counter() - started, "runs_dir": runs_dir,
    }
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    _write_json(os.path.splitext(out)[0] + ".json", results)
    folder = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    stem = os.path.splitext(os.path.basename(out))[0].lower()  # two reports in one folder keep their own figures
    figures = {"comparison": plot_comparison(results, os.path.join(folder, f"{stem}_comparison.png")),
               "seeded_curves": plot_seeded_curves(results, os.path.join(folder, f"{stem}_curves.png")),
               "headroom": plot_headroom(results, os.path.join(folder, f"{stem}_headroom.png"))}
    write_comparison_markdown(results, out, figures)
    return results


def run_generalization_report(
    out: str,
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    progress: bool = True,
    command: str = "dthrl generalize",
) -> dict:
    """The generalization section of reproduce alone (``generalization``), with the main
    comparison's ``goal_pel`` (its tuning and seeds: cached when reproduce or compare ran it) as
    the fixed-size row: the same cached pieces in ``runs_dir``, its own report ``out`` (its JSON
    beside it, ``<name>.png`` in ``figures/`` beside it)."""
    plan = plan or ResultsPlan()
    data_dir = plan.data_dir or runs_dir
    started = time.perf_counter()
    os.makedirs(os.path.join(runs_dir, "eval"), exist_ok=True)
    base = plan_datasets(plan, have_robosuite=False)[0]
    c = _Collector(plan, runs_dir, {base.name: ensure_dataset(base, plan, data_dir, progress)}, progress)
    seeded = run_seeded_comparison(c, plan, progress, keys=[OURS])
    generalization = _run_generalization(c, plan, seeded, data_dir, robosuite)
    # the fixed model on held-out goals: the setting with headroom's goal_pel (cached where compare ran it)
    held_out = replace(plan, headroom=("held_out_goals",), headroom_contenders=(OURS,))
    headroom = _run_headroom(c, held_out, seeded, data_dir) if plan.generalization_held_out else {}
    results = {
        "generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "command": command,
        "machine": machine_description(), "software": software_description(), "plan": asdict(plan),
        "datasets": _dataset_summaries([base] + generalization_datasets(plan) + [s.data for s in headroom_settings(held_out)
                                                                                   if s.key in headroom],
                                       c.datasets), "runs": c.trained, "evaluations": c.evaluations,
        "seeded": seeded, "headroom": headroom, "generalization": generalization, "seconds": time.perf_counter() - started,
        "runs_dir": runs_dir,
    }
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    _write_json(os.path.splitext(out)[0] + ".json", results)
    folder = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    stem = os.path.splitext(os.path.basename(out))[0].lower()
    figure = plot_generalization(results, os.path.join(folder, f"{stem}.png"))
    write_generalization_markdown(results, out, figure)
    return results
