"""The main comparison of ``dthrl reproduce``: every method with equal information, tuned alike,
trained with several seeds, evaluated on fresh seeds (``run_seeded_comparison``):

1. **Tuning, the same for everyone** (``choose_candidate``): each contender's two candidates train
   with seed 0 and are scored on ``plan.seeded_tune_episodes`` tuning episodes per task in the
   symbolic backend (the screening tool: the same episodes, no physics).
2. **Training seeds**: the chosen candidate trained with seeds 0 .. ``plan.training_seeds`` - 1.
3. **Evaluation** of every seed in ManiSkill, greedy and at temperature 1 (the paper's rule), and
   greedy in the symbolic backend (how far the screening tool agrees), on scenes of each training
   seed's own (``settings.SCENE_OFFSET``), the same for every contender, never used for tuning; the
   planner on seed 0's episodes is the upper bound.
4. **Statistics** (``policies.evaluation.stats``): per seed the episodes pooled; intervals over
   seeds; rliable's IQM; ``goal_pel`` paired seed by seed against the best other row of its
   information class (``information_class``) and, on its own, of any class (verdicts: ``blocks``).

Each contender states what it is given: the oracle distance (the BFS planner over the symbolic
model, as the paper's PEL), the data distance (the dataset's own transitions), or neither."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Optional

from experiments.plan import SHORT, SKIP_REFUSED_LABEL, TASK_ORDER, Row, RunSpec, with_base
from experiments.settings import FRESH, SAMPLED, TUNE, EvalSetting
from policies.data.sequences import PEL_FAILURES_LABELS
from policies.evaluation.stats import improvement_probability, iqm_interval, paired_difference, seed_interval
from policies.experiments.records import MissingRecord

TUNE_BACKEND = "symbolic"
OURS = "goal_pel"


@dataclass(frozen=True)
class Contender(Row):
    """One row of the main table: a method with its tuning candidates (seed 0, default first)."""

    candidates: tuple[RunSpec, ...]


def _contender(key: str, label: str, information: str, method: str, variant: str = "goal_pel", alternative: tuple = (),
               **fixed) -> Contender:
    """A contender's declaration: its two candidates on the ManiSkill data, ``fixed`` overrides in both
    and ``alternative`` in the second."""
    base = tuple(sorted(fixed.items()))
    return Contender(key, label, information, tuple(
        RunSpec(f"seeded_{key}_c{i}", "maniskill", method, variant=variant, overrides=base + extra)
        for i, extra in enumerate(((), alternative))))


PEL_ALTERNATIVE = (("pel_coef", 3.0), ("pel_growth", 0.5))
"""goal_pel's and MLP + PEL's second candidate: a weaker penalty (the PEL settings are tuned too)."""
ORACLE, DATA, NONE = "oracle distance (planner)", "data distance (dataset graph)", "none"
SYMBOLIC_MODEL = "symbolic model (preconditions and effects: its hindsight actions and -H penalty)"
"""HAC's information (offline and online: ``hac.episode_transitions``) asks the symbolic model whether
a macro-action applies (``inapplicable_reason``) and what it leads to (``symbolic_transition``), which the imitation
rows without a distance are not given."""
LR = (("lr", 3e-4),)

CONTENDERS = (  # the rows of the main table, in order: a new contender is one line here
    _contender("goal_pel", "MTGC-DT `goal_pel` (ours)", ORACLE, "mtgc_dt", alternative=PEL_ALTERNATIVE),
    _contender("goal_pel_data", "MTGC-DT `goal_pel`, data distance", DATA, "mtgc_dt", alternative=PEL_ALTERNATIVE,
               pel_distance="data"),
    _contender("goal_pel_norm", "MTGC-DT `goal_pel`, lengths in cube edges", ORACLE, "mtgc_dt",
               alternative=PEL_ALTERNATIVE, normalized=True),
    _contender("goal", "MTGC-DT `goal`", NONE, "mtgc_dt", "goal", SHORT),
    _contender("rtg", "MTGC-DT `rtg` (sees the goal)", NONE, "mtgc_dt", "rtg", SHORT),
    _contender("mlp_pel", "MLP + relabelling + PEL", ORACLE, "bc", alternative=PEL_ALTERNATIVE, relabel=True, pel_coef=10.0),
    _contender("mlp_pel_data", "MLP + relabelling + PEL, data distance", DATA, "bc", alternative=PEL_ALTERNATIVE,
               relabel=True, pel_coef=10.0, pel_distance="data"),
    _contender("step_filtered_bc", "step-filtered BC", ORACLE, "bc", alternative=SHORT, step_filter=True, relabel=True),
    _contender("step_filtered_bc_data", "step-filtered BC, data distance", DATA, "bc", alternative=SHORT,
               step_filter=True, relabel=True, pel_distance="data"),
    _contender("bc", "BC", NONE, "bc", alternative=SHORT),
    _contender("filtered_bc", "filtered BC (per task)", NONE, "bc", alternative=(("filter_fraction", 0.25),),
               filter_fraction=0.1),
    _contender("bc_relabel", "BC + hindsight relabelling", NONE, "bc", alternative=SHORT, relabel=True),
    _contender("hac_offline", "HAC offline", SYMBOLIC_MODEL, "hac_offline", alternative=LR),
    _contender("hac_offline_detour", "HAC offline, reward -detour", f"{ORACLE}; {SYMBOLIC_MODEL}", "hac_offline",
               alternative=LR, reward="detour"),
)


def contenders() -> list[Contender]:
    """``CONTENDERS``, then one per registered method of another package that declares its row
    (``Method.contender``: key its name, its candidates on the ManiSkill data)."""
    from policies.methods.registry import registered_methods

    taken = {c.key for c in CONTENDERS}
    return list(CONTENDERS) + [Contender(m.name, m.contender.label, m.contender.information,
                                         tuple(RunSpec(f"seeded_{m.name}_c{i}", "maniskill", m.name, overrides=over)
                                               for i, over in enumerate(m.contender.candidates)))
                               for m in registered_methods() if m.contender is not None and m.name not in taken]


def seeded_spec(chosen: RunSpec, seed: int) -> RunSpec:
    """The chosen candidate trained with training seed ``seed`` (seed 0: the candidate itself)."""
    if seed == 0:
        return chosen
    return replace(chosen, name=f"{chosen.name}_s{seed}", curve=False, overrides=chosen.overrides + (("seed", seed),))


def summarize_task(reports: list[dict]) -> dict:
    """One task's success and normalized score intervals over training seeds (one report per seed),
    the mean macro-step ratio on successes and the looping failures."""
    success = [r["success_rate_mean"] for r in reports]
    ratios = [r["optimal_ratio"] for r in reports if r["optimal_ratio"] is not None]
    return {"success": seed_interval(success).to_dict(),
            "score": seed_interval([r["normalized_score"] / 100 for r in reports]).to_dict(),
            "optimal_ratio": sum(ratios) / len(ratios) if ratios else None,
            "per_seed_success": success,
            "looping_failures": sum(r.get("looping_failures", 0) for r in reports)}


def summarize_contender(reports_by_seed: list[list[dict]]) -> dict:
    """``summarize_task`` per task and over both, from per seed the tasks' reports."""
    out = {task: summarize_task([reports[t] for reports in reports_by_seed]) for t, task in enumerate(TASK_ORDER)}
    flat = [r for reports in reports_by_seed for r in reports]
    both = [sum(r["success_rate_mean"] for r in reports) / len(reports) for reports in reports_by_seed]  # per seed
    out["both"] = {"success": seed_interval(both).to_dict(), "per_seed_success": both,
                   "failures": round(sum(r["episodes"] * (1 - r["success_rate_mean"]) for r in flat)),
                   "looping_failures": sum(r.get("looping_failures", 0) for r in flat)}
    return out


