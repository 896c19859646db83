"""``dthrl results``: train the MTGC-DT variants, evaluate them in both simulators and write
``docs/RESULTS.md`` with PNG learning curves.

    dthrl results --maniskill-dataset runs/datasets/maniskill.h5 --robosuite-dataset runs/datasets/robosuite.h5

What it runs (every piece is cached under ``--runs``, so a rerun or an interrupted run only does
what is missing; a cached evaluation is reused only for the same checkpoint bytes and settings):

1. Training: ``rtg``, ``goal`` and ``goal_pel`` on the ManiSkill dataset, each with a learning
   curve (``curve_episodes`` fixed-seed episodes per task in ManiSkill every ``eval_every`` steps),
   ``goal_pel`` on the robosuite dataset, and ``goal_pel`` without hindsight relabelling and
   without the task embedding (ablations of our additions).
2. Evaluation of the final checkpoint of each run (no checkpoint selection): the ManiSkill
   variants in ManiSkill, ``goal_pel`` of each simulator in both simulators (cross-simulator),
   ``seeds`` runs x ``episodes`` episodes per task.
3. The peer benchmark (``policies.model_bench``) when ``transformers`` is installed.
4. ``RESULTS.md``: the tables, and figures ``learning_curves.png`` (success and mean macro steps
   vs training step, per task and variant, as the paper's figures 5 and 6).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from dataclasses import asdict, dataclass
from typing import Optional

VARIANT_ORDER = ("rtg", "goal", "goal_pel")
TASK_ORDER = ("stack", "sort")
BACKEND_LABEL = {"maniskill": "ManiSkill", "robosuite": "robosuite"}


@dataclass
class ResultsPlan:
    """Sizes of one results run (``--quick`` shrinks them for a smoke run)."""

    steps: int = 3000
    eval_every: int = 500
    curve_episodes: int = 10
    episodes: int = 5
    seeds: int = 40
    workers: int = 2
    base_seed: int = 100_000
    embed_dim: Optional[int] = None
    """None: ``TrainConfig``'s default width (the tests set a tiny one)."""

    @classmethod
    def quick(cls) -> "ResultsPlan":
        return cls(steps=300, eval_every=100, curve_episodes=3, episodes=1, seeds=5)


@dataclass
class RunSpec:
    name: str
    dataset_backend: str
    variant: str
    curve: bool
    relabel: bool = True
    """Hindsight relabelling (False: the ablation)."""
    task_embedding: bool = True
    """The task embedding (False: the ablation)."""


def plan_runs(have_robosuite: bool) -> list[RunSpec]:
    """The training runs, the method first (so that a run cut short has its headline figures)."""
    runs = [RunSpec("maniskill_goal_pel", "maniskill", "goal_pel", curve=True)]
    if have_robosuite:
        runs.append(RunSpec("robosuite_goal_pel", "robosuite", "goal_pel", curve=False))
    runs += [RunSpec(f"maniskill_{v}", "maniskill", v, curve=True) for v in ("goal", "rtg")]
    return runs + [RunSpec("maniskill_goal_pel_no_relabel", "maniskill", "goal_pel", curve=False, relabel=False),
                   RunSpec("maniskill_goal_pel_no_task_embedding", "maniskill", "goal_pel", curve=False,
                           task_embedding=False)]


def plan_evaluations(runs: list[RunSpec]) -> list[tuple[str, str]]:
    """(run name, evaluation backend): every run in its own simulator, goal_pel also in the other."""
    evals = [(r.name, r.dataset_backend) for r in runs]
    other = {"maniskill": "robosuite", "robosuite": "maniskill"}
    evals += [(r.name, other[r.dataset_backend]) for r in runs
              if r.variant == "goal_pel" and r.relabel and r.task_embedding]
    return evals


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


