"""``docs/RESULTS.md`` from ``run_reproduce``'s results (``write_markdown``): the setup, the declared
sections' renderers (``pipeline.SECTION_DECLARATIONS``), failure reasons, the peer benchmark, the
records behind them (``compute``) and what is pending. The fixed prose is in ``experiments/templates``
(``markdown.prose``); the tables a page quotes are ``blocks``'."""

from __future__ import annotations

import os
from typing import Optional

from experiments.blocks import (
    BOOTSTRAP,
    against_best_text,
    deployment_table,
    headroom_adjusted,
    headroom_summary,
    main_table,
    main_verdict_lines,
    our_rows,
)
from experiments.compute import records_section, rows_or_settings
from experiments.generalization import FIXED
from experiments.hac_online import macro_steps_to
from experiments.markdown import LOOPS, ci, count_of, information_column, label_column, prose, ratio, success_column, summary_table, table
from experiments.plan import BACKEND_LABEL, TASK_ORDER, find_report
from experiments.seeded import HAC_ONLINE_ROWS, late_rise
from experiments.settings import FRESH_BASE_SEED, SCENE_OFFSET, TUNE_BASE_SEED
from policies.evaluation.stats import Interval, differ, smallest_sign_flip_p
from policies.experiments.records import write_atomically
from policies.methods import get_method


def _plan_fields(plan: dict) -> dict:
    """The fields every template of the page may name: the plan's, ``n_eval``, ``last_seed``, the seed bases."""
    return dict(plan, n_eval=plan["seeded_eval_seeds"] * plan["seeded_eval_episodes"], last_seed=plan["training_seeds"] - 1,
                tune_base_seed=TUNE_BASE_SEED, fresh_base_seed=FRESH_BASE_SEED, scene_offset=SCENE_OFFSET)


def _describe_config(run: dict) -> str:
    return get_method(run.get("method", "mtgc_dt")).describe(run["config"])


def _figure_link(figure: Optional[str], out: str, alt: str) -> list[str]:
    if not figure:
        return []
    return ["", f"![{alt}]({os.path.relpath(figure, os.path.dirname(os.path.abspath(out)))})"]


def _plateau(run: dict) -> str:
    """One run's learning curve by the rule every curve is read with (``seeded.late_rise``)."""
    history = run.get("history", [])
    rise = late_rise([history])
    if rise is None:
        return f"{len(history)} points: too few to tell whether it reached its plateau"
    d = rise["difference"]
    return f"{100 * d['mean']:+.1f} points over the last 20 % ({len(history)} points): {_rise_verdict(d)}"


def _hac_online_paragraph(seeded: dict, runs: dict) -> list[str]:
    """How HAC online's rows were made: each seed's budget and whether its curve is flat."""
    rows = [row for row in HAC_ONLINE_ROWS if row in seeded["runs"]]
    if not rows:
        return []
    first = runs[seeded["runs"][rows[0]][0]]
    actors = first["config"].get("actors", 1)
    budgets = " and ".join(sorted({f"{runs[n]['env_steps']:,} macro steps per training seed where it trains in "
                                   f"{'the symbolic backend' if runs[n].get('train_backend') == 'symbolic' else 'ManiSkill'}"
                                   for row in rows for n in seeded["runs"][row]}))
    said = [prose("main", "hac-online", configuration=_describe_config(first), budgets=budgets)]
    said += [prose("main", "hac-online-actors", actors=actors)] if actors > 1 else []
    lines = ["", " ".join(said + [prose("main", "hac-online-90")]), ""]
    table_rows = []
    for row in rows:
        for seed, name in enumerate(seeded["runs"][row]):
            r = runs[name]
            reached = macro_steps_to(r.get("history") or [])
            table_rows.append([seeded["labels"][row], str(seed), f"{r['env_steps']:,}", f"{r['control_steps']:,}",
                               str(r["episodes"]), f"{100 * r['train_success_rate']:.1f} %",
                               f"{r.get('train_seconds', r['seconds']) / 3600:.1f}",
                               "not reached" if reached is None else f"{reached:,}", _plateau(r)])
    lines += table(["row", "training seed", "budget (macro steps)", "control steps", "episodes", "success while training",
                    "hours", "macro steps to 90 %", "learning curve"], table_rows)
    for row in rows:
        rise = (seeded.get("online_rise") or {}).get(row)
        if rise:
            d = rise["difference"]
            lines += ["", prose("main", "hac-online-rise", row=seeded["labels"][row], difference=ci(d),
                                seeds=count_of(d["seeds"], "training seed"), higher=rise["a_better"],
                                lower=rise["b_better"], verdict=_rise_verdict(d))]
    return lines


