"""The figures of ``dthrl reproduce`` (PNG): the main comparison, the learning curves, the settings with
headroom, the generalization to more cubes, the long-horizon study's success against N. Each
``plot_*`` returns the file written, or None with nothing to draw; matplotlib is imported only when
a figure is drawn (Agg backend)."""

from __future__ import annotations

import os
from typing import Optional

from experiments.plan import TASK_ORDER


def _task_title(task: str) -> str:
    return "Sequential Stacking" if task == "stack" else "Spatial Sorting"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _short(label: str) -> str:
    return label.replace("MTGC-DT ", "").replace("`", "")


def _error_bars(cis: list[dict]) -> list[list[float]]:
    return [[100 * (c["mean"] - c["low"]) for c in cis], [100 * (c["high"] - c["mean"]) for c in cis]]


def _axes(ax, ylabel: str, ylim: tuple, grid: str = "both") -> None:
    ax.set_ylabel(ylabel)
    ax.set_ylim(*ylim)
    ax.grid(axis=grid, alpha=0.3)


def _save_figure(fig, path: str) -> str:
    plt = _pyplot()
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_comparison(results: dict, path: str) -> Optional[str]:
    """Success per contender and task, mean over training seeds with its bootstrap interval, the planner a line."""
    seeded = results.get("seeded") or {}
    keys = list(seeded.get("summary", {}))
    if not keys:
        return None
    import numpy as np

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(12, 4.5))
    width = 0.8 / len(TASK_ORDER)
    for k, task in enumerate(TASK_ORDER):
        cis = [seeded["summary"][m][task]["success"] for m in keys]
        means = np.array([100 * c["mean"] for c in cis])
        ax.bar(np.arange(len(keys)) + (k - 0.5 * (len(TASK_ORDER) - 1)) * width, means, width, yerr=np.array(_error_bars(cis)),
               capsize=3, label=_task_title(task))
    planner = seeded.get("planner", {})
    if planner:
        ax.axhline(100 * min(p["success_rate"] for p in planner.values()), color="k", lw=0.8, ls=":", label="planner")
    ax.set_xticks(np.arange(len(keys)))
    ax.set_xticklabels([_short(seeded["labels"][m]) for m in keys], rotation=30, ha="right", fontsize=8)
    _axes(ax, "success (%)", (0, 105), "y")
    ax.legend(fontsize=8)
    seeds = seeded["summary"][keys[0]]["both"]["success"]["seeds"]
    ax.set_title(f"Same ManiSkill data and primitives: mean over {seeds} training seeds, 95 % bootstrap interval")
    return _save_figure(fig, path)


def plot_headroom(results: dict, path: str) -> Optional[str]:
    """Success (both tasks) per setting and contender, mean over training seeds with its interval."""
    seeded = results.get("seeded") or {}
    headroom = {key: h for key, h in (results.get("headroom") or {}).items() if h["summary"]}  # recorded rows only
    if not seeded.get("summary") or not headroom:
        return None
    import numpy as np

    plt = _pyplot()
    settings = [("main", seeded["summary"])] + [(h["title"], h["summary"]) for h in headroom.values()]
    keys = list(seeded["summary"])
    fig, ax = plt.subplots(figsize=(13, 4.8))
    width = 0.8 / len(keys)
    cmap = plt.get_cmap("tab20")
    missing = {"mean": np.nan, "low": np.nan, "high": np.nan}  # a contender a setting did not run
    for j, key in enumerate(keys):
        cis = [summary[key]["both"]["success"] if key in summary else missing for _, summary in settings]
        means = np.array([100 * c["mean"] for c in cis])
        err = np.nan_to_num(np.array(_error_bars(cis)))
        ax.bar(np.arange(len(settings)) + (j - 0.5 * (len(keys) - 1)) * width, means, width, yerr=err, capsize=1.5,
               color=cmap(j % 20), label=_short(seeded["labels"][key]))
    ax.set_xticks(np.arange(len(settings)))
    ax.set_xticklabels([t for t, _ in settings], fontsize=8)
    _axes(ax, "success, both tasks (%)", (0, 105), "y")
    ax.legend(fontsize=6, ncol=4, loc="lower left")
    ax.set_title("Success per setting: mean over training seeds, 95 % bootstrap interval (ManiSkill)")
    return _save_figure(fig, path)


