"""The table of docs/rearrange.md's "Learning in the family (symbolic)" from its records.

Each record file (docs/records/rearrange_learning_symbolic/*.jsonl) holds one JSON line per scene
size N = 3..10, in order: the ``--json`` output of ``dthrl expert`` or ``dthrl eval`` at that N
(tuning seeds 500000-500099). A missing file prints as "-".

    python scripts/rearrange_learning_table.py
"""

import json
import os

RECORDS = os.path.join(os.path.dirname(__file__), "..", "docs", "records", "rearrange_learning_symbolic")
COLUMNS = (  # (header, record file)
    ("expert, camera", "expert_camera"),
    ("expert, true state (the optimum)", "expert_true"),
    ("MTGC-DT greedy", "mtgc_dt_camera"),
    ("MTGC-DT skip-refused", "mtgc_dt_camera_skip"),
    ("MTGC-DT skip-refused, fed the true state", "mtgc_dt_true_skip"),
    ("memoryless twin greedy", "memoryless_camera"),
    ("memoryless twin skip-refused", "memoryless_camera_skip"),
)
SIZES = range(3, 11)


def cell(record: dict) -> str:
    """Success (of 100 episodes), mean macro steps on successes, share of refused choices."""
    success = record.get("success_rate", record.get("success_rate_mean"))
    text = f"{success:.0%}"
    if record.get("mean_macro_steps"):
        text += f" / {record['mean_macro_steps']:.1f}"
    if "inapplicable_share" in record:
        text += f" / {record['inapplicable_share']:.0%}"
    return text


def main() -> None:
    columns = []
    for header, name in COLUMNS:
        path = os.path.join(RECORDS, name + ".jsonl")
        rows = [json.loads(line) for line in open(path)] if os.path.exists(path) else []
        columns.append((header, dict(zip(SIZES, rows))))
    print("| N | " + " | ".join(h for h, _ in columns) + " |")
    print("|---|" + "---|" * len(columns))
    for n in SIZES:
        print(f"| {n} | " + " | ".join(cell(c[n]) if n in c else "-" for _, c in columns) + " |")


if __name__ == "__main__":
    main()