def _rise_verdict(d: dict) -> str:
    """What a rise's interval over seeds says: flat within 5 points of zero, rising or falling when
    it excludes zero, else undecided."""
    if -0.05 <= d["low"] and d["high"] <= 0.05:
        return "flat, at its plateau"
    if d["low"] > 0:
        return "still rising, not at its plateau"
    if d["high"] < 0:
        return "falling"
    return "undecided: the interval contains zero but reaches past 5 points"


def _improvement_line(paired: dict, labels: dict, ours: str = "`goal_pel`") -> list[str]:
    p = paired.get("improvement")
    if not p:
        return []
    return [prose("main", "improvement", ours=ours, against=labels.get(paired["against"], paired["against"]),
                  improvement=Interval(**p).format(1.0, ".2f"))]


def _iqm_table(section: dict, labels: Optional[dict] = None) -> list[str]:
    """rliable's IQM per contender of ``section`` (a setting with headroom: with the main ``labels``)."""
    labels = labels or section.get("labels", {})
    iqm = section.get("iqm")
    if not iqm:
        return []
    return ["", prose("main", "iqm"), "", *table(["method", "IQM success %"],
                                                 ([labels.get(key, key), ci(interval)] for key, interval in iqm.items()))]


def _main_table(results: dict) -> list[str]:
    seeded, runs = results["seeded"], results["runs"]
    steps = lambda planner: " / ".join(f"{planner[t]['mean_macro_steps'] or 0:.2f}" for t in TASK_ORDER) + " steps"
    return main_table(results, [
        ("configuration", lambda key, _: _describe_config(runs[seeded["chosen"][key]]), lambda _: "BFS, no learning"),
        success_column("stack", "stack success %"), success_column("sort", "sort success %"),
        ("stack score", lambda _, s: ci(s["stack"]["score"]), lambda _: None),
        ("sort score", lambda _, s: ci(s["sort"]["score"]), lambda _: None),
        ("macro-step ratio stack / sort", lambda _, s: " / ".join(ratio(s[t]) for t in TASK_ORDER), steps), LOOPS])


def _paired_lines(seeded: dict) -> list[str]:
    lines = []
    for paired in (p for p in (seeded.get("paired"), seeded.get("paired_any")) if p):
        lines += ["", prose("main", "paired", against=seeded["labels"][paired["against"]],
                            better=count_of(paired["a_better"], "seed"), worse=paired["b_better"], ties=paired["ties"],
                            bootstrap=BOOTSTRAP, difference=ci(paired["difference"]))]
        lines += _improvement_line(paired, seeded["labels"])
    return lines


def _symbolic_lines(seeded: dict, plan: dict) -> list[str]:
    """The same checkpoints in the symbolic backend against ManiSkill, a cell apart marked *."""
    if not seeded.get("symbolic"):
        return []
    rows = []
    for key, summary in seeded["symbolic"].items():
        cells = [seeded["labels"][key]]
        for task in TASK_ORDER:
            real, sym = seeded["summary"][key][task], summary[task]
            apart = differ(real["per_seed_success"], sym["per_seed_success"], paired=True)
            cells += [ci(real["success"]), ci(sym["success"]) + (" *" if apart else "")]
        rows.append(cells)
    seeds = plan["training_seeds"]
    return ["", prose("main", "symbolic-heading"), "",
            prose("main", "symbolic", training_seeds=seeds, smallest_p=smallest_sign_flip_p(seeds)), "",
            *table(["method", "stack ManiSkill", "stack symbolic", "sort ManiSkill", "sort symbolic"], rows)]


def _tuning_lines(results: dict) -> list[str]:
    seeded, rows = results["seeded"], []
    for key, t in seeded["tuning"].items():
        for name in t["candidates"]:
            rs = [find_report(results, name, task, "seeded_tune", "symbolic") for task in TASK_ORDER]
            if all(rs):
                label = t["label"] if "label" in t else seeded["labels"][key]  # HAC online's: whichever rows ran
                rows.append([label, f"`{name}`", _describe_config(results["runs"][name]),
                             *(f"{100 * r['success_rate_mean']:.0f} %" for r in rs), "yes" if name == t["chosen"] else ""])
    return ["", prose("main", "tuning-heading"), "",
            *table(["method", "candidate", "configuration", "tuning success stack", "tuning success sort", "chosen"], rows)]


