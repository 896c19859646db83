"""``dthrl train`` (any registered method) and ``dthrl eval`` (any checkpoint).

Every method's options come from its config dataclass (``add_config_arguments``): ``dthrl train
--method NAME --help`` lists them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict
from typing import Any, Callable, Optional, Sequence

from policies.cli.common import (
    add_config_arguments,
    add_primitive_args,
    add_rearrange_arguments,
    backends,
    config_from_args,
    fmt,
    no_empty_folder_left_on_failure,
    positive_int,
    primitive_kwargs,
    print_report,
    rearrange_kwargs,
    refuse_rearrange_only,
    tasks_of,
)
from policies.core.executor import add_executor_arguments, executor_from_args

DEFAULT_METHOD = "mtgc_dt"


def method_in(argv: Optional[Sequence[str]]) -> str:
    """The ``--method`` an argument list names (before parsing: the method decides the options)."""
    argv = list(argv or [])
    for i, arg in enumerate(argv):
        if arg == "--method" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--method="):
            return arg.split("=", 1)[1]
    return DEFAULT_METHOD


def _format_eval(r) -> str:
    return "\n".join([
        f"{r.task} in {r.backend}: {r.seeds} seeds x {r.episodes // max(1, r.seeds)} episodes",
        f"  success rate        {r.success_rate_mean:.1%} ± {r.success_rate_std:.1%}",
        f"  normalized return   {r.normalized_return:.3f} ± {r.normalized_return_std:.3f}",
        f"  mean macro steps    {fmt(r.mean_macro_steps)} on successes (optimal {fmt(r.mean_optimal_steps)}, "
        f"ratio {fmt(r.optimal_ratio, '.3f')})",
        f"  normalized score    {r.normalized_score:.1f} ± {r.normalized_score_std:.1f}",
        f"  inapplicable steps  {r.inapplicable_share:.1%} of macro steps; {r.looping_failures} failed episodes ended "
        "repeating one",
    ] + ([f"  failed primitives   {r.failed_primitives} ({r.injected_failures} injected); "
          f"{fmt(r.recovery_rate, '.1%')} of the episodes with one still succeeded; "
          f"{r.disturbed_steps} steps moved a cube they should not have"] if r.failed_primitives or r.disturbed_steps else []))


def _train(method_name: str, args: argparse.Namespace) -> int:
    from policies.methods import get_method

    method = get_method(method_name)
    cfg = config_from_args(method.config_class, args)
    if method.needs_dataset and not args.dataset:
        raise ValueError(f"{method.name} trains on a dataset: pass --dataset")
    if args.dataset and not os.path.isfile(args.dataset):  # before anything is created
        raise FileNotFoundError(f"--dataset: no file {args.dataset!r} (dthrl convert dataset makes one)")
    evaluate_fn = None
    if getattr(cfg, "eval_every", 0):
        from policies.evaluation.runner import learning_curve_evaluator

        evaluate_fn = learning_curve_evaluator(args.eval_backend, args.eval_episodes, progress=False)
    try:
        with no_empty_folder_left_on_failure(args.out):
            summary = method.train(cfg, args.out, args.dataset, resume=args.resume,
                                   progress=not args.no_progress, evaluate_fn=evaluate_fn, backend=args.backend)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    rate = f" ({summary['tokens_per_second']:,.0f} tokens/s)" if "tokens_per_second" in summary else ""
    text = (f"trained {method.label} ({method.describe(asdict(cfg))}) for {summary['steps']} steps in "
            f"{summary['seconds']:.0f} s{rate}; final loss {summary['final_loss']:.4f}; checkpoint {args.out}/ckpt.pt")
    print_report({k: v for k, v in summary.items() if k != "history"}, text, args.json)
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    return _train(args.method, args)


def evaluation_reports(args: argparse.Namespace, make_workers: Callable[[], Any], progress: bool) -> list:
    """The ``TaskReport`` of each task `dthrl eval`'s parsed ``args`` name (their checkpoint, scenes
    and controller options), its episodes run on ``make_workers()`` (an executor or a worker count;
    made once the options are checked, so a bad option starts no cluster)."""
    from policies.evaluation.runner import evaluate_checkpoint

    if args.task == "rearrange":
        controller_kwargs = {"num_cubes": args.num_cubes, **rearrange_kwargs(args)}
    else:
        refuse_rearrange_only(args)
        controller_kwargs = primitive_kwargs(args)
    workers = make_workers()
    return [evaluate_checkpoint(args.checkpoint, t, args.backend, episodes=args.episodes, seeds=args.seeds,
                                base_seed=args.seed, workers=workers, progress=progress,
                                controller_kwargs=controller_kwargs, temperature=args.temperature, goals=args.goals,
                                skip_refused=args.skip_refused)
            for t in tasks_of(args)]


def _cmd_eval(args: argparse.Namespace) -> int:
    from policies.checkpoints import policy_checkpoint

    args.checkpoint = policy_checkpoint(args.checkpoint)
    tasks = tasks_of(args)
    if args.task == "rearrange" and args.video:
        raise ValueError("--video: not for --task rearrange yet")
    reports = evaluation_reports(args, lambda: executor_from_args(args), progress=not args.no_progress)
    if args.json:
        for r in reports:
            print(json.dumps(r.to_dict()))
    else:
        print("\n".join(_format_eval(r) for r in reports))
    if args.video:
        from policies.evaluation.videos import record_videos

        seeds = [args.seed + 1000 * (k // args.episodes) + k % args.episodes for k in range(args.video_episodes)]
        for t in tasks:
            for path in record_videos(args.checkpoint, t, args.backend, seeds, args.video, primitive_kwargs(args)):
                print(f"wrote {path}", file=sys.stderr)
    return 0


def _add_training_args(p: argparse.ArgumentParser) -> None:
    """What every training command takes besides the method's own settings."""
    p.add_argument("--dataset", default=None, help="a training dataset (dthrl convert dataset); offline methods")
    p.add_argument("--out", required=True, help="run folder for ckpt.pt (and history.jsonl)")
    p.add_argument("--backend", choices=backends(), default="maniskill", help="online methods: the simulator they act in")
    p.add_argument("--eval-episodes", type=positive_int, default=10, help="learning curves: episodes per task per point")
    p.add_argument("--eval-backend", choices=backends(), default="maniskill", help="learning curves: the simulator")
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt (methods that support it)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_parsers(sub, argv: Optional[Sequence[str]] = None) -> None:
    from policies.checkpoints import SHIPPED_POLICIES
    from policies.methods import get_method, method_names

    names = method_names()
    chosen = method_in(argv)
    p = sub.add_parser("train", help=f"train a high-level policy (--method {{{','.join(names)}}}; default {DEFAULT_METHOD})",
                       description="Train any registered method. Its settings below are those of --method "
                                   f"({chosen}); `dthrl train --method NAME --help` shows another method's.")
    p.add_argument("--method", choices=names, default=DEFAULT_METHOD)
    _add_training_args(p)
    if chosen in names:
        add_config_arguments(p, get_method(chosen).config_class)
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("eval", help="evaluate a checkpoint (any method) in either simulator")
    p.add_argument("--checkpoint", default="default", metavar="NAME|PATH",
                   help="a checkpoint file, or a shipped one by name: "
                        + "; ".join(f"{name}: {what}" for name, (_, what) in SHIPPED_POLICIES.items()))
    p.add_argument("--backend", choices=backends(), default="maniskill")
    p.add_argument("--task", choices=["stack", "sort", "both", "rearrange"], default="both",
                   help="rearrange: DTHRL-Rearrange-v0 (an object-centric MTGC-DT trained on rearrange data; "
                        "--num-cubes 3-10, --num-places, --state)")
    p.add_argument("--episodes", type=positive_int, default=5, help="episodes per seed")
    p.add_argument("--seeds", type=positive_int, default=40, help="evaluation runs (mean ± std across them)")
    p.add_argument("--seed", type=int, default=100_000, help="first simulator seed; run k, episode i uses seed+1000k+i")
    add_executor_arguments(p)
    p.add_argument("--temperature", type=float, default=0.0,
                   help="0: greedy actions (default); T > 0: sample from softmax(scores / T), the paper's T = 1")
    p.add_argument("--goals", choices=["seen", "held_out"], default=None,
                   help="only episodes whose goal is in this split (the held-out-goal setting, policies.data.subsets): "
                        "run k takes the first seeds from seed+1000k on with such a goal")
    p.add_argument("--skip-refused", action="store_true",
                   help="never choose again a macro-action the controller refused in the same state (it left the "
                        "state unchanged): the next-best one instead")
    p.add_argument("--video", default=None, metavar="DIR", help="also write MP4s of the first evaluation episodes here")
    p.add_argument("--video-episodes", type=positive_int, default=2, help="episodes per task with --video")
    add_primitive_args(p)
    add_rearrange_arguments(p)
    p.add_argument("--json", action="store_true", help="print one JSON object per task")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval)
