"""``dthrl reproduce`` and ``agreement`` (also ``python -m experiments ...``), from a source checkout:
the installed library never imports this package; ``policies.cli`` adds these commands when
``experiments/`` is importable."""

from __future__ import annotations

import argparse
import json
import os

from policies.cli.common import positive_int
from policies.core.executor import add_executor_arguments, executor_from_args

SIZES = ("steps", "workers", "hac_env_steps", "hac_online_seeds", "training_seeds", "headroom_seeds",
         "generalization_seeds", "seeded_eval_seeds", "seeded_eval_episodes")
"""The plan fields reproduce's options of the same name (dashes for underscores) set."""


def _plan(args: argparse.Namespace):
    """(the ResultsPlan of reproduce's options, the runs folder)."""
    from experiments import ResultsPlan
    from experiments.seeded import chosen_contenders

    plan = ResultsPlan.quick() if args.quick else ResultsPlan()
    for name in SIZES:
        if getattr(args, name) is not None:
            setattr(plan, name, getattr(args, name))
    if args.headroom is not None:
        plan.headroom = tuple(name for name in args.headroom.split(",") if name)
    if args.headroom_contenders:
        plan.headroom_contenders = tuple(args.headroom_contenders.split(","))
        chosen_contenders(plan.headroom_contenders)  # unknown names: a one-line error now, not hours later
    if args.data_dir is not None:
        plan.data_dir = args.data_dir
    executor = executor_from_args(args)  # checks --address against --executor
    plan.executor, plan.address = executor.kind, executor.address
    if executor.kind == "ray" and args.workers is None:
        plan.workers = None  # every CPU of the cluster
    return plan, args.runs or ("runs/results_quick" if args.quick else "runs/results")


def _store(args: argparse.Namespace, runs: str) -> dict:
    """The record store options: --records (default results/records; --quick: RUNS/records, a smoke
    run's records are not science), --rerun, --store-only."""
    from policies.experiments.records import DEFAULT_ROOT

    records = args.records or (os.path.join(runs, "records") if args.quick else DEFAULT_ROOT)
    return {"records": records, "rerun": tuple(args.rerun or ()), "store_only": args.store_only}


def _sections(args: argparse.Namespace) -> tuple:
    from experiments.pipeline import section_named
    from experiments.seeded import chosen_contenders

    sections = tuple(section_named(name) for name in args.sections.split(",")) if args.sections else None
    contenders = args.contenders.split(",") if args.contenders else None
    chosen_contenders(contenders)  # unknown names: a one-line error now
    return sections, contenders


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from policies.primitives.waypoints import EARLY_STOP_ENV

    # The store's records were made with the primitives' full waits (docs/records.md): so is every
    # record this command makes, here and in its workers; the environment is restored after it.
    given = os.environ.get(EARLY_STOP_ENV)
    os.environ[EARLY_STOP_ENV] = "0" if given is None else given
    try:
        return _reproduce(args)
    finally:
        if given is None:
            os.environ.pop(EARLY_STOP_ENV, None)


def _reproduce(args: argparse.Namespace) -> int:
    from experiments import run_reproduce
    from experiments.blocks import quoting_pages

    plan, runs = _plan(args)
    sections, contenders = _sections(args)
    whole = sections is None and contenders is None and not args.quick
    out = args.out or ("docs/RESULTS.md" if whole else os.path.join(runs, "RESULTS.md"))
    quote_in = tuple(quoting_pages(".")) if out == "docs/RESULTS.md" and whole else ()  # the pages quoting the page
    r = run_reproduce(out=out, runs_dir=runs, plan=plan, robosuite=not args.no_robosuite, bench=not args.no_bench,
                      progress=not args.no_progress, quote_in=quote_in, sections=sections, contenders=contenders,
                      **_store(args, runs))
    print(f"wrote {out} ({len(r['runs'])} training runs, {len(r['evaluations'])} evaluations, {r['seconds'] / 60:.1f} min); "
          f"every figure in {runs}/results.json" + (f"; quoted blocks in {', '.join(quote_in)}" if quote_in else ""))
    print(records_line(r["records"], os.path.join(runs, "results.json")))
    if r["pending"]:
        print(f"{len(r['pending'])} rows or settings are not in the record store yet (listed at the end of {out})")
    return 0


def records_line(records: dict, where: str, shown: int = 10) -> str:
    """"records read: X of Y in the store", per kind, then the unread ones (the first ``shown``)."""
    kinds = ", ".join(f"{kind} {read}/{stored}" for kind, (read, stored) in records["read_per_kind"].items())
    line = f"records read: {records['read']} of {records['in_store']} in the store ({kinds})"
    unread = records["unread"]
    if unread:
        more = f" and {len(unread) - shown} more (records.unread in {where})" if len(unread) > shown else ""
        line += f"; not read: {', '.join(unread[:shown])}{more}"
    return line


