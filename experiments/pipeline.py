"""The reproduce pipeline (``run_reproduce``): the declared sections of the page
(``SECTION_DECLARATIONS``), each asking the scheduler for its pieces, then the peer benchmark, the
figures, RESULTS.md and the quoted blocks. A store-only rebuild makes nothing and lists what the store
lacks as pending, with the compute it still needs (``experiments.costs.estimate``)."""

from __future__ import annotations

import datetime
import os
import time
from dataclasses import asdict, dataclass, field
from typing import Callable, Optional

from experiments.blocks import result_blocks, rewrite_quotes
from experiments.costs import estimate, own_seconds, record_span, wall_seconds
from experiments.figures import plot_comparison, plot_generalization, plot_headroom, plot_seeded_curves, plot_success_against_n
from experiments.generalization import generalization_datasets, run_generalization, shipped_choice
from experiments.hac_online import run_online_rows
from experiments.long_horizon_making import section_rows
from experiments.long_horizon_results import long_horizon_section
from experiments.making import write_json
from experiments.plan import (
    SECTIONS,
    Headroom,
    ResultsPlan,
    failure_trained_setting,
    headroom_settings,
    setting_named,
    with_base,
)
from experiments.provenance import check as check_provenance
from experiments.provenance import counts as provenance_counts
from experiments.provenance import label_rows
from experiments.report import (
    cross_simulator_section,
    curves_section,
    deployment_section,
    generalization_section,
    headroom_section,
    seeded_section,
    write_markdown,
)
from experiments.scheduler import Collector, collector
from experiments.seeded import (
    OURS,
    choose_candidate,
    choose_default,
    run_deployment,
    run_headroom_setting,
    run_seeded_comparison,
    run_seeded_curves,
    summarize_contender,
)
from policies.experiments.records import DEFAULT_ROOT, machine_description, software_description

CHOSEN_FIRST = "main comparison"
"""The section every other reads (its chosen candidates and seeds): it runs whatever ``sections`` says."""


def section_named(text: str) -> str:
    """The section ``text`` names (any case, spaces as '-' or '_'); ValueError listing them otherwise."""
    choices = {name.lower().replace(" ", "-"): name for name in SECTIONS if name != "datasets"}
    wanted = text.strip().lower().replace(" ", "-").replace("_", "-")
    if wanted not in choices:
        raise ValueError(f"unknown section {text!r}; choose from {', '.join(choices)}")
    return choices[wanted]


def run_reproduce(
    out: str = "docs/RESULTS.md",
    runs_dir: str = "runs/results",
    plan: Optional[ResultsPlan] = None,
    robosuite: bool = True,
    bench: bool = True,
    progress: bool = True,
    records: str = DEFAULT_ROOT,
    rerun: tuple = (),
    store_only: bool = False,
    quote_in: tuple = (),
    sections: Optional[tuple] = None,
    contenders: Optional[list[str]] = None,
) -> dict:
    """Every step of the package docstring, each piece served from the record store ``records`` where
    it holds one (``rerun``: name patterns to run again; ``store_only``: make nothing); returns the
    results (also in ``runs_dir/results.json``). ``quote_in``: pages whose quoted blocks are rewritten;
    ``sections``: only these (the main comparison always runs); ``contenders``: only these main rows."""
    plan = plan or ResultsPlan()
    started = time.perf_counter()
    os.makedirs(runs_dir, exist_ok=True)
    c = collector(plan, runs_dir, records, rerun, progress, store_only)
    collected = _run_sections(c, plan, robosuite, sections, contenders)
    tags = check_provenance(c.evaluations, c.train_records, c.store.root)  # fails in one line where they do not match
    c.provenance = {"counts": provenance_counts(c.evaluations, c.train_records), "rows": label_rows(collected, tags, c.reads)}
    bench_result = _cached_bench(c) if bench else None
    results = {**_header(plan, c, started), "model_bench": bench_result, **collected, "pending": c.pending,
               "estimate": (estimate(c.missing if store_only else [], c.remade, c.store)
                            if c.pending or not store_only else None)}
    results["records"].update(records_read(c))
    write_json(os.path.join(runs_dir, "results.json"), results)
    figures_dir = os.path.join(os.path.dirname(os.path.abspath(out)), "figures")
    figures = {
        "seeded_curves": plot_seeded_curves(results, os.path.join(figures_dir, "seeded_curves.png")),
        "comparison": plot_comparison(results, os.path.join(figures_dir, "comparison.png")),
        "headroom": plot_headroom(results, os.path.join(figures_dir, "headroom.png")),
        "generalization": plot_generalization(results, os.path.join(figures_dir, "generalization.png")),
        "long_horizon": plot_success_against_n((results.get("long_horizon") or {}).get("results") or {},
                                               os.path.join(figures_dir, "long_horizon.png")),
    }
    write_markdown(results, out, figures, [s.render for s in SECTION_DECLARATIONS if s.render])
    for path in quote_in:
        rewrite_quotes(path, result_blocks(results))
    return results


