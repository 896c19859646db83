"""Markdown tables of the scene-size runs (docs/tasks_and_primitives.md, "Scenes of more cubes"):

    .venv/bin/python scripts/scene_tables.py            # every table whose rows exist

reads runs/scenes/experts_<backend>.jsonl (scripts/scene_experts.sh) and runs/scenes/parity.jsonl
(scripts/scene_parity.sh), in the order the scripts run their rows.
"""

from __future__ import annotations

import json
import os
import sys

RUNS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "runs", "scenes")
with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), "scene_rows.txt")) as _rows_file:
    ORDER = tuple(line.strip() for line in _rows_file if line.strip() and not line.startswith("#"))
"""The rows in the order of the tables (``scene_rows.txt``, which the scripts run)."""


def _rows(name: str) -> list[dict]:
    path = os.path.join(RUNS, name)
    if not os.path.exists(path):
        return []
    with open(path) as f:
        rows = [json.loads(line) for line in f if line.strip()]
    return sorted(rows, key=lambda row: ORDER.index(row["key"]))


def _scene(key: str) -> tuple[str, str, str]:
    task, cubes, towers = key.split()
    return task, cubes, "towers" if towers == "1" else "table"


def experts_table(backend: str) -> str:
    lines = ["| task | cubes | start | success | macro steps (optimal) | optimal on successes | control steps | episodes/s "
             "| failure reasons |", "|---|---|---|---|---|---|---|---|---|"]
    for row in _rows(f"experts_{backend}.jsonl"):
        r = row["report"]
        failures = "; ".join(f"{k} x{v}" for k, v in r["failures"].items()) or "none"
        lines.append(f"| {' | '.join(_scene(row['key']))} | {r['success_rate']:.1%} | {r['mean_macro_steps']:.2f} "
                     f"({r['mean_optimal_steps']:.2f}) | {r['optimal_on_successes']:.1%} | {r['mean_low_level_steps']:.0f} "
                     f"| {r['episodes_per_second']:.2f} | {failures} |")
    return "\n".join(lines)


def parity_table() -> str:
    lines = ["| task | cubes | start | plan succeeded in both | within 1 cm after every macro-action | max / mean difference "
             "| worst seeds |", "|---|---|---|---|---|---|---|"]
    for row in _rows("parity.jsonl"):
        r = row["report"]
        lines.append(f"| {' | '.join(_scene(row['key']))} | {r['both_succeeded']:.0%} | {r['within_tolerance']:.0%} of episodes "
                     f"| {r['max_error'] * 1000:.1f} / {r['mean_error'] * 1000:.1f} mm | {', '.join(map(str, r['worst_seeds'][:3]))} |")
    return "\n".join(lines)


def main() -> int:
    for backend in ("maniskill", "robosuite"):
        if _rows(f"experts_{backend}.jsonl"):
            print(f"expert, {backend}\n\n{experts_table(backend)}\n")
    if _rows("parity.jsonl"):
        print(f"parity\n\n{parity_table()}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
