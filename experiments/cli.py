"""``dthrl reproduce``, ``compare``, ``generalize``, ``agreement`` (also ``python -m experiments ...``):
the protocol behind docs/RESULTS.md, from a source checkout (the installed library never imports
this package; ``policies.cli`` adds these commands when ``experiments/`` is importable)."""

from __future__ import annotations

import argparse
import json
import os

from policies.cli.common import positive_int
from policies.core.executor import add_executor_arguments, executor_from_args


def _plan(args: argparse.Namespace, sizes: tuple):
    """(the ResultsPlan of reproduce's or compare's options, the runs folder): --quick's or the
    full sizes, then each of ``sizes`` (plan field names) given on the command line, --data-dir,
    the executor."""
    from experiments import ResultsPlan

    plan = ResultsPlan.quick() if args.quick else ResultsPlan()
    for name in sizes:
        if getattr(args, name) is not None:
            setattr(plan, name, getattr(args, name))
    if args.data_dir is not None:
        plan.data_dir = args.data_dir
    executor = executor_from_args(args)  # checks --address against --executor
    plan.executor, plan.address = executor.kind, executor.address
    if executor.kind == "ray" and args.workers is None:
        plan.workers = None  # every CPU of the cluster
    return plan, args.runs or ("runs/results_quick" if args.quick else "runs/results")


def _store(args: argparse.Namespace, runs: str) -> dict:
    """The record store options of reproduce, compare and generalize (``records``, ``rerun``):
    --records, default the committed results/records (--quick: RUNS/records, a smoke run's
    records are not science), and the --rerun patterns."""
    from policies.experiments.records import DEFAULT_ROOT

    records = args.records or (os.path.join(runs, "records") if args.quick else DEFAULT_ROOT)
    return {"records": records, "rerun": tuple(args.rerun or ()), "store_only": args.store_only}


def _add_store_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--records", default=None, help="the record store every finished piece is written to and served "
                   "from (default results/records, committed; --quick: RUNS/records)")
    p.add_argument("--rerun", action="append", default=None, metavar="PATTERN",
                   help="run again the pieces whose record names match this glob (e.g. 'seeded_bc_c0*': the run and "
                   "its evaluations) and replace their records; repeatable")
    p.add_argument("--store-only", action="store_true", help="make nothing: rebuild the report from the record store "
                   "alone; a row or setting it lacks records for is left out and listed as pending (no dataset, checkpoint "
                   "or simulator is needed)")


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from experiments import run_reproduce
    from experiments.blocks import quoting_pages
    from experiments.seeded import chosen_contenders

    plan, runs = _plan(args, ("steps", "workers", "hac_env_steps", "hac_online_seeds"))
    if args.headroom_contenders:
        plan.headroom_contenders = tuple(args.headroom_contenders.split(","))
        chosen_contenders(plan.headroom_contenders)  # unknown names: a one-line error now, not hours later
    out = args.out or (os.path.join(runs, "RESULTS.md") if args.quick else "docs/RESULTS.md")
    quote_in = tuple(quoting_pages(".")) if out == "docs/RESULTS.md" else ()  # the pages that quote the real page
    r = run_reproduce(out=out, runs_dir=runs, plan=plan, robosuite=not args.no_robosuite, bench=not args.no_bench,
                      progress=not args.no_progress, quote_in=quote_in, **_store(args, runs))
    print(f"wrote {out} ({len(r['runs'])} training runs, {len(r['evaluations'])} evaluations, {r['seconds'] / 60:.1f} min); "
          f"every figure in {runs}/results.json" + (f"; quoted blocks in {', '.join(quote_in)}" if quote_in else ""))
    if r["pending"]:
        print(f"{len(r['pending'])} rows or settings are not in the record store yet (listed at the end of {out})")
    return 0


