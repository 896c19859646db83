"""The table of docs/rearrange.md's "A recipe that learns (symbolic, tuning seeds)" from its records.

Each record (docs/records/rearrange_learning_symbolic_v2/RUN_nN_DECODING.json) is the ``--json``
output of one ``dthrl eval`` (100 tuning episodes, seeds 500000-500099) of the checkpoint of the
training run RUN (``RUNS`` below says what each one is) at N cubes, decoded greedy or
skip-refused. Each cell: success / mean macro steps on successes / share of the policy's choices
the controller refused. A run
whose greedy choices were never refused has no skip-refused records: that rule would decode the
very same actions (it only acts after a refusal), and its row says so. RUN_train.json is the
``dthrl train --json`` summary of the run (seconds of the training loop, final loss).

    python scripts/rearrange_learning_v2_table.py
"""

import glob
import json
import os
import re
from collections import defaultdict

RECORDS = os.path.join(os.path.dirname(__file__), "..", "docs", "records", "rearrange_learning_symbolic_v2")
NAME = re.compile(r"([a-z0-9_]+)_n(\d+)_(skip|greedy)\.json$")
DECODING = {"greedy": "greedy", "skip": "skip-refused", "same": "greedy = skip-refused (nothing refused)"}
RUNS = {  # run -> what it is (the commands are in docs/rearrange.md)
    "base600": "before: 600 steps of 16 episodes, no mask",
    "mask600": "+ action mask (observed preconditions)",
    "rev600": "+ reverse relations, no mask",
    "maskrev600": "+ reverse relations + action mask",
    "revsettled600": "+ reverse relations + settled flags, no mask",
    "maskrevsettled600": "+ reverse relations + action mask + settled flags (the recipe)",
    "twin_maskrevsettled600": "the recipe, memoryless twin (--no-history)",
    "maskrevsettled600_data": "the recipe, data distance",
    "maskrevsettled2400": "the recipe, 2400 steps",
    "maskrevsettled600_s1": "the recipe, training seed 1",
    "twin_maskrevsettled600_s1": "the recipe, memoryless twin, training seed 1",
}


def cell(record: dict) -> str:
    """Success, mean macro steps on successes (none without a success), refused share."""
    steps = f" / {record['mean_macro_steps']:.1f}" if record.get("mean_macro_steps") else ""
    return f"{record['success_rate_mean']:.0%}{steps} / {record['inapplicable_share']:.0%}"


def main() -> None:
    cells: dict = defaultdict(dict)  # (run, decoding) -> {N: record}
    for path in sorted(glob.glob(os.path.join(RECORDS, "*.json"))):
        if (match := NAME.search(path)) is None:  # RUN_train.json
            continue
        run, n, decoding = match.groups()
        with open(path) as f:
            cells[(run, decoding)][int(n)] = json.load(f)
    sizes = sorted({n for runs in cells.values() for n in runs})
    for run, decoding in list(cells):
        never_refused = all(r["inapplicable_share"] == 0 for r in cells[(run, decoding)].values())
        if decoding == "greedy" and never_refused and (run, "skip") not in cells:
            cells[(run, "same")] = cells.pop((run, "greedy"))
    print("| run | decoding | " + " | ".join(f"N = {n}" for n in sizes) + " |")
    print("|---|---|" + "---|" * len(sizes))
    order = {run: i for i, run in enumerate(RUNS)}
    for (run, decoding), runs in sorted(cells.items(), key=lambda kv: (order.get(kv[0][0], len(order)), kv[0][0],
                                                                       kv[0][1] != "greedy")):
        row = [cell(runs[n]) if n in runs else "-" for n in sizes]
        print(f"| {RUNS.get(run, run)} | {DECODING[decoding]} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
