"""The ``dthrl`` command line.

    dthrl expert --task stack --backend maniskill --episodes 20 --seed 0 [--json]
    dthrl parity --task both --episodes 50 [--json]
    dthrl bench [--steps 500] [--json]
    dthrl collect --task stack --backend maniskill --episodes 1000 --expert-fraction 0.05 --workers 2 --out F.h5
    dthrl convert dataset F.h5 G.hdf5 --out D.h5 | cross F.h5 --to robosuite --out G.hdf5 | merge A B --out C
    dthrl inspect FILE [--json]
    dthrl verify FILE [--use-env-states] [--json]
    dthrl train --dataset D.h5 --variant goal_pel --steps 3000 --out runs/train/goal_pel [--eval-every 500] [--resume]
    dthrl eval [--checkpoint CKPT] --backend maniskill --task both --episodes 5 --seeds 40 [--workers 2] [--json]
    dthrl train-bc --dataset D.h5 --out runs/train/bc [--filter-fraction 0.1]
    dthrl train-hac --mode online|offline [--dataset D.h5] --out runs/train/hac
    dthrl export CKPT --out SMALL.pt
    dthrl bench-model [--dataset D.h5] [--json]
    dthrl train-primitive [--timesteps 100000] [--out runs/primitives/approach] [--resume]
    dthrl eval-primitive [--policy P.zip] [--targets 200]
    dthrl eval-perception [--task both] [--backend maniskill] [--scenes 200]
    dthrl expert|eval ... [--approach scripted|learned|P.zip] [--perception state|camera]
    dthrl reproduce [--quick] [--no-robosuite]        (alias: dthrl results)

Progress bars go to stderr; results (text or ``--json``) to stdout. Bad input ends with a one-line
error and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Optional, Sequence


def _fmt(value: Optional[float], spec: str = ".2f") -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _cmd_expert(args: argparse.Namespace) -> int:
    from policies.core.expert import run_expert

    tasks = ["stack", "sort"] if args.task == "both" else [args.task]
    reports = []
    for task in tasks:
        report, _ = run_expert(task, args.backend, episodes=args.episodes, seed=args.seed, progress=not args.no_progress,
                               workers=args.workers, **_primitive_kwargs(args))
        reports.append(report)
    if args.json:
        out = reports[0].to_dict() if len(reports) == 1 else {r.task: r.to_dict() for r in reports}
        print(json.dumps(out))
        return 0
    for r in reports:
        print(f"expert on {r.task} ({r.backend}; approach {args.approach}, perception {args.perception}), "
              f"{r.episodes} episodes from seed {args.seed}:")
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
    from policies.experiments.bench import format_bench, run_bench

    result = run_bench(
        steps=args.steps, expert_episodes=args.expert_episodes, seed=args.seed, repeats=args.repeats,
        progress=not args.no_progress,
    )
    print(json.dumps(result) if args.json else format_bench(result))
    return 0


def _cmd_parity(args: argparse.Namespace) -> int:
    from policies.experiments.parity import format_parity, run_parity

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


def _print_report(report, text: str, as_json: bool) -> None:
    print(json.dumps(report.to_dict() if hasattr(report, "to_dict") else report) if as_json else text)


def _format_collect(r) -> str:
    mix = ", ".join(f"{q} {n} ({r.success_by_quality[q]:.0%} success)" for q, n in r.qualities.items())
    lines = [
        f"wrote {r.out} ({r.backend}, {r.task}): {r.episodes} episodes, success {r.success_rate:.1%}",
        f"  quality mix      {mix}",
        f"  this run         {r.recorded_now} episodes in {r.seconds:.1f} s = {r.episodes_per_second:.2f} episodes/s "
        f"with {r.workers} worker(s)",
    ]
    if r.extra:
        by_q = ", ".join(f"{q} {v:.1%}" for q, v in r.extra["reproduced_by_quality"].items())
        lines.append(f"  reproduced       {r.extra['reproduced']:.1%} of source outcomes ({by_q})")
    return "\n".join(lines)


def _cmd_collect(args: argparse.Namespace) -> int:
    from demos.collect import CollectionSpec, collect

    spec = CollectionSpec(
        task=args.task, backend=args.backend, episodes=args.episodes, expert_fraction=args.expert_fraction,
        suboptimal_fraction=args.suboptimal_fraction, detour_prob=args.detour_prob, noise=args.noise, seed=args.seed,
    )
    report = collect(spec, out=args.out, workers=args.workers, resume=args.resume, overwrite=args.overwrite,
                     progress=not args.no_progress)
    _print_report(report, _format_collect(report), args.json)
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from demos import convert

    if args.mode == "dataset":
        r = convert.to_dataset(args.inputs, args.out, task=args.task, overwrite=args.overwrite)
        text = (f"wrote {r.out}: {r.episodes} episodes, {r.steps} macro steps, tasks {r.tasks}, "
                f"qualities {r.qualities}, success {r.success_rate:.1%}")
        _print_report(r, text, args.json)
    elif args.mode == "cross":
        if len(args.inputs) != 1:
            raise ValueError("cross converts one file at a time")
        r = convert.cross_simulator(args.inputs[0], args.to, args.out, workers=args.workers, count=args.count,
                                    resume=args.resume, overwrite=args.overwrite, progress=not args.no_progress)
        _print_report(r, _format_collect(r), args.json)
    else:
        n = convert.merge_native(args.inputs, args.out, overwrite=args.overwrite)
        _print_report({"out": args.out, "episodes": n}, f"wrote {args.out}: {n} episodes", args.json)
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    from demos.summary import format_inspect, inspect_file

    summary = inspect_file(args.file)
    _print_report(summary, format_inspect(summary), args.json)
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from demos.native import MANISKILL, open_demo
    from demos.verify import format_verify, verify_maniskill, verify_robosuite

    fmt = open_demo(args.file).format
    if fmt == MANISKILL:
        r = verify_maniskill(args.file, use_env_states=args.use_env_states, count=args.count, workers=args.workers)
    elif fmt == "robosuite":
        r = verify_robosuite(args.file, count=args.count)
    else:
        raise ValueError(f"{args.file}: a training dataset has no low-level data to verify")
    _print_report(r, format_verify(r), args.json)
    return 0


def _format_eval(r) -> str:
    fmt = lambda v, spec=".2f": "n/a" if v is None else format(v, spec)
    return "\n".join([
        f"{r.task} in {r.backend}: {r.seeds} seeds x {r.episodes // max(1, r.seeds)} episodes",
        f"  success rate        {r.success_rate_mean:.1%} ± {r.success_rate_std:.1%}",
        f"  normalized return   {r.normalized_return:.3f} ± {r.normalized_return_std:.3f}",
        f"  mean macro steps    {fmt(r.mean_macro_steps)} on successes (optimal {fmt(r.mean_optimal_steps)}, "
        f"ratio {fmt(r.optimal_ratio, '.3f')})",
        f"  normalized score    {r.normalized_score:.1f} ± {r.normalized_score_std:.1f}",
    ])


def _cmd_train(args: argparse.Namespace) -> int:
    from policies.methods.mtgc_dt import TrainConfig, train

    cfg = TrainConfig(
        variant=args.variant, embed_dim=args.embed_dim, layers=args.layers, heads=args.heads, dropout=args.dropout,
        task_embedding=not args.no_task_embedding, relabel=not args.no_relabel, pel_coef=args.pel_coef,
        pel_growth=args.pel_growth, steps=args.steps, batch_size=args.batch_size, lr=args.lr,
        checkpoint_every=args.checkpoint_every, eval_every=args.eval_every, seed=args.seed, device=args.device,
    )
    evaluate_fn = None
    if args.eval_every:
        from policies.evaluation.runner import learning_curve_evaluator

        evaluate_fn = learning_curve_evaluator(args.eval_backend, args.eval_episodes, progress=False)
    try:
        result = train(args.dataset, args.out, cfg, resume=args.resume, progress=not args.no_progress, evaluate_fn=evaluate_fn)
    finally:
        if evaluate_fn is not None:
            evaluate_fn.close()
    text = (f"trained {cfg.variant} for {result.steps} steps in {result.seconds:.0f} s "
            f"({result.tokens_per_second:,.0f} tokens/s); final loss {result.final_loss:.4f}; checkpoint {args.out}/ckpt.pt")
    _print_report({"out": result.out, "steps": result.steps, "final_loss": result.final_loss,
                   "tokens_per_second": result.tokens_per_second, "seconds": result.seconds}, text, args.json)
    return 0


def _cmd_train_bc(args: argparse.Namespace) -> int:
    from policies.methods.bc import BCConfig, train_bc

    cfg = BCConfig(filter_fraction=args.filter_fraction, relabel=args.relabel, hidden=args.hidden, layers=args.layers, steps=args.steps,
                   batch_size=args.batch_size, lr=args.lr, seed=args.seed)
    r = train_bc(args.dataset, args.out, cfg, progress=not args.no_progress)
    text = (f"trained {'filtered ' if cfg.filter_fraction < 1 else ''}BC{' (hindsight-relabelled)' if cfg.relabel else ''} on {r['episodes_used']} episodes "
            f"({r['pairs']} steps) for {r['steps']} steps in {r['seconds']:.0f} s; final loss {r['final_loss']:.4f}; "
            f"checkpoint {args.out}/ckpt.pt")
    _print_report(r, text, args.json)
    return 0


def _cmd_train_hac(args: argparse.Namespace) -> int:
    from policies.methods.hac import HACConfig, train_hac_offline, train_hac_online

    cfg = HACConfig(hidden=args.hidden, lr=args.lr, gamma=args.gamma, updates=args.updates, env_steps=args.env_steps,
                    epsilon=args.epsilon, seed=args.seed)
    if args.mode == "offline":
        if not args.dataset:
            raise ValueError("--mode offline needs --dataset")
        r = train_hac_offline(args.dataset, args.out, cfg, progress=not args.no_progress)
        text = f"trained HAC offline: {r['updates']} updates on {r['transitions']} transitions in {r['seconds']:.0f} s"
    else:
        r = train_hac_online(args.out, cfg, backend=args.backend, progress=not args.no_progress)
        text = (f"trained HAC online in {args.backend}: {r['env_steps']} macro steps ({r['control_steps']} control steps, "
                f"{r['episodes']} episodes, {r['train_success_rate']:.0%} successful), {r['updates']} updates in {r['seconds']:.0f} s")
    _print_report(r, text + f"; checkpoint {args.out}/ckpt.pt", args.json)
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from policies.methods.mtgc_dt import export_checkpoint, load_policy_model

    load_policy_model(args.checkpoint)
    export_checkpoint(args.checkpoint, args.out)
    print(f"wrote {args.out}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from policies.evaluation.runner import evaluate_checkpoint

    tasks = ["stack", "sort"] if args.task == "both" else [args.task]
    reports = [
        evaluate_checkpoint(args.checkpoint, t, args.backend, episodes=args.episodes, seeds=args.seeds,
                            base_seed=args.seed, workers=args.workers, progress=not args.no_progress,
                            controller_kwargs=_primitive_kwargs(args))
        for t in tasks
    ]
    if args.json:
        for r in reports:
            print(json.dumps(r.to_dict()))
    else:
        print("\n".join(_format_eval(r) for r in reports))
    if args.video:
        from policies.evaluation.runner import record_videos

        seeds = [args.seed + 1000 * (k // args.episodes) + k % args.episodes for k in range(args.video_episodes)]
        for t in tasks:
            for path in record_videos(args.checkpoint, t, args.backend, seeds, args.video, _primitive_kwargs(args)):
                print(f"wrote {path}", file=sys.stderr)
    return 0


def _cmd_train_primitive(args: argparse.Namespace) -> int:
    from policies.primitives.train_primitive import PrimitiveTrainConfig, train_approach

    config = PrimitiveTrainConfig(timesteps=args.timesteps, n_envs=args.workers, backend=args.backend, seed=args.seed)
    log = train_approach(args.out, config, resume=args.resume, progress=not args.no_progress)
    curve = log["config"]["curve"]
    last = f", last rollout {curve[-1][1]:.0%} of reaches succeeded" if curve else ""
    print(f"trained the approach policy: {log['timesteps']} control steps in {log['seconds']:.0f} s{last}")
    print(f"wrote {log['policy']}")
    return 0


def _cmd_eval_primitive(args: argparse.Namespace) -> int:
    from policies.experiments.primitive_eval import evaluate_approach, format_approach

    report = evaluate_approach(args.policy, args.backend, targets=args.targets, seed=args.seed, progress=not args.no_progress)
    print(json.dumps(report.to_dict()) if args.json else format_approach(report))
    return 0


def _cmd_eval_perception(args: argparse.Namespace) -> int:
    from policies.experiments.primitive_eval import evaluate_perception, format_perception

    tasks = ["stack", "sort"] if args.task == "both" else [args.task]
    for task in tasks:
        report = evaluate_perception(task, args.backend, scenes=args.scenes, seed=args.seed, progress=not args.no_progress)
        print(json.dumps(report.to_dict()) if args.json else format_perception(report))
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


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from policies.experiments.reproduce import ResultsPlan, run_reproduce

    plan = ResultsPlan.quick() if args.quick else ResultsPlan()
    for name in ("steps", "episodes", "seeds", "workers"):
        if getattr(args, name) is not None:
            setattr(plan, name, getattr(args, name))
    if args.data_dir is not None:
        plan.data_dir = args.data_dir
    if args.hac_env_steps is not None:
        plan.hac_env_steps = args.hac_env_steps
    runs = args.runs or ("runs/results_quick" if args.quick else "runs/results")
    out = args.out or (os.path.join(runs, "RESULTS.md") if args.quick else "docs/RESULTS.md")
    r = run_reproduce(out=out, runs_dir=runs, plan=plan, robosuite=not args.no_robosuite, bench=not args.no_bench,
                      progress=not args.no_progress)
    print(f"wrote {out} ({len(r['runs'])} training runs, {len(r['evaluations'])} evaluations, {r['seconds'] / 60:.1f} min); "
          f"every figure in {runs}/results.json")
    return 0


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {value}")
    return value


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


def _add_primitive_args(p: argparse.ArgumentParser) -> None:
    """How the primitives run: their approach phase and where they read their target object."""
    p.add_argument("--approach", default="scripted", metavar="{scripted,learned,PATH}",
                   help="the pick primitive's approach: scripted waypoints, the shipped PPO policy, or a policy .zip")
    p.add_argument("--perception", choices=["state", "camera"], default="state",
                   help="target object positions from the simulator state or the RGB-D perception camera")


def _primitive_kwargs(args: argparse.Namespace) -> dict:
    """Controller keyword arguments of ``_add_primitive_args``'s options (none at their defaults,
    so that default runs make the same controllers as before these options existed)."""
    kwargs = {}
    if args.approach != "scripted":
        if args.approach != "learned" and not os.path.isfile(args.approach):
            raise ValueError(f"--approach: no policy file {args.approach!r} (or use scripted / learned)")
        kwargs["approach"] = args.approach
    if args.perception != "state":
        kwargs["perception"] = args.perception
    return kwargs


def build_parser() -> argparse.ArgumentParser:
    from policies.core.controller import BACKENDS

    parser = argparse.ArgumentParser(prog="dthrl", description="DT-HRL: hierarchical policies over action primitives in ManiSkill3 and robosuite.")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("expert", help="run the optimal symbolic expert through the primitives and report its success")
    _add_episode_args(p, task="stack", episodes=20)
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel simulator processes")
    _add_primitive_args(p)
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

    p = sub.add_parser("collect", help="record mixed-quality demonstrations in the simulator's native HDF5 format")
    p.add_argument("--task", choices=["stack", "sort"], default="stack")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--episodes", type=_positive_int, default=100)
    p.add_argument("--expert-fraction", type=_fraction, default=0.05, help="share of optimal-plan episodes")
    p.add_argument("--suboptimal-fraction", type=_fraction, default=0.25,
                   help="share of expert-with-detours episodes; the rest explore at random")
    p.add_argument("--detour-prob", type=_fraction, default=0.3, help="per-step detour probability of suboptimal episodes")
    p.add_argument("--noise", type=_fraction, default=0.0, help="probability that any chosen macro-action is replaced by a random one")
    p.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel simulator processes")
    p.add_argument("--out", default=None, help="output file (default runs/demos/<task>_<backend>.h5|.hdf5)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run (OUT.parts/)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_collect)

    p = sub.add_parser("convert", help="demo files -> training dataset (dataset), into the other simulator (cross), or merged (merge)")
    p.add_argument("mode", choices=["dataset", "cross", "merge"])
    p.add_argument("inputs", nargs="+", help="input files")
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--task", choices=["stack", "sort"], default=None, help="dataset: require that every input holds this task")
    p.add_argument("--to", choices=sorted(BACKENDS), default="robosuite", help="cross: the target simulator")
    p.add_argument("--count", type=_positive_int, default=None, help="cross: convert only the first COUNT episodes")
    p.add_argument("--workers", type=_positive_int, default=1, help="cross: parallel simulator processes")
    p.add_argument("--resume", action="store_true", help="cross: continue an interrupted conversion")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser("inspect", help="summarise a demo file or training dataset")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_inspect)

    from policies.models.mtgc_dt import VARIANTS
    from policies.methods.mtgc_dt import TrainConfig

    defaults = TrainConfig()
    p = sub.add_parser("train", help="train MTGC-DT offline on a macro-level dataset")
    p.add_argument("--dataset", required=True, help="a training dataset (dthrl convert dataset)")
    p.add_argument("--out", required=True, help="run folder for checkpoints and history.jsonl")
    p.add_argument("--variant", choices=list(VARIANTS), default=defaults.variant)
    p.add_argument("--steps", type=_positive_int, default=defaults.steps)
    p.add_argument("--batch-size", type=_positive_int, default=defaults.batch_size)
    p.add_argument("--lr", type=float, default=defaults.lr)
    p.add_argument("--embed-dim", type=_positive_int, default=defaults.embed_dim)
    p.add_argument("--layers", type=_positive_int, default=defaults.layers)
    p.add_argument("--heads", type=_positive_int, default=defaults.heads)
    p.add_argument("--dropout", type=_fraction, default=defaults.dropout)
    p.add_argument("--pel-coef", type=float, default=defaults.pel_coef, help="weight of the path-efficiency loss (goal_pel)")
    p.add_argument("--pel-growth", type=float, default=defaults.pel_growth,
                   help="growth rate beta of the PEL penalty with the detour")
    p.add_argument("--no-relabel", action="store_true", help="no hindsight relabelling of failed episodes")
    p.add_argument("--no-task-embedding", action="store_true", help="ablation: no task embedding")
    p.add_argument("--checkpoint-every", type=_positive_int, default=defaults.checkpoint_every)
    p.add_argument("--eval-every", type=int, default=0, help="evaluate in the simulator every N steps (0: never)")
    p.add_argument("--eval-episodes", type=_positive_int, default=10, help="episodes per task per evaluation")
    p.add_argument("--eval-backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--seed", type=int, default=defaults.seed)
    p.add_argument("--device", default=defaults.device, help="auto (CUDA when present), cpu or cuda")
    p.add_argument("--resume", action="store_true", help="continue from OUT/ckpt.pt")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)

    from policies.methods.bc import BCConfig

    bc = BCConfig()
    p = sub.add_parser("train-bc", help="baseline: flat behaviour cloning (--filter-fraction < 1: filtered BC)")
    p.add_argument("--dataset", required=True, help="a training dataset (dthrl convert dataset)")
    p.add_argument("--out", required=True, help="run folder for ckpt.pt")
    p.add_argument("--filter-fraction", type=_fraction, default=bc.filter_fraction,
                   help="keep the best share of episodes (by return, then length); 1 = plain BC")
    p.add_argument("--relabel", action="store_true", help="hindsight-relabel failed episodes (goal-conditioned BC)")
    p.add_argument("--hidden", type=_positive_int, default=bc.hidden)
    p.add_argument("--layers", type=_positive_int, default=bc.layers)
    p.add_argument("--steps", type=_positive_int, default=bc.steps)
    p.add_argument("--batch-size", type=_positive_int, default=bc.batch_size)
    p.add_argument("--lr", type=float, default=bc.lr)
    p.add_argument("--seed", type=int, default=bc.seed)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_bc)

    from policies.methods.hac import HACConfig

    hac = HACConfig()
    p = sub.add_parser("train-hac", help="baseline: Hierarchical Actor-Critic over the macro-actions, online or offline")
    p.add_argument("--mode", choices=["online", "offline"], default="online")
    p.add_argument("--dataset", default=None, help="offline: the training dataset")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill", help="online: the simulator")
    p.add_argument("--out", required=True, help="run folder for ckpt.pt")
    p.add_argument("--env-steps", type=_positive_int, default=hac.env_steps, help="online: macro steps in the simulator")
    p.add_argument("--updates", type=_positive_int, default=hac.updates, help="offline: gradient updates")
    p.add_argument("--epsilon", type=_fraction, default=hac.epsilon, help="online: exploration rate")
    p.add_argument("--hidden", type=_positive_int, default=hac.hidden)
    p.add_argument("--lr", type=float, default=hac.lr)
    p.add_argument("--gamma", type=_fraction, default=hac.gamma)
    p.add_argument("--seed", type=int, default=hac.seed)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_hac)

    p = sub.add_parser("export", help="copy a checkpoint without its optimiser state (for evaluation and shipping)")
    p.add_argument("checkpoint")
    p.add_argument("--out", required=True)
    p.set_defaults(func=_cmd_export)

    from policies.methods.mtgc_dt import SHIPPED_CHECKPOINT

    p = sub.add_parser("eval", help="evaluate a checkpoint in either simulator")
    p.add_argument("--checkpoint", default=SHIPPED_CHECKPOINT, help="default: the shipped goal_pel checkpoint")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--task", choices=["stack", "sort", "both"], default="both")
    p.add_argument("--episodes", type=_positive_int, default=5, help="episodes per seed")
    p.add_argument("--seeds", type=_positive_int, default=40, help="evaluation runs (mean ± std across them)")
    p.add_argument("--seed", type=int, default=100_000, help="first simulator seed; run k, episode i uses seed+1000k+i")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel simulator processes")
    p.add_argument("--video", default=None, metavar="DIR", help="also write MP4s of the first evaluation episodes here")
    p.add_argument("--video-episodes", type=_positive_int, default=2, help="episodes per task with --video")
    _add_primitive_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object per task")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval)

    from policies.primitives.approach import SHIPPED_APPROACH

    p = sub.add_parser("train-primitive", help="train the learned approach primitive with PPO (Stable-Baselines3) in ManiSkill")
    p.add_argument("--out", default="runs/primitives/approach", help="output folder (checkpoints, approach_ppo.zip, train_log.json)")
    p.add_argument("--timesteps", type=_positive_int, default=100_000, help="control steps of experience")
    p.add_argument("--workers", type=_positive_int, default=2, help="simulator processes (one env each)")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out (a finished run is kept)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_primitive)

    p = sub.add_parser("eval-primitive", help="learned vs scripted approach: success and steps over random targets")
    p.add_argument("--policy", default=SHIPPED_APPROACH, help="default: the shipped approach policy")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--targets", type=_positive_int, default=200)
    p.add_argument("--seed", type=int, default=500_000, help="target k uses seed+k")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval_primitive)

    p = sub.add_parser("eval-perception", help="camera estimates of the cubes vs the simulator's positions")
    p.add_argument("--task", choices=["stack", "sort", "both"], default="both")
    p.add_argument("--backend", choices=sorted(BACKENDS), default="maniskill")
    p.add_argument("--scenes", type=_positive_int, default=200)
    p.add_argument("--seed", type=int, default=600_000, help="scene i uses seed+i")
    p.add_argument("--json", action="store_true", help="print one JSON object per task")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval_perception)

    p = sub.add_parser("bench-model", help="training tokens/s and decision latency: MTGC-DT vs transformers' DecisionTransformerModel")
    p.add_argument("--dataset", default="runs/datasets/maniskill.h5", help="training batches come from this dataset")
    p.add_argument("--embed-dim", type=_positive_int, default=defaults.embed_dim)
    p.add_argument("--layers", type=_positive_int, default=defaults.layers)
    p.add_argument("--heads", type=_positive_int, default=defaults.heads)
    p.add_argument("--batch-size", type=_positive_int, default=defaults.batch_size)
    p.add_argument("--train-steps", type=_positive_int, default=100, help="timed training steps per model")
    p.add_argument("--context", type=_positive_int, default=8, help="macro steps of context for the latency")
    p.add_argument("--decisions", type=_positive_int, default=300, help="timed decisions per model")
    p.add_argument("--save", default=None, help="also write the JSON result to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_bench_model)

    p = sub.add_parser("reproduce", aliases=["results"],
                       help="the paper's experiments: data, every method tuned and evaluated, robustness; writes docs/RESULTS.md and figures")
    p.add_argument("--quick", action="store_true",
                   help="smoke-run sizes (30 demos per task, 300 steps, 5 seeds x 1 episode), everything in runs/results_quick")
    p.add_argument("--no-robosuite", action="store_true", help="ManiSkill only (no robosuite data, training or evaluation)")
    p.add_argument("--data-dir", default=None,
                   help="demonstrations in DIR/demos, datasets in DIR/datasets (default: runs, as make demos; --quick: the runs folder)")
    p.add_argument("--steps", type=_positive_int, default=None, help="MTGC-DT training steps per run")
    p.add_argument("--hac-env-steps", type=_positive_int, default=None, help="HAC online's budget of macro steps (default 4000)")
    p.add_argument("--episodes", type=_positive_int, default=None, help="evaluation episodes per seed (ablation tables)")
    p.add_argument("--seeds", type=_positive_int, default=None, help="evaluation runs per task")
    p.add_argument("--workers", type=_positive_int, default=None, help="parallel simulator processes")
    p.add_argument("--runs", default=None, help="cache folder (default runs/results)")
    p.add_argument("--out", default=None, help="the Markdown file (default docs/RESULTS.md; figures go beside it)")
    p.add_argument("--no-bench", action="store_true", help="skip the peer benchmark")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("verify", help="replay a native demo file with the simulator's own means and compare")
    p.add_argument("file")
    p.add_argument("--use-env-states", action="store_true", help="ManiSkill: replay with --use-env-states")
    p.add_argument("--count", type=_positive_int, default=None, help="only the first COUNT episodes")
    p.add_argument("--workers", type=_positive_int, default=1, help="ManiSkill: replay processes (the tool's -n)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_verify)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from policies.core.controller import BackendNotAvailableError

    try:
        return args.func(args)
    except (BackendNotAvailableError, ValueError, FileNotFoundError) as exc:
        print(f"dthrl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"dthrl {args.command}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
