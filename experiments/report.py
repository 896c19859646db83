"""``docs/RESULTS.md`` from ``run_reproduce``'s results (``write_markdown``): the setup, the main
comparison with its tuning, sampled actions, symbolic agreement and HAC online, the learning
curves, across simulators, the settings with headroom, generalization, failure reasons, the peer
benchmark, the records behind them and what is still pending (``dthrl reproduce --sections``:
those of the sections it ran)."""

from __future__ import annotations

import json
import os
from typing import Optional

from experiments.blocks import (
    BOOTSTRAP,
    against_best_text,
    count_of,
    deployment_table,
    headroom_adjusted,
    headroom_summary,
    main_verdict_lines,
    rows_or_settings,
)
from experiments.generalization import FIXED
from experiments.plan import (
    BACKEND_LABEL,
    SECTIONS,
    TASK_ORDER,
    find_report,
)
from experiments.seeded import HAC_ONLINE_ROWS, late_rise, macro_steps_to
from experiments.settings import FRESH_BASE_SEED, SCENE_OFFSET, TUNE_BASE_SEED
from policies.evaluation.stats import Interval, differ, smallest_sign_flip_p
from policies.experiments.records import write_atomically
from policies.methods import get_method


def _describe_config(run: dict) -> str:
    """The settings that tell a run's candidates apart (the method's own description)."""
    return get_method(run.get("method", "mtgc_dt")).describe(run["config"])


def _figure_link(figure: Optional[str], out: str, alt: str) -> list[str]:
    if not figure:
        return []
    return ["", f"![{alt}]({os.path.relpath(figure, os.path.dirname(os.path.abspath(out)))})"]


def _unique_evaluations(evals: list[dict]) -> dict[str, float]:
    """Seconds per distinct evaluation (one may serve several tables)."""
    return {json.dumps(e["key"], sort_keys=True): e["seconds"] for e in evals}


def _ci(interval: dict, scale: float = 100.0) -> str:
    return Interval(**interval).format(scale)


def _plateau(run: dict) -> str:
    """One run's learning curve by the rule every curve of the report is read with
    (``seeded.late_rise``, ``_rise_verdict``): its last 20 % against the 20 % before."""
    history = run.get("history", [])
    rise = late_rise([history])
    if rise is None:
        return f"{len(history)} points: too few to tell whether it reached its plateau"
    d = rise["difference"]
    return f"{100 * d['mean']:+.1f} points over the last 20 % ({len(history)} points): {_rise_verdict(d)}"