def seeded_section(results: dict, out: str, figures: dict) -> list[str]:
    plan, seeded = results["plan"], results["seeded"]
    fields = _plan_fields(plan)
    lines = ["", prose("main", "heading", fields), "", prose("main", "intro", fields), "", *_main_table(results)]
    lines += _hac_online_paragraph(seeded, results["runs"])
    lines += main_verdict_lines(seeded)
    lines += _paired_lines(seeded)
    lines += _iqm_table(seeded)
    lines += _figure_link(figures.get("comparison"), out, "comparison")
    if seeded.get("sampled"):
        lines += ["", prose("main", "sampled"), "",
                  *summary_table(seeded["sampled"], [label_column(seeded["labels"]), success_column("stack", "stack success %"),
                                                     success_column("sort", "sort success %"), LOOPS])]
    return lines + _symbolic_lines(seeded, plan) + _tuning_lines(results)


def _setting_lines(results: dict, key: str, h: dict, adjusted: dict) -> list[str]:
    d, seeded = results["datasets"].get(h["dataset"], {}), results["seeded"]
    labels = {**seeded["labels"], **h.get("labels", {})}
    lines = ["", f"### {h['title']}", "",
             prose("headroom", "setting", what=h["what"][0].upper() + h["what"][1:], dataset=h["dataset"],
                   episodes=d.get("episodes", "?"), success=100 * d.get("success_rate", 0),
                   expert=100 * d.get("expert_share", 0)), "",
             *summary_table(h["summary"], [label_column(labels), information_column(h.get("information", seeded["information"])),
                                           success_column("stack", "stack success %"),
                                           success_column("sort", "sort success %"), LOOPS], h.get("planner"))]
    for row, paired in our_rows(h):
        lines += ["", prose("headroom", "paired", ours=labels[row], against=labels[paired["against"]],
                            verdict=against_best_text(paired, adjusted[key, row]),
                            better=count_of(paired["a_better"], "seed"), worse=paired["b_better"],
                            difference=ci(paired["difference"]))]
        lines += _improvement_line(paired, labels, labels[row])
    return lines + _iqm_table(h, labels)


def headroom_section(results: dict, out: str, figures: dict) -> list[str]:
    plan = results["plan"]
    headroom = {key: h for key, h in (results.get("headroom") or {}).items() if h["summary"]}  # recorded rows only
    if not headroom:
        return []
    lines = ["", prose("headroom", "heading"), "", prose("headroom", "intro", plan, last_seed=plan["headroom_seeds"] - 1)]
    lines += _figure_link(figures.get("headroom"), out, "success per setting")
    lines += ["", *headroom_summary(results)]
    adjusted = headroom_adjusted(results)
    for key, h in headroom.items():
        lines += _setting_lines(results, key, h, adjusted)
    return lines


def deployment_section(results: dict, out: str = "", figures: Optional[dict] = None) -> list[str]:
    d = results.get("deployment") or {}
    if not d.get("clean"):
        return []
    return ["", prose("headroom", "deployment-heading"), "", prose("headroom", "deployment", setting=d["setting"]),
            "", *deployment_table(results)]


def curves_section(results: dict, out: str, figures: dict) -> list[str]:
    curves, plan, seeded = results.get("curves") or {}, results["plan"], results["seeded"]
    if not curves:
        return []
    rows = []
    for key, curve in curves.items():
        best = max(range(len(curve["steps"])), key=lambda i: curve["both"][i]["mean"])
        rise = curve.get("late_rise")
        rows.append([seeded["labels"][key], f"{curve['steps'][-1]} ({len(curve['steps'])})", ci(curve["stack"][-1]),
                     ci(curve["sort"][-1]), f"{ci(curve['both'][best])} at {curve['steps'][best]}",
                     ci(rise["difference"]) + ": " + _rise_verdict(rise["difference"]) if rise else "too few points"])
    lines = ["", prose("main", "curves-heading"), "",
             prose("main", "curves", _plan_fields(plan)), "",
             *table(["method", "training steps (points)", "stack at the end", "sort at the end", "best point, both tasks",
                     "last 20 % against the 20 % before (points)"], rows)]
    return lines + _figure_link(figures.get("seeded_curves"), out, "learning curves over training seeds")