def chosen_contenders(keys=None) -> list[Contender]:
    """The contenders named by ``keys`` (None: all), in the table's order; ValueError for an unknown key."""
    every = contenders()
    if keys is None:
        return every
    unknown = sorted(set(keys) - {c.key for c in every})
    if unknown:
        raise ValueError(f"unknown contenders {unknown}; choose from {', '.join(c.key for c in every)}")
    return [c for c in every if c.key in keys]


def choose_candidate(collector, candidates):
    """The main comparison's choice rule: each candidate (the default first) trained and scored on the
    tuning episodes in the symbolic backend; the higher success summed over the tasks wins, ties to the
    earlier."""
    scores = []
    collector.train_together(list(candidates))
    for spec in candidates:
        scores.append(sum(r["success_rate_mean"] for r in collector.evaluate(spec.name, TUNE_BACKEND, TUNE.name)))
    return candidates[max(range(len(candidates)), key=lambda i: (scores[i], -i))]


MAIN_TABLES = ((FRESH.name, "maniskill", "summary"), (SAMPLED.name, "maniskill", "sampled"), (FRESH.name, TUNE_BACKEND, "symbolic"))
"""(setting, backend, key in ``results["seeded"]``) of every row: greedy and sampled in ManiSkill,
greedy in the symbolic backend (the screening tool's agreement)."""