def _train_run(spec: RunSpec, dataset: str, plan: ResultsPlan, folder: str, progress: bool) -> dict:
    from .evaluate import learning_curve_evaluator
    from .train import TrainConfig, train

    cfg = TrainConfig(variant=spec.variant, steps=plan.steps, eval_every=plan.eval_every if spec.curve else 0,
                      checkpoint_every=max(plan.steps // 3, 1), relabel=spec.relabel,
                      task_embedding=spec.task_embedding)
    if plan.embed_dim is not None:
        cfg.embed_dim, cfg.heads = plan.embed_dim, 2
    summary_path = os.path.join(folder, "summary.json")
    if os.path.exists(summary_path) and os.path.exists(os.path.join(folder, "ckpt.pt")):
        with open(summary_path) as f:
            summary = json.load(f)
        if summary["train_config"] == asdict(cfg) and summary["dataset"] == dataset:
            return summary  # finished before: keep its figures (and its training time)
    evaluate_fn = learning_curve_evaluator("maniskill", plan.curve_episodes) if spec.curve else None
    start = time.perf_counter()
    try:
        result = train(dataset, folder, cfg, resume=True, progress=progress, evaluate_fn=evaluate_fn)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    summary = {"name": spec.name, "variant": spec.variant, "dataset": dataset, "dataset_backend": spec.dataset_backend,
               "steps": result.steps, "final_loss": result.final_loss, "history": result.history,
               "seconds": time.perf_counter() - start, "tokens_per_second": result.tokens_per_second,
               "train_config": asdict(cfg)}
    with open(summary_path, "w") as f:
        json.dump(summary, f, indent=1)
    return summary


def _cached_eval(checkpoint: str, backend: str, task: str, plan: ResultsPlan, path: str, progress: bool) -> dict:
    from .evaluate import evaluate_checkpoint
    from .train import file_sha256

    key = {"checkpoint_sha256": file_sha256(checkpoint), "backend": backend, "task": task,
           "episodes": plan.episodes, "seeds": plan.seeds, "base_seed": plan.base_seed}
    if os.path.exists(path):
        with open(path) as f:
            cached = json.load(f)
        if cached.get("key") == key:
            return cached
    start = time.perf_counter()
    report = evaluate_checkpoint(checkpoint, task, backend, episodes=plan.episodes, seeds=plan.seeds,
                                 base_seed=plan.base_seed, workers=plan.workers, progress=progress)
    entry = {"key": key, "report": report.to_dict(), "seconds": time.perf_counter() - start}
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(entry, f, indent=1)
    os.replace(tmp, path)
    return entry


def _cached_bench(dataset: str, path: str, progress: bool) -> Optional[dict]:
    from .model_bench import peer_version, run_model_bench

    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    if peer_version() is None:
        return None
    result = run_model_bench(dataset, progress=progress)
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    return result


def run_results(
    maniskill_dataset: str,
    robosuite_dataset: Optional[str],
    out: str = "docs/RESULTS.md",
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    bench: bool = True,
    progress: bool = True,
) -> dict:
    """Everything in the module docstring; returns the collected figures (also in ``runs_dir/results.json``)."""
    from .dataset import load_dataset

    plan = plan or ResultsPlan()
    for path in filter(None, (maniskill_dataset, robosuite_dataset)):
        if not os.path.exists(path):
            raise ValueError(f"{path}: no such dataset (make demos / make demos-robosuite build them)")
    datasets = {"maniskill": maniskill_dataset}
    if robosuite_dataset:
        datasets["robosuite"] = robosuite_dataset
    os.makedirs(os.path.join(runs_dir, "eval"), exist_ok=True)
    started = time.perf_counter()
    runs = plan_runs("robosuite" in datasets)
    trained, evaluations = {}, []
    for spec in runs:  # each run is evaluated as soon as it is trained
        trained[spec.name] = _train_run(spec, datasets[spec.dataset_backend], plan,
                                        os.path.join(runs_dir, "train", spec.name), progress)
        for name, backend in plan_evaluations([r for r in runs if r.name in trained]):
            if any(e["run"] == name and e["backend"] == backend for e in evaluations):
                continue
            checkpoint = os.path.join(runs_dir, "train", name, "ckpt.pt")
            for task in TASK_ORDER:
                entry = _cached_eval(checkpoint, backend, task, plan,
                                     os.path.join(runs_dir, "eval", f"{name}__{backend}__{task}.json"), progress)
                evaluations.append({"run": name, "backend": backend, "task": task, **entry})
    bench_result = _cached_bench(maniskill_dataset, os.path.join(runs_dir, "model_bench.json"), progress) if bench else None
    data_summary = {}
    for backend, path in datasets.items():
        d = load_dataset(path)
        data_summary[backend] = {
            "path": path, "episodes": len(d), "macro_steps": int(d.length.sum()),
            "expert_share": float((d.quality == 0).mean()), "success_rate": float(d.success.mean()),
        }
    results = {
        "generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "machine": _machine(), "software": _software(), "plan": asdict(plan), "datasets": data_summary,
        "runs": trained, "evaluations": evaluations, "model_bench": bench_result,
        "seconds": time.perf_counter() - started, "runs_dir": runs_dir,
    }
    with open(os.path.join(runs_dir, "results.json"), "w") as f:
        json.dump(results, f, indent=1)
    figures_dir = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    figure = plot_learning_curves(trained, os.path.join(figures_dir, "learning_curves.png"))
    write_markdown(results, out, figure)
    return results


# ---- figures and tables ------------------------------------------------------------------------

CURVE_ROWS = (("success", "success (%)", 100.0), ("return", "normalized return", 1.0),
              ("macro_steps", "mean macro steps on successes", 1.0))


def plot_learning_curves(trained: dict, path: str) -> Optional[str]:
    """Success rate, normalized return and mean macro steps on successes vs training step, per
    task (columns) and variant (lines); None when no run has a learning curve."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = {r["variant"]: r["history"] for r in trained.values()
              if r["history"] and r["dataset_backend"] == "maniskill" and r["train_config"]["relabel"]
              and r["train_config"]["task_embedding"]}
    if not curves:
        return None
    fig, axes = plt.subplots(len(CURVE_ROWS), len(TASK_ORDER), figsize=(5 * len(TASK_ORDER), 9), sharex=True)
    for col, task in enumerate(TASK_ORDER):
        for variant in VARIANT_ORDER:
            if variant not in curves:
                continue
            steps = [h["step"] for h in curves[variant]]
            for row, (key, _, scale) in enumerate(CURVE_ROWS):
                values = [float("nan") if h[f"{task}_{key}"] is None else scale * h[f"{task}_{key}"] for h in curves[variant]]
                axes[row, col].plot(steps, values, marker="o", label=variant)
        axes[0, col].set_title(f"{'Sequential Stacking' if task == 'stack' else 'Spatial Sorting'} (ManiSkill)")
        axes[0, col].set_ylim(-5, 105)
        axes[1, col].set_ylim(-0.05, 1.05)
        axes[2, col].set_ylim(bottom=0)  # a detour or two should not look like a cliff
        axes[-1, col].set_xlabel("training step")
        for row, (_, label, _) in enumerate(CURVE_ROWS):
            axes[row, col].set_ylabel(label)
            axes[row, col].grid(alpha=0.3)
    axes[0, 0].legend()
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _pm(mean: float, std: float, scale: float = 100.0, spec: str = ".1f") -> str:
    return f"{scale * mean:{spec}} ± {scale * std:{spec}}"


def _row(r: dict) -> str:
    steps = "n/a" if r["mean_macro_steps"] is None else f"{r['mean_macro_steps']:.2f} ({r['optimal_ratio']:.2f})"
    return (f"{_pm(r['success_rate_mean'], r['success_rate_std'])} % | {r['normalized_return']:.3f} | {steps} | "
            f"{_pm(r['normalized_score'], r['normalized_score_std'], scale=1.0)}")


def write_markdown(results: dict, out: str, figure: Optional[str]) -> None:
    plan, evals = results["plan"], results["evaluations"]
    by = {(e["run"], e["backend"], e["task"]): e["report"] for e in evals}
    train_backend = {name: r["dataset_backend"] for name, r in results["runs"].items()}
    lines = [
        "# Results",
        "",
        f"Generated by `dthrl results` (`make results`) on {results['generated']}; do not edit by hand.",
        f"Machine: {results['machine']}; {results['software']}. Compute time of all pieces: training "
        f"{sum(r['seconds'] for r in results['runs'].values()) / 60:.1f} min (learning curves included), "
        f"evaluation {sum(e['seconds'] for e in evals) / 60:.1f} min; every figure is in "
        f"`{results['runs_dir']}/results.json`.",
        "",
        "## Setup",
        "",
        "| training dataset | episodes | macro steps | expert share | success in the data |",
        "|---|---|---|---|---|",
    ]
    for backend, d in results["datasets"].items():
        lines.append(f"| {BACKEND_LABEL[backend]} (`{d['path']}`) | {d['episodes']} | {d['macro_steps']} | "
                     f"{100 * d['expert_share']:.1f} % | {100 * d['success_rate']:.1f} % |")
    cfg = next(iter(results["runs"].values()))["train_config"]
    lines += [
        "",
        f"One model for both tasks per run: width {cfg['embed_dim']}, {cfg['layers']} layers, {cfg['heads']} heads, "
        f"{plan['steps']} steps of batch {cfg['batch_size']}, AdamW lr {cfg['lr']}, seed {cfg['seed']}; "
        f"`goal_pel` with PEL coefficient {cfg['pel_coef']} and growth {cfg['pel_growth']}; hindsight relabelling "
        "in the goal variants. Checkpoint selection: none, the final step's checkpoint is evaluated.",
        f"Evaluation: {plan['seeds']} runs x {plan['episodes']} episodes per task (run k, episode i: simulator seed "
        f"{plan['base_seed']} + 1000 k + i), greedy actions; mean ± std across the runs. Normalized return = "
        "0.9^(steps − optimal) on success, 0 otherwise; macro steps on successes with their ratio to the optimal "
        "plan; normalized score = 100 · success · min(1, optimal/steps) (docs/mtgc_dt.md).",
        "",
        "## Variants (trained on ManiSkill data, evaluated in ManiSkill)",
        "",
        "| variant | task | success | normalized return | macro steps (ratio to optimal) | normalized score |",
        "|---|---|---|---|---|---|",
    ]
    rows = [(f"maniskill_{v}", f"`{v}`") for v in VARIANT_ORDER]
    rows.append(("maniskill_goal_pel_no_relabel", "`goal_pel` without hindsight relabelling"))
    rows.append(("maniskill_goal_pel_no_task_embedding", "`goal_pel` without the task embedding"))
    for run, label in rows:
        for task in TASK_ORDER:
            r = by.get((run, "maniskill", task))
            if r:
                lines.append(f"| {label} | {task} | {_row(r)} |")
    lines += [
        "",
        "## Across simulators (`goal_pel`)",
        "",
        "| trained on | evaluated in | task | success | normalized return | macro steps (ratio) | normalized score |",
        "|---|---|---|---|---|---|---|",
    ]
    for (run, backend, task), r in by.items():
        if run in ("maniskill_goal_pel", "robosuite_goal_pel"):
            lines.append(f"| {BACKEND_LABEL[train_backend[run]]} | {BACKEND_LABEL[backend]} | {task} | {_row(r)} |")
    if figure:
        rel = os.path.relpath(figure, os.path.dirname(os.path.abspath(out)))
        lines += [
            "",
            "## Learning curves",
            "",
            f"Every {plan['eval_every']} training steps, {plan['curve_episodes']} episodes per task in ManiSkill "
            "(the same seeds, 900000 + i, at every point; these are not the evaluation seeds above).",
            "",
            f"![learning curves]({rel})",
        ]
    lines += ["", "## Training time", "", "| run | steps | final loss | seconds (this run, learning curve included) |",
              "|---|---|---|---|"]
    for name, r in results["runs"].items():
        lines.append(f"| {name} | {r['steps']} | {r['final_loss']:.4f} | {r['seconds']:.0f} |")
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
