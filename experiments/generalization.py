"""The generalization section of ``dthrl reproduce``: one object-centric MTGC-DT trained on 3- and
4-cube scenes of both tasks, evaluated zero-shot on larger ones (``run_generalization``), the main
comparison's protocol wherever it applies:

1. **Data**: the base mix at each of ``plan.TRAINED_SIZES``, both tasks, one dataset in the
   object-centric layout (``generalization_data``).
2. **Rows** (``ROWS``): the object-centric MTGC-DT with the settings the main comparison's tuning
   chose for ``goal_pel`` (nothing is retuned here) and its variants, each a test of one hypothesis
   (memoryless: does the history matter?; relative heights and settled flags: the six-cube height
   hypothesis; no previous action: the six-cube loop at the last target; ``SkipRefused``'s rule on
   that row's runs, ``runs_of``); each trained with ``plan.generalization_seeds`` seeds.
3. **Evaluation**: greedy in ManiSkill on the main comparison's fresh seeds at every size of
   ``plan.GENERALIZATION_SIZES``, the first row in robosuite at ``plan.CROSS_SIMULATOR_SIZE`` (it saw
   only ManiSkill data); the planner on the same episodes is the upper bound.
4. **Held-out goals**: the first row trained again without the held-out 3-cube goals, evaluated on them.
5. **The checkpoint to ship** (``shipped_choice``): chosen on the tuning episodes, never on the reported scenes.
6. **The fixed model** (the paper's 66-float state) is the main comparison's ``goal_pel`` at N = 3:
   it has no input for a fourth cube, so N > 3 is n/a."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from experiments.plan import (
    CROSS_SIMULATOR_SIZE,
    GENERALIZATION_SIZES,
    SKIP_REFUSED_LABEL,
    TASK_ORDER,
    TRAINED_SIZES,
    DataSpec,
    Row,
    RunSpec,
    size_setting,
)
from experiments.seeded import (
    ORACLE,
    OURS,
    TUNE_BACKEND,
    chosen_candidates,
    seeded_spec,
    summarize_task,
)

FIXED = "fixed"


@dataclass(frozen=True)
class GeneralizationRow(Row):
    """One row of the generalization table: the object-centric MTGC-DT with ``overrides``;
    ``runs_of``: the row whose runs it evaluates its own way (``skip_refused``: with ``SkipRefused``'s rule)."""

    overrides: tuple
    runs_of: str = ""
    skip_refused: bool = False

    @property
    def trains(self) -> str:
        return self.runs_of or self.key


ROWS = {row.key: row for row in (
    GeneralizationRow("objects", "object-centric MTGC-DT `goal_pel` (ours)", ORACLE, (("architecture", "objects"),)),
    GeneralizationRow("objects_no_history", "object-centric, no history (memoryless)", ORACLE,
                      (("architecture", "objects"), ("history", False))),
    GeneralizationRow("objects_relative", "object-centric MTGC-DT `goal_pel`, relative heights, settled flags",
                      ORACLE, (("architecture", "objects"), ("heights", "relative"), ("settled", True))),
    GeneralizationRow("objects_no_previous_action", "object-centric MTGC-DT `goal_pel`, history without the previous action",
                      ORACLE, (("architecture", "objects"), ("previous_action", False))),
    GeneralizationRow("objects_no_previous_action_skip_refused",
                      f"object-centric MTGC-DT `goal_pel`, history without the previous action, {SKIP_REFUSED_LABEL}",
                      ORACLE, (), runs_of="objects_no_previous_action", skip_refused=True),
    GeneralizationRow("objects_data", "object-centric MTGC-DT `goal_pel`, data distance", "data distance (dataset graph)",
                      (("architecture", "objects"), ("pel_distance", "data"))),
)}
FIXED_LABEL = "fixed-size MTGC-DT `goal_pel` (the paper's; main comparison)"


def generalization_data() -> DataSpec:
    """The training mixture: the base mix at every trained size, both tasks."""
    return DataSpec("maniskill_n" + "".join(str(n) for n in TRAINED_SIZES), "maniskill", sizes=TRAINED_SIZES)


def generalization_seen_data() -> DataSpec:
    data = generalization_data()
    return DataSpec(f"{data.name}_seen_goals", "maniskill", source=data.name, goals="seen")


def generalization_datasets(plan) -> list[DataSpec]:
    return [generalization_data()] + ([generalization_seen_data()] if plan.generalization_held_out else [])


def check_rows(rows) -> None:
    """ValueError naming the rows ``rows`` holds that ``ROWS`` does not."""
    unknown = sorted(set(rows) - set(ROWS))
    if unknown:
        raise ValueError(f"unknown generalization rows {unknown}; choose from {', '.join(ROWS)}")


def generalization_spec(row: str, seed: int, seeded: Optional[dict] = None, held_out: bool = False) -> RunSpec:
    """Training seed ``seed`` of ``row`` on the mixture (``held_out``: without the held-out goals):
    the main comparison's tuned ``goal_pel`` overrides (the defaults without one) with the row's."""
    chosen = chosen_candidates(seeded, [OURS]) if seeded else []
    tuned = dict(chosen[0][1].overrides) if chosen else {}
    row = ROWS[row].trains
    overrides = tuple(sorted({**tuned, **dict(ROWS[row].overrides)}.items()))
    data = generalization_seen_data() if held_out else generalization_data()
    name = f"gen_{row}_seen_goals" if held_out else f"gen_{row}"
    return seeded_spec(RunSpec(name, data.name, "mtgc_dt", overrides=overrides), seed)


def _training_speed(summaries: list[dict]) -> Optional[dict]:
    """Mean training steps/s and tokens/s of ``summaries`` (the runs' ``summary.json``)."""
    timed = [s for s in summaries if s.get("train_seconds") and s.get("tokens_per_second")]
    if not timed:
        return None
    return {"steps_per_second": sum(s["steps"] / s["train_seconds"] for s in timed) / len(timed),
            "tokens_per_second": sum(s["tokens_per_second"] for s in timed) / len(timed), "runs": len(timed)}


def _skips(row: str) -> bool:
    return row in ROWS and ROWS[row].skip_refused


def shipped_choice(collector, runs: dict[str, list[str]]) -> dict:
    """The generalization choice rule, which object-centric checkpoint to ship: the row with the
    highest mean success on the tuning episodes at every size (symbolic backend), then its best seed;
    ties to the earlier. A row with ``SkipRefused``'s rule is scored with it and ships with it."""
    scores = {row: [sum(r["success_rate_mean"] for task in TASK_ORDER for n in GENERALIZATION_SIZES[task]
                        for r in collector.evaluate(run, TUNE_BACKEND, size_setting(n, True, _skips(row)), (task,)))
                    for run in group] for row, group in runs.items()}
    order = list(runs)
    row = max(order, key=lambda r: (sum(scores[r]) / len(scores[r]), -order.index(r)))
    seed = max(range(len(scores[row])), key=lambda i: (scores[row][i], -i))
    return {"row": row, "seed": seed, "run": runs[row][seed], "tuning_scores": scores, "skip_refused": _skips(row),
            "out_of": sum(len(sizes) for sizes in GENERALIZATION_SIZES.values())}


def _cells(plan, names: dict[str, list[str]], robosuite: bool) -> dict[str, list[tuple]]:
    """Run name -> the (backend, setting, tasks) cells ``run_generalization`` evaluates it at: every
    size greedy in ManiSkill and on the tuning episodes with its row's rule, the first row in robosuite
    too, the held-out row on the held-out goals."""
    cells: dict[str, list[tuple]] = {}
    for key, runs in names.items():
        if key == "held_out":
            wanted = [("maniskill", "seeded_held_out", TASK_ORDER)]
        else:
            skip = ROWS[key].skip_refused
            wanted = [(backend, size_setting(n, backend == TUNE_BACKEND, skip), (task,))
                      for backend in ("maniskill", TUNE_BACKEND) for task in TASK_ORDER for n in GENERALIZATION_SIZES[task]]
            if robosuite and key == plan.generalization_rows[0]:
                wanted += [("robosuite", size_setting(CROSS_SIMULATOR_SIZE), TASK_ORDER)]
        for run in runs:
            cells.setdefault(run, [])
            cells[run] += [cell for cell in wanted if cell not in cells[run]]
    return cells


def _over_seeds(collector, runs: list[str], backend: str, setting: str, task: str) -> dict:
    return summarize_task([collector.evaluate(run, backend, setting, (task,))[0] for run in runs])


def _zero_shot_rows(collector, rows: list[str], names: dict, summaries: dict, robosuite: bool, out: dict) -> None:
    """Into ``out``: each of ``rows`` evaluated at every size, the first also in robosuite; each
    pending on its own."""
    for i, row in enumerate(rows):
        with collector.unless_missing("generalization", row):
            skip = ROWS[row].skip_refused
            cells = {task: {str(n): _over_seeds(collector, names[row], "maniskill", size_setting(n, False, skip), task)
                            for n in GENERALIZATION_SIZES[task]} for task in TASK_ORDER}
            out["rows"][row] = {"label": ROWS[row].label, "information": ROWS[row].information, "runs": names[row],
                                "cells": cells}
            if not ROWS[row].runs_of:  # a row evaluating another's runs trained nothing of its own
                out["training"][row] = _training_speed(summaries[row])
        if robosuite and i == 0 and row in out["rows"]:  # pending on its own: the row stands without it
            with collector.unless_missing("generalization", f"{row} in robosuite"):
                out["rows"][row]["robosuite"] = {
                    task: _over_seeds(collector, names[row], "robosuite", size_setting(CROSS_SIMULATOR_SIZE), task)
                    for task in TASK_ORDER}


def run_generalization(collector, plan, seeded: dict, robosuite: bool = True, choose=None) -> dict:
    """Steps 2-6 of the module docstring; ``results["generalization"]``."""
    check_rows(plan.generalization_rows)
    out: dict = {"dataset": generalization_data().name, "trained_sizes": list(TRAINED_SIZES),
                 "sizes": {task: list(GENERALIZATION_SIZES[task]) for task in TASK_ORDER},
                 "cross_simulator_size": CROSS_SIMULATOR_SIZE, "rows": {}, "training": {}}
    zero_shot = plan.generalization_rows if plan.generalization_zero_shot else ()
    specs = {row: [generalization_spec(row, seed, seeded) for seed in range(plan.generalization_seeds)]
             for row in zero_shot}
    if plan.generalization_held_out:  # the first row without the held-out goals
        specs["held_out"] = [generalization_spec(plan.generalization_rows[0], seed, seeded, held_out=True)
                             for seed in range(plan.generalization_seeds)]
    names = {key: [spec.name for spec in group] for key, group in specs.items()}
    summaries = {}
    if not collector.store.store_only:  # every row's missing runs side by side at once (no core idles between
        # rows), each evaluated at its rows' cells as it finishes: a session that ends mid-section keeps those
        cells = _cells(plan, names, robosuite)
        collector.train_and_evaluate(list({spec.name: spec for group in specs.values() for spec in group}.values()),
                                     lambda run: cells[run])
    for key, group in specs.items():
        with collector.unless_missing("generalization", key):
            summaries[key] = collector.train_together(group)
    _zero_shot_rows(collector, [r for r in zero_shot if r in summaries], names, summaries, robosuite, out)
    if "held_out" in summaries:  # evaluated only on the held-out goals
        row = plan.generalization_rows[0]
        with collector.unless_missing("generalization", "held-out goals"):
            out["held_out"] = {"row": row, "label": ROWS[row].label, "dataset": generalization_seen_data().name,
                               "runs": names["held_out"],
                               "cells": {task: _over_seeds(collector, names["held_out"], "maniskill", "seeded_held_out", task)
                                         for task in TASK_ORDER}}
    fixed = seeded.get("runs", {}).get(OURS)
    if fixed and (out["rows"] or "held_out" in out):  # trained and evaluated at N = 3 by the main comparison: cached
        out["rows"][FIXED] = {"label": FIXED_LABEL, "information": ORACLE, "runs": fixed,
                              "cells": {task: {"3": _over_seeds(collector, fixed, "maniskill", "seeded", task)}
                                        for task in TASK_ORDER}}
        out["training"][FIXED] = _training_speed([collector.trained[name] for name in fixed])
    if "held_out" in out:  # after the fixed model's, as the report lists them
        out["training"]["held_out"] = _training_speed(summaries["held_out"])
    candidates = {row: names[row] for row in zero_shot if row in out["rows"]}
    if candidates:
        with collector.unless_missing("generalization", "shipped checkpoint"):
            out["shipped"] = (choose or shipped_choice)(collector, candidates)
    if zero_shot and out["rows"]:
        with collector.unless_missing("generalization", "planner"):
            out["planner"] = {task: {str(n): collector.planner(task, size_setting(n)) for n in GENERALIZATION_SIZES[task]}
                              for task in TASK_ORDER}
    return out

