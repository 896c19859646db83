"""The long-horizon study's results, from its records (``experiments.long_horizon``'s pieces): per
setting, contender and N the success over training seeds (mean and Student-t interval) with the
secondary metrics; the primary comparisons with the exact paired sign-flip test over seeds,
Holm-corrected across them; issue 51's verdict rule; the smallest difference the design could have
detected; and the figure of success against N.

Pairs are seed by seed (training seed i of one contender against seed i of the other, both on the
same scenes), as every comparison in the protocol (``policies.evaluation.stats``). A comparison is
made on the seeds both sides hold and says so while either side is short of its declared seeds;
the verdict waits for every one of them.
"""

from __future__ import annotations

import os
from typing import Optional

import numpy as np

from experiments.long_horizon import (
    CORES,
    FROZEN,
    MAKING_MISSING,
    PLANNERS,
    RECORDS,
    SCENES,
    SEEDS,
    STUDY,
    TARGET_HOURS,
    TEST_BASE_SEED,
    TRAINING_SIZES,
    TUNING_SEEDS,
    ZERO_SHOT,
    Piece,
    cut_plan,
    eval_piece,
    price_lines,
    priced_lines,
    read_costs,
    total,
)
from experiments.markdown import ci, prose, table
from policies.evaluation.metrics import episode_score
from policies.evaluation.stats import LEVEL, holm, paired_difference, t_interval

OURS = "mtgc_dt"
EQUAL_INFORMATION = ("memoryless_twin", "bc_step_filtered", "cql")
"""The primary comparisons: ours against each at every zero-shot size, one Holm family."""
SECONDARY = ("hac_online",)
"""Compared the same way outside the family (5 seeds where the plan cut it: issue 51 allows it)."""
WIN_OVER_BEST, WIN_OVER_TWIN, GAP_CLOSED, IN_DISTRIBUTION = 0.05, 0.03, 0.5, 0.01
"""Issue 51's win: at least +5 points over the best equal-information contender and +3 over the
memoryless twin (each significant after Holm), at least half of the gap to the camera planner
closed, and at most 1 point below the best contender tested in distribution (N = 3..6)."""
POWER = 0.8
LABELS = {"mtgc_dt": "MTGC-DT with history (ours)", "memoryless_twin": "memoryless twin",
          "bc_step_filtered": "step-filtered BC", "cql": "discrete CQL", "hac_online": "HAC online (ManiSkill)",
          "planner_camera": "planner, camera state", "planner_true": "planner, true state (reference)"}


def _episodes(store, setting, contender: str, seed: int, n: int) -> Optional[dict]:
    piece = eval_piece(setting, contender, seed, n)
    record = store.find(piece.kind, piece.name, piece.key)
    return None if record is None else record["data"]["episodes"]


def _cell(per_seed: dict, planner: Optional[dict]) -> dict:
    """A (contender, N) cell from its seeds' episode columns (seed -> columns): success per seed and
    its interval; pooled over the episodes, the normalised score, the recovery rate after a failed
    primitive, the share of episodes ending with a hidden cube off its goal, and macro steps against
    the camera planner's."""
    success = [float(np.mean(e["success"])) for e in per_seed.values()]
    failed = [(f > 0, s) for e in per_seed.values() for f, s in zip(e["failed_primitives"], e["success"])]
    episodes = [s for e in per_seed.values() for s in e["success"]]
    scores = [episode_score(s, o, m)
              for e in per_seed.values() for s, o, m in zip(e["success"], e["optimal_steps"], e["macro_steps"])]
    hidden = [h > 0 for e in per_seed.values() for h in e.get("hidden_misplaced", [])]
    cell = {"seeds": sorted(per_seed), "per_seed": success, "success": t_interval(success).to_dict(),
            "episodes": len(episodes), "normalized_score": float(np.mean(scores)),
            "recovery_rate": (float(np.mean([s for f, s in failed if f])) if any(f for f, _ in failed) else None),
            "failed_episodes": int(sum(f for f, _ in failed)),
            "hidden_left_wrong": float(np.mean(hidden)) if hidden else None}
    if planner is not None:  # macro steps against the camera planner's, on the scenes both solved
        ratios = [m / p for e in per_seed.values()
                  for m, s, p, ps in zip(e["macro_steps"], e["success"], planner["macro_steps"], planner["success"])
                  if s and ps and p]
        cell["steps_over_planner"] = float(np.mean(ratios)) if ratios else None
    return cell


