"""The decision of issue 51's freeze on tuning scenes, printed from its records.

The rule is data, written before any run: docs/records/long_horizon_freeze/design.json. The
records beside it are the ``--json`` outputs of ``freeze.sh`` there: ``NAME_s0_train.json`` of
``dthrl train`` and ``NAME_s0_nN_DECODING.json`` of ``dthrl eval`` (100 tuning episodes, seeds
500000-500099, camera state) at N cubes, ``DECODING`` greedy or skip_refused. ``NAME`` is
``CONTENDER_TRAINING_BUDGET``: TRAINING ``mask`` (--action-mask) or ``nomask``, BUDGET ``u600`` or
``u1800`` (updates of 335 macro steps). Tuning seeds, one training seed: not a result.

    python scripts/long_horizon_freeze_table.py                    # the tables and the decision
    python scripts/long_horizon_freeze_table.py --chosen-decoding  # only the rule (freeze.sh reads it)
"""

import argparse
import glob
import json
import os
import re
import sys

RECORDS = os.path.join(os.path.dirname(__file__), "..", "docs", "records", "long_horizon_freeze")
CONTENDERS = {"mtgc_dt": "MTGC-DT with history, data distance", "mtgc_dt_memoryless": "its memoryless twin (--no-history)",
              "bc_step_data": "step-filtered BC, data distance", "cql": "discrete CQL"}
BUDGETS = ("u600", "u1800")  # the candidate grid, the smaller first (ties go to it)
RULES = ("none", "skip_refused", "mask")  # simplest first (ties go to it)
EVAL = re.compile(r"^(\w+?)_(mask|nomask)_(u\d+)_s0_n(\d+)_(greedy|skip_refused)\.json$")
TIE_POINTS = 1.0  # design.json: within 1 point of the best counts as tied


def load_design() -> dict:
    with open(os.path.join(RECORDS, "design.json")) as f:
        return json.load(f)


def load_cells() -> dict:
    """(contender, rule, budget) -> {N: eval record}; a rule is mask, skip_refused or none."""
    cells: dict = {}
    for path in sorted(glob.glob(os.path.join(RECORDS, "*.json"))):
        match = EVAL.match(os.path.basename(path))
        if not match:
            continue
        contender, training, budget, n, decoding = match.groups()
        if training == "mask" and decoding != "greedy":
            continue  # masked: nothing is refused, skip-refused decodes the same
        rule = "mask" if training == "mask" else ("skip_refused" if decoding == "skip_refused" else "none")
        with open(path) as f:
            cells.setdefault((contender, rule, budget), {})[int(n)] = json.load(f)
    return cells


def score(cells: dict, key: tuple, sizes: list) -> "float | None":
    """Mean success in points over ``sizes``; None while a size is missing."""
    runs = cells.get(key, {})
    if any(n not in runs for n in sizes):
        return None
    return 100 * sum(runs[n]["success_rate_mean"] for n in sizes) / len(sizes)


def pick(scores: dict, order: tuple) -> "str | None":
    """The best of ``scores`` (name -> points); within TIE_POINTS of it, the first in ``order``."""
    if not scores or any(v is None for v in scores.values()):
        return None
    best = max(scores.values())
    return next(name for name in order if name in scores and scores[name] >= best - TIE_POINTS)


def decoding_decision(cells: dict, sizes: list) -> tuple["str | None", dict]:
    """The rule for all contenders at the first budget, and each rule's score averaged over them."""
    averaged = {}
    for rule in RULES:
        per = [score(cells, (c, rule, BUDGETS[0]), sizes) for c in CONTENDERS]
        averaged[rule] = None if None in per else sum(per) / len(per)
    return pick(averaged, RULES), averaged


def _cell(record: "dict | None") -> str:
    if record is None:
        return ""
    steps = record["mean_macro_steps"]
    steps = "" if steps is None or steps != steps else f" / {steps:.1f}"
    return f"{record['success_rate_mean']:.0%}{steps} / {record['inapplicable_share']:.0%}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chosen-decoding", action="store_true", help="print only the chosen rule (exit 1 if undecided)")
    args = parser.parse_args()
    sizes = load_design()["evaluation"]["num_cubes"]
    cells = load_cells()
    rule, averaged = decoding_decision(cells, sizes)
    if args.chosen_decoding:
        if rule is None:
            sys.exit("undecided: the decoding records at " + BUDGETS[0] + " are incomplete")
        print(rule)
        return
    print("Tuning seeds 500000-500099, one training seed (0), symbolic, camera state: not a result.\n")
    print("| contender | rule | budget | " + " | ".join(f"N = {n}" for n in sizes) + " | mean success |")
    print("|---|---|---|" + "---|" * len(sizes) + "---|")
    for contender, label in CONTENDERS.items():
        for budget in BUDGETS:
            for r in RULES:
                runs = cells.get((contender, r, budget))
                if runs is None:
                    continue
                points = score(cells, (contender, r, budget), sizes)
                mean = "" if points is None else f"{points:.1f}"
                row = " | ".join(_cell(runs.get(n)) for n in sizes)
                print(f"| {label} | {r.replace('_', '-')} | {budget[1:]} updates | {row} | {mean} |")
    print("\nDecoding rule (mean over the four contenders of their mean success, at "
          f"{BUDGETS[0][1:]} updates): "
          + ", ".join(f"{r.replace('_', '-')} {'incomplete' if v is None else f'{v:.1f}'}" for r, v in averaged.items()))
    print(f"Chosen for every contender: {'undecided (records incomplete)' if rule is None else rule.replace('_', '-')}")
    if rule is None:
        return
    for contender, label in CONTENDERS.items():
        scores = {b: score(cells, (contender, rule, b), sizes) for b in BUDGETS}
        chosen = pick(scores, BUDGETS)
        shown = ", ".join(f"{b[1:]} updates {'missing' if v is None else f'{v:.1f}'}" for b, v in scores.items())
        print(f"- {label}: {shown} -> {'undecided' if chosen is None else chosen[1:] + ' updates'}")
    for path in sorted(glob.glob(os.path.join(RECORDS, "*_train.json"))):
        with open(path) as f:
            summary = json.load(f)
        print(f"\n{os.path.basename(path)}: {summary['steps']} updates, {summary['seconds']:.0f} s of training, "
              f"final loss {summary['final_loss']:.3f}", end="")
    print()


if __name__ == "__main__":
    main()