@dataclass(frozen=True)
class Section:
    """One section of the page, declared: ``rows(run, choose)`` collects its entry ``key`` of the
    results from the plan and the sections before it (``run``: a ``SectionRun``), ``choose`` is the
    rule that picks among its rows (a tuned candidate, the shipped default; None: nothing is chosen
    here), ``render(results, out, figures)`` its lines of RESULTS.md (None: another section's
    renderer gives them)."""

    name: str
    key: Optional[str]
    rows: Optional[Callable[["SectionRun", Optional[Callable]], dict]]
    choose: Optional[Callable] = None
    render: Optional[Callable[[dict, str, dict], list[str]]] = None


@dataclass
class SectionRun:
    """What a section's rows are collected with: the scheduler, the plan, the options of this run and
    the results of the sections collected before it (``out``)."""

    c: Collector
    plan: ResultsPlan
    robosuite: bool
    contenders: Optional[list[str]]
    out: dict = field(default_factory=dict)
    named: tuple = ()
    """The sections this run was asked for by name (``--sections``; none: every section)."""


SECTION_DECLARATIONS = (  # each after those it reads
    Section("main comparison", "seeded", lambda r, choose: run_seeded_comparison(r.c, r.plan, r.c.progress, r.contenders,
                                                                                 choose), choose_candidate, seeded_section),
    Section("learning curves", "curves", lambda r, _: run_seeded_curves(r.c, r.plan, r.out["seeded"]), None, curves_section),
    Section("across simulators", "cross_simulator",
            lambda r, _: run_cross_simulator(r.c, r.out["seeded"]) if r.robosuite else {}, None, cross_simulator_section),
    Section("settings with headroom", "headroom", lambda r, _: _run_headroom(r.c, r.plan, r.out["seeded"]), None,
            headroom_section),
    Section("deployment", "deployment", lambda r, choose: _run_deployment(r.c, r.plan, r.out["seeded"], choose),
            choose_default, deployment_section),
    Section("generalization", "generalization",
            lambda r, choose: _run_generalization(r.c, r.plan, r.out["seeded"], r.robosuite, choose), shipped_choice,
            generalization_section),
    Section("HAC online", "seeded", lambda r, choose: run_online_rows(r.c, r.plan, r.out["seeded"], choose),
            choose_candidate),  # its rows join the main comparison's, rendered there
    Section("long horizon", "long_horizon", lambda r, _: section_rows(r), None, long_horizon_section),
    Section("datasets", None, None),  # the datasets' summaries, read after the sections (rendered in the setup)
)
assert tuple(s.name for s in SECTION_DECLARATIONS) == SECTIONS, "pipeline and plan.SECTIONS name other sections"


def _run_sections(c: Collector, plan: ResultsPlan, robosuite: bool, sections: Optional[tuple] = None,
                  contenders: Optional[list[str]] = None) -> dict:
    """The declared sections with ``c`` (``sections``: only these, None: all; the main comparison
    always), in order, each piece counted towards the section collecting it (``c.section``); a
    section left out gives its key an empty dict."""
    run = SectionRun(c, plan, robosuite, contenders, named=tuple(sections or ()))
    chosen = set(SECTIONS if sections is None else (CHOSEN_FIRST, *sections))
    for section in SECTION_DECLARATIONS:
        c.section = section.name
        if section.rows is not None and section.name in chosen:
            run.out[section.key] = section.rows(run, section.choose)
        elif section.key is not None:
            run.out.setdefault(section.key, {})
    return run.out


def _cached_bench(c: Collector) -> Optional[dict]:
    """The peer benchmark on the base dataset (a ``bench`` record); None without the peer."""
    from policies.experiments.model_bench import peer_version, run_model_bench

    key = {"bench": "model", "data": c.dataset_key("maniskill")}
    record = c.store.find("bench", "model_bench", key)
    if record is not None:
        return record["data"]["result"]
    if peer_version() is None or c.store.store_only:  # a speed measurement: nothing to rebuild a report without
        return None
    result = run_model_bench(c.dataset_path("maniskill"), progress=c.progress)
    return c.store.write("bench", "model_bench", key, {"result": result})["data"]["result"]


# ---- the sections beyond the main comparison's module (experiments.seeded) -----------------------

def run_cross_simulator(c: Collector, seeded: dict) -> dict:
    """``goal_pel``'s training seeds (ManiSkill data) evaluated greedy in robosuite on the same scenes."""
    names = seeded["runs"].get(OURS)
    if not names:
        return {}
    out: dict = {}
    with c.unless_missing("across simulators", OURS):
        c.checkpoints_for(names, [("robosuite", "seeded")])  # those this machine lacks, side by side
        reports = [c.evaluate(name, "robosuite", "seeded") for name in names]
        out = {"runs": names, "summary": summarize_contender(reports)}
    return out