def _command_line() -> str:
    """This invocation as a shell line (``dthrl ...``), for a report's provenance."""
    import shlex
    import sys

    return "dthrl " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def _cmd_compare(args: argparse.Namespace) -> int:
    from experiments.pipeline import run_comparison
    from experiments.seeded import HAC_ONLINE_ROWS, chosen_contenders
    from policies.data.sequences import PEL_FAILURES

    plan, runs = _plan(args, ("training_seeds", "headroom_seeds", "seeded_eval_seeds", "seeded_eval_episodes", "workers",
                              "hac_env_steps", "hac_online_seeds"))
    plan.headroom = tuple(args.headroom.split(",")) if args.headroom else ()
    plan.curve_contenders = tuple(args.curves.split(",")) if args.curves else ()
    if args.failure_rules is not None:
        plan.failure_rules = tuple(r for r in args.failure_rules.split(",") if r)
        unknown = sorted(set(plan.failure_rules) - set(PEL_FAILURES) - {"charge"})
        if unknown or "charge" in plan.failure_rules:
            raise ValueError(f"unknown failure rules {unknown or ['charge']}; choose from "
                             f"{', '.join(r for r in PEL_FAILURES if r != 'charge')} (the paper's rule always runs)")
    plan.deployment = plan.deployment if args.deployment else None
    if args.deployment:
        plan.deployment_contenders = tuple(args.deployment.split(","))
        chosen_contenders(plan.deployment_contenders)
    chosen_contenders(plan.curve_contenders)
    out = args.out or os.path.join(runs, "COMPARISON.md")
    if args.hac_online:
        plan.hac_online_rows = tuple(args.hac_online.split(","))
        unknown = sorted(set(plan.hac_online_rows) - set(HAC_ONLINE_ROWS))
        if unknown:
            raise ValueError(f"unknown HAC online rows {unknown}; choose from {', '.join(HAC_ONLINE_ROWS)}")
    contenders = args.contenders.split(",") if args.contenders else None
    r = run_comparison(out, runs, plan, contenders, progress=not args.no_progress,
                       command=_command_line(), hac_online=bool(args.hac_online), **_store(args, runs))
    print(f"wrote {out} ({len(r['runs'])} training runs, {len(r['evaluations'])} evaluations, "
          f"{r['seconds'] / 60:.1f} min)")
    return 0


def _cmd_generalize(args: argparse.Namespace) -> int:
    from experiments.generalization import check_rows
    from experiments.pipeline import run_generalization_report

    plan, runs = _plan(args, ("generalization_seeds", "seeded_eval_seeds", "seeded_eval_episodes", "workers"))
    if args.rows:
        plan.generalization_rows = tuple(args.rows.split(","))
    check_rows(plan.generalization_rows)
    if args.no_held_out and args.held_out_only:
        raise SystemExit("dthrl generalize: --no-held-out and --held-out-only exclude each other")
    if args.no_held_out:
        plan.generalization_held_out = False
    if args.held_out_only:
        plan.generalization_zero_shot = False
    out = args.out or os.path.join(runs, "GENERALIZATION.md")
    r = run_generalization_report(out, runs, plan, robosuite=not args.no_robosuite, progress=not args.no_progress,
                                  command=_command_line(), **_store(args, runs))
    print(f"wrote {out} ({len(r['runs'])} training runs, {len(r['evaluations'])} evaluations, "
          f"{r['seconds'] / 60:.1f} min)")
    return 0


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


def _add_hac_online_seeds(p: argparse.ArgumentParser) -> None:
    from experiments import ResultsPlan

    p.add_argument("--hac-online-seeds", type=positive_int, default=None, help="HAC online's training seeds in "
                   f"ManiSkill (default {ResultsPlan().hac_online_seeds}, --quick {ResultsPlan.quick().hac_online_seeds}; "
                   f"each a resumable run of {ResultsPlan().hac_maniskill_env_steps} macro steps)")


def _add_section_arguments(p: argparse.ArgumentParser, report: str) -> None:
    """The options of a command that runs one section of reproduce (compare, generalize): where it
    runs, its sizes, its cache and its report (default RUNS/``report``)."""
    from experiments import ResultsPlan

    add_executor_arguments(p, local_workers=ResultsPlan().workers)
    p.add_argument("--quick", action="store_true", help="reproduce --quick's sizes, in runs/results_quick")
    p.add_argument("--data-dir", default=None, help="as reproduce's (default runs: the datasets of make demos)")
    p.add_argument("--runs", default=None, help="checkpoints and datasets (default runs/results, shared with reproduce)")
    _add_store_arguments(p)
    p.add_argument("--out", default=None, help=f"the report (default RUNS/{report}; its JSON beside it, its figures in figures/)")
    p.add_argument("--no-progress", action="store_true")


