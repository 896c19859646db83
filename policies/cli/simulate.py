"""``dthrl expert``, ``dthrl parity``, ``dthrl bench``: the primitives and simulators themselves."""

from __future__ import annotations

import argparse
import json

from policies.cli.common import (
    add_episode_args,
    add_primitive_args,
    add_rearrange_arguments,
    add_scene_arguments,
    backends,
    fmt,
    positive_int,
    primitive_kwargs,
    rearrange_kwargs,
    refuse_rearrange_only,
    tasks_of,
)
from policies.core.executor import add_executor_arguments, executor_from_args


def _cmd_expert_rearrange(args: argparse.Namespace) -> int:
    from collections import Counter

    from policies.core.rearrange import get_rearrange_task
    from policies.core.rearrange_expert import disturbances_by_primitive, failures_by_primitive, run_rearrange_expert

    if args.video and args.backend == "symbolic":
        raise ValueError("--video: the symbolic backend has no control steps to film; use --backend maniskill or robosuite")
    kwargs = rearrange_kwargs(args)
    report, records = run_rearrange_expert(args.num_cubes, args.backend, episodes=args.episodes, seed=args.seed,
                                           progress=not args.no_progress, workers=executor_from_args(args), **kwargs)
    vocab = get_rearrange_task(args.num_cubes, kwargs["num_places"]).vocabulary
    attempts = Counter(vocab[a].primitive for r in records for a in r.actions)
    by_primitive = failures_by_primitive(records)
    disturbed = disturbances_by_primitive(records)
    wins = [r for r in records if r.success and r.optimal_steps]
    ratio = sum(r.macro_steps / r.optimal_steps for r in wins) / len(wins) if wins else None
    if args.json:
        out = report.to_dict()
        out.update(num_cubes=args.num_cubes, num_places=kwargs["num_places"], state=args.state,
                   perception=kwargs.get("perception", "camera"), mean_step_ratio=ratio,
                   primitive_attempts=dict(attempts),
                   primitive_failures={p: dict(c) for p, c in by_primitive.items()},
                   primitive_disturbances={p: dict(c) for p, c in disturbed.items()})
        print(json.dumps(out))
        return 0
    print(f"expert on rearrange ({report.backend}; {args.num_cubes} cubes, {kwargs['num_places']} places; state "
          f"{args.state}, perception {kwargs.get('perception', 'camera')}), {report.episodes} episodes from seed {args.seed}:")
    print(f"  success rate           {report.success_rate:.1%}")
    print(f"  mean macro steps       {fmt(report.mean_macro_steps)} (on successes)")
    print(f"  mean optimal steps     {fmt(report.mean_optimal_steps)} (exact, from the true start)")
    print(f"  steps / optimal        {fmt(ratio, '.3f')} (mean over successes)")
    print(f"  optimal on successes   {fmt(report.optimal_on_successes, '.1%')}")
    print(f"  speed                  {report.episodes_per_second:.2f} episodes/s")
    print("  primitive failures (failed / attempts; injected ones are the --failure-rate stress):")
    for primitive in sorted(attempts):
        failed = by_primitive.get(primitive, Counter())
        reasons = ", ".join(f"{n} {reason}" for reason, n in failed.most_common()) or "none"
        print(f"    {primitive:9s} {sum(failed.values()):5d} / {attempts[primitive]:<6d} {reasons}")
    print("  other cubes moved (executions that changed another cube's support / attempts, cubes moved):")
    for primitive in sorted(attempts):
        moved = disturbed.get(primitive, Counter())
        cubes = sum(int(n) * k for n, k in moved.items())
        print(f"    {primitive:9s} {sum(moved.values()):5d} / {attempts[primitive]:<6d} {cubes} cubes")
    episode_failures = {k: v for k, v in report.failures.items() if k.startswith("episode: ")}
    for reason, count in episode_failures.items():
        print(f"  {count:4d} x {reason}")
    if args.video:
        for path in _rearrange_videos(args, kwargs):
            print(f"  video: {path}")
    return 0


def _rearrange_videos(args: argparse.Namespace, env_kwargs: dict) -> list[str]:
    """MP4s of the expert's first ``--video-episodes`` episodes (the report's own seeds and physics)
    at ``--video-speed`` times real time."""
    import os

    import gymnasium as gym

    from policies.core.rearrange_expert import RearrangeExpert, run_rearrange_episode
    from policies.evaluation.videos import write_episode_video

    env = gym.make("DTHRL-Rearrange-v0", backend=args.backend, num_cubes=args.num_cubes, render_mode="rgb_array",
                   disable_env_checker=True, **env_kwargs)
    expert = RearrangeExpert()
    try:
        return [write_episode_video(env, lambda s: run_rearrange_episode(env, s, expert).success, seed,
                                    os.path.join(args.video, f"rearrange_n{args.num_cubes}_{args.backend}_seed{seed}"),
                                    speed=args.video_speed)
                for seed in range(args.seed, args.seed + min(args.video_episodes, args.episodes))]
    finally:
        env.close()