def run_seeded_comparison(collector, plan, progress: bool = True, keys=None, choose=choose_candidate) -> dict:
    """Steps 1-4 of the module docstring; the ``results["seeded"]`` dict (``keys``: only these contenders)."""
    out: dict = {"tuning": {}, "chosen": {}, "runs": {}, "summary": {}, "sampled": {}, "symbolic": {}, "labels": {},
                 "information": {}}
    for c in chosen_contenders(keys):
        out["labels"][c.key], out["information"][c.key] = c.label, c.information
        with collector.unless_missing("main comparison: tuning", c.key):
            best = choose(collector, c.candidates)
            out["tuning"][c.key] = {"candidates": [s.name for s in c.candidates], "chosen": best.name}
            out["chosen"][c.key] = best.name
        if c.key not in out["chosen"]:
            continue
        with collector.unless_missing("main comparison", c.key):
            specs = [seeded_spec(best, seed) for seed in range(plan.training_seeds)]
            collector.train_together(specs)
            reports = {table: [] for _, _, table in MAIN_TABLES}
            for spec in specs:  # seed by seed, each in every table
                for setting, backend, table in MAIN_TABLES:
                    reports[table].append(collector.evaluate(spec.name, backend, setting))
            out["runs"][c.key] = [spec.name for spec in specs]
            for table, by_seed in reports.items():
                out[table][c.key] = summarize_contender(by_seed)
    with collector.unless_missing("main comparison", "planner"):
        out["planner"] = {task: collector.planner(task, FRESH.name) for task in TASK_ORDER}
    out.update(paired_both_ways(out))
    out["iqm"] = iqm_by_contender(out["summary"])
    return out


def _task_scores(summary: dict) -> list[list[float]]:
    """One contender's success per training seed and task (S x T), from ``summarize_contender``."""
    return [list(row) for row in zip(*(summary[task]["per_seed_success"] for task in TASK_ORDER))]


def iqm_by_contender(summaries: dict) -> dict:
    """Per contender: rliable's IQM of success over (training seed, task), stratified bootstrap interval."""
    return {key: iqm_interval(_task_scores(summary)).to_dict() for key, summary in summaries.items()}


def chosen_candidates(seeded: dict, keys=None) -> list[tuple[Contender, RunSpec]]:
    """(contender, its tuned candidate) for each contender of ``seeded`` in ``keys`` (None: all); not
    HAC online (trained online, no dataset to vary)."""
    wanted = [k for k in seeded["chosen"] if k not in HAC_ONLINE_ROWS and (keys is None or k in keys)]
    return [(c, next(s for s in c.candidates if s.name == seeded["chosen"][c.key])) for c in chosen_contenders(wanted)]


