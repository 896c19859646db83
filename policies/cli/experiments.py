"""``dthrl bench-model`` and ``dthrl bench-executor``: the peer benchmark and the executors' throughput."""

from __future__ import annotations

import argparse
import json

from policies.cli.common import positive_int


def _cmd_bench_executor(args: argparse.Namespace) -> int:
    from policies.experiments.executor_bench import format_executor_bench, plot_executor_bench, run_executor_bench

    result = run_executor_bench(args.task, args.episodes, progress=not args.no_progress)
    if args.figure:
        plot_executor_bench(result, args.figure)
    print(json.dumps(result) if args.json else format_executor_bench(result))
    return 0


def _cmd_bench_model(args: argparse.Namespace) -> int:
    from policies.experiments.model_bench import BenchSettings, format_model_bench, run_model_bench

    settings = BenchSettings(embed_dim=args.embed_dim, layers=args.layers, heads=args.heads, batch_size=args.batch_size,
                             train_steps=args.train_steps, context=args.context, decisions=args.decisions)
    result = run_model_bench(args.dataset, settings, progress=not args.no_progress)
    if args.save:
        with open(args.save, "w") as f:
            json.dump(result, f, indent=1)
    print(json.dumps(result) if args.json else format_model_bench(result))
    return 0


def add_parsers(sub) -> None:
    from policies.methods.mtgc_dt import TrainConfig

    defaults = TrainConfig()
    p = sub.add_parser("bench-model", help="training tokens/s and decision latency: MTGC-DT vs transformers' DecisionTransformerModel")
    p.add_argument("--dataset", default="runs/datasets/maniskill.h5", help="training batches come from this dataset")
    p.add_argument("--embed-dim", type=positive_int, default=defaults.embed_dim)
    p.add_argument("--layers", type=positive_int, default=defaults.layers)
    p.add_argument("--heads", type=positive_int, default=defaults.heads)
    p.add_argument("--batch-size", type=positive_int, default=defaults.batch_size)
    p.add_argument("--train-steps", type=positive_int, default=100, help="timed training steps per model")
    p.add_argument("--context", type=positive_int, default=8, help="macro steps of context for the latency")
    p.add_argument("--decisions", type=positive_int, default=300, help="timed decisions per model")
    p.add_argument("--save", default=None, help="also write the JSON result to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench_model)

    p = sub.add_parser("bench-executor", help="collection episodes/s in this process, a local pool and Ray (1 and 2 "
                                              "workers), and Ray's cost per task (needs the ray extra)")
    p.add_argument("--task", choices=["stack", "sort"], default="stack")
    p.add_argument("--episodes", type=positive_int, default=40, help="episodes per timed collection")
    p.add_argument("--figure", default=None, help="also write a bar chart here (PNG)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench_executor)