def add_parsers(sub) -> None:
    from experiments.plan import ResultsPlan
    from experiments.seeded import contenders

    p = sub.add_parser("reproduce",
                       help="the paper's experiments: data, every method tuned and evaluated, robustness; "
                            "writes docs/RESULTS.md and figures")
    p.add_argument("--quick", action="store_true",
                   help="smoke-run sizes (30 demos per task, 300 steps, 2 training seeds), everything in runs/results_quick")
    p.add_argument("--no-robosuite", action="store_true", help="ManiSkill only (no robosuite data, training or evaluation)")
    p.add_argument("--data-dir", default=None,
                   help="demonstrations in DIR/demos, datasets in DIR/datasets (default: runs, as make demos; --quick: the runs folder)")
    p.add_argument("--steps", type=positive_int, default=None, help="MTGC-DT training steps per run")
    p.add_argument("--hac-env-steps", type=positive_int, default=None, help="HAC online's budget of macro steps "
                   f"(default {ResultsPlan().hac_env_steps}, --quick {ResultsPlan.quick().hac_env_steps})")
    _add_hac_online_seeds(p)
    p.add_argument("--headroom-contenders", default=None, help="comma-separated: these contenders in the settings "
                   f"with headroom (default {','.join(ResultsPlan().headroom_contenders)}; those settings are the "
                   "longest part)")
    add_executor_arguments(p, local_workers=ResultsPlan().workers)
    p.add_argument("--runs", default=None, help="checkpoints and datasets (default runs/results)")
    _add_store_arguments(p)
    p.add_argument("--out", default=None, help="the Markdown file (default docs/RESULTS.md; figures go beside it)")
    p.add_argument("--no-bench", action="store_true", help="skip the peer benchmark")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("compare", help="only the fair comparison of reproduce: chosen contenders, tuned alike, "
                                       "several training seeds, fresh ManiSkill seeds, and settings with headroom")
    p.add_argument("--contenders", default=None,
                   help=f"comma-separated, default all: {','.join(c.key for c in contenders())}")
    p.add_argument("--headroom", default="", help="comma-separated settings with headroom (default none): "
                                                  f"{','.join(ResultsPlan().headroom)}")
    p.add_argument("--training-seeds", type=positive_int, default=None, help="main comparison (default 5)")
    p.add_argument("--headroom-seeds", type=positive_int, default=None, help="settings with headroom (default 5)")
    p.add_argument("--seeded-eval-seeds", type=positive_int, default=None, help="evaluation runs per task and seed (default 10)")
    p.add_argument("--seeded-eval-episodes", type=positive_int, default=None, help="episodes per run (default 5)")
    p.add_argument("--curves", default="", help="comma-separated contenders (default none) trained again with every "
                   "training seed and a learning curve in ManiSkill, drawn with a band over seeds")
    deploy = ResultsPlan()
    p.add_argument("--failure-rules", default=None, metavar="RULES",
                   help="comma-separated failure-aware rules the failing-primitives settings also run (default "
                   f"{','.join(deploy.failure_rules)}; empty: only the paper's rule)")
    p.add_argument("--deployment", nargs="?", const=",".join(deploy.deployment_contenders), default=None,
                   metavar="CONTENDERS", help="also the deployment section of reproduce: these candidates for the shipped "
                   f"default (comma-separated, default {','.join(deploy.deployment_contenders)}; each also in --contenders), "
                   f"trained without failures and on the {deploy.deployment} data with the {deploy.deployment_rule} rule, "
                   "each evaluated with and without failing primitives")
    rows = ",".join(ResultsPlan().hac_online_rows)
    p.add_argument("--hac-online", nargs="?", const=rows, default=None, metavar="ROWS",
                   help="also HAC online as reproduce runs it: two candidates tuned on the symbolic backend, the better "
                   f"one trained in ManiSkill (hours per seed; resumable); ROWS: comma-separated, of {rows} (default all)")
    p.add_argument("--hac-env-steps", type=positive_int, default=None, help="with --hac-online: its budget of macro "
                   f"steps (default {ResultsPlan().hac_env_steps})")
    _add_hac_online_seeds(p)
    _add_section_arguments(p, "COMPARISON.md")
    p.set_defaults(func=_cmd_compare)

    from experiments.generalization import ROWS

    p = sub.add_parser("generalize", help="only the generalization section of reproduce: the object-centric MTGC-DT "
                                          "trained on 3 and 4 cubes, evaluated zero-shot on up to 6, with 5 training seeds")
    p.add_argument("--rows", default=None, help="comma-separated, of " + ",".join(ROWS)
                   + f" (default {','.join(ResultsPlan().generalization_rows)}); the fixed model and the planner come along")
    p.add_argument("--generalization-seeds", type=positive_int, default=None, help="training seeds per row (default 5)")
    p.add_argument("--seeded-eval-seeds", type=positive_int, default=None, help="evaluation runs per size, task and seed (default 10)")
    p.add_argument("--seeded-eval-episodes", type=positive_int, default=None, help="episodes per run (default 5)")
    p.add_argument("--no-robosuite", action="store_true", help="no cross-simulator row")
    p.add_argument("--no-held-out", action="store_true", help="no held-out-goal row (the first row trained again "
                   "without the held-out 3-cube goals)")
    p.add_argument("--held-out-only", action="store_true", help="only the held-out-goal row (and the fixed model in "
                   "the same setting): no zero-shot rows")
    _add_section_arguments(p, "GENERALIZATION.md")
    p.set_defaults(func=_cmd_generalize)

    p = sub.add_parser("agreement", help="do two result JSONs (of reproduce, compare or generalize; two machines, "
                                         "say) agree? every success interval both hold, side by side")
    p.add_argument("a", help="a result JSON (e.g. runs/results/GENERALIZATION.json)")
    p.add_argument("b", help="the other one")
    p.add_argument("--out", default=None, help="write the Markdown table here (default: print it)")
    p.set_defaults(func=_cmd_agreement)
