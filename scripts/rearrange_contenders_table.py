"""The table of docs/baselines.md's "The rearrangement contenders (issue 51)" from its records.

Each record in docs/records/rearrange_contenders_symbolic/ is the ``--json`` output of one command
of ``screen.sh`` there: ``NAME_sSEED_train.json`` of ``dthrl train``,
``NAME_sSEED_nN_DECODING.json`` of ``dthrl eval`` (100 tuning episodes, seeds 500000-500099) at N
cubes, greedy or skip-refused. A CQL summary's ``loss_by_tenth`` is printed as its mean TD loss per
tenth of the updates.

    python scripts/rearrange_contenders_table.py
"""

import glob
import json
import os
import re

RECORDS = os.path.join(os.path.dirname(__file__), "..", "docs", "records", "rearrange_contenders_symbolic")
EVAL = re.compile(r"(\w+?)_s(\d+)_n(\d+)_(greedy|skip_refused)\.json$")
LABELS = {"bc_step_data": "step-filtered BC, data distance (set encoder), 1500 steps",
          "bc_step_data_750": "step-filtered BC, data distance (set encoder), 750 steps",
          "cql": "discrete CQL (set encoder), alpha 1", "cql_a4": "discrete CQL (set encoder), alpha 4",
          # the second round: the recipe's options (--reverse-relations --action-mask --settled)
          "bc_step_data_recipe": "step-filtered BC, data distance, + the recipe's options, 1500 steps",
          "cql_recipe_2500": "discrete CQL, alpha 1, + the recipe's options, 2500 updates",
          "cql_recipe_2500_a4": "discrete CQL, alpha 4, + the recipe's options, 2500 updates",
          "cql_recipe_3500_a4": "discrete CQL, alpha 4, + the recipe's options, 3500 updates"}


def _cell(record: dict) -> str:
    steps = record["mean_macro_steps"]
    steps = "" if steps is None or steps != steps else f" / {steps:.1f}"
    return f"{record['success_rate_mean']:.0%}{steps} / {record['inapplicable_share']:.0%}"


def main() -> None:
    cells: dict = {}
    for path in sorted(glob.glob(os.path.join(RECORDS, "*.json"))):
        match = EVAL.search(os.path.basename(path))
        if match:
            name, seed, n, decoding = match.groups()
            with open(path) as f:
                cells[(name, int(seed), decoding, int(n))] = json.load(f)
    sizes = sorted({n for *_, n in cells})
    print("| contender | training seed | decoding | " + " | ".join(f"N = {n}" for n in sizes) + " |")
    print("|---|---|---|" + "---|" * len(sizes))
    for name, seed, decoding in sorted({k[:3] for k in cells}, key=lambda k: (k[0], k[1], k[2] != "greedy")):
        row = [_cell(cells[(name, seed, decoding, n)]) if (name, seed, decoding, n) in cells else "" for n in sizes]
        print(f"| {LABELS.get(name, name)} | {seed} | {decoding.replace('_', '-')} | " + " | ".join(row) + " |")
    for path in sorted(glob.glob(os.path.join(RECORDS, "*_train.json"))):
        with open(path) as f:
            text = f.read()
        if not text.strip():  # a run still going
            continue
        summary = json.loads(text)
        size = f"{summary['pairs']} pairs" if "pairs" in summary else f"{summary['transitions']} transitions"
        print(f"\n{os.path.basename(path)}: {summary['steps']} steps, {summary['seconds']:.0f} s of training, "
              f"final loss {summary['final_loss']:.3f}, {size}", end="")
        if "loss_by_tenth" in summary:  # CQL: whether its TD loss flattened
            print("; TD loss by tenth " + " ".join(f"{t['td']:.3f}" for t in summary["loss_by_tenth"]), end="")
    print()


if __name__ == "__main__":
    main()