def _run_headroom(c: Collector, plan: ResultsPlan, seeded: dict) -> dict:
    headroom = {}
    failing = failure_trained_setting(plan)
    if failing is not None:
        c.add_data(failing.data, with_base(failing))
    for setting in headroom_settings(plan):
        c.add_data(setting.data)
        headroom[setting.key] = run_headroom_setting(c, plan, seeded, setting, failing)
    return headroom


def _deployment_setting(plan: ResultsPlan) -> Optional[Headroom]:
    return setting_named(plan, plan.deployment)


def _run_deployment(c: Collector, plan: ResultsPlan, seeded: dict, choose: Callable) -> dict:
    setting = _deployment_setting(plan)
    if setting is None:
        return {}
    c.add_data(setting.data, with_base(setting))
    return run_deployment(c, plan, seeded, setting, choose)


def _run_generalization(c: Collector, plan: ResultsPlan, seeded: dict, robosuite: bool, choose: Callable) -> dict:
    c.add_data(*generalization_datasets(plan))
    return run_generalization(c, plan, seeded, robosuite, choose)


def _protocol_datasets(plan: ResultsPlan) -> list[str]:
    """Every dataset of the protocol, in the page's order, each once."""
    names = ["maniskill"] + [h.data.name for h in headroom_settings(plan)]
    for setting in (_deployment_setting(plan), failure_trained_setting(plan)):
        names += [setting.data.name, with_base(setting).name] if setting is not None else []
    return list(dict.fromkeys(names + [s.name for s in generalization_datasets(plan)]))


# ---- what the results say about themselves -------------------------------------------------------

def _header(plan: ResultsPlan, c: Collector, started: float) -> dict:
    """The keys the result JSON starts with: when, the command, the machine, the plan, the datasets,
    the runs and evaluations, the records behind them."""
    names = [name for name in _protocol_datasets(plan) if name in c.data_specs]
    return {"generated": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
            "command": "dthrl reproduce", "machine": machine_description(), "software": software_description(),
            "plan": asdict(plan), "datasets": _dataset_summaries(c, names), "runs": c.trained,
            "evaluations": c.evaluations, "records": _records_used(c), "seconds": time.perf_counter() - started,
            "runs_dir": c.runs_dir}


def _dataset_summaries(c: Collector, names: list[str]) -> dict:
    out = {}
    c.section = "datasets"
    for name in dict.fromkeys(names):
        with c.unless_missing("datasets", name):
            out[name] = c.dataset_summary(name)
    return out


def _records_used(c: Collector) -> dict:
    """Which machines and commits made the records read, their compute (summed, and as wall time per
    section: each piece in the first section that read it), and the evaluations of retrained checkpoints."""
    out: dict = {"store": c.store.root, "machines": {}, "commits": {}, "train_seconds": 0.0, "eval_seconds": 0.0,
                 "retrained": sum(e.get("retrained", False) for e in c.evaluations), "provenance": c.provenance}
    sections: dict = {}

    def of(section: str) -> dict:
        return sections.setdefault(section or "other", {"train_seconds": 0.0, "eval_seconds": 0.0, "spans": []})

    for e in c.evaluations:
        of(e.get("section", ""))["eval_seconds"] += e["seconds"]
        of(e.get("section", ""))["spans"] += [e["span"]] if e.get("span") else []
    for name, record in c.train_records.items():
        p = record["provenance"]
        machine = f"{p['cores']} cores, {p['cpu']}"
        out["machines"][machine] = out["machines"].get(machine, 0) + 1
        out["commits"][p["commit"]] = out["commits"].get(p["commit"], 0) + 1
        section = of(c.train_sections.get(name, ""))
        section["train_seconds"] += own_seconds(record["data"]["summary"])
        section["spans"].append(record_span(record, record["data"]["summary"].get("seconds", 0.0)))
    out["train_seconds"] = sum(s["train_seconds"] for s in sections.values())
    out["eval_seconds"] = sum(s["eval_seconds"] for s in sections.values())
    out["wall_seconds"] = wall_seconds([span for s in sections.values() for span in s["spans"]])
    out["sections"] = {name: {"train_seconds": s["train_seconds"], "eval_seconds": s["eval_seconds"],
                              "wall_seconds": wall_seconds(s.pop("spans"))} for name, s in sections.items()}
    return out


def records_read(c: Collector) -> dict:
    """How many of the store's records these results read, per kind, and which they did not: no record
    is kept unread unnoticed."""
    stored = {(r["kind"], r["name"], r["key_sha256"]): os.path.basename(r["path"]) for r in c.store.records()}
    unread = sorted(f"{kind}/{stored[(kind, name, sha)]}" for kind, name, sha in set(stored) - c.store.served)
    kinds = sorted({kind for kind, _, _ in stored})
    return {"read": len(set(stored) & c.store.served), "in_store": len(stored), "unread": unread,
            "read_per_kind": {k: [sum(1 for i in set(stored) & c.store.served if i[0] == k),
                                  sum(1 for i in stored if i[0] == k)] for k in kinds}}