def curve_spec(chosen: RunSpec, seed: int) -> RunSpec:
    """Training seed ``seed`` of ``chosen`` again with its learning curve, in a folder of its own (the
    curve costs simulator episodes)."""
    spec = seeded_spec(chosen, seed)
    return replace(spec, name=f"{spec.name}_curve", curve=True)


def both_success(point: dict) -> float:
    """A learning-curve point's success averaged over the tasks."""
    return sum(point[f"{t}_success"] for t in TASK_ORDER) / len(TASK_ORDER)


def summarize_curves(histories: list[list[dict]], by_order: bool = False) -> dict:
    """Per task and over both: the mean success over training seeds with its 95 % bootstrap interval
    at every step all the seeds' curves have. ``by_order``: match the seeds' points by order, at the mean
    of their steps (HAC online's points fall wherever an actors' round ends, so no two seeds share a step)."""
    if by_order:
        if len({len(history) for history in histories}) != 1:
            raise ValueError(f"curves matched by order need one length, got {[len(h) for h in histories]}")
        points = list(zip(*histories))
        steps = [round(sum(p["step"] for p in point) / len(point)) for point in points]
        at = [{step: history[i] for i, step in enumerate(steps)} for history in histories]
    else:
        steps = sorted(set.intersection(*({h["step"] for h in history} for history in histories)))
        at = [{h["step"]: h for h in history} for history in histories]
    out: dict = {"steps": steps, "seeds": len(histories)}
    for task in TASK_ORDER:
        out[task] = [seed_interval([a[step][f"{task}_success"] for a in at]).to_dict() for step in steps]
    out["both"] = [seed_interval([both_success(a[step]) for a in at]).to_dict()
                   for step in steps]
    return out


def late_rise(histories: list[list[dict]], window: float = 0.2) -> Optional[dict]:
    """How much learning curves still rise at their end: per seed, the mean success of its points in
    the last ``window`` of its budget minus that of the ``window`` before, paired over seeds; None when
    a window is empty."""
    late, before = [], []
    for history in histories:
        if not history:
            return None
        budget = history[-1]["step"]
        both = [(h["step"], both_success(h)) for h in history]
        last = [v for step, v in both if step >= (1 - window) * budget]
        prior = [v for step, v in both if (1 - 2 * window) * budget <= step < (1 - window) * budget]
        if not last or not prior:
            return None
        late.append(sum(last) / len(last))
        before.append(sum(prior) / len(prior))
    return paired_difference(late, before).to_dict()


def run_seeded_curves(collector, plan, seeded: dict) -> dict:
    """Learning curves of ``plan.curve_contenders``: per contender its runs and ``summarize_curves``."""
    out: dict = {}
    for c, chosen in chosen_candidates(seeded, plan.curve_contenders):
        with collector.unless_missing("learning curves", c.key):
            specs = [curve_spec(chosen, seed) for seed in range(plan.training_seeds)]
            histories = [summary["history"] for summary in collector.train_together(specs)]
            out[c.key] = {"runs": [s.name for s in specs], "method": chosen.method, **summarize_curves(histories),
                          "late_rise": late_rise(histories)}
    return out


def information_class(key: str, information: str) -> tuple[str, str]:
    """A row's information class: its distance signal ("oracle", "data" or "none", from its
    information column) and whether it learns offline from the dataset or online (HAC online's
    rows). "Best other" is taken within the class; across classes it is a comparison of its own."""
    signal = "oracle" if ORACLE in information else "data" if DATA in information else "none"
    return signal, "online" if key in HAC_ONLINE_ROWS else "offline"


def best_other(summary: dict, information: Optional[dict] = None) -> tuple[Optional[str], int]:
    """(the row ``goal_pel`` is compared with, how many rows it was picked from): the other method's
    row (not ``goal_pel``'s variants) with the highest mean success trained with as many seeds, given
    ``information`` only within ``goal_pel``'s information class. The pick is made on the scenes the
    comparison is scored on, so its verdict corrects for it (``blocks.verdict_p``)."""
    a = summary[OURS]["both"]["per_seed_success"]
    others = [k for k in summary if not k.startswith(OURS) and len(summary[k]["both"]["per_seed_success"]) == len(a)]
    if information is not None:
        within = information_class(OURS, information[OURS])
        others = [k for k in others if information_class(k, information[k]) == within]
    if not others:
        return None, 0
    return max(others, key=lambda k: summary[k]["both"]["success"]["mean"]), len(others)