def setting_results(store, setting) -> dict:
    """Every cell of one setting the store holds: {contender: {N: cell}} (a planner: one seed)."""
    cells: dict = {}
    for n in setting.sizes:
        planner = _episodes(store, setting, "planner_camera", 0, n)
        for contender in (*setting.learners, *PLANNERS):
            if n not in setting.sizes_of(contender):
                continue
            runs = {seed: e for seed in range(setting.runs_of(contender))
                    if (e := _episodes(store, setting, contender, seed, n)) is not None}
            if runs:
                cells.setdefault(contender, {})[n] = _cell(runs, None if contender in PLANNERS else planner)
    return cells


def detectable_difference(differences, comparisons: int, level: float = LEVEL, power: float = POWER) -> Optional[float]:
    """The smallest true difference the paired design detects with ``power`` at Holm's strictest
    step (``level`` / ``comparisons``, two-sided), from the observed spread of the per-seed
    ``differences`` (a normal approximation with Student-t quantiles): (t_{1 - a/2} + t_power) * sd / sqrt(S)."""
    from scipy import stats as scipy_stats

    d = np.asarray(differences, dtype=np.float64)
    if len(d) < 2 or d.std(ddof=1) == 0:  # no spread seen: nothing to size a difference by
        return None
    df = len(d) - 1
    quantiles = scipy_stats.t.ppf(1 - level / comparisons / 2, df) + scipy_stats.t.ppf(power, df)
    return float(quantiles * d.std(ddof=1) / np.sqrt(len(d)))


def comparisons(cells: dict, setting) -> list:
    """Ours against each equal-information contender (the Holm family) and each secondary one at
    every zero-shot size, on the seeds both hold; Holm's adjusted p across the family."""
    out = []
    ours = cells.get(OURS, {})
    for other in (*EQUAL_INFORMATION, *SECONDARY):
        for n in ZERO_SHOT:
            if n not in ours or n not in cells.get(other, {}):
                continue
            a, b = ours[n], cells[other][n]
            seeds = sorted(set(a["seeds"]) & set(b["seeds"]))
            if len(seeds) < 2:
                continue
            x = [a["per_seed"][a["seeds"].index(s)] for s in seeds]
            y = [b["per_seed"][b["seeds"].index(s)] for s in seeds]
            paired = paired_difference(x, y).to_dict()
            complete = len(seeds) == setting.runs_of(OURS) and len(seeds) == setting.runs_of(other)
            out.append({"other": other, "n": n, "seeds": seeds, "complete": complete, "family": other in EQUAL_INFORMATION,
                        "ours_per_seed": x, "other_per_seed": y, **paired})
    family = [c for c in out if c["family"]]
    for c, adjusted in zip(family, holm([c["p"] for c in family]) if family else []):
        c["holm_p"] = adjusted
        c["detectable"] = detectable_difference(np.subtract(c["ours_per_seed"], c["other_per_seed"]), len(family))
    return out


def verdict(cells: dict, compared: list, setting) -> dict:
    """Issue 51's rule on the primary setting, or what it still waits for."""
    family = [c for c in compared if c["family"]]
    expected = len(EQUAL_INFORMATION) * len(ZERO_SHOT)
    if len(family) < expected or not all(c["complete"] for c in family):
        return {"state": "pending", "complete": sum(c["complete"] for c in family), "expected": expected}
    by = {(c["other"], c["n"]): c for c in family}
    checks = {}
    for n in ZERO_SHOT:
        best = max(EQUAL_INFORMATION, key=lambda o: cells[o][n]["success"]["mean"])
        over_best, over_twin = by[best, n], by["memoryless_twin", n]
        planner = cells.get("planner_camera", {}).get(n)
        gap = planner["success"]["mean"] - cells[best][n]["success"]["mean"] if planner else None
        checks[n] = {"best": best,
                     "over_best": over_best["difference"]["mean"] >= WIN_OVER_BEST and over_best["holm_p"] < LEVEL,
                     "over_twin": over_twin["difference"]["mean"] >= WIN_OVER_TWIN and over_twin["holm_p"] < LEVEL,
                     "gap_closed": (over_best["difference"]["mean"] / gap) if gap and gap > 0 else None}
    ours_in = [cells[OURS][n]["success"]["mean"] for n in TRAINING_SIZES if n in cells.get(OURS, {})]
    others_in = {o: [cells[o][n]["success"]["mean"] for n in TRAINING_SIZES if n in cells.get(o, {})]
                 for o in EQUAL_INFORMATION}
    others_in = {o: v for o, v in others_in.items() if len(v) == len(ours_in) and v}
    in_distribution = (float(np.mean(ours_in)) - max(float(np.mean(v)) for v in others_in.values())
                       if ours_in and others_in else None)
    win = all(c["over_best"] and c["over_twin"] and (c["gap_closed"] or 0) >= GAP_CLOSED for c in checks.values()) \
        and in_distribution is not None and in_distribution >= -IN_DISTRIBUTION
    largest = max((c["detectable"] for c in family if c["detectable"] is not None), default=None)
    return {"state": "win" if win else "no win", "checks": checks, "in_distribution": in_distribution,
            "detectable": largest}