def write_lines(lines: list[str], out: str) -> None:
    """``lines`` to ``out`` in one move: never half-written."""
    write_atomically(out, "\n".join(lines) + "\n")


def _config_of(results: dict, key: str) -> Optional[dict]:
    run = results["runs"].get(results["seeded"]["chosen"].get(key, ""))
    return run["config"] if run else None


def setup_section(results: dict) -> list[str]:
    plan = results["plan"]
    rows = [[f"`{name}`", BACKEND_LABEL[d["backend"]], str(d["episodes"]), f"{d['macro_steps']:,}",
             f"{100 * d['expert_share']:.1f} %", f"{100 * d['success_rate']:.1f} %",
             f"`{d['sha256'][:12]}`" + "".join(f"; earlier `{e['sha256'][:12]}` ({e['cpu']}, {e['created'][:10]})"
                                               for e in d.get("earlier", []))]
            for name, d in results["datasets"].items()]
    cfg, bc, hac = (_config_of(results, k) for k in ("goal_pel", "bc", "hac_offline"))
    models = [prose("setup", "mtgc-dt", cfg, steps=plan["steps"])] if cfg else []
    models += [prose("setup", "bc", bc, steps=plan["bc_steps"])] if bc else []
    models += [prose("setup", "hac", hac, updates=plan["hac_updates"], env_steps=plan["hac_env_steps"])] if hac else []
    fields = _plan_fields(plan)
    n_eval, seeds = fields["n_eval"], plan["training_seeds"]
    reach = "reach-none" if smallest_sign_flip_p(seeds) >= 0.05 else "reach-sign"
    evaluation = prose("setup", "evaluation", fields, all_success_low=100 * all_success_lower_bound(seeds * n_eval),
                       smallest_p=smallest_sign_flip_p(seeds), reach=prose("setup", reach))
    return ["", prose("setup", "heading"), "", prose("setup", "demonstrations", plan, last_demo_seed=plan["demo_episodes"] - 1),
            "", *table(["training dataset", "simulator", "episodes", "macro steps", "expert share", "success in the data",
                        "SHA-256"], rows),
            "", " ".join(models + ["See docs/baselines.md and docs/mtgc_dt.md."]) if models else "See docs/baselines.md.",
            "", evaluation]


def all_success_lower_bound(episodes: int, level: float = 0.95) -> float:
    """The lower end of the exact (Clopper-Pearson) ``level`` interval when all ``episodes`` succeeded."""
    return ((1 - level) / 2) ** (1 / episodes)


def cross_simulator_section(results: dict, out: str = "", figures: Optional[dict] = None) -> list[str]:
    cross, seeded = results.get("cross_simulator") or {}, results["seeded"]
    if not cross or "goal_pel" not in seeded["summary"]:
        return []
    real, rows = seeded["summary"]["goal_pel"], []
    for task in TASK_ORDER:
        other = cross["summary"][task]
        apart = differ(real[task]["per_seed_success"], other["per_seed_success"], paired=True)
        rows.append([task, ci(real[task]["success"]), ci(other["success"]) + (" *" if apart else ""), ratio(other)])
    seeds = len(cross["runs"])
    return ["", prose("main", "cross-simulator-heading"), "",
            prose("main", "cross-simulator", seeds=seeds, smallest_p=smallest_sign_flip_p(seeds)), "",
            *table(["task", "ManiSkill success %", "robosuite success %", "robosuite macro-step ratio"], rows)]


def failures_section(results: dict) -> list[str]:
    summary = results["seeded"]["summary"]
    if not summary:
        return []
    n_eval = results["plan"]["seeded_eval_seeds"] * results["plan"]["seeded_eval_episodes"]
    rows = []
    for key, s in summary.items():
        episodes = sum(len(s[task]["per_seed_success"]) for task in TASK_ORDER)  # seeds x tasks
        both = s["both"]
        rows.append([results["seeded"]["labels"][key], str(episodes * n_eval), str(both["failures"]),
                     str(both["looping_failures"]), str(both["failures"] - both["looping_failures"])])
    return ["", prose("page", "failures-heading"), "", prose("page", "failures"), "",
            *table(["method", "episodes", "failed", "ended in a loop", "step limit"], rows)]


