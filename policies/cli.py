"""The ``dthrl`` command line.

    dthrl expert --task stack --backend maniskill --episodes 20 --seed 0 [--json]
    dthrl parity --task both --episodes 50 [--json]
    dthrl bench [--steps 500] [--json]

Progress bars go to stderr; results (text or ``--json``) to stdout. Bad input ends with a one-line
error and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Optional, Sequence


def _fmt(value: Optional[float], spec: str = ".2f") -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _cmd_expert(args: argparse.Namespace) -> int:
    from .expert import run_expert

    tasks = ["stack", "sort"] if args.task == "both" else [args.task]
    reports = []
    for task in tasks:
        report, _ = run_expert(task, args.backend, episodes=args.episodes, seed=args.seed, progress=not args.no_progress)
        reports.append(report)
    if args.json:
        out = reports[0].to_dict() if len(reports) == 1 else {r.task: r.to_dict() for r in reports}
        print(json.dumps(out))
        return 0
    for r in reports:
        print(f"expert on {r.task} ({r.backend}), {r.episodes} episodes from seed {args.seed}:")
        print(f"  success rate           {r.success_rate:.1%}")
        print(f"  mean macro steps       {_fmt(r.mean_macro_steps)} (on successes)")
        print(f"  mean optimal steps     {_fmt(r.mean_optimal_steps)}")
        print(f"  optimal on successes   {_fmt(r.optimal_on_successes, '.1%')}")
        print(f"  mean low-level steps   {_fmt(r.mean_low_level_steps, '.1f')} (on successes)")
        print(f"  speed                  {r.episodes_per_second:.2f} episodes/s")
        if r.failures:
            print("  failures:")
            for reason, count in r.failures.items():
                print(f"    {count:4d} x {reason}")
        else:
            print("  failures: none")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench import format_bench, run_bench

    result = run_bench(
        steps=args.steps, expert_episodes=args.expert_episodes, seed=args.seed, repeats=args.repeats,
        progress=not args.no_progress,
    )
    print(json.dumps(result) if args.json else format_bench(result))
    return 0


def _cmd_parity(args: argparse.Namespace) -> int:
    from .parity import format_parity, run_parity

    tasks = ["stack", "sort"] if args.task == "both" else [args.task]
    reports = [
        run_parity(t, episodes=args.episodes, seed=args.seed, tolerance=args.tolerance, progress=not args.no_progress)[0]
        for t in tasks
    ]
    if args.json:
        out = reports[0].to_dict() if len(reports) == 1 else {r.task: r.to_dict() for r in reports}
        print(json.dumps(out))
    else:
        print("\n".join(format_parity(r) for r in reports))
    return 0


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def _add_episode_args(p: argparse.ArgumentParser, task: str, episodes: int) -> None:
    """The options every episode-running command shares."""
    p.add_argument("--task", choices=["stack", "sort", "both"], default=task)
    p.add_argument("--episodes", type=_positive_int, default=episodes)
    p.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    from .controller import BACKENDS

    parser = argparse.ArgumentParser(prog="dthrl", description="DT-HRL: hierarchical policies over action primitives in ManiSkill3 and robosuite.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("expert", help="run the optimal symbolic expert through the primitives and report its success")
    _add_episode_args(p, task="stack", episodes=20)
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.set_defaults(func=_cmd_expert)

    p = sub.add_parser("parity", help="set up ManiSkill episodes in robosuite, run the same macro-actions in both, compare")
    _add_episode_args(p, task="both", episodes=50)
    p.add_argument("--tolerance", type=float, default=0.01, help="cube position agreement (m)")
    p.set_defaults(func=_cmd_parity)

    p = sub.add_parser("bench", help="control steps/s of our tasks vs native StackCube-v1, and expert episodes/s")
    p.add_argument("--steps", type=_positive_int, default=500, help="control steps per measurement")
    p.add_argument("--repeats", type=_positive_int, default=3, help="measurements per figure (median reported)")
    p.add_argument("--expert-episodes", type=_positive_int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from .controller import BackendNotAvailableError

    try:
        return args.func(args)
    except (BackendNotAvailableError, ValueError) as exc:
        print(f"dthrl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dthrl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