def paired_against_best(summary: dict, information: Optional[dict] = None) -> Optional[dict]:
    """``goal_pel`` minus the best other row, seed by seed (None without one)."""
    if OURS not in summary:
        return None
    best, picked_from = best_other(summary, information)
    if best is None:
        return None
    within = information_class(OURS, information[OURS]) if information is not None else None
    a = summary[OURS]["both"]["per_seed_success"]
    return {"against": best, **paired_difference(a, summary[best]["both"]["per_seed_success"]).to_dict(),
            "improvement": improvement_probability(_task_scores(summary[OURS]), _task_scores(summary[best])).to_dict(),
            "class": list(within) if within else None, "picked_from": picked_from}


def paired_both_ways(seeded: dict) -> dict:
    """``paired``: against the best other row of ``goal_pel``'s information class; ``paired_any``:
    against the best of any class, where that is another row."""
    within = paired_against_best(seeded["summary"], seeded["information"])
    anywhere = paired_against_best(seeded["summary"])
    if anywhere and within and anywhere["against"] == within["against"]:
        anywhere = None
    return {"paired": within, "paired_any": anywhere}


@dataclass(frozen=True)
class HeadroomRow(Row):
    """One row of a setting with headroom: the main comparison's candidate it repeats (``chosen``)
    with failure rule ``rule``, the row whose runs it evaluates (``runs_of``), the setting it is
    evaluated at; ``specs``: its own runs where they are not the setting's data."""

    chosen: RunSpec
    rule: str
    runs_of: str
    evaluation: str
    specs: tuple = ()


def headroom_rows(plan, seeded: dict, setting, failing=None) -> list[HeadroomRow]:
    """The rows of ``setting``, declared: every contender's chosen candidate; with failing primitives
    the failure-aware detours; in an evaluation-only setting the failure-trained rows (given
    ``failing``); and the ``plan.skip_refused_contenders`` rows again with ``SkipRefused``'s rule."""
    evaluation = setting.evaluation.name
    rows = [HeadroomRow(c.key, c.label, c.information, chosen, "", c.key, evaluation)
            for c, chosen in chosen_candidates(seeded, plan.headroom_contenders)]
    skipping = []  # the keys of the rows also evaluated with the rule
    if setting.data.failure_rate:  # failing primitives: also the failure-aware detours
        rows += [HeadroomRow(f"{c.key}_{rule}", f"{c.label}, {PEL_FAILURES_LABELS[rule]}", c.information, chosen, rule,
                             f"{c.key}_{rule}", evaluation)
                 for rule in plan.failure_rules for c, chosen in chosen_candidates(seeded, plan.failure_aware)]
        skipping += [f"{c}_{plan.deployment_rule}" for c in plan.skip_refused_contenders]
    if not setting.retrain and failing is not None:
        rule, trained_on = plan.deployment_rule, " + ".join(f"`{d}`" for d in with_base(failing).union)
        for c, chosen in chosen_candidates(seeded, plan.failure_trained_contenders):
            key, base = f"{c.key}_with_{failing.key}_{rule}", failure_trained_spec(failing, chosen, rule)
            rows.append(HeadroomRow(key, f"{c.label}, trained on {trained_on}, {PEL_FAILURES_LABELS[rule]}", c.information,
                                    chosen, rule, key, evaluation,
                                    tuple(seeded_spec(base, seed) for seed in range(plan.headroom_seeds))))
        skipping += [f"{c}_with_{failing.key}_{rule}" for c in plan.skip_refused_contenders]
    skip_refused = setting.evaluation.skip_refused().name
    return rows + [replace(row, key=f"{row.key}_skip_refused", label=f"{row.label}, {SKIP_REFUSED_LABEL}",
                           evaluation=skip_refused, specs=()) for row in rows if row.key in skipping]