def _hac_online_paragraph(seeded: dict, runs: dict) -> list[str]:
    """How HAC online's rows were made: the budget of each training seed and whether its curve is flat."""
    rows = [row for row in HAC_ONLINE_ROWS if row in seeded["runs"]]
    if not rows:
        return []
    first = runs[seeded["runs"][rows[0]][0]]
    actors = first["config"].get("actors", 1)
    budgets = " and ".join(sorted({f"{runs[n]['env_steps']:,} macro steps per training seed where it trains in "
                                   f"{'the symbolic backend' if runs[n].get('train_backend') == 'symbolic' else 'ManiSkill'}"
                                   for row in rows for n in seeded["runs"][row]}))
    lines = ["", f"HAC online is tuned like every row (two candidates trained online on the symbolic backend, scored on "
                 f"the same tuning episodes); its choice ({_describe_config(first)}) is trained online, {budgets} (the "
                 "symbolic backend is its best case: noise-free and instant; the hours column gives the cost of each), "
                 "as is and with the training dataset's transitions in its replay buffer from the start; every row is "
                 "evaluated in ManiSkill. "
                 + (f"Experience comes from {actors} actor processes in rounds (one episode each with the critic of the "
                    "round's start, then the round's updates): a change to HAC's interleaved loop, made to use the cores. "
                    if actors > 1 else "")
                 + "Macro steps to 90 %: the first learning-curve point (success over both tasks, ManiSkill) at 90 % or more; "
                 "the offline rows learn from the dataset's 400 logged episodes.",
             "", "| row | training seed | budget (macro steps) | control steps | episodes | success while training | hours "
                 "| macro steps to 90 % | learning curve |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        for seed, name in enumerate(seeded["runs"][row]):
            r = runs[name]
            reached = macro_steps_to(r.get("history") or [])
            lines.append(f"| {seeded['labels'][row]} | {seed} | {r['env_steps']:,} | {r['control_steps']:,} | {r['episodes']} | "
                         f"{100 * r['train_success_rate']:.1f} % | {r.get('train_seconds', r['seconds']) / 3600:.1f} | "
                         f"{'not reached' if reached is None else f'{reached:,}'} | {_plateau(r)} |")
    for row in rows:
        rise = (seeded.get("online_rise") or {}).get(row)
        if rise:
            d = rise["difference"]
            lines += ["", f"{seeded['labels'][row]}: over the last 20 % of the budget its success (both tasks, the "
                          f"curve's points) moved by {_ci(d)} points against the 20 % before, over "
                          f"{count_of(d['seeds'], 'training seed')} (higher on {rise['a_better']}, lower on "
                          f"{rise['b_better']}): {_rise_verdict(d)}."]
    return lines


def _rise_verdict(d: dict) -> str:
    """What the rise's interval over seeds (one seed: the rise itself; fractions) says: flat when it
    lies within 5 points of zero, rising or falling when it excludes zero, else undecided."""
    if -0.05 <= d["low"] and d["high"] <= 0.05:
        return "flat, at its plateau"
    if d["low"] > 0:
        return "still rising, not at its plateau"
    if d["high"] < 0:
        return "falling"
    return "undecided: the interval contains zero but reaches past 5 points"


def _improvement_line(paired: dict, labels: dict, ours: str = "`goal_pel`") -> list[str]:
    """rliable's probability of improvement of ``goal_pel`` over the best other contender."""
    p = paired.get("improvement")
    if not p:
        return []
    return [f"Probability of improvement (rliable: that a training seed of {ours} beats one of "
            f"{labels.get(paired['against'], paired['against'])} on a task, averaged over tasks; 0.50 is a tie): "
            f"{Interval(**p).format(1.0, '.2f')} "
            f"(95 % stratified bootstrap interval over training seeds)."]


def _iqm_table(section: dict, labels: Optional[dict] = None) -> list[str]:
    """rliable's interquartile mean of success over (training seed, task) per contender of
    ``section`` (the main comparison, or a setting with headroom with the main one's ``labels``)."""
    labels = labels or section.get("labels", {})
    iqm = section.get("iqm")
    if not iqm:
        return []
    lines = ["", "Success aggregated over both tasks with rliable: interquartile mean over (training seed, task) "
             "[95 % stratified bootstrap interval, seeds resampled within each task].", "",
             "| method | IQM success % |", "|---|---|"]
    return lines + [f"| {labels.get(key, key)} | {_ci(interval)} |" for key, interval in iqm.items()]


def seeded_section(results: dict, out: str, figures: dict) -> list[str]:
    """The main comparison's tables (``experiments.seeded``)."""
    plan, runs, seeded = results["plan"], results["runs"], results["seeded"]
    n_eval = plan["seeded_eval_seeds"] * plan["seeded_eval_episodes"]
    lines = [
        "",
        f"## Main comparison (ManiSkill, {plan['training_seeds']} training seeds, {n_eval} fresh episodes per task "
        "and seed)",
        "",
        f"Every contender trained on the same ManiSkill dataset (`maniskill`) and acting through the same primitives. "
        f"Each configuration is the better of two candidates on {plan['seeded_tune_episodes']} tuning episodes per "
        f"task (symbolic backend, seeds {TUNE_BASE_SEED} + i; table below), then trained with seeds 0..."
        f"{plan['training_seeds'] - 1} and evaluated on seeds {FRESH_BASE_SEED} + {SCENE_OFFSET} s + 1000 k + i "
        "(training seed s: scenes of its own, the same for every contender), which nothing was tuned on. "
        "Figures: mean over training seeds [95 % percentile-bootstrap interval over training seeds]; each seed's "
        "episodes pooled. The information column says what a method learns from besides states, actions, success "
        "and length: the oracle distance is the BFS planner over the true symbolic model (the paper's PEL), the data "
        "distance is shortest paths in the graph of the dataset's own symbolic transitions (docs/mtgc_dt.md). The "
        "last column counts the failed episodes (all seeds, both tasks) that ended repeating an inapplicable "
        "macro-action.",
        "",
        "| method | information | configuration | stack success % | sort success % | stack score | sort score "
        "| macro-step ratio stack / sort | failures ending in a loop |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, summary in seeded["summary"].items():
        st, so = summary["stack"], summary["sort"]
        ratio = " / ".join(_ratio(t) for t in (st, so))
        lines.append(f"| {seeded['labels'][key]} | {seeded['information'][key]} | "
                     f"{_describe_config(runs[seeded['chosen'][key]])} | {_ci(st['success'])} | {_ci(so['success'])} | "
                     f"{_ci(st['score'])} | {_ci(so['score'])} | {ratio} | "
                     f"{summary['both']['looping_failures']} of {summary['both']['failures']} |")
    planner = seeded.get("planner", {})
    if planner:
        p = [planner[t] for t in TASK_ORDER]
        lines.append(f"| planner (upper bound) | symbolic model | BFS, no learning | {100 * p[0]['success_rate']:.1f} | "
                     f"{100 * p[1]['success_rate']:.1f} | | | {p[0]['mean_macro_steps'] or 0:.2f} / "
                     f"{p[1]['mean_macro_steps'] or 0:.2f} steps | |")
    lines += _hac_online_paragraph(seeded, runs)
    lines += main_verdict_lines(seeded)
    for paired in (p for p in (seeded.get("paired"), seeded.get("paired_any")) if p):
        lines += ["", f"`goal_pel` against {seeded['labels'][paired['against']]}, seed by seed (both tasks' success "
                      f"averaged per seed): better on {count_of(paired['a_better'], 'seed')}, worse on "
                      f"{paired['b_better']}, tied on {paired['ties']}; the difference's {BOOTSTRAP}: "
                      f"{_ci(paired['difference'])} points."]
        lines += _improvement_line(paired, seeded["labels"])
    lines += _iqm_table(seeded)
    lines += _figure_link(figures.get("comparison"), out, "comparison")
    if seeded.get("sampled"):
        lines += ["", "The same checkpoints and episodes with actions sampled at temperature 1 (the paper's rule) "
                      "instead of greedy:", "",
                  "| method | stack success % | sort success % | failures ending in a loop |", "|---|---|---|---|"]
        for key, summary in seeded["sampled"].items():
            lines.append(f"| {seeded['labels'][key]} | {_ci(summary['stack']['success'])} | "
                         f"{_ci(summary['sort']['success'])} | {summary['both']['looping_failures']} of "
                         f"{summary['both']['failures']} |")
    if seeded.get("symbolic"):
        lines += ["", "### The symbolic backend against ManiSkill (same checkpoints, same episode seeds, greedy)", "",
                  "The tuning above runs in the symbolic backend; this is how far it agrees with ManiSkill. A "
                  "symbolic cell that differs from ManiSkill's by the exact two-sided paired sign-flip test at level "
                  "0.05 (the same checkpoint per training seed; each cell on its own, uncorrected) is marked *; at "
                  f"{plan['training_seeds']} seeds its smallest p is {smallest_sign_flip_p(plan['training_seeds']):.3g}.", "",
                  "| method | stack ManiSkill | stack symbolic | sort ManiSkill | sort symbolic |", "|---|---|---|---|---|"]
        for key, summary in seeded["symbolic"].items():
            cells = []
            for task in TASK_ORDER:
                real, sym = seeded["summary"][key][task], summary[task]
                apart = differ(real["per_seed_success"], sym["per_seed_success"], paired=True)
                cells += [_ci(real["success"]), _ci(sym["success"]) + (" *" if apart else "")]
            lines.append(f"| {seeded['labels'][key]} | " + " | ".join(cells) + " |")
    lines += ["", "### Tuning of the main comparison (two candidates per contender, seed 0)", "",
              "| method | candidate | configuration | tuning success stack | tuning success sort | chosen |",
              "|---|---|---|---|---|---|"]
    for key, t in seeded["tuning"].items():
        for name in t["candidates"]:
            rs = [find_report(results, name, task, "seeded_tune", "symbolic") for task in TASK_ORDER]
            if all(rs):
                label = t["label"] if "label" in t else seeded["labels"][key]  # HAC online's: whichever rows ran
                lines.append(f"| {label} | `{name}` | {_describe_config(runs[name])} | "
                             f"{100 * rs[0]['success_rate_mean']:.0f} % | {100 * rs[1]['success_rate_mean']:.0f} % | "
                             f"{'yes' if name == t['chosen'] else ''} |")
    return lines


def headroom_section(results: dict, out: str, figures: dict) -> list[str]:
    """One section per setting with headroom (``plan.headroom_settings``), every contender."""
    seeded, plan = results["seeded"], results["plan"]
    headroom = {key: h for key, h in (results.get("headroom") or {}).items() if h["summary"]}  # recorded rows only
    if not headroom:
        return []
    lines = ["", "## Settings with headroom", "",
             f"Each contender keeps the configuration its main-comparison tuning chose (nothing retuned), trains on "
             f"the setting's ManiSkill dataset with seeds 0...{plan['headroom_seeds'] - 1} and is evaluated greedy in "
             f"ManiSkill on {plan['seeded_eval_seeds']} x {plan['seeded_eval_episodes']} fresh episodes per task and "
             "seed (the main comparison's seeds, or with held-out goals the first such seeds from each run's base on). "
             "Mean over training seeds [95 % bootstrap interval]."]
    lines += _figure_link(figures.get("headroom"), out, "success per setting")
    lines += ["", *headroom_summary(results)]
    adjusted = headroom_adjusted(results)
    for key, h in headroom.items():
        d = results["datasets"].get(h["dataset"], {})
        lines += ["", f"### {h['title']}", "", f"{h['what'][0].upper()}{h['what'][1:]}. Dataset `{h['dataset']}`: "
                  f"{d.get('episodes', '?')} episodes, {100 * d.get('success_rate', 0):.1f} % successful, "
                  f"{100 * d.get('expert_share', 0):.1f} % expert.", "",
                  "| method | information | stack success % | sort success % | failures ending in a loop |",
                  "|---|---|---|---|---|"]
        labels = {**seeded["labels"], **h.get("labels", {})}
        for c, summary in h["summary"].items():
            lines.append(f"| {labels[c]} | {h.get('information', seeded['information'])[c]} | {_ci(summary['stack']['success'])} | "
                         f"{_ci(summary['sort']['success'])} | {summary['both']['looping_failures']} of "
                         f"{summary['both']['failures']} |")
        planner = h.get("planner") or {}
        if planner:
            lines.append(f"| planner (upper bound) | symbolic model | {100 * planner['stack']['success_rate']:.1f} | "
                         f"{100 * planner['sort']['success_rate']:.1f} | |")
        for row, paired in [("goal_pel", h.get("paired")), *(h.get("paired_rows") or {}).items()]:
            if paired:
                lines += ["", f"Paired by training seed: {labels[row]} minus {labels[paired['against']]} = "
                              f"{against_best_text(paired, adjusted[key, row])} (both tasks; better on "
                              f"{count_of(paired['a_better'], 'seed')}, worse on {paired['b_better']}; the "
                              f"difference's percentile bootstrap: {_ci(paired['difference'])})."]
                lines += _improvement_line(paired, labels, labels[row])
        lines += _iqm_table(h, labels)
    return lines


def deployment_section(results: dict) -> list[str]:
    """Which configuration is shipped as the default, and why (``seeded.run_deployment``)."""
    d = results.get("deployment") or {}
    if not d.get("clean"):
        return []
    return ["", "## The shipped default: with and without failing primitives", "",
            "A user's real primitives fail sometimes, so the default checkpoint is chosen for that: each candidate "
            "configuration trained on the base data (its main-comparison seeds) and on the data of the failing-primitives "
            f"setting `{d['setting']}`, every training seed evaluated on its own fresh scenes with and without failures. The "
            "rule: the best with failures among those whose success without failures is not below the reference's "
            "(paired interval's upper bound not below zero). The chosen row also acting with the skip-refused rule (an "
            "action refused in a state is not chosen again in it, `policies.models.policy.SkipRefused`) is one more "
            "candidate under the same test; the seed shipped is chosen on the tuning episodes.",
            "", *deployment_table(results)]


def curves_section(results: dict, out: str, figures: dict) -> list[str]:
    """The learning curves of the main comparison's contenders over training seeds (``seeded.run_seeded_curves``)."""
    curves, plan, seeded = results.get("curves") or {}, results["plan"], results["seeded"]
    if not curves:
        return []
    lines = ["", "### Learning curves over training seeds", "",
             f"Each contender's chosen configuration trained again with seeds 0...{plan['training_seeds'] - 1} and a "
             f"learning curve: success on {plan['curve_episodes']} tuning episodes per task (seeds {TUNE_BASE_SEED} + i, "
             "ManiSkill, greedy) every few training steps; mean over training seeds [95 % bootstrap interval]. The curve "
             "runs draw the same random numbers as the table's runs (the curve's episodes draw none), so their last "
             "point is the table's checkpoint on other episodes.", "",
             "| method | training steps (points) | stack at the end | sort at the end | best point, both tasks "
             "| last 20 % against the 20 % before (points) |",
             "|---|---|---|---|---|---|"]
    for key, curve in curves.items():
        best = max(range(len(curve["steps"])), key=lambda i: curve["both"][i]["mean"])
        rise = curve.get("late_rise")
        lines.append(f"| {seeded['labels'][key]} | {curve['steps'][-1]} ({len(curve['steps'])}) | "
                     f"{_ci(curve['stack'][-1])} | {_ci(curve['sort'][-1])} | "
                     f"{_ci(curve['both'][best])} at {curve['steps'][best]} | "
                     f"{_ci(rise['difference']) + ': ' + _rise_verdict(rise['difference']) if rise else 'too few points'} |")
    lines += _figure_link(figures.get("seeded_curves"), out, "learning curves over training seeds")
    return lines


def write_lines(lines: list[str], out: str) -> None:
    """``lines`` to the file ``out`` (its folder made), in one move: never half-written."""
    write_atomically(out, "\n".join(lines) + "\n")


def records_section(results: dict) -> list[str]:
    """Where the figures come from: the record store, the machines and commits that made the
    training records, their compute, and evaluations of checkpoints retrained since their record."""
    r = results.get("records")
    if not r:
        return []
    lines = ["", "## Records", "",
             f"Every figure above is rebuilt from the records in `{r['store']}` (`dthrl reproduce --store-only` "
             "rebuilds this page from them alone). Compute of the pieces read here, as recorded when each was made: "
             f"training {r['train_seconds'] / 3600:.2f} h, evaluation {r['eval_seconds'] / 3600:.2f} h. "
             + _wall_sentence(r), "",
             "| training runs made on | runs |", "|---|---|"]
    lines += [f"| {machine} | {n} |" for machine, n in sorted(r["machines"].items())]
    lines += ["", "| at commit | training runs |", "|---|---|"]
    lines += [f"| `{commit[:12]}{'+dirty' if commit.endswith('+dirty') else ''}` | {n} |"
              for commit, n in sorted(r["commits"].items())]
    lines += section_compute_lines(r.get("sections") or {}, (results.get("estimate") or {}).get("sections") or {})
    if r["retrained"]:
        lines += ["", f"{r['retrained']} evaluations ran a checkpoint retrained since its training record (the same "
                  "configuration, dataset spec and seed; bitwise the same weights only on the same machine at the same "
                  "torch thread count) whose "
                  "weights differ from the recorded ones, or, for records made before weights were hashed, whose "
                  "file does (a file of the same weights differs too when its stored config has gained a field)."]
    return lines + estimate_lines(results.get("estimate"), r["train_seconds"] + r["eval_seconds"], r.get("wall_seconds"))


def section_compute_lines(recorded: dict, needed: dict) -> list[str]:
    """What each section of the page cost (``_records_used``'s ``sections``) and, given the estimate's
    ``sections``, what it still needs: a re-check of one section costs about its row."""
    if not recorded and not needed:
        return []
    lines = ["", "Per section, in the order the page collects them (a piece counts once, in the first section that "
             "reads it; wall time: the union of the section's pieces' spans, so sections made at the same time by two "
             "jobs add up to more than the total above; still needed: priced as below, per kind of piece).", "",
             "| section | training h | evaluation h | wall h | still needed |", "|---|---|---|---|---|"]
    for name in [*SECTIONS, *sorted((set(recorded) | set(needed)) - set(SECTIONS))]:
        if name not in recorded and name not in needed:
            continue
        r, n = recorded.get(name, {}), needed.get(name)
        left = ""
        if n:
            left = f"{n['seconds'] / 3600:.1f} h ({count_of(n['pieces'], 'piece')}"
            left += f", {n['unpriced']} not priced yet)" if n["unpriced"] else ")"
        lines.append(f"| {name} | {r.get('train_seconds', 0.0) / 3600:.2f} | {r.get('eval_seconds', 0.0) / 3600:.2f} | "
                     f"{r.get('wall_seconds', 0.0) / 3600:.2f} | {left} |")
    return lines


def _wall_sentence(r: dict) -> str:
    """How long the machines took, in wall time, to make the pieces of ``_records_used``'s ``r``."""
    if not r.get("wall_seconds"):
        return ""
    return (f"In wall time the machines took {r['wall_seconds'] / 3600:.2f} h for them: the union of the pieces' "
            "time spans (each ends when its record was written and lasts its recorded seconds), so that pieces "
            "that ran at the same time, side by side or in two jobs, count once. A piece timed while another "
            "job ran beside it counts its full wall time in the sums above.")


def estimate_lines(estimate: Optional[dict], recorded_seconds: float, wall_seconds: Optional[float] = None) -> list[str]:
    """The compute the protocol still needs (``costs.estimate``): per kind of piece, its
    count, size and estimated hours at the recorded cost per unit; then the whole protocol's, with
    the ``recorded_seconds`` of the pieces already made (and, given their ``wall_seconds``, in wall
    time at the same overlap)."""
    if not estimate or not estimate["groups"]:
        return []
    lines = ["", "### Compute still needed", "",
             "Every piece the store lacks (the protocol's own control flow run without making anything), priced at "
             "the cost per unit its kind took in the records (training: each run's share of the cores; a demonstration "
             "episode at an evaluation episode's cost; evaluations whose primitives read rendered cameras apart from "
             "the others). Records made while other jobs shared the cores make these upper "
             "bounds for a quiet machine; a kind with no record yet is not priced.", "",
             "| kind of piece | pieces | units (steps, updates, macro steps or episodes) | recorded s per unit | "
             "estimated hours |", "|---|---|---|---|---|"]
    for group, g in sorted(estimate["groups"].items()):
        cost = estimate["recorded"].get(group.replace("collect ", "evaluate "), {}).get("seconds_per_unit")
        hours = "not priced yet" if g["seconds"] is None else f"{g['seconds'] / 3600:.1f}"
        lines.append(f"| {group} | {g['pieces']} | {g['units']:,} | {'' if cost is None else f'{cost:.3f}'} | {hours} |")
    recorded, priced = recorded_seconds / 3600, estimate["seconds"] / 3600
    wall = ""
    if wall_seconds and recorded:
        wall_hours = wall_seconds / 3600
        pending_wall = priced * wall_hours / recorded  # the pieces still needed, at the records' overlap
        wall = (f" In wall time, at the overlap the records show ({wall_hours:.1f} h for {recorded:.1f} h of pieces): "
                f"{wall_hours:.1f} h + about {pending_wall:.1f} h = {wall_hours + pending_wall:.1f} h.")
    return lines + ["", f"Priced total: {priced:.1f} h"
                        + (f", plus {count_of(len(estimate['unpriced']), 'kind')} not priced yet." if estimate["unpriced"] else "."),
                    "", f"The whole protocol, then: {recorded:.1f} h recorded + {priced:.1f} h still needed = "
                        f"{recorded + priced:.1f} h of compute on the machines above"
                        + (" and more for the kinds not priced yet" if estimate["unpriced"] else "")
                        + " (upper bounds where the records were made with the cores shared)." + wall] + _remade_lines(estimate)


def _remade_lines(estimate: dict) -> list[str]:
    """What a machine without the runs folder (a fresh clone) makes before the pieces still needed:
    the recorded datasets and checkpoints they read (``estimate["remade"]``), priced the same way."""
    remade = estimate.get("remade") or {}
    if not remade:
        return []
    count = {kind: sum(g["pieces"] for group, g in remade.items() if group.startswith(kind))
             for kind in ("collect", "derive", "train")}
    unpriced = [group for group, g in remade.items() if g["seconds"] is None and g["units"]]
    hours = sum(g["seconds"] or 0.0 for g in remade.values()) / 3600
    return ["", "These figures assume the runs folder that made the records (its datasets and checkpoints). A machine "
                f"without it, a fresh clone, first makes what the pieces still needed read: {count_of(count['collect'], 'dataset')} "
                f"collected again and {count['derive']} derived from them, and {count_of(count['train'], 'recorded run')} "
                f"retrained for {'its checkpoint' if count['train'] == 1 else 'their checkpoints'}: "
                f"about {hours:.1f} h more, priced the same way"
                + (f", plus {', '.join(unpriced)} (not priced yet)" if unpriced else "") + "."]


def _config_of(results: dict, key: str) -> Optional[dict]:
    """The config of contender ``key``'s chosen candidate, None when the store holds no run of it."""
    run = results["runs"].get(results["seeded"]["chosen"].get(key, ""))
    return run["config"] if run else None


def setup_section(results: dict) -> list[str]:
    """What every section shares: the datasets, the models' sizes, the evaluation protocol."""
    plan = results["plan"]
    lines = ["", "## Setup", "",
             f"Demonstrations: {plan['demo_episodes']} episodes per task and dataset (simulator seeds 0..."
             f"{plan['demo_episodes'] - 1}): 5 % expert (optimal plans), 25 % expert with detours (probability 0.3 per "
             "step), the rest random macro-actions; a setting with headroom changes one thing about this mix. Every "
             "dataset's file differs across CPUs (physics): the records keep its SHA-256 and the machine that built it, "
             "and each training record the SHA-256 of the file it was trained on; a dataset rebuilt with other bytes lists "
             "its earlier builds.",
             "", "| training dataset | simulator | episodes | macro steps | expert share | success in the data | SHA-256 |",
             "|---|---|---|---|---|---|---|"]
    for name, d in results["datasets"].items():
        lines.append(f"| `{name}` | {BACKEND_LABEL[d['backend']]} | {d['episodes']} | {d['macro_steps']:,} | "
                     f"{100 * d['expert_share']:.1f} % | {100 * d['success_rate']:.1f} % | `{d['sha256'][:12]}`"
                     + "".join(f"; earlier `{e['sha256'][:12]}` ({e['cpu']}, {e['created'][:10]})" for e in d.get("earlier", []))
                     + " |")
    cfg, bc, hac = (_config_of(results, k) for k in ("goal_pel", "bc", "hac_offline"))
    models = []
    if cfg:
        models.append(f"MTGC-DT: one model for both tasks, width {cfg['embed_dim']}, {cfg['layers']} layers, "
                      f"{cfg['heads']} heads, {plan['steps']} steps of batch {cfg['batch_size']}, AdamW lr {cfg['lr']}.")
    if bc:
        models.append(f"BC: an MLP on the 66-float abstract state ({bc['layers']} x {bc['hidden']}, dropout "
                      f"{bc['dropout']}), {plan['bc_steps']} steps of batch {bc['batch_size']}.")
    if hac:
        models.append(f"HAC: a critic ({hac['layers']} x {hac['hidden']}) over the macro-actions, {plan['hac_updates']} "
                      f"updates offline; online {plan['hac_env_steps']:,} environment macro steps per training seed.")
    n_eval = plan["seeded_eval_seeds"] * plan["seeded_eval_episodes"]
    lines += ["", " ".join(models + ["See docs/baselines.md and docs/mtgc_dt.md."]) if models else "See docs/baselines.md.",
              "", f"Evaluation: no checkpoint selection (each run's final checkpoint). Training seed s is evaluated on "
                  f"{n_eval} scenes of its own per task ({plan['seeded_eval_seeds']} runs x {plan['seeded_eval_episodes']} "
                  f"episodes, simulator seeds {FRESH_BASE_SEED} + {SCENE_OFFSET} s + 1000 k + i), the same for every "
                  "contender, so intervals over training seeds hold scene-to-scene variance and contenders pair by seed. "
                  "Figures are means over training seeds with 95 % percentile-bootstrap intervals over training seeds "
                  "(each seed's episodes pooled): descriptive, since at 5 seeds such an interval covers about 83 %, not "
                  "95 % (tests/test_verdicts.py measures it on a seed x scene model). A bootstrap cannot reach past what "
                  "it saw: [100.0, 100.0] means every "
                  f"episode of every seed succeeded, and over {plan['training_seeds']} seeds x {n_eval} scenes the exact "
                  "(Clopper-Pearson) 95 % interval of a success rate with no failure still starts at "
                  f"{100 * all_success_lower_bound(plan['training_seeds'] * n_eval):.1f} %. "
                  "rliable's interquartile mean and probability of improvement use its "
                  "stratified bootstrap. Verdicts rest on exact tests whose size holds at any number of seeds "
                  "(`policies.evaluation.stats`): two rows paired by training seed are *ahead* or *behind* when the "
                  "two-sided sign-flip test over the per-seed differences (all 2^S sign patterns) gives p below 0.05, "
                  "times the number of rows a best other row was picked from on the same scenes (Bonferroni over that "
                  "pick) and Holm-adjusted across the comparisons a summary makes; a test checks the whole rule's size "
                  "under the null by simulation (tests/test_verdicts.py); two cells are *apart* by the same test "
                  "(`stats.differ`; unpaired: the two-sample permutation test). Its smallest p over S seeds is 2 / 2^S: "
                  f"{smallest_sign_flip_p(plan['training_seeds']):.3g} at {plan['training_seeds']} seeds, "
                  + ("so no difference can be set apart and the verdicts read not apart; a claim needs more seeds. "
                     if smallest_sign_flip_p(plan["training_seeds"]) >= 0.05 else
                     "so a difference is set apart only where nearly every seed agrees in sign. ")
                  + "A paired difference is given with its 95 % Student-t interval over seeds, "
                  "whose coverage a test checks by simulation (at least 93 % at 5 seeds). Normalized score = 100 · "
                  "success · min(1, optimal / macro steps) (docs/mtgc_dt.md)."]
    return lines


def all_success_lower_bound(episodes: int, level: float = 0.95) -> float:
    """The lower end of the exact two-sided (Clopper-Pearson) ``level`` interval of a success rate
    when all ``episodes`` succeeded: (alpha / 2) ** (1 / n)."""
    return ((1 - level) / 2) ** (1 / episodes)


def cross_simulator_section(results: dict) -> list[str]:
    """``goal_pel``'s training seeds (ManiSkill data) in robosuite against the same seeds in ManiSkill."""
    cross, seeded = results.get("cross_simulator") or {}, results["seeded"]
    if not cross or "goal_pel" not in seeded["summary"]:
        return []
    real = seeded["summary"]["goal_pel"]
    lines = ["", "## Across simulators", "",
             f"The main comparison's `goal_pel` checkpoints ({len(cross['runs'])} training seeds, trained on ManiSkill data "
             "only) evaluated greedy in robosuite (MuJoCo) on the same scene seeds as in ManiSkill; a robosuite cell "
             "apart from ManiSkill's by the exact paired sign-flip test at level 0.05 is marked * (its smallest p at "
             f"{len(cross['runs'])} seeds: {smallest_sign_flip_p(len(cross['runs'])):.3g}).", "",
             "| task | ManiSkill success % | robosuite success % | robosuite macro-step ratio |", "|---|---|---|---|"]
    for task in TASK_ORDER:
        other = cross["summary"][task]
        apart = differ(real[task]["per_seed_success"], other["per_seed_success"], paired=True)
        lines.append(f"| {task} | {_ci(real[task]['success'])} | {_ci(other['success'])}{' *' if apart else ''} | "
                     f"{_ratio(other)} |")
    return lines


def failures_section(results: dict) -> list[str]:
    """How the main comparison's failed episodes ended (ManiSkill, greedy, every training seed)."""
    summary = results["seeded"]["summary"]
    if not summary:
        return []
    lines = ["", "## Failure reasons (main comparison, ManiSkill, greedy)", "",
             "A failed episode either ends repeating a macro-action whose preconditions do not hold (a loop: the "
             "controller stops it) or runs out of its macro-step limit.", "",
             "| method | episodes | failed | ended in a loop | step limit |", "|---|---|---|---|---|"]
    n_eval = results["plan"]["seeded_eval_seeds"] * results["plan"]["seeded_eval_episodes"]
    for key, s in summary.items():
        episodes = sum(len(s[task]["per_seed_success"]) for task in TASK_ORDER)  # seeds x tasks
        both = s["both"]
        lines.append(f"| {results['seeded']['labels'][key]} | {episodes * n_eval} | {both['failures']} | "
                     f"{both['looping_failures']} | {both['failures'] - both['looping_failures']} |")
    return lines


def bench_section(results: dict) -> list[str]:
    """The peer benchmark (``dthrl bench-model``), when it ran."""
    bench = results.get("model_bench")
    lines = ["", "## Against the peer: `transformers.DecisionTransformerModel`", ""]
    if bench is None:
        return lines + ["Not in the record store: the peer is not installed where the records were made "
                        "(`make bench-model` installs and runs it)."]
    s = bench["settings"]
    lines += [f"`dthrl bench-model` ({bench['peer']}, torch {bench['torch']}, {bench['threads']} threads): width "
              f"{s['embed_dim']}, {s['layers']} layers, {s['heads']} heads, the same {s['train_steps']} batches of "
              f"{s['batch_size']} episodes from the ManiSkill dataset for every model; latency: batch 1, "
              f"context {s['context']} macro steps, median (95th percentile) of {s['decisions']} calls.", "",
              "| model | parameters | tokens/step | training tokens/s | macro steps/s | tokens/s vs peer | latency ms "
              "| `DTPolicy.act` ms |", "|---|---|---|---|---|---|---|---|"]
    for name, m in bench["models"].items():
        act = f"{m['policy_latency']['median_ms']:.2f}" if "policy_latency" in m else "–"
        lines.append(f"| {name} | {m['parameters']:,} | {m['tokens_per_step']} | {m['train']['tokens_per_second']:,.0f} | "
                     f"{m['train']['macro_steps_per_second']:,.0f} | {m['throughput_vs_peer']:.2f}x | "
                     f"{m['latency']['median_ms']:.2f} ({m['latency']['p95_ms']:.2f}) | {act} |")
    return lines


def pending_section(results: dict) -> list[str]:
    """What the record store does not hold yet (a store-only rebuild), by section."""
    pending = results.get("pending") or []
    if not pending:
        return []
    lines = ["", "## Not yet in the record store", "",
             f"{rows_or_settings(len(pending))} of the protocol {'have' if len(pending) > 1 else 'has'} no records yet, "
             "so the tables above leave them "
             "out. `dthrl reproduce` (without `--store-only`) runs exactly these and records each piece as it finishes.",
             "", "| section | row | first missing piece |", "|---|---|---|"]
    return lines + [f"| {p['section']} | {p['item']} | {p['missing']} |" for p in pending]


def write_markdown(results: dict, out: str, figures: dict) -> None:
    """Write ``out`` (RESULTS.md) from ``results`` (``run_reproduce``'s dict), linking ``figures``
    (name -> PNG path, or None where a figure was not drawn); replaced in one move, never
    half-written. The page depends only on the records (no clock, no host): rebuilt from the same
    store it is the same text, which the results-page test checks."""
    r = results["records"]
    lines = [
        "# Results",
        "",
        f"Generated by `dthrl reproduce` from the record store `{r['store']}`: every figure below is recomputed from "
        "per-episode records (which machine, commit and software made each is in them; summary at the end). Do not "
        "edit by hand: `dthrl reproduce --store-only` rebuilds this page from the committed records alone, and the "
        "tests fail when this page, or a result quoted in README or docs, differs from what the store gives. Physics "
        "differs across CPUs: a figure holds for the machines named at the end; another machine agrees statistically.",
    ]
    if results.get("pending"):
        lines += ["", f"**Incomplete:** {rows_or_settings(len(results['pending']))} of the protocol "
                      f"{'are' if len(results['pending']) > 1 else 'is'} not recorded yet "
                      "(listed at the end); the tables hold only what is."]
    lines += setup_section(results)
    lines += seeded_section(results, out, figures)
    lines += curves_section(results, out, figures)
    lines += cross_simulator_section(results)
    lines += headroom_section(results, out, figures)
    lines += deployment_section(results)
    lines += generalization_section(results, out, figures)
    lines += failures_section(results)
    lines += bench_section(results)
    lines += records_section(results)
    lines += pending_section(results)
    write_lines(lines, out)


ZERO_SHOT_TARGETS = (("stack", 5, 0.95, None), ("stack", 6, 0.90, 0.80), ("sort", 5, 0.90, None))
"""The zero-shot targets (issue 32; sorting's from the generalization issue): (task, cubes, mean
success, every training seed's success or None), greedy, ManiSkill."""
RATIO_TARGET = 1.15
"""... with a macro-step ratio on successes at most this."""


def _ratio(summary: dict) -> str:
    """A task summary's macro-step ratio on successes ("n/a" without a success)."""
    return "n/a" if summary["optimal_ratio"] is None else f"{summary['optimal_ratio']:.2f}"


def _cell(cells: dict, n: int, key: str = "success") -> str:
    c = cells.get(str(n))
    if c is None:
        return "n/a"
    return _ci(c["success"]) if key == "success" else _ratio(c)


def _targets(g: dict) -> list[str]:
    """Per row of the object-centric model and zero-shot target: reached or not, by the row's mean
    (and its worst training seed where the target names one); the trained sizes against the fixed
    model at N = 3."""
    lines = []
    fixed = g["rows"].get(FIXED)
    for row in (r for key, r in g["rows"].items() if key != FIXED):
        parts = []
        for task, n, target, each in ZERO_SHOT_TARGETS:
            c = row["cells"][task].get(str(n))
            if c is None:
                continue
            ratio, worst = c["optimal_ratio"], min(c["per_seed_success"])
            met = c["success"]["mean"] >= target and ratio is not None and ratio <= RATIO_TARGET \
                and (each is None or worst >= each)
            seeds = f", worst seed {100 * worst:.0f} % (target ≥ {100 * each:.0f} %)" if each is not None else ""
            parts.append(f"{task} N = {n} {_ci(c['success'])} % (target ≥ {100 * target:.0f} %){seeds}, ratio "
                         f"{_ratio(c)}: **{'met' if met else 'not met'}**")
        if fixed:
            for task in TASK_ORDER:
                base = fixed["cells"][task]["3"]["success"]
                for n in g["trained_sizes"]:
                    c = row["cells"][task].get(str(n))
                    if c is not None:
                        worse = c["success"]["high"] < base["mean"]
                        parts.append(f"{task} N = {n} (trained) against the fixed model's {_ci(base)} % at N = 3: "
                                     f"**{'worse' if worse else 'not worse'}**")
        lines.append(f"- {row['label']}: " + "; ".join(parts))
    return lines


def _shipped_lines(g: dict) -> list[str]:
    """Which object-centric checkpoint the section chose to ship, and how."""
    shipped = g.get("shipped")
    if not shipped:
        return []
    scores = "; ".join(f"{g['rows'][row]['label'] if row in g['rows'] else row}: "
                       + " / ".join(f"{s:.2f}" for s in group) for row, group in shipped["tuning_scores"].items())
    return ["", f"The checkpoint to ship (`dthrl eval --checkpoint objects`): training seed {shipped['seed']} of "
                f"{g['rows'][shipped['row']]['label']} (`{shipped['run']}`), the row with the best mean and then its "
                f"best seed on the tuning episodes (symbolic backend, every size, out of {shipped['out_of']}: {scores}); "
                f"never chosen on the scenes above. Exported with `dthrl export checkpoint "
                f"runs/results/train/{shipped['run']}/ckpt.pt --out policies/checkpoints/mtgc_dt_objects.pt"
                f"{' --skip-refused' if shipped.get('skip_refused') else ''}`."]


def generalization_section(results: dict, out: str, figures: dict) -> list[str]:
    """The generalization section (``experiments.generalization``): success and
    macro-step ratio per row and size, the robosuite row, the issue's targets, training speed."""
    g = results.get("generalization")
    if not g or not (g.get("planner") or g.get("held_out")):
        return []
    lines = _zero_shot_lines(results) if g.get("planner") else []
    held = g.get("held_out")
    if held:
        fixed = (results.get("headroom") or {}).get("held_out_goals", {}).get("summary", {}).get("goal_pel")
        versus = (f"; the fixed-size `goal_pel` in the held-out setting (trained on the 3-cube base mix without "
                  f"them): stack {_ci(fixed['stack']['success'])} %, sort {_ci(fixed['sort']['success'])} %" if fixed else "")
        lines += ["", f"Held-out goals (N = 3): {held['label']} trained on "
                      f"`{held['dataset']}` (the mixture without the held-out 3-cube goals, its 4-cube scenes all kept), "
                      f"evaluated greedy in ManiSkill only on those goals: stack {_ci(held['cells']['stack']['success'])} % "
                      f"(ratio {_ratio(held['cells']['stack'])}), sort {_ci(held['cells']['sort']['success'])} % (ratio "
                      f"{_ratio(held['cells']['sort'])}); {len(held['runs'])} training seeds{versus}."]
    if g.get("planner"):
        lines += ["", "The targets, per row:", ""] + _targets(g) + _shipped_lines(g)
    speed = {k: v for k, v in g.get("training", {}).items() if v}
    if speed:
        labels = {k: row["label"] for k, row in g["rows"].items()}
        if held:
            labels["held_out"] = f"{held['label']}, without the held-out goals"
        lines += ["", "Training speed on this machine (mean over the runs; the cost of a step grows with the tokens per "
                      "step: 13 per macro step for the object model, 2 for the fixed `goal_pel`):", "",
                  "| model | runs | steps/s | tokens/s |", "|---|---|---|---|"]
        for key, v in speed.items():
            lines.append(f"| {labels[key]} | {v['runs']} | {v['steps_per_second']:.2f} | {v['tokens_per_second']:,.0f} |")
    lines += _figure_link(figures.get("generalization"), out, "success vs number of cubes")
    return lines


def _zero_shot_lines(results: dict) -> list[str]:
    """The generalization section's tables: success and macro-step ratio per row and size, and
    the robosuite row."""
    g, plan = results["generalization"], results["plan"]
    d = results["datasets"].get(g["dataset"], {})
    trained = " and ".join(str(n) for n in g["trained_sizes"])
    n_eval = plan["seeded_eval_seeds"] * plan["seeded_eval_episodes"]
    columns = [(task, n) for task in TASK_ORDER for n in g["sizes"][task]]
    head = " | ".join(f"{task} N = {n}{' (trained)' if n in g['trained_sizes'] else ''}" for task, n in columns)
    lines = ["", f"## Zero-shot to more cubes (ManiSkill, trained on N = {trained})", "",
             f"One object-centric MTGC-DT per training seed, trained on both tasks' base mix at N = {trained} "
             f"(dataset `{g['dataset']}`: {d.get('episodes', '?')} episodes, {100 * d.get('expert_share', 0):.1f} % "
             f"expert), then evaluated greedy in ManiSkill at every size on {n_eval} fresh episodes per task, size and "
             f"training seed (seeds {FRESH_BASE_SEED} + {SCENE_OFFSET} s + 1000 k + i for training seed s). "
             "The rows keep the configuration the main "
             "comparison's tuning chose for `goal_pel` (nothing retuned). The fixed-size model reads 3 cubes and "
             "chooses among 10 actions: it has no input for a fourth cube (n/a); its N = 3 figures are the main "
             "comparison's. Mean over training seeds [95 % bootstrap interval]; architecture in docs/mtgc_dt.md.",
             "", "Success %:", "", f"| method | training seeds | {head} |", "|---|---|" + "---|" * len(columns)]
    for row in g["rows"].values():
        lines.append(f"| {row['label']} | {len(row['runs'])} | "
                     + " | ".join(_cell(row["cells"][task], n) for task, n in columns) + " |")
    planner = g["planner"]
    lines.append("| planner (upper bound) | | " + " | ".join(f"{100 * planner[task][str(n)]['success_rate']:.1f}"
                                                          for task, n in columns) + " |")
    lines += ["", "Macro-step ratio on successes (macro steps / the optimal plan's):", "",
              f"| method | {head} |", "|---|" + "---|" * len(columns)]
    for row in g["rows"].values():
        lines.append(f"| {row['label']} | " + " | ".join(_cell(row["cells"][task], n, "ratio") for task, n in columns) + " |")
    cross = [(row["label"], row["robosuite"]) for row in g["rows"].values() if row.get("robosuite")]
    for label, cells in cross:
        n = g["cross_simulator_size"]
        lines += ["", f"Across simulators: {label}, trained on ManiSkill data only, in robosuite at N = {n} (same "
                      f"seeds): stack {_ci(cells['stack']['success'])} % (ratio {_ratio(cells['stack'])}), sort "
                      f"{_ci(cells['sort']['success'])} % (ratio {_ratio(cells['sort'])})."]
    return lines