def study_results(store, plan: tuple) -> dict:
    """{setting name: {"cells", "comparisons", "verdict" (the primary setting only)}} for the
    settings of ``plan`` whose records the store holds."""
    out = {}
    for setting in plan:
        cells = setting_results(store, setting)
        if not cells:
            continue
        compared = comparisons(cells, setting)
        out[setting.name] = {"cells": {c: {str(n): cell for n, cell in by_n.items()} for c, by_n in cells.items()},
                             "sizes": list(setting.sizes), "comparisons": compared,
                             **({"verdict": verdict(cells, compared, setting)} if setting.primary else {})}
    return out


# ---- the page's section ------------------------------------------------------------------------

def _found(store, piece: Piece, cache: dict) -> bool:
    """Whether the store holds ``piece``'s record (each record looked up once)."""
    if (piece.kind, piece.name) not in cache:
        cache[piece.kind, piece.name] = store.find(piece.kind, piece.name, piece.key) is not None
    return cache[piece.kind, piece.name]


def study_rows(store, records: str = RECORDS, maker=None) -> dict:
    """The section's entry of the results: the plan that fits (``cut_plan``), each of its records
    served from ``store`` or pending with its share of the price; per price line, its records, those
    in the store and the CPU hours still needed. With a ``maker`` (not store-only) the pieces it can
    make are made first (``StudyMaker.make``; not the rest: ``MAKING_MISSING``). Prints the pending lines."""
    costs = read_costs(records)
    capacity = TARGET_HOURS * CORES
    cuts, plan = cut_plan(STUDY, costs, capacity)
    if maker is not None and not store.store_only:
        maker.make(plan)
    found: dict = {}
    lines = []
    for line in priced_lines(plan, costs):
        recorded = [p for p in line["pieces"] if _found(store, p, found)]
        pending_s = sum(p.cpu_s for p in line["pieces"] if not _found(store, p, found))
        lines.append({"setting": line["setting"], "piece": line["piece"], "records": line["count"],
                      "recorded": len(recorded), "cpu_hours": line["cpu_hours"], "pending_cpu_hours": pending_s / 3600})
    pending = sorted(f"{kind}/{name}" for (kind, name), held in found.items() if not held)
    out = {"settings": [s.name for s in plan], "scenes": SCENES, "test_base_seed": TEST_BASE_SEED,
           "tuning_seeds": [TUNING_SEEDS[0], TUNING_SEEDS[-1]], "training_seeds": SEEDS,
           "contenders": {c: flags for c, (_, flags) in FROZEN.items()}, "lines": lines,
           "recorded": sorted(f"{kind}/{name}" for (kind, name), held in found.items() if held), "pending": pending,
           "pending_cpu_hours": sum(line["pending_cpu_hours"] for line in lines),
           "plan_cpu_hours": sum(line["cpu_hours"] for line in lines), "capacity_cpu_hours": capacity,
           "total_cpu_hours": total(price_lines(STUDY, costs)), "cuts": cuts, "making": MAKING_MISSING,
           "results": study_results(store, plan)}
    _print_pending(out)
    return out


def _print_pending(study: dict) -> None:
    print(f"long-horizon study: {len(study['recorded'])} of {len(study['recorded']) + len(study['pending'])} records "
          f"in the store; pending, priced at {study['pending_cpu_hours']:.1f} CPU h of {study['plan_cpu_hours']:.1f}:")
    for line in study["lines"]:
        if line["recorded"] < line["records"]:
            print(f"  {line['setting']:<24} {line['piece']:<78} {line['records'] - line['recorded']:>5} records "
                  f"{line['pending_cpu_hours']:7.2f} CPU h")
    print(f"  not made by dthrl reproduce --sections long-horizon: {study['making']}")


def long_horizon_section(results: dict, out: str = "", figures: dict = None) -> list[str]:
    """RESULTS.md's "Long-horizon study (issue 51)": what is recorded, what is pending and its price."""
    study = results.get("long_horizon")
    if not study:
        return []
    records = len(study["recorded"]) + len(study["pending"])
    rows = [[line["setting"], line["piece"], f"{line['recorded']} of {line['records']}", f"{line['pending_cpu_hours']:.2f}"]
            for line in study["lines"]]
    fields = dict(study, records=records, held=len(study["recorded"]), first_seed=study["test_base_seed"],
                  last_seed=study["test_base_seed"] + study["scenes"] - 1, tuning_first=study["tuning_seeds"][0],
                  tuning_last=study["tuning_seeds"][1], settings=", ".join(study["settings"]))
    cuts = "; ".join(c["cut"] for c in study["cuts"]) or "none"
    return ["", prose("long_horizon", "heading"), "", prose("long_horizon", "intro", fields), "",
            *table(["setting", "piece", "records in the store", "CPU h still needed"], rows),
            "", prose("long_horizon", "cuts", fields, cuts=cuts), "", prose("long_horizon", "making", fields),
            *results_lines(study.get("results") or {}, out, (figures or {}).get("long_horizon"))]