def _command_line() -> str:
    import shlex
    import sys

    return "dthrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _cmd_agreement(args: argparse.Namespace) -> int:
    from experiments.agreement import agreement_markdown, compare_results
    from experiments.report import write_lines

    results = []
    for path in (args.a, args.b):
        try:
            with open(path) as f:
                results.append(json.load(f))
        except (OSError, json.JSONDecodeError) as e:
            raise SystemExit(f"dthrl agreement: cannot read {path}: {e}") from None
    if not compare_results(*results):
        raise SystemExit(f"dthrl agreement: {args.a} and {args.b} hold no success interval in common")
    lines = agreement_markdown(*results, names=(args.a, args.b),
                               command=_command_line())
    if args.out:
        write_lines(lines, args.out)
        print(f"wrote {args.out}")
    else:
        print("\n".join(lines))
    return 0


def _add_store_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--records", default=None, help="the record store every finished piece is written to and served "
                   "from (default results/records, committed; --quick: RUNS/records)")
    p.add_argument("--rerun", action="append", default=None, metavar="PATTERN",
                   help="run again the pieces whose record names match this glob (e.g. 'seeded_bc_c0*': the run and "
                   "its evaluations) and replace their records; repeatable")
    p.add_argument("--store-only", action="store_true", help="make nothing: rebuild the report from the record store "
                   "alone; a row or setting it lacks records for is left out and listed as pending (no dataset, checkpoint "
                   "or simulator is needed)")


def _add_selection_arguments(p: argparse.ArgumentParser) -> None:
    from experiments.plan import SECTIONS, ResultsPlan
    from experiments.seeded import contenders

    names = ",".join(name.replace(" ", "-") for name in SECTIONS if name != "datasets")
    p.add_argument("--sections", default=None, metavar="NAMES", help=f"comma-separated, of {names} (default all); the "
                   "main comparison always runs (every other section reads its chosen rows); the page goes to "
                   "RUNS/RESULTS.md unless --out says otherwise")
    p.add_argument("--contenders", default=None, help="comma-separated rows of the main comparison (default all: "
                   f"{','.join(c.key for c in contenders())}); the page goes to RUNS/RESULTS.md unless --out")
    p.add_argument("--headroom", default=None, metavar="SETTINGS", help="comma-separated settings with headroom "
                   f"(default {','.join(ResultsPlan().headroom)}; empty: none)")
    p.add_argument("--headroom-contenders", default=None, help="comma-separated: these contenders in the settings "
                   f"with headroom (default {','.join(ResultsPlan().headroom_contenders)}; those settings are the "
                   "longest part)")


def _add_size_arguments(p: argparse.ArgumentParser) -> None:
    from experiments.plan import ResultsPlan

    full, quick = ResultsPlan(), ResultsPlan.quick()
    p.add_argument("--steps", type=positive_int, default=None, help="MTGC-DT training steps per run")
    p.add_argument("--hac-env-steps", type=positive_int, default=None, help="HAC online's budget of macro steps "
                   f"(default {full.hac_env_steps}, --quick {quick.hac_env_steps})")
    p.add_argument("--hac-online-seeds", type=positive_int, default=None, help="HAC online's training seeds in "
                   f"ManiSkill (default {full.hac_online_seeds}, --quick {quick.hac_online_seeds}; "
                   f"each a resumable run of {full.hac_maniskill_env_steps} macro steps)")
    for name, what in (("training_seeds", "training seeds per row of the main comparison"),
                       ("headroom_seeds", "training seeds per row of a setting with headroom"),
                       ("generalization_seeds", "training seeds per generalization row"),
                       ("seeded_eval_seeds", "evaluation runs per task and training seed"),
                       ("seeded_eval_episodes", "episodes per evaluation run")):
        p.add_argument("--" + name.replace("_", "-"), type=positive_int, default=None,
                       help=f"{what} (default {getattr(full, name)})")


def add_parsers(sub) -> None:
    from experiments.plan import ResultsPlan

    p = sub.add_parser("reproduce",
                       help="the paper's experiments: data, every method tuned and evaluated, robustness; "
                            "writes docs/RESULTS.md and figures")
    p.add_argument("--quick", action="store_true",
                   help="smoke-run sizes (30 demos per task, 300 steps, 2 training seeds), everything in runs/results_quick")
    p.add_argument("--no-robosuite", action="store_true", help="ManiSkill only (no robosuite data, training or evaluation)")
    p.add_argument("--data-dir", default=None,
                   help="demonstrations in DIR/demos, datasets in DIR/datasets (default: runs, as make demos; --quick: the runs folder)")
    _add_selection_arguments(p)
    _add_size_arguments(p)
    add_executor_arguments(p, local_workers=ResultsPlan().workers)
    p.add_argument("--runs", default=None, help="checkpoints and datasets (default runs/results)")
    _add_store_arguments(p)
    p.add_argument("--out", default=None, help="the Markdown file (default docs/RESULTS.md; figures go beside it)")
    p.add_argument("--no-bench", action="store_true", help="skip the peer benchmark")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("agreement", help="do two result JSONs (of reproduce; two machines, say) agree? every "
                                         "success interval both hold, side by side")
    p.add_argument("a", help="a result JSON (e.g. runs/results/results.json)")
    p.add_argument("b", help="the other one")
    p.add_argument("--out", default=None, help="write the Markdown table here (default: print it)")
    p.set_defaults(func=_cmd_agreement)
