"""Do two result files agree statistically? (``dthrl agreement A.json B.json``)

Physics differs across CPUs, so the same command on two machines builds other datasets and models;
what can be claimed across machines is statistical agreement: every success interval over training
seeds both files hold, the pairs apart by ``stats.differ``'s exact two-sided permutation test
(independent samples: two machines' seeds are not paired) marked."""

from __future__ import annotations

from typing import Optional

from experiments.plan import TASK_ORDER
from policies.evaluation.stats import Interval, differ


def success_cells(results: dict) -> dict[tuple, dict]:
    """Every task summary over training seeds in ``results``, keyed by (section, row, task, size or setting)."""
    cells: dict[tuple, dict] = {}
    for key, summary in (results.get("seeded") or {}).get("summary", {}).items():
        for task in TASK_ORDER:
            cells[("main", key, task, "")] = summary[task]
    for setting, section in (results.get("headroom") or {}).items():
        for key, summary in section.get("summary", {}).items():
            for task in TASK_ORDER:
                cells[("headroom", key, task, setting)] = summary[task]
    g = results.get("generalization") or {}
    for row, entry in g.get("rows", {}).items():
        for task, by_size in entry["cells"].items():
            for n, summary in by_size.items():
                cells[("generalization", row, task, f"N={n}")] = summary
        for task, summary in entry.get("robosuite", {}).items():
            cells[("generalization robosuite", row, task, f"N={g['cross_simulator_size']}")] = summary
    if g.get("held_out"):
        for task, summary in g["held_out"]["cells"].items():
            cells[("generalization held-out goals", g["held_out"]["row"], task, "")] = summary
    return cells


def compare_results(a: dict, b: dict) -> list[dict]:
    """The cells both ``a`` and ``b`` hold, in ``a``'s order, with the difference and whether they differ."""
    left, right = success_cells(a), success_cells(b)
    return [{"key": key, "a": left[key]["success"], "b": right[key]["success"],
             "difference": right[key]["success"]["mean"] - left[key]["success"]["mean"],
             "apart": differ(left[key]["per_seed_success"], right[key]["per_seed_success"], paired=False)}
            for key in left if key in right]


def agreement_markdown(a: dict, b: dict, names: tuple[str, str], command: Optional[str] = None) -> list[str]:
    rows = compare_results(a, b)
    apart = [r for r in rows if r["apart"]]
    lines = ["# Do two result files agree?", ""]
    if command:
        lines += [f"Written by `{command}`.", ""]
    for label, name, r in (("A", names[0], a), ("B", names[1], b)):
        lines.append(f"- **{label}** `{name}`: {r.get('command', 'dthrl reproduce')}, {r.get('generated', '?')}, "
                     f"{r.get('machine', 'machine not recorded')}")
    lines += ["", f"{len(rows)} success intervals in both (mean over training seeds [95 % bootstrap interval "
              "over training seeds], %); a pair that differs by the exact two-sided permutation test at level 0.05 "
              "over training seeds (independent samples: every split of the pooled seeds into groups of their "
              "sizes) is marked *, uncorrected for the number of cells. "
              f"Apart: {len(apart)} of {len(rows)}.", "",
              "| section | row | task | size or setting | A | B | B - A (points) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        section, row, task, where = r["key"]
        lines.append(f"| {section} | {row} | {task} | {where or '-'} | {Interval(**r['a']).format()} | "
                     f"{Interval(**r['b']).format()}{' *' if r['apart'] else ''} | {100 * r['difference']:+.1f} |")
    return lines