def run_headroom_setting(collector, plan, seeded: dict, setting, failing=None) -> dict:
    """One setting with headroom: each row of ``headroom_rows`` trained on the setting's data (or,
    evaluation-only, the main comparison's runs), evaluated greedy in ManiSkill; the planner on the same
    episodes; our rows paired against the best other row of their class."""
    out: dict = {"title": setting.title, "what": setting.what, "dataset": setting.data.name,
                 "evaluation": setting.evaluation.name, "runs": {}, "summary": {}, "labels": {}, "information": {}}
    rows = headroom_rows(plan, seeded, setting, failing)
    trained_for_failures = {row.key: list(row.specs) for row in rows if row.specs}
    main_runs = seeded.get("runs") or {}
    if not setting.retrain:  # the main comparison's checkpoints a fresh machine lacks (store-only: none made)
        main_rows = [(main_runs[row.runs_of], row.evaluation) for row in rows if main_runs.get(row.runs_of)]
        collector.checkpoints_for([n for names, _ in main_rows for n in names],
                                  sorted({("maniskill", evaluation) for _, evaluation in main_rows}))
    for row in rows:
        key, runs_of, evaluation = row.key, row.runs_of, row.evaluation
        out["labels"][key], out["information"][key] = row.label, row.information
        with collector.unless_missing(f"headroom: {setting.key}", key):
            if runs_of in out["runs"]:  # another row's runs, evaluated with the rule
                names = out["runs"][runs_of]
                collector.checkpoints_for(names, [("maniskill", evaluation)])
            elif setting.retrain or runs_of in trained_for_failures:
                specs = trained_for_failures.get(runs_of) or [seeded_spec(setting_spec(setting, row.chosen, row.rule), seed)
                                                              for seed in range(plan.headroom_seeds)]
                collector.train_and_evaluate(specs, [("maniskill", evaluation)])  # each seed as it finishes
                names = [spec.name for spec in specs]
            else:  # the main comparison's runs of the contender (its training seeds), evaluated here
                names = main_runs.get(runs_of)
                if not names:
                    raise MissingRecord(f"the main comparison's runs of {runs_of}", piece=f"the main comparison's {runs_of}")
            out["runs"][key], out["summary"][key] = names, evaluated_summary(collector, names, evaluation)
    with collector.unless_missing(f"headroom: {setting.key}", "planner"):
        out["planner"] = {task: collector.planner(task, setting.evaluation.name) for task in TASK_ORDER}
    theirs = {k: v for k, v in out["summary"].items() if not k.startswith(OURS)}  # ours against the others only
    info = out["information"]
    out["paired"] = (paired_against_best({OURS: out["summary"][OURS], **theirs}, {**info, OURS: info[OURS]})
                     if OURS in out["summary"] else None)
    # every other MTGC-DT row of ours (goal_pel's variants, the failure rules' rows) against the best of the
    # others of its information class
    out["paired_rows"] = {k: paired_against_best({OURS: v, **theirs}, {**info, OURS: info[k]})
                          for k, v in out["summary"].items() if k.startswith(OURS) and k != OURS}
    out["iqm"] = iqm_by_contender(out["summary"])
    return out


SHIP_LEVEL = 0.85
"""The shipped default's target with failing primitives: at least this success on each task."""


def setting_spec(setting, chosen: RunSpec, rule: str = "") -> RunSpec:
    """Training seed 0 of ``chosen`` on the data of ``setting``, with the failure-aware detour ``rule``."""
    suffix, extra = (f"_{rule}", (("pel_failures", rule),)) if rule else ("", ())
    return RunSpec(f"{setting.key}_{chosen.name}{suffix}", setting.data.name, chosen.method, chosen.variant, False,
                   chosen.overrides + extra)