def _cmd_expert(args: argparse.Namespace) -> int:
    from policies.core.expert import run_expert

    if args.task == "rearrange":
        return _cmd_expert_rearrange(args)
    refuse_rearrange_only(args, also=("video",))  # --video films the rearrangement expert only
    tasks = tasks_of(args)
    executor = executor_from_args(args)
    reports = []
    for task in tasks:
        report, _ = run_expert(task, args.backend, episodes=args.episodes, seed=args.seed, progress=not args.no_progress,
                               workers=executor, **primitive_kwargs(args))
        reports.append(report)
    if args.json:
        out = reports[0].to_dict() if len(reports) == 1 else {r.task: r.to_dict() for r in reports}
        print(json.dumps(out))
        return 0
    for r in reports:
        print(f"expert on {r.task} ({r.backend}; control {args.control}, approach {args.approach}, perception {args.perception}), "
              f"{r.episodes} episodes from seed {args.seed}:")
        print(f"  success rate           {r.success_rate:.1%}")
        print(f"  mean macro steps       {fmt(r.mean_macro_steps)} (on successes)")
        print(f"  mean optimal steps     {fmt(r.mean_optimal_steps)}")
        print(f"  optimal on successes   {fmt(r.optimal_on_successes, '.1%')}")
        print(f"  mean low-level steps   {fmt(r.mean_low_level_steps, '.1f')} (on successes)")
        print(f"  speed                  {r.episodes_per_second:.2f} episodes/s")
        if r.failures:
            print("  failures:")
            for reason, count in r.failures.items():
                print(f"    {count:4d} x {reason}")
        else:
            print("  failures: none")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from policies.experiments.bench import format_bench, run_bench

    result = run_bench(
        steps=args.steps, expert_episodes=args.expert_episodes, seed=args.seed, repeats=args.repeats,
        progress=not args.no_progress, full=args.full, eval_episodes=args.eval_episodes,
    )
    print(json.dumps(result) if args.json else format_bench(result))
    return 0


def _cmd_parity(args: argparse.Namespace) -> int:
    from policies.experiments.parity import format_parity, run_parity

    tasks = tasks_of(args)
    reports = [
        run_parity(t, episodes=args.episodes, seed=args.seed, tolerance=args.tolerance, progress=not args.no_progress,
                   num_cubes=args.num_cubes, initial_towers=args.initial_towers)[0]
        for t in tasks
    ]
    if args.json:
        out = reports[0].to_dict() if len(reports) == 1 else {r.task: r.to_dict() for r in reports}
        print(json.dumps(out))
    else:
        print("\n".join(format_parity(r) for r in reports))
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("expert", help="run the optimal symbolic expert through the primitives and report its success")
    add_episode_args(p, task="stack", episodes=20, more_tasks=("rearrange",))
    p.add_argument("--backend", choices=backends(), default="maniskill")
    add_executor_arguments(p)
    add_primitive_args(p)
    add_rearrange_arguments(p, "the expert")
    p.add_argument("--video", default=None, metavar="DIR",
                   help="rearrange: also write MP4s of the first episodes here (a simulator backend)")
    p.add_argument("--video-episodes", type=positive_int, default=1, help="episodes with --video")
    p.add_argument("--video-speed", type=positive_int, default=1, help="times real time of the --video MP4s")
    p.set_defaults(func=_cmd_expert)

    p = sub.add_parser("parity", help="set up ManiSkill episodes in robosuite, run the same macro-actions in both, compare")
    add_episode_args(p, task="both", episodes=50)
    p.add_argument("--tolerance", type=float, default=0.01, help="cube position agreement (m)")
    add_scene_arguments(p)
    p.set_defaults(func=_cmd_parity)

    p = sub.add_parser("bench", help="control steps/s of our tasks vs native StackCube-v1, and expert episodes/s")
    p.add_argument("--steps", type=positive_int, default=500, help="control steps per measurement")
    p.add_argument("--repeats", type=positive_int, default=3, help="measurements per figure (median reported)")
    p.add_argument("--expert-episodes", type=positive_int, default=5)
    p.add_argument("--eval-episodes", type=positive_int, default=5,
                   help="episodes per task of the shipped default's dthrl eval on each inner loop")
    p.add_argument("--full", action="store_true", help="the whole matrix: every control mode, the largest scenes, the "
                   "expert --repeats times (679 s on 2 cores; default: the joint path at 3 cubes, 130 s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench)