def plot_seeded_curves(results: dict, path: str) -> Optional[str]:
    """Success vs training per task, each curve contender's mean over seeds with its band; beside them
    HAC online's against environment macro steps (seeds matched by order), with the offline rows' logged
    macro steps."""
    curves = results.get("curves") or {}
    online = {row: band for row, band in (results["seeded"].get("online_curves") or {}).items() if band}
    if not curves and not online:
        return None
    plt, labels = _pyplot(), results["seeded"]["labels"]
    task_panels = TASK_ORDER if curves else ()  # no empty panels when only HAC online has a curve
    columns = len(task_panels) + (1 if online else 0)
    fig, axes = plt.subplots(1, columns, figsize=(5 * columns, 4.2), squeeze=False)
    cmap = plt.get_cmap("tab10")
    for col, task in enumerate(task_panels):
        ax = axes[0, col]
        for j, (key, curve) in enumerate(curves.items()):
            mean = [100 * c["mean"] for c in curve[task]]
            ax.plot(curve["steps"], mean, marker="o", markersize=3, color=cmap(j % 10),
                    label=labels.get(key, key).replace("`", ""))
            ax.fill_between(curve["steps"], [100 * c["low"] for c in curve[task]], [100 * c["high"] for c in curve[task]],
                            color=cmap(j % 10), alpha=0.18, linewidth=0)
        ax.set_title(f"{_task_title(task)}: success vs training step")
        ax.set_xlabel("training step (HAC offline: update)")
        _axes(ax, "success, tuning episodes (%)", (-5, 105))
    if curves:
        seeds = max(c["seeds"] for c in curves.values())
        axes[0, 0].legend(fontsize=7, title=f"mean, 95 % band over {seeds} training seeds", title_fontsize=7)
    if online:
        ax = axes[0, -1]
        for r, (row, band) in enumerate(online.items()):
            seeds = f"{band['seeds']} seed{'s' if band['seeds'] > 1 else ''}"
            for t, task in enumerate(TASK_ORDER):
                ax.plot(band["steps"], [100 * c["mean"] for c in band[task]], marker="o", markersize=3, color=cmap(t),
                        ls=("-", "--", ":")[r % 3], label=f"{labels.get(row, row)}, {task} ({seeds})")
                if band["seeds"] > 1:
                    ax.fill_between(band["steps"], [100 * c["low"] for c in band[task]],
                                    [100 * c["high"] for c in band[task]], color=cmap(t), alpha=0.12, linewidth=0)
        logged = (results.get("datasets") or {}).get("maniskill")
        if logged:  # what the offline rows learn from, on the same axis
            ax.axvline(logged["macro_steps"], color="k", lw=0.8, ls=":",
                       label=f"offline rows' data: {logged['episodes']} episodes, {logged['macro_steps']:,} macro steps")
        ax.set_title("HAC online: success vs environment macro steps")
        ax.set_xlabel("environment macro steps of training (each row's backend)")
        _axes(ax, "success, tuning episodes (%)", (-5, 105))
        ax.legend(fontsize=7)
    return _save_figure(fig, path)


def plot_generalization(results: dict, path: str) -> Optional[str]:
    """Success vs number of cubes per task: each generalization row, the planner dashed, the trained
    sizes shaded."""
    g = results.get("generalization") or {}
    if not g.get("rows") or not g.get("planner"):  # the held-out row alone has no sizes to plot
        return None
    fig, axes = _pyplot().subplots(1, len(TASK_ORDER), figsize=(11, 4), sharey=True)
    for ax, task in zip(axes, TASK_ORDER):
        sizes = g["sizes"][task]
        ax.axvspan(min(g["trained_sizes"]) - 0.5, max(g["trained_sizes"]) + 0.5, color="0.9", label="trained sizes")
        for j, (key, row) in enumerate(g["rows"].items()):
            cells = row["cells"][task]
            xs = [n for n in sizes if str(n) in cells]
            cis = [cells[str(n)]["success"] for n in xs]
            ax.errorbar(xs, [100 * c["mean"] for c in cis], capsize=3, marker="os^vD"[j % 5], lw=1.2,
                        yerr=_error_bars(cis), label=_short(row["label"]))
        planner = g["planner"][task]
        ax.plot(sizes, [100 * planner[str(n)]["success_rate"] for n in sizes], "k:", lw=1, label="planner")
        ax.set_xticks(sizes)
        ax.set_xlabel("cubes in the scene")
        ax.set_title(_task_title(task))
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success (%)")
    axes[-1].legend(fontsize=7, loc="lower left")
    seeds = max(len(row["runs"]) for row in g["rows"].values())
    fig.suptitle(f"Zero-shot to more cubes (ManiSkill, fresh seeds, greedy): mean over {seeds} training seeds, 95 % interval",
                 fontsize=10)
    return _save_figure(fig, path)


def plot_success_against_n(results: dict, path: str) -> Optional[str]:
    """Success against N per contender in the primary setting, mean over seeds with its Student-t
    interval, the planners dashed, the training sizes shaded."""
    from experiments.long_horizon import PLANNERS, TRAINING_SIZES
    from experiments.long_horizon_results import LABELS

    primary = next((r for r in results.values() if "verdict" in r), None)
    if not primary:
        return None
    fig, ax = _pyplot().subplots(figsize=(7, 4))
    ax.axvspan(min(TRAINING_SIZES) - 0.5, max(TRAINING_SIZES) + 0.5, color="0.9", label="training sizes")
    for j, (contender, by_n) in enumerate(primary["cells"].items()):
        xs = sorted(int(n) for n in by_n)
        cis = [by_n[str(n)]["success"] for n in xs]
        style = {"ls": ":", "marker": "+", "color": "k" if contender == "planner_camera" else "0.5"} \
            if contender in PLANNERS else {"marker": "os^vD"[j % 5], "capsize": 3}
        ax.errorbar(xs, [100 * c["mean"] for c in cis], yerr=_error_bars(cis), lw=1.2, label=LABELS.get(contender, contender),
                    **style)
    sizes = range(min(TRAINING_SIZES), max(int(n) for by_n in primary["cells"].values() for n in by_n) + 1)
    ax.set_xticks(list(sizes))
    ax.set_xlim(sizes[0] - 0.5, sizes[-1] + 0.5)
    ax.set_xlabel("cubes in the scene")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title("Long-horizon rearrangement, ManiSkill, camera state: mean over training seeds, t 95 %", fontsize=9)
    return _save_figure(fig, path)