# ---- the page -------------------------------------------------------------------------------------

def _points(x: Optional[float]) -> str:
    return "-" if x is None else f"{100 * x:+.1f}"


def _share(x: Optional[float], digits: int = 0) -> str:
    """A share as a percentage (``digits`` > 0: a ratio with that many decimals); "-" for None."""
    if x is None:
        return "-"
    return f"{x:.{digits}f}" if digits else f"{100 * x:.0f} %"


def _cell_text(cell: Optional[dict], contender: str) -> str:
    if cell is None:
        return ""
    if contender in PLANNERS:  # one run
        return f"{100 * cell['success']['mean']:.1f}"
    return f"{ci(cell['success'])} ({len(cell['seeds'])})"


def results_lines(results: dict, out: str = "", figure: Optional[str] = None) -> list[str]:
    """Per setting: success per contender and N (mean [Student-t 95 %] over seeds, seeds held), the
    comparisons, and in the primary setting the verdict and the figure."""
    lines = []
    for name, r in results.items():
        sizes = sorted({int(n) for by_n in r["cells"].values() for n in by_n})
        rows = [[LABELS.get(c, c)] + [_cell_text(by_n.get(str(n)), c) for n in sizes] for c, by_n in r["cells"].items()]
        lines += ["", prose("long_horizon_results", "cells", setting=name), "",
                  *table(["contender"] + [f"N = {n}" for n in sizes], rows)]
        rows = [[LABELS.get(c, c), str(n), f"{cell['normalized_score']:.1f}", _share(cell.get("steps_over_planner"), 2),
                 _share(cell["recovery_rate"]) + f" of {cell['failed_episodes']}", _share(cell["hidden_left_wrong"])]
                for c, by_n in r["cells"].items() for n in ZERO_SHOT if (cell := by_n.get(str(n)))]
        if rows:
            lines += ["", prose("long_horizon_results", "secondary"), "",
                      *table(["contender", "N", "normalised score", "macro steps / camera planner's",
                              "recovery after a failed primitive", "ended with a hidden cube off its goal"], rows)]
        if r["comparisons"]:
            rows = [[f"ours - {LABELS[c['other']]}", str(c["n"]), f"{len(c['seeds'])}" + ("" if c["complete"] else " (partial)"),
                     ci(c["t_interval"]), f"{c['a_better']}/{c['b_better']}/{c['ties']}", f"{c['p']:.4f}",
                     f"{c['holm_p']:.4f}" if "holm_p" in c else "secondary",
                     "-" if c.get("detectable") is None else f"{100 * c['detectable']:.1f}"] for c in r["comparisons"]]
            lines += ["", prose("long_horizon_results", "comparisons", level=f"{LEVEL:.2f}"), "",
                      *table(["comparison", "N", "seeds", "difference [t 95 %]", "ours better / worse / tied",
                              "sign-flip p", "Holm p", "detectable (points)"], rows)]
        if "verdict" in r:
            lines += ["", verdict_line(r["verdict"])]
        if figure and "verdict" in r:
            lines += ["", f"![success against N]({os.path.relpath(figure, os.path.dirname(os.path.abspath(out)))})"]
    return lines


def _check_words(n: int, c: dict) -> str:
    met = {True: "met", False: "not met"}
    gap = "-" if c["gap_closed"] is None else f"{100 * c['gap_closed']:.0f} %"
    return (f"N = {n}: best other {LABELS[c['best']]}, +5 over it {met[c['over_best']]}, +3 over the twin "
            f"{met[c['over_twin']]}, gap to the camera planner closed {gap}")


def verdict_line(v: dict) -> str:
    """The study's one-line verdict (quoted in the README)."""
    if v["state"] == "pending":
        return prose("long_horizon_results", "verdict-pending", **v)
    checks = "; ".join(_check_words(n, c) for n, c in v["checks"].items())
    return prose("long_horizon_results", "verdict-win" if v["state"] == "win" else "verdict-null", checks=checks,
                 in_distribution=_points(v["in_distribution"]),
                 detectable="-" if v["detectable"] is None else f"{100 * v['detectable']:.1f}")