def failure_trained_spec(setting, chosen: RunSpec, rule: str) -> RunSpec:
    """``setting_spec`` on the base data joined with ``setting``'s: the shipped default's kind of run."""
    spec = setting_spec(setting, chosen, rule)
    return replace(spec, name=f"with_{spec.name}", dataset=with_base(setting).name)


def _deployment_rows(plan, seeded: dict, setting) -> list[tuple[str, str, list[str], list[RunSpec]]]:
    """``run_deployment``'s candidates, (key, label, run names, specs to train): each deployment
    contender as the main comparison trained it, on the setting's data, and on the base data with it."""
    rows, rule = [], PEL_FAILURES_LABELS[plan.deployment_rule]
    for c, chosen in chosen_candidates(seeded, plan.deployment_contenders):
        if c.key in seeded["runs"]:
            rows.append((c.key, f"{c.label}, trained without failures", seeded["runs"][c.key], []))
        for data in (setting.data, with_base(setting)):  # the setting's data; the base data with it
            base = (setting_spec(setting, chosen, plan.deployment_rule) if data is setting.data
                    else failure_trained_spec(setting, chosen, plan.deployment_rule))
            specs = [seeded_spec(base, seed) for seed in range(plan.headroom_seeds)]
            trained_on = " + ".join(f"`{d}`" for d in (data.union or (data.name,)))
            rows.append((f"{'with_' if data.union else ''}{setting.key}_{c.key}_{plan.deployment_rule}",
                         f"{c.label}, trained on {trained_on}, {rule}", [s.name for s in specs], specs))
    return rows


def evaluated_summary(collector, runs: list[str], setting: str, backend: str = "maniskill") -> dict:
    return summarize_contender([collector.evaluate(n, backend, setting) for n in runs])


def _deployment_cells(collector, out: dict, key: str, runs: list[str], failing: EvalSetting, skip_refused: bool = False):
    """Row ``key`` of ``run_deployment``'s tables: ``runs`` without failures and at ``failing``."""
    at = [(s.skip_refused() if skip_refused else s).name for s in (FRESH, failing)]  # records name settings
    out["clean"][key], out["failing"][key] = [evaluated_summary(collector, runs, s) for s in at]
    out["runs"][key] = runs


def run_deployment(collector, plan, seeded: dict, setting, choose=None) -> dict:
    """Which configuration to ship as the default, since a user's real primitives fail sometimes: the
    candidates of ``_deployment_rows`` evaluated greedy in ManiSkill without failures and at
    ``setting.evaluation``; ``choose`` (default ``choose_default``) picks the row; with
    ``plan.deployment_skip_refused`` the chosen row acting with ``SkipRefused``'s rule is one more
    candidate under the same test."""
    choose = choose or choose_default
    rows = _deployment_rows(plan, seeded, setting)
    out: dict = {"setting": setting.key, "title": setting.title, "evaluation": setting.evaluation.name, "reference": OURS,
                 "level": SHIP_LEVEL, "labels": {}, "runs": {}, "clean": {}, "failing": {}}
    settings = [("maniskill", FRESH.name), ("maniskill", setting.evaluation.name)]
    trained = []
    for key, _, runs, specs in rows:
        with collector.unless_missing("deployment", key):
            collector.train_together(specs)  # the setting's runs (recorded by its headroom rows where those ran)
            trained.append(key)
    collector.checkpoints_for([n for key, _, runs, _ in rows if key in trained for n in runs], settings)  # one batch
    for key, label, runs, _ in rows:
        with collector.unless_missing("deployment", key):
            if key in trained:  # both tables or neither (a store-only rebuild may lack one)
                _deployment_cells(collector, out, key, runs, setting.evaluation)
                out["labels"][key] = label
    out["labels"].setdefault(OURS, seeded["labels"].get(OURS, OURS))
    out.update(choose(seeded["summary"].get(OURS), out["clean"], out["failing"]))
    out["skip_refused"] = []
    chosen = out["chosen"]
    if chosen and plan.deployment_skip_refused:  # the chosen row acting with the rule: one more candidate, the same test
        key, runs = f"{chosen}_skip_refused", out["runs"][chosen]
        with collector.unless_missing("deployment", key):
            collector.checkpoints_for(runs, [(backend, EvalSetting.parse(s).skip_refused().name) for backend, s in settings])
            _deployment_cells(collector, out, key, runs, setting.evaluation, skip_refused=True)
            out["labels"][key] = f"{out['labels'][chosen]}, {SKIP_REFUSED_LABEL}"
            out["skip_refused"].append(key)
            out.update(choose(seeded["summary"].get(OURS), out["clean"], out["failing"]))
    if out["chosen"]:
        with collector.unless_missing("deployment", "shipped seed"):
            out["shipped"] = shipped_seed(collector, out["runs"][out["chosen"]], replace(setting.evaluation, split="tune"),
                                          out["chosen"] in out["skip_refused"])
    return out


