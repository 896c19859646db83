"""HAC online's rows of the main comparison (``seeded.HAC_ONLINE_ROWS``): tuned on the symbolic backend
like every contender, then trained online, as is and with the demonstrations in its replay buffer, each
seed a resumable run with its learning curve, evaluated in every table of the main comparison."""

from __future__ import annotations

from dataclasses import replace
from typing import Optional

from experiments.plan import HAC_ONLINE_ALTERNATIVE, RunSpec
from experiments.seeded import (
    HAC_ONLINE,
    HAC_ONLINE_ROWS,
    MAIN_TABLES,
    SYMBOLIC_MODEL,
    both_success,
    choose_candidate,
    evaluated_summary,
    hac_online_label,
    iqm_by_contender,
    late_rise,
    paired_both_ways,
    seeded_spec,
    summarize_curves,
)


def hac_online_spec(chosen: RunSpec, seed: int, row: str = HAC_ONLINE) -> RunSpec:
    """Training seed ``seed`` of HAC online's chosen candidate as ``row``, with its learning curve."""
    _, dataset, extra, backend = HAC_ONLINE_ROWS[row]
    base = RunSpec(f"maniskill_{row}", dataset, "hac_online", curve=True, overrides=chosen.overrides + extra,
                   train_backend=backend)
    return replace(seeded_spec(base, seed), curve=True)


def hac_online_seeds(plan, row: str) -> int:
    return plan.training_seeds if HAC_ONLINE_ROWS[row].train_backend == "symbolic" else plan.hac_online_seeds


def macro_steps_to(history: list[dict], level: float = 0.9) -> Optional[int]:
    return next((h["step"] for h in history if both_success(h) >= level), None)


def run_online_rows(collector, plan, seeded: dict, choose=choose_candidate) -> dict:
    """HAC online's rows joined to the main comparison ``seeded`` (in place): two candidates tuned with
    ``choose`` in the symbolic backend, the better trained as each of ``plan.hac_online_rows``, each seed
    evaluated as soon as it is trained; ``seeded["online_curves"]``: per row its curves."""
    candidates = [RunSpec(f"tune_hac_online_c{i}", "", "hac_online", overrides=over, train_backend="symbolic")
                  for i, over in enumerate(((), HAC_ONLINE_ALTERNATIVE))]
    with collector.unless_missing("HAC online: tuning", HAC_ONLINE):
        best = choose(collector, candidates)
        seeded["tuning"][HAC_ONLINE] = {"candidates": [c.name for c in candidates], "chosen": best.name,  # once for all rows
                                        "label": HAC_ONLINE_ROWS[HAC_ONLINE].label}  # not a row's (its seed count)
    if HAC_ONLINE not in seeded["tuning"]:
        return seeded
    seeded.setdefault("online_curves", {})
    for row in plan.hac_online_rows:
        specs = [hac_online_spec(best, seed, row) for seed in range(hac_online_seeds(plan, row))]
        names = [spec.name for spec in specs]
        seeds = f" ({len(names)} training seed{'s' if len(names) > 1 else ''})" if len(names) != plan.training_seeds else ""
        seeded["labels"][row], seeded["information"][row] = hac_online_label(row, [plan.hac_env_steps]) + seeds, SYMBOLIC_MODEL
        with collector.unless_missing("HAC online", row):
            trained = collector.train_and_evaluate(specs, [(backend, setting) for setting, backend, _ in MAIN_TABLES])
            seeded["labels"][row] = hac_online_label(row, [summary["env_steps"] for summary in trained]) + seeds
            histories = [summary["history"] for summary in trained]
            tables = {table: evaluated_summary(collector, names, setting, backend) for setting, backend, table in MAIN_TABLES}
            for table, summary in tables.items():
                seeded[table][row] = summary
            seeded["chosen"][row], seeded["runs"][row] = names[0], names
            one_length = len({len(h) for h in histories}) == 1
            seeded["online_curves"][row] = summarize_curves(histories, by_order=one_length) if all(histories) else None
            seeded.setdefault("online_rise", {})[row] = late_rise(histories)
    seeded.update(paired_both_ways(seeded))
    seeded["iqm"] = iqm_by_contender(seeded["summary"])
    return seeded
