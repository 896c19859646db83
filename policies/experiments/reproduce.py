"""``dthrl reproduce``: the paper's experiments on this project's data and primitives, written to
``docs/RESULTS.md`` with PNG figures.

    dthrl reproduce                 # full size (make results): about 3 h on 2 cores from nothing
    dthrl reproduce --quick         # smoke-run sizes, into runs/results_quick (make results-quick): 18 min

What it runs, in this order (every piece is cached under ``--runs``, so a rerun or an interrupted
run only does what is missing; a finished training run is reused only for the same config and
dataset, an evaluation only for the same checkpoint bytes and settings):

1. **Data**: the mixed-quality demonstrations of both tasks (``demo_episodes`` per task, 5 % expert,
   25 % expert with detours, the rest random; seed 0: the files ``make demos`` and
   ``make demos-robosuite`` make), in ManiSkill and robosuite, and their training datasets;
   collected only where missing.
2. **MTGC-DT**: ``rtg``, ``goal`` and ``goal_pel`` on the ManiSkill dataset with learning curves,
   ``goal_pel`` on the robosuite dataset, and ``goal_pel`` without hindsight relabelling and without
   the task embedding (ablations of our additions); each evaluated ``seeds`` x ``episodes`` per task,
   ``goal_pel`` of each simulator in both.
3. **Baselines** on the same ManiSkill dataset and the same primitives: flat BC, filtered BC, BC on
   hindsight-relabelled data, HAC offline; HAC online in ManiSkill (its environment-step budget
   ``hac_env_steps`` macro steps, with a learning curve).
4. **Tuning**, the same for every method: a small grid per method (``method_candidates``), each
   candidate scored by its success on ``tune_episodes`` tuning episodes per task (seeds 900000 + i,
   disjoint from the evaluation seeds); the best mean success (ties: the first listed) is the
   method's entry in the comparison, evaluated ``seeds`` x ``comparison_episodes`` per task.
   HAC online takes the learner settings selected for HAC offline (one online run is the budget).
5. **Robustness**: ``goal_pel`` trained on datasets with a lower or higher expert share
   (``expert_fractions``) and with macro-action noise (``noises``), evaluated like the comparison.
6. The peer benchmark (``policies.experiments.model_bench``) when ``transformers`` is installed.
7. ``RESULTS.md`` and the figures ``learning_curves.png`` (MTGC-DT variants), ``dthrl_vs_hac.png``,
   ``comparison.png`` and ``robustness.png``.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from dataclasses import asdict, dataclass, field
from typing import Optional

from policies.methods import get_method
from policies.methods.checkpoint import file_sha256

VARIANT_ORDER = ("rtg", "goal", "goal_pel")
TASK_ORDER = ("stack", "sort")
BACKEND_LABEL = {"maniskill": "ManiSkill", "robosuite": "robosuite"}
BASE_EXPERT_FRACTION = 0.05
TUNE_BASE_SEED = 900_000
SMALL_EVALUATION = 10
"""Evaluations of at most this many episodes run in this process (no worker pool)."""
METHOD_LABEL = {"goal_pel": "MTGC-DT `goal_pel` (ours)", "goal": "MTGC-DT `goal`", "rtg": "MTGC-DT `rtg`",
                "hac_online": "HAC online", "hac_offline": "HAC offline", "bc": "BC", "filtered_bc": "filtered BC",
                "bc_relabel": "BC + hindsight relabelling"}
"""The comparison's methods, in table order."""