def shipped_seed(collector, runs: list[str], failing_tune: EvalSetting, skip_refused: bool = False) -> dict:
    """The training seed of the chosen row to ship: the highest success on the tuning episodes
    (symbolic backend) without failures and with them, ties to the earlier; chosen on tuning seeds, so
    its fresh-scene figures are no selection among seeds."""
    settings = [(s.skip_refused() if skip_refused else s).name for s in (TUNE, failing_tune)]
    scores = [sum(r["success_rate_mean"] for setting in settings for r in collector.evaluate(run, TUNE_BACKEND, setting))
              for run in runs]
    best = max(range(len(runs)), key=lambda i: (scores[i], -i))
    return {"run": runs[best], "seed": best, "tuning_scores": scores, "skip_refused": skip_refused}


def choose_default(reference: Optional[dict], clean: dict, failing: dict) -> dict:
    """The deployment choice rule: each row's success without failures paired with ``reference``'s
    (``goal_pel`` on the base data; "as good": the difference's upper bound not below zero), and among
    those the best with failures (None without a reference)."""
    if reference is None:
        return {"paired": {}, "as_good": [], "chosen": None}
    ours = reference["both"]["per_seed_success"]
    paired = {key: paired_difference(s["both"]["per_seed_success"], ours).to_dict()
              for key, s in clean.items() if len(s["both"]["per_seed_success"]) == len(ours)}
    as_good = [key for key, p in paired.items() if p["difference"]["high"] >= 0 and key in failing]
    chosen = max(as_good, key=lambda k: failing[k]["both"]["success"]["mean"], default=None)
    return {"paired": paired, "as_good": as_good, "chosen": chosen}


HAC_ONLINE = "hac_online"
DEMOS = (("demos", True),)


class OnlineRow(NamedTuple):
    """One of HAC online's rows: its label, the dataset whose transitions start its replay buffer,
    its overrides over the tuned candidate, where it acts while training ('': ManiSkill)."""

    label: str
    dataset: str
    overrides: tuple
    train_backend: str


HAC_ONLINE_ROWS = {
    HAC_ONLINE: OnlineRow("HAC online", "", (), ""),
    "hac_online_demos": OnlineRow("HAC online, demonstrations in its replay buffer", "maniskill", DEMOS, ""),
    "hac_online_symbolic": OnlineRow("HAC online", "", (), "symbolic"),
    "hac_online_demos_symbolic": OnlineRow("HAC online, demonstrations in its buffer", "maniskill", DEMOS, "symbolic"),
}
"""HAC online's rows of the main comparison (``hac_online.run_online_rows``); symbolic-trained: its best
case, noise-free and instant, evaluated in ManiSkill like every row."""


def hac_online_label(row: str, env_steps) -> str:
    """``row``'s label; a symbolic-trained row says where it learned and for how long ("HAC online, in
    the noise-free symbolic model, N macro steps", a range where ``env_steps`` differ)."""
    label = HAC_ONLINE_ROWS[row].label
    if HAC_ONLINE_ROWS[row].train_backend == "symbolic":
        low, high = min(env_steps), max(env_steps)
        label += f", in the noise-free symbolic model, {low:,}{'' if low == high else f'-{high:,}'} macro steps"
    return label

