"""The table of docs/rearrange.md's "Oracle against data distance (symbolic)" from its records.

Each record (docs/records/rearrange_data_distance_symbolic/DISTANCE_sSEED_nN_DECODING.json) is the
``--json`` output of one ``dthrl eval`` (100 tuning episodes, seeds 500000-500099) of the checkpoint
trained with ``--pel-distance DISTANCE --seed SEED``, at N cubes, decoded greedy or skip-refused.

    python scripts/rearrange_distance_table.py
"""

import glob
import json
import os
import re
from collections import defaultdict

RECORDS = os.path.join(os.path.dirname(__file__), "..", "docs", "records", "rearrange_data_distance_symbolic")
NAME = re.compile(r"(oracle|data)_s(\d+)_n(\d+)_(skip|greedy)\.json$")
DECODING = {"skip": "skip-refused", "greedy": "greedy"}


def main() -> None:
    cells: dict = defaultdict(dict)  # (distance, decoding, N) -> {seed: record}
    for path in sorted(glob.glob(os.path.join(RECORDS, "*.json"))):
        distance, seed, n, decoding = NAME.search(path).groups()
        with open(path) as f:
            cells[(distance, decoding, int(n))][int(seed)] = json.load(f)
    print("| PEL distance | decoding | N | success per training seed | mean | refused choices (mean) |")
    print("|---|---|---|---|---|---|")
    for (distance, decoding, n), runs in sorted(cells.items(), key=lambda kv: (kv[0][1] != "skip", kv[0][2], kv[0][0] != "oracle")):
        success = [runs[s]["success_rate_mean"] for s in sorted(runs)]
        refused = sum(runs[s]["inapplicable_share"] for s in runs) / len(runs)
        per_seed = ", ".join(f"s{s} {runs[s]['success_rate_mean']:.0%}" for s in sorted(runs))
        print(f"| {distance} | {DECODING[decoding]} | {n} | {per_seed} | {sum(success) / len(success):.1%} | {refused:.0%} |")


if __name__ == "__main__":
    main()