@dataclass
class ResultsPlan:
    """Sizes of one reproduce run (``--quick`` shrinks them for a smoke run)."""

    steps: int = 3000
    """MTGC-DT training steps."""
    eval_every: int = 500
    curve_episodes: int = 10
    episodes: int = 5
    seeds: int = 40
    comparison_episodes: int = 5
    """Episodes per seed of the comparison and robustness evaluations (every method alike; equal
    to ``episodes``, the MTGC-DT rows are the ablation table's evaluations)."""
    tune_episodes: int = 10
    bc_steps: int = 3000
    hac_updates: int = 5000
    hac_env_steps: int = 4000
    """About 0.7 times the macro steps in the base dataset (5610); `dthrl reproduce --hac-env-steps N` gives it more."""
    hac_curve_points: int = 4
    demo_episodes: int = 200
    expert_fractions: tuple = (0.20, 0.05, 0.01)
    noises: tuple = (0.0, 0.1, 0.3)
    data_dir: Optional[str] = "runs"
    """Demonstrations in DATA_DIR/demos, datasets in DATA_DIR/datasets (None: inside the runs folder)."""
    workers: int = 2
    base_seed: int = 100_000
    embed_dim: Optional[int] = None
    """None: the default widths (the tests set a tiny one for every network)."""

    def budget(self, spec: "RunSpec", scale: float = 1.0) -> dict:
        """The config fields this plan sets for ``spec``'s method (training length, learning-curve
        rate); a method it does not list trains with its defaults."""
        if spec.method == "mtgc_dt":
            steps = max(1, round(self.steps * scale))
            return {"variant": spec.variant, "steps": steps, "eval_every": self.eval_every if spec.curve else 0,
                    "checkpoint_every": max(steps // 3, 1)}
        if spec.method == "bc":
            return {"steps": max(1, round(self.bc_steps * scale))}
        if spec.method == "hac_offline":  # the online-only fields keep their defaults (a budget change retrains nothing offline)
            return {"updates": self.hac_updates}
        if spec.method == "hac_online":
            return {"updates": self.hac_updates, "env_steps": self.hac_env_steps,
                    "learning_starts": min(get_method("hac_online").config().learning_starts, max(1, self.hac_env_steps // 4)),
                    "eval_every": max(1, self.hac_env_steps // self.hac_curve_points) if spec.curve else 0}
        return {}

    @classmethod
    def quick(cls) -> "ResultsPlan":
        return cls(steps=300, eval_every=100, curve_episodes=3, episodes=1, seeds=5, comparison_episodes=1,
                   tune_episodes=3, bc_steps=300, hac_updates=500, hac_env_steps=200, hac_curve_points=2,
                   demo_episodes=30, data_dir=None)

    def eval_size(self, setting: str) -> tuple[int, int, int]:
        """(seeds, episodes per seed, first seed) of an evaluation setting."""
        return {"final": (self.seeds, self.episodes, self.base_seed),
                "compare": (self.seeds, self.comparison_episodes, self.base_seed),
                "tune": (1, self.tune_episodes, TUNE_BASE_SEED)}[setting]


# ---- data ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class DataSpec:
    """One training dataset: both tasks' demonstrations in ``backend`` with this mix."""

    name: str
    backend: str
    expert_fraction: float = BASE_EXPERT_FRACTION
    noise: float = 0.0

    @property
    def label(self) -> str:
        """The robustness label ('expert20', 'noise10'), '' for the base mix."""
        return self.name[len(self.backend) + 1:]


def _pct(x: float) -> str:
    return f"{round(100 * x):02d}"


def plan_datasets(plan: ResultsPlan, have_robosuite: bool) -> list[DataSpec]:
    specs = [DataSpec("maniskill", "maniskill")] + ([DataSpec("robosuite", "robosuite")] if have_robosuite else [])
    specs += [DataSpec(f"maniskill_expert{_pct(f)}", "maniskill", expert_fraction=f)
              for f in plan.expert_fractions if f != BASE_EXPERT_FRACTION]
    return specs + [DataSpec(f"maniskill_noise{_pct(n)}", "maniskill", noise=n) for n in plan.noises if n != 0.0]


def demo_path(spec: DataSpec, task: str, data_dir: str) -> str:
    from demos.native import NATIVE_SUFFIX

    suffix = NATIVE_SUFFIX[spec.backend]
    if not spec.label:  # the files of make demos / make demos-robosuite
        return os.path.join(data_dir, "demos", f"{task}_{spec.backend}{suffix}")
    return os.path.join(data_dir, "demos", "robustness", f"{task}_{spec.backend}_{spec.label}{suffix}")


def _collection(spec: DataSpec, task: str, plan: ResultsPlan):
    from demos.collect import CollectionSpec

    return CollectionSpec(task, spec.backend, episodes=plan.demo_episodes, expert_fraction=spec.expert_fraction,
                          noise=spec.noise, seed=0)


def _check_demo_file(path: str, wanted) -> None:
    import h5py

    with h5py.File(path, "r") as f:
        recorded = json.loads(f.attrs["dthrl"]) if "dthrl" in f.attrs else {}
    differ = sorted(k for k, v in asdict(wanted).items() if recorded.get(k) != v)
    if differ:
        raise ValueError(f"{path} was recorded with other settings ({', '.join(differ)}); move it away to collect "
                         "the demonstrations this run needs")


def ensure_dataset(spec: DataSpec, plan: ResultsPlan, data_dir: str, progress: bool) -> str:
    """The training dataset of ``spec`` (path), collecting and converting only what is missing."""
    from demos.collect import collect
    from demos.convert import to_dataset

    demos = []
    for task in TASK_ORDER:
        path, wanted = demo_path(spec, task, data_dir), _collection(spec, task, plan)
        if os.path.exists(path):
            _check_demo_file(path, wanted)
        else:
            os.makedirs(os.path.dirname(path), exist_ok=True)
            collect(wanted, out=path, workers=plan.workers, resume=True, progress=progress)
        demos.append(path)
    out = os.path.join(data_dir, "datasets", f"{spec.name}.h5")
    if not os.path.exists(out) or os.path.getmtime(out) < max(os.path.getmtime(d) for d in demos):
        to_dataset(demos, out, overwrite=True)
    return out


# ---- runs ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RunSpec:
    """One training run: ``method`` (mtgc_dt | bc | hac_offline | hac_online) on dataset ``dataset``
    (a DataSpec name; '' for HAC online), ``overrides`` over the method's default config
    ((field, value) pairs; ``steps_scale`` scales the plan's training steps)."""

    name: str
    dataset: str
    method: str = "mtgc_dt"
    variant: str = "goal_pel"
    curve: bool = False
    overrides: tuple = ()

    @property
    def backend(self) -> str:
        return "robosuite" if self.dataset.startswith("robosuite") else "maniskill"


SHORT = (("steps_scale", 1 / 3),)
"""The tuning alternative of the imitation methods: a third of the training steps (early stopping)."""


def method_candidates() -> dict[str, list[RunSpec]]:
    """The tuning grid of each method, its default first (every method gets two candidates)."""
    grid = {v: [RunSpec(f"maniskill_{v}", "maniskill", variant=v, curve=True),
                RunSpec(f"maniskill_{v}_short", "maniskill", variant=v, overrides=SHORT)] for v in VARIANT_ORDER}
    grid["bc"] = [RunSpec("maniskill_bc", "maniskill", "bc"), RunSpec("maniskill_bc_short", "maniskill", "bc", overrides=SHORT)]
    grid["filtered_bc"] = [RunSpec(f"maniskill_filtered_bc_{_pct(f)}", "maniskill", "bc", overrides=(("filter_fraction", f),))
                           for f in (0.1, 0.25)]
    relabel = (("relabel", True),)
    grid["bc_relabel"] = [RunSpec("maniskill_bc_relabel", "maniskill", "bc", overrides=relabel),
                          RunSpec("maniskill_bc_relabel_short", "maniskill", "bc", overrides=relabel + SHORT)]
    grid["hac_offline"] = [RunSpec("maniskill_hac_offline", "maniskill", "hac_offline"),
                           RunSpec("maniskill_hac_offline_lr3e-4", "maniskill", "hac_offline", overrides=(("lr", 3e-4),))]
    return grid


def hac_online_spec(offline_choice: RunSpec) -> RunSpec:
    """HAC online with the learner settings tuned offline."""
    return RunSpec("maniskill_hac_online", "", "hac_online", curve=True, overrides=offline_choice.overrides)


def plan_runs(have_robosuite: bool) -> list[RunSpec]:
    """The MTGC-DT runs of step 2, the method first (a run cut short has its headline figures)."""
    dt = method_candidates()
    runs = [dt["goal_pel"][0]]
    if have_robosuite:
        runs.append(RunSpec("robosuite_goal_pel", "robosuite"))
    runs += [dt["goal"][0], dt["rtg"][0]]
    return runs + [RunSpec("maniskill_goal_pel_no_relabel", "maniskill", overrides=(("relabel", False),)),
                   RunSpec("maniskill_goal_pel_no_task_embedding", "maniskill", overrides=(("task_embedding", False),))]


def plan_evaluations(runs: list[RunSpec]) -> list[tuple[str, str]]:
    """(run name, evaluation backend): every run in its own simulator, goal_pel also in the other."""
    evals = [(r.name, r.backend) for r in runs]
    other = {"maniskill": "robosuite", "robosuite": "maniskill"}
    return evals + [(r.name, other[r.backend]) for r in runs if r.method == "mtgc_dt" and not r.overrides
                    and r.variant == "goal_pel"]


def run_config(spec: RunSpec, plan: ResultsPlan):
    """The method's config for ``spec`` under ``plan``: the method's defaults, the plan's budget for
    it (``plan.budget``), then the spec's overrides."""
    method = get_method(spec.method)
    over = dict(spec.overrides)
    scale = over.pop("steps_scale", 1.0)
    cfg = method.config(**{**plan.budget(spec, scale), **over})
    if plan.embed_dim is not None:  # tiny networks for the tests
        for name, value in (("embed_dim", plan.embed_dim), ("heads", 2), ("hidden", plan.embed_dim)):
            if hasattr(cfg, name):
                setattr(cfg, name, value)
    return cfg


def _software() -> str:
    from importlib.metadata import PackageNotFoundError, version

    parts = []
    for package in ("mani-skill", "robosuite", "mujoco", "torch"):
        try:
            parts.append(f"{package} {version(package)}")
        except PackageNotFoundError:
            parts.append(f"{package} (not installed)")
    return ", ".join(parts) + " (ManiSkill on physx_cpu)"


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    import torch

    gpu = f"GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available() else "no GPU"
    return (f"{os.cpu_count()} CPU cores ({cpu}), {gpu}, {platform.system()} {platform.machine()}, "
            f"Python {platform.python_version()}")


def _train_run(spec: RunSpec, dataset: Optional[str], plan: ResultsPlan, folder: str, progress: bool) -> dict:
    """Train ``spec`` into ``folder`` (``ckpt.pt``, ``summary.json``), or return the summary of the
    same run finished before."""
    from policies.evaluation.runner import learning_curve_evaluator

    method = get_method(spec.method)
    cfg = run_config(spec, plan)
    summary_path = os.path.join(folder, "summary.json")
    if os.path.exists(summary_path) and os.path.exists(os.path.join(folder, "ckpt.pt")):
        with open(summary_path) as f:
            summary = json.load(f)
        if summary.get("config") == asdict(cfg) and summary["dataset"] == dataset:
            return summary  # finished before: keep its figures (and its training time)
    evaluate_fn = learning_curve_evaluator("maniskill", plan.curve_episodes) if spec.curve else None
    start = time.perf_counter()
    try:
        extra = method.train(cfg, folder, dataset if method.needs_dataset else None, resume=True, progress=progress,
                             evaluate_fn=evaluate_fn)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    extra = dict(extra)
    extra.setdefault("history", [])
    if "seconds" in extra:  # the method's own training time (HAC: without its learning-curve episodes)
        extra["train_seconds"] = extra.pop("seconds")
    summary = {**extra, "name": spec.name, "method": spec.method, "variant": spec.variant, "dataset": dataset,
               "dataset_backend": spec.backend, "seconds": time.perf_counter() - start, "config": asdict(cfg)}
    with open(summary_path, "w") as f:
        json.dump(summary, f, indent=1)
    return summary


def _eval_path(runs_dir: str, run: str, backend: str, task: str, plan: ResultsPlan, setting: str) -> str:
    seeds, episodes, base = plan.eval_size(setting)
    suffix = "" if plan.eval_size(setting) == plan.eval_size("final") else f"__{seeds}x{episodes}_{base}"
    return os.path.join(runs_dir, "eval", f"{run}__{backend}__{task}{suffix}.json")


def _cached_eval(checkpoint: str, backend: str, task: str, plan: ResultsPlan, path: str, progress: bool,
                 setting: str = "final") -> dict:
    from policies.evaluation.runner import evaluate_checkpoint

    seeds, episodes, base_seed = plan.eval_size(setting)
    key = {"checkpoint_sha256": file_sha256(checkpoint), "backend": backend, "task": task,
           "episodes": episodes, "seeds": seeds, "base_seed": base_seed}
    if os.path.exists(path):
        with open(path) as f:
            cached = json.load(f)
        if cached.get("key") == key:
            return cached
    start = time.perf_counter()
    # a worker pool costs more to start (a simulator per process) than it saves on a handful of episodes
    workers = plan.workers if seeds * episodes > SMALL_EVALUATION else 1
    report = evaluate_checkpoint(checkpoint, task, backend, episodes=episodes, seeds=seeds, base_seed=base_seed,
                                 workers=workers, progress=progress)
    entry = {"key": key, "report": report.to_dict(), "seconds": time.perf_counter() - start}
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(entry, f, indent=1)
    os.replace(tmp, path)
    return entry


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


def select_candidate(candidates: list[RunSpec], tune_reports: dict[str, list[dict]]) -> RunSpec:
    """The candidate with the best mean tuning success over the tasks (ties: the first listed)."""
    def score(spec: RunSpec) -> float:
        return sum(r["success_rate_mean"] for r in tune_reports[spec.name]) / len(tune_reports[spec.name])

    return max(candidates, key=lambda c: (score(c), -candidates.index(c)))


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
            self.trained[spec.name] = _train_run(spec, self.datasets.get(spec.dataset), self.plan,
                                                 os.path.join(self.runs_dir, "train", spec.name), self.progress)
        return self.trained[spec.name]

    def evaluate(self, run: str, backend: str, setting: str) -> list[dict]:
        """Both tasks' reports of ``run`` in ``backend`` at ``setting`` (cached)."""
        reports = []
        for task in TASK_ORDER:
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


def run_reproduce(
    out: str = "docs/RESULTS.md",
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    bench: bool = True,
    progress: bool = True,
) -> dict:
    """Everything in the module docstring; returns the collected figures (also in ``runs_dir/results.json``)."""
    from policies.data.dataset import load_dataset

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

    # 3-4. every method's candidates, tuned alike; the chosen one evaluated for the comparison
    grid = method_candidates()
    tune_reports, chosen = {}, {}
    for method, candidates in grid.items():
        for spec in candidates:
            c.train(spec)
            tune_reports[spec.name] = c.evaluate(spec.name, "maniskill", "tune")
        chosen[method] = select_candidate(candidates, tune_reports)
        c.evaluate(chosen[method].name, "maniskill", "compare")
    online = hac_online_spec(chosen["hac_offline"])
    c.train(online)
    chosen["hac_online"] = online
    c.evaluate(online.name, "maniskill", "compare")

    # 5. robustness to the data: goal_pel (default config) on each mix
    robustness = {"maniskill": "maniskill_goal_pel"}
    for spec in data_specs:
        if spec.label:
            datasets[spec.name] = ensure_dataset(spec, plan, data_dir, progress)
            robustness[spec.name] = c.train(RunSpec(f"{spec.name}_goal_pel", spec.name))["name"]
    for run in robustness.values():
        c.evaluate(run, "maniskill", "compare")

    bench_result = _cached_bench(datasets["maniskill"], os.path.join(runs_dir, "model_bench.json"), progress) if bench else None
    data_summary = {}
    for spec in data_specs:
        d = load_dataset(datasets[spec.name])
        data_summary[spec.name] = {
            "path": datasets[spec.name], "backend": spec.backend, "expert_fraction": spec.expert_fraction,
            "noise": spec.noise, "episodes": len(d), "macro_steps": int(d.length.sum()),
            "expert_share": float((d.quality == 0).mean()), "success_rate": float(d.success.mean()),
        }
    results = {
        "generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": _machine(), "software": _software(), "plan": asdict(plan), "datasets": data_summary,
        "runs": c.trained, "evaluations": c.evaluations, "model_bench": bench_result,
        "tuning": {m: {"candidates": [s.name for s in cands], "chosen": chosen[m].name} for m, cands in grid.items()},
        "comparison": {m: s.name for m, s in chosen.items()}, "robustness": robustness,
        "seconds": time.perf_counter() - started, "runs_dir": runs_dir,
    }
    with open(os.path.join(runs_dir, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    figures_dir = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    figures = {
        "learning_curves": plot_learning_curves(c.trained, os.path.join(figures_dir, "learning_curves.png")),
        "dthrl_vs_hac": plot_dthrl_vs_hac(results, os.path.join(figures_dir, "dthrl_vs_hac.png")),
        "comparison": plot_comparison(results, os.path.join(figures_dir, "comparison.png")),
        "robustness": plot_robustness(results, os.path.join(figures_dir, "robustness.png")),
    }
    write_markdown(results, out, figures)
    return results


# ---- figures and tables ------------------------------------------------------------------------

CURVE_ROWS = (("success", "success (%)", 100.0), ("return", "normalized return", 1.0),
              ("macro_steps", "mean macro steps on successes", 1.0))


def _plot_curve_grid(lines: list[tuple[str, list[float], list[dict], str]], xlabel: str, path: str,
                     legend_size: Optional[int] = None) -> str:
    """``CURVE_ROWS`` (rows) per task (columns) for ``lines`` = [(label, x per point, history,
    line style)] (history: the ``{task}_{row key}`` dicts of ``dthrl train``'s curve hook)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(CURVE_ROWS), len(TASK_ORDER), figsize=(5 * len(TASK_ORDER), 9), sharex=True)
    for col, task in enumerate(TASK_ORDER):
        for label, xs, history, style in lines:
            for row, (key, _, scale) in enumerate(CURVE_ROWS):
                ys = [float("nan") if h[f"{task}_{key}"] is None else scale * h[f"{task}_{key}"] for h in history]
                axes[row, col].plot(xs, ys, marker="o", label=label, linestyle=style)
        axes[0, col].set_title(f"{_task_title(task)} (ManiSkill)")
        axes[0, col].set_ylim(-5, 105)
        axes[1, col].set_ylim(-0.05, 1.05)
        axes[2, col].set_ylim(bottom=0)  # a detour or two should not look like a cliff
        axes[-1, col].set_xlabel(xlabel)
        for row, (_, label, _) in enumerate(CURVE_ROWS):
            axes[row, col].set_ylabel(label)
            axes[row, col].grid(alpha=0.3)
    axes[0, 0].legend(fontsize=legend_size)
    return _save_figure(fig, path)


def plot_learning_curves(trained: dict, path: str) -> Optional[str]:
    """Success rate, normalized return and mean macro steps on successes vs training step, per
    task (columns) and variant (lines); None when no run has a learning curve."""
    curves = {r["variant"]: r["history"] for r in trained.values()
              if r["history"] and r.get("method", "mtgc_dt") == "mtgc_dt" and r["dataset_backend"] == "maniskill"
              and r["config"]["relabel"] and r["config"]["task_embedding"]}
    if not curves:
        return None
    lines = [(v, [h["step"] for h in curves[v]], curves[v], "-") for v in VARIANT_ORDER if v in curves]
    return _plot_curve_grid(lines, "training step", path)


def _task_title(task: str) -> str:
    return "Sequential Stacking" if task == "stack" else "Spatial Sorting"


def plot_dthrl_vs_hac(results: dict, path: str) -> Optional[str]:
    """MTGC-DT's variants and HAC online on one axis of training progress (% of each run: gradient
    steps for MTGC-DT, environment macro steps for HAC online); rows as ``CURVE_ROWS``."""
    trained = results["runs"]
    hac = trained.get("maniskill_hac_online")
    if not hac or not hac["history"]:
        return None

    def progress(history: list[dict], total: int) -> list[float]:
        return [100.0 * h["step"] / total for h in history]

    lines = []
    for variant in VARIANT_ORDER:
        r = trained.get(f"maniskill_{variant}")
        if r and r["history"]:
            lines.append((f"MTGC-DT {variant} ({r['steps']} gradient steps)", progress(r["history"], r["steps"]),
                          r["history"], "-"))
    lines.append((f"HAC online ({hac['env_steps']} env macro steps)", progress(hac["history"], hac["env_steps"]),
                  hac["history"], "--"))
    return _plot_curve_grid(lines, "training progress (% of the run)", path, legend_size=8)


def _save_figure(fig, path: str) -> str:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _report(results: dict, run: str, task: str, setting: str, backend: str = "maniskill") -> Optional[dict]:
    return next((e["report"] for e in results["evaluations"]
                 if (e["run"], e["backend"], e["task"], e["setting"]) == (run, backend, task, setting)), None)


def plot_comparison(results: dict, path: str) -> Optional[str]:
    """Success (mean ± std across seeds) of every method's chosen configuration, per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    methods = [m for m in METHOD_LABEL if m in results["comparison"]]
    if not methods:
        return None
    fig, ax = plt.subplots(figsize=(10, 4))
    width = 0.8 / len(TASK_ORDER)
    for k, task in enumerate(TASK_ORDER):
        reports = [_report(results, results["comparison"][m], task, "compare") for m in methods]
        means = [100 * r["success_rate_mean"] if r else np.nan for r in reports]
        stds = [100 * r["success_rate_std"] if r else 0.0 for r in reports]
        ax.bar(np.arange(len(methods)) + (k - 0.5 * (len(TASK_ORDER) - 1)) * width, means, width, yerr=stds, capsize=3,
               label=_task_title(task))
    ax.set_xticks(np.arange(len(methods)))
    ax.set_xticklabels([METHOD_LABEL[m].replace("MTGC-DT ", "").replace("`", "") for m in methods], rotation=20, ha="right")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    ax.set_title("Every method on the same ManiSkill data and primitives (mean ± std across seeds)")
    return _save_figure(fig, path)


def _robustness_points(results: dict) -> dict[str, list[tuple[float, str, str]]]:
    """axis -> [(x, dataset name, run)] sorted by x: the expert-share and the noise sweeps (the
    base dataset is on both)."""
    axes: dict[str, list] = {"expert_fraction": [], "noise": []}
    for name, run in results["robustness"].items():
        d = results["datasets"][name]
        if d["noise"] == 0.0:
            axes["expert_fraction"].append((d["expert_fraction"], name, run))
        if d["expert_fraction"] == BASE_EXPERT_FRACTION:
            axes["noise"].append((d["noise"], name, run))
    return {k: sorted(v) for k, v in axes.items()}


def plot_robustness(results: dict, path: str) -> Optional[str]:
    """goal_pel's success and mean macro steps as the expert share falls and the noise rises."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = _robustness_points(results)
    if len(points["expert_fraction"]) + len(points["noise"]) < 2:
        return None
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex="col")
    titles = {"expert_fraction": "expert share of the data (%)", "noise": "macro-action noise in the data"}
    for col, (axis, pts) in enumerate(points.items()):
        xs = [100 * x if axis == "expert_fraction" else x for x, _, _ in pts]
        for task in TASK_ORDER:
            reports = [_report(results, run, task, "compare") for _, _, run in pts]
            axes[0, col].errorbar(xs, [100 * r["success_rate_mean"] for r in reports],
                                  yerr=[100 * r["success_rate_std"] for r in reports], marker="o", capsize=3,
                                  label=_task_title(task))
            axes[1, col].plot(xs, [float("nan") if r["mean_macro_steps"] is None else r["mean_macro_steps"] for r in reports],
                              marker="o", label=_task_title(task))
        if axis == "expert_fraction":
            axes[0, col].set_xscale("log")
            axes[0, col].invert_xaxis()  # data quality falls to the right (the column shares its x axis)
        for ax in axes[:, col]:
            ax.set_xticks(xs)
            ax.set_xticklabels([f"{x:g}" for x in xs])
            ax.minorticks_off()
        axes[0, col].set_ylim(-5, 105)
        axes[1, col].set_ylim(bottom=0)
        axes[0, col].set_ylabel("success (%)")
        axes[1, col].set_ylabel("mean macro steps on successes")
        axes[1, col].set_xlabel(titles[axis])
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend()
    fig.suptitle("MTGC-DT goal_pel vs the quality of its training data (ManiSkill)")
    return _save_figure(fig, path)


def _pm(mean: float, std: float, scale: float = 100.0, spec: str = ".1f") -> str:
    return f"{scale * mean:{spec}} ± {scale * std:{spec}}"


def _row(r: dict) -> str:
    steps = "n/a" if r["mean_macro_steps"] is None else f"{r['mean_macro_steps']:.2f} ({r['optimal_ratio']:.2f})"
    return (f"{_pm(r['success_rate_mean'], r['success_rate_std'])} % | {r['normalized_return']:.3f} | {steps} | "
            f"{_pm(r['normalized_score'], r['normalized_score_std'], scale=1.0)}")


def _describe_config(run: dict) -> str:
    """The settings that tell a run's candidates apart (the method's own description)."""
    return get_method(run.get("method", "mtgc_dt")).describe(run["config"])


def _figure_link(figure: Optional[str], out: str, alt: str) -> list[str]:
    if not figure:
        return []
    return ["", f"![{alt}]({os.path.relpath(figure, os.path.dirname(os.path.abspath(out)))})"]


def _unique_evaluations(evals: list[dict]) -> dict[str, float]:
    """Seconds per distinct evaluation (one may serve several tables)."""
    return {json.dumps(e["key"], sort_keys=True): e["seconds"] for e in evals}


def write_markdown(results: dict, out: str, figures: dict) -> None:
    plan, evals, runs = results["plan"], results["evaluations"], results["runs"]
    compare_seeds, compare_episodes = plan["seeds"], plan["comparison_episodes"]
    lines = [
        "# Results",
        "",
        f"Generated by `dthrl reproduce` (`make results`) on {results['generated']}; do not edit by hand.",
        f"Machine: {results['machine']}; {results['software']}. Compute time of all pieces: training "
        f"{sum(r['seconds'] for r in runs.values()) / 60:.1f} min (learning curves included), "
        f"evaluation {sum(_unique_evaluations(evals).values()) / 60:.1f} min; every figure is in "
        f"`{results['runs_dir']}/results.json`.",
        "",
        "## Setup",
        "",
        f"Demonstrations: {plan['demo_episodes']} episodes per task and dataset (simulator seeds 0..{plan['demo_episodes'] - 1}), "
        "the given share expert (optimal plans), 25 % expert with detours (probability 0.3 per step), the rest random "
        "macro-actions; with noise p, any chosen macro-action is replaced by a random one with probability p.",
        "",
        "| training dataset | simulator | expert share | noise | episodes | macro steps | success in the data |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, d in results["datasets"].items():
        lines.append(f"| `{d['path']}` | {BACKEND_LABEL[d['backend']]} | {100 * d['expert_share']:.1f} % | {d['noise']} | "
                     f"{d['episodes']} | {d['macro_steps']} | {100 * d['success_rate']:.1f} % |")
    cfg = runs["maniskill_goal_pel"]["config"]
    bc, hac = runs["maniskill_bc"]["config"], runs["maniskill_hac_offline"]["config"]
    lines += [
        "",
        f"MTGC-DT: one model for both tasks per run: width {cfg['embed_dim']}, {cfg['layers']} layers, {cfg['heads']} heads, "
        f"{plan['steps']} steps of batch {cfg['batch_size']}, AdamW lr {cfg['lr']}, seed {cfg['seed']}; "
        f"`goal_pel` with PEL coefficient {cfg['pel_coef']} and growth {cfg['pel_growth']}; hindsight relabelling "
        f"in the goal variants. BC: an MLP on the 66-dimensional abstract state ({bc['layers']} x {bc['hidden']}, "
        f"dropout {bc['dropout']}), {plan['bc_steps']} steps of batch {bc['batch_size']}. HAC: a bounded critic "
        f"({hac['layers']} x {hac['hidden']}) over the macro-actions, {plan['hac_updates']} updates offline; online "
        f"{plan['hac_env_steps']} environment macro steps (epsilon-greedy {hac['epsilon']}, {hac['updates_per_step']} "
        "updates per step). See docs/baselines.md.",
        "",
        "Checkpoint selection: none, each run's final checkpoint is evaluated. Evaluation: run k, episode i uses "
        f"simulator seed {plan['base_seed']} + 1000 k + i; greedy actions; mean ± std across the runs (seeds). "
        "Normalized return = 0.9^(steps − optimal) on success, 0 otherwise; macro steps on successes with their "
        "ratio to the optimal plan; normalized score = 100 · success · min(1, optimal/steps) (docs/mtgc_dt.md).",
        "",
        f"## Comparison (ManiSkill, {compare_seeds} seeds x {compare_episodes} episodes per task, every method alike)",
        "",
        "Every method trained on the same ManiSkill dataset (`maniskill`, above) and acting through the same "
        "primitives; HAC online collects its own experience in ManiSkill instead. Each method's configuration "
        "is the one its tuning chose (next section).",
        "",
        "| method | configuration | task | success | normalized return | macro steps (ratio to optimal) | normalized score |",
        "|---|---|---|---|---|---|---|",
    ]
    for method in METHOD_LABEL:
        run = results["comparison"].get(method)
        for task in TASK_ORDER:
            r = run and _report(results, run, task, "compare")
            if r:
                lines.append(f"| {METHOD_LABEL[method]} | {_describe_config(runs[run])} | {task} | {_row(r)} |")
    lines += _figure_link(figures.get("comparison"), out, "comparison")
    hac = runs.get("maniskill_hac_online")
    if hac:
        lines += ["", f"HAC online's budget: {hac['env_steps']} macro steps in ManiSkill ({hac['control_steps']:,} "
                      f"control steps at 20 Hz, {hac['episodes']} episodes, success while training "
                      f"{100 * hac['train_success_rate']:.1f} %), {hac.get('train_seconds', hac['seconds']):.0f} s of "
                      "training on this machine (learning-curve episodes not counted). MTGC-DT and the offline "
                      "methods used no simulator step beyond their dataset's."]
    lines += [
        "",
        "## Tuning (the same for every method)",
        "",
        f"Two candidates per method (the default, and one alternative: a third of the training steps for the "
        "imitation methods, the top 25 % instead of 10 % for filtered BC, a lower learning rate for HAC), each "
        f"scored by its success on {plan['tune_episodes']} tuning episodes per task (simulator seeds {TUNE_BASE_SEED} + i, "
        "none of them an evaluation seed). The better mean success is chosen (ties: the default). HAC online "
        "reuses HAC offline's choice (one online run is the budget).",
        "",
        "| method | candidate | configuration | tuning success stack | tuning success sort | chosen |",
        "|---|---|---|---|---|---|",
    ]
    for method, t in results["tuning"].items():
        for name in t["candidates"]:
            rs = [_report(results, name, task, "tune") for task in TASK_ORDER]
            if all(rs):
                lines.append(f"| {METHOD_LABEL[method]} | `{name}` | {_describe_config(runs[name])} | "
                             f"{100 * rs[0]['success_rate_mean']:.0f} % | {100 * rs[1]['success_rate_mean']:.0f} % | "
                             f"{'yes' if name == t['chosen'] else ''} |")
    lines += [
        "",
        f"## Ablations (trained on ManiSkill data, evaluated in ManiSkill, {plan['seeds']} seeds x {plan['episodes']} episodes per task)",
        "",
        "| variant | task | success | normalized return | macro steps (ratio to optimal) | normalized score |",
        "|---|---|---|---|---|---|",
    ]
    rows = [(f"maniskill_{v}", f"`{v}`") for v in VARIANT_ORDER]
    rows.append(("maniskill_goal_pel_no_relabel", "`goal_pel` without hindsight relabelling"))
    rows.append(("maniskill_goal_pel_no_task_embedding", "`goal_pel` without the task embedding"))
    for run, label in rows:
        for task in TASK_ORDER:
            r = _report(results, run, task, "final")
            if r:
                lines.append(f"| {label} | {task} | {_row(r)} |")
    lines += [
        "",
        f"## Across simulators (`goal_pel`, {plan['seeds']} seeds x {plan['episodes']} episodes per task)",
        "",
        "| trained on | evaluated in | task | success | normalized return | macro steps (ratio) | normalized score |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in evals:
        if e["run"] in ("maniskill_goal_pel", "robosuite_goal_pel") and e["setting"] == "final":
            lines.append(f"| {BACKEND_LABEL[runs[e['run']]['dataset_backend']]} | {BACKEND_LABEL[e['backend']]} | "
                         f"{e['task']} | {_row(e['report'])} |")
    points = _robustness_points(results)
    if any(len(p) > 1 for p in points.values()):
        lines += [
            "",
            f"## Robustness to the data (`goal_pel`, ManiSkill, {compare_seeds} seeds x {compare_episodes} episodes per task)",
            "",
            "Sparse binary reward throughout. Each row trains `goal_pel` (default configuration) on another "
            "mix of the same size; everything else as above.",
            "",
            "| training dataset | expert share | noise | task | success | normalized return | macro steps (ratio) | normalized score |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, run in results["robustness"].items():
            d = results["datasets"][name]
            for task in TASK_ORDER:
                r = _report(results, run, task, "compare")
                if r:
                    lines.append(f"| `{name}` | {100 * d['expert_fraction']:.0f} % | {d['noise']} | {task} | {_row(r)} |")
        lines += _figure_link(figures.get("robustness"), out, "robustness")
    if figures.get("learning_curves") or figures.get("dthrl_vs_hac"):
        lines += [
            "",
            "## Learning curves",
            "",
            f"Every {plan['eval_every']} training steps (MTGC-DT) or {plan['hac_env_steps'] // plan['hac_curve_points']} "
            f"environment macro steps (HAC online), {plan['curve_episodes']} episodes per task in ManiSkill (the same "
            f"seeds, {TUNE_BASE_SEED} + i, at every point; not the evaluation seeds).",
        ]
        lines += _figure_link(figures.get("learning_curves"), out, "learning curves")
        lines += _figure_link(figures.get("dthrl_vs_hac"), out, "DT-HRL vs HAC")
    lines += ["", "## Training time", "", "| run | method | steps (updates for HAC) | seconds (this run, learning curve included) |",
              "|---|---|---|---|"]
    for name, r in runs.items():
        lines.append(f"| {name} | {r.get('method', 'mtgc_dt')} | {r['steps']} | {r['seconds']:.0f} |")
    bench = results["model_bench"]
    lines += ["", "## Against the peer: `transformers.DecisionTransformerModel`", ""]
    if bench is None:
        lines.append("Not measured in this run: the peer is not installed (`make bench-model` installs and runs it).")
    else:
        s = bench["settings"]
        lines += [
            f"`dthrl bench-model` ({bench['peer']}, torch {bench['torch']}, {bench['threads']} threads): width "
            f"{s['embed_dim']}, {s['layers']} layers, {s['heads']} heads, the same {s['train_steps']} batches of "
            f"{s['batch_size']} episodes from the ManiSkill dataset for every model; latency: batch 1, "
            f"context {s['context']} macro steps, median (95th percentile) of {s['decisions']} calls.",
            "",
            "| model | parameters | tokens/step | training tokens/s | macro steps/s | tokens/s vs peer | latency ms | `DTPolicy.act` ms |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for name, m in bench["models"].items():
            vs = f"{m['throughput_vs_peer']:.2f}x"
            act = f"{m['policy_latency']['median_ms']:.2f}" if "policy_latency" in m else "–"
            lines.append(
                f"| {name} | {m['parameters']:,} | {m['tokens_per_step']} | {m['train']['tokens_per_second']:,.0f} | "
                f"{m['train']['macro_steps_per_second']:,.0f} | {vs} | {m['latency']['median_ms']:.2f} "
                f"({m['latency']['p95_ms']:.2f}) | {act} |")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    tmp = out + ".tmp"
    with open(tmp, "w") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(tmp, out)