def bench_section(results: dict) -> list[str]:
    bench = results.get("model_bench")
    lines = ["", prose("page", "bench-heading"), ""]
    if bench is None:
        return lines + [prose("page", "bench-missing")]
    rows = [[name, f"{m['parameters']:,}", str(m["tokens_per_step"]), f"{m['train']['tokens_per_second']:,.0f}",
             f"{m['train']['macro_steps_per_second']:,.0f}", f"{m['throughput_vs_peer']:.2f}x",
             f"{m['latency']['median_ms']:.2f} ({m['latency']['p95_ms']:.2f})",
             f"{m['policy_latency']['median_ms']:.2f}" if "policy_latency" in m else "–"]
            for name, m in bench["models"].items()]
    return lines + [prose("page", "bench", bench, bench["settings"]), "",
                    *table(["model", "parameters", "tokens/step", "training tokens/s", "macro steps/s", "tokens/s vs peer",
                            "latency ms", "`DTPolicy.act` ms"], rows)]


def pending_section(results: dict) -> list[str]:
    pending = results.get("pending") or []
    if not pending:
        return []
    return ["", prose("page", "pending-heading"), "",
            prose("page", "pending", pending=rows_or_settings(len(pending)), have="have" if len(pending) > 1 else "has"),
            "", *table(["section", "row", "first missing piece"], ([p["section"], p["item"], p["missing"]] for p in pending))]


def write_markdown(results: dict, out: str, figures: dict, sections: list) -> None:
    """Write ``out`` (RESULTS.md) from ``results``, linking ``figures`` (name -> PNG or None), the
    declared ``sections``' renderers between the setup and the failures. The page depends only on the
    records (no clock, no host): the same store gives the same text."""
    pending = results.get("pending")
    lines = ["# Results", "", prose("page", "intro", store=results["records"]["store"])]
    if pending:
        lines += ["", prose("page", "incomplete", pending=rows_or_settings(len(pending)), are="are" if len(pending) > 1 else "is")]
    lines += setup_section(results)
    for render in sections:
        lines += render(results, out, figures)
    lines += failures_section(results)
    lines += bench_section(results)
    lines += records_section(results)
    lines += pending_section(results)
    write_lines(lines, out)


ZERO_SHOT_TARGETS = (("stack", 5, 0.95, None), ("stack", 6, 0.90, 0.80), ("sort", 5, 0.90, None))
"""The zero-shot targets of issue 32: (task, cubes, mean success, every seed's success or None)."""
RATIO_TARGET = 1.15
"""... with a macro-step ratio on successes at most this."""


def _cell(cells: dict, n: int, key: str = "success") -> str:
    c = cells.get(str(n))
    if c is None:
        return "n/a"
    return ci(c["success"]) if key == "success" else ratio(c)


def _targets(g: dict) -> list[str]:
    """Per object-centric row and zero-shot target: met or not by the row's mean (and worst seed where
    the target names one); the trained sizes against the fixed model at N = 3."""
    lines = []
    fixed = g["rows"].get(FIXED)
    for row in (r for key, r in g["rows"].items() if key != FIXED):
        parts = []
        for task, n, target, each in ZERO_SHOT_TARGETS:
            c = row["cells"][task].get(str(n))
            if c is None:
                continue
            steps, worst = c["optimal_ratio"], min(c["per_seed_success"])
            met = c["success"]["mean"] >= target and steps is not None and steps <= RATIO_TARGET \
                and (each is None or worst >= each)
            seeds = f", worst seed {100 * worst:.0f} % (target ≥ {100 * each:.0f} %)" if each is not None else ""
            parts.append(f"{task} N = {n} {ci(c['success'])} % (target ≥ {100 * target:.0f} %){seeds}, ratio "
                         f"{ratio(c)}: **{'met' if met else 'not met'}**")
        if fixed:
            for task in TASK_ORDER:
                base = fixed["cells"][task]["3"]["success"]
                for n in g["trained_sizes"]:
                    c = row["cells"][task].get(str(n))
                    if c is not None:
                        worse = c["success"]["high"] < base["mean"]
                        parts.append(f"{task} N = {n} (trained) against the fixed model's {ci(base)} % at N = 3: "
                                     f"**{'worse' if worse else 'not worse'}**")
        lines.append(f"- {row['label']}: " + "; ".join(parts))
    return lines


def _shipped_lines(g: dict) -> list[str]:
    shipped = g.get("shipped")
    if not shipped:
        return []
    scores = "; ".join(f"{g['rows'][row]['label'] if row in g['rows'] else row}: "
                       + " / ".join(f"{s:.2f}" for s in group) for row, group in shipped["tuning_scores"].items())
    return ["", prose("generalization", "shipped", shipped, label=g["rows"][shipped["row"]]["label"], scores=scores,
                      rule=" --skip-refused" if shipped.get("skip_refused") else "")]


def _task_cells(cells: dict) -> dict:
    return {**{task: ci(cells[task]["success"]) for task in TASK_ORDER},
            **{f"{task}_ratio": ratio(cells[task]) for task in TASK_ORDER}}


def _held_out_lines(results: dict, held: dict) -> list[str]:
    fixed = (results.get("headroom") or {}).get("held_out_goals", {}).get("summary", {}).get("goal_pel")
    versus = prose("generalization", "held-out-versus", _task_cells(fixed)) if fixed else ""
    return ["", prose("generalization", "held-out", _task_cells(held["cells"]), label=held["label"],
                      dataset=held["dataset"], seeds=len(held["runs"]), versus=versus)]


def _speed_lines(g: dict, held: Optional[dict]) -> list[str]:
    speed = {k: v for k, v in g.get("training", {}).items() if v}
    if not speed:
        return []
    labels = {k: row["label"] for k, row in g["rows"].items()}
    if held:
        labels["held_out"] = f"{held['label']}, without the held-out goals"
    return ["", prose("generalization", "speed"), "",
            *table(["model", "runs", "steps/s", "tokens/s"],
                   ([labels[key], str(v["runs"]), f"{v['steps_per_second']:.2f}", f"{v['tokens_per_second']:,.0f}"]
                    for key, v in speed.items()))]


def generalization_section(results: dict, out: str, figures: dict) -> list[str]:
    g = results.get("generalization")
    if not g or not (g.get("planner") or g.get("held_out")):
        return []
    lines = _zero_shot_lines(results) if g.get("planner") else []
    held = g.get("held_out")
    if held:
        lines += _held_out_lines(results, held)
    if g.get("planner"):
        lines += ["", "The targets, per row:", ""] + _targets(g) + _shipped_lines(g)
    lines += _speed_lines(g, held)
    return lines + _figure_link(figures.get("generalization"), out, "success vs number of cubes")


def _zero_shot_lines(results: dict) -> list[str]:
    g, plan = results["generalization"], results["plan"]
    d = results["datasets"].get(g["dataset"], {})
    trained = " and ".join(str(n) for n in g["trained_sizes"])
    columns = [(task, n) for task in TASK_ORDER for n in g["sizes"][task]]
    head = [f"{task} N = {n}{' (trained)' if n in g['trained_sizes'] else ''}" for task, n in columns]
    planner = g["planner"]
    success = [[row["label"], str(len(row["runs"])), *(_cell(row["cells"][task], n) for task, n in columns)]
               for row in g["rows"].values()]
    success.append(["planner (upper bound)", None, *(f"{100 * planner[task][str(n)]['success_rate']:.1f}" for task, n in columns)])
    lines = ["", prose("generalization", "heading", trained=trained), "",
             prose("generalization", "intro", trained=trained, dataset=g["dataset"], episodes=d.get("episodes", "?"),
                   expert=100 * d.get("expert_share", 0), n_eval=plan["seeded_eval_seeds"] * plan["seeded_eval_episodes"],
                   fresh_base_seed=FRESH_BASE_SEED, scene_offset=SCENE_OFFSET),
             "", "Success %:", "", *table(["method", "training seeds", *head], success),
             "", prose("generalization", "ratio"), "",
             *table(["method", *head], ([row["label"], *(_cell(row["cells"][task], n, "ratio") for task, n in columns)]
                                        for row in g["rows"].values()))]
    for row in (row for row in g["rows"].values() if row.get("robosuite")):
        lines += ["", prose("generalization", "cross-simulator", _task_cells(row["robosuite"]), label=row["label"],
                            n=g["cross_simulator_size"])]
    return lines
