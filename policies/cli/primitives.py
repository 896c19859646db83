"""``dthrl train-primitive``, ``eval-primitive``, ``eval-perception``: the learned approach primitive and perception."""

from __future__ import annotations

import argparse
import json

from policies.cli.common import backends, positive_int, tasks_of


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

    tasks = tasks_of(args)
    for task in tasks:
        report = evaluate_perception(task, args.backend, scenes=args.scenes, seed=args.seed, progress=not args.no_progress,
                                     perception=args.perception)
        print(json.dumps(report.to_dict()) if args.json else format_perception(report))
    return 0


def add_parsers(sub) -> None:
    from policies.primitives.approach import SHIPPED_APPROACH
    from policies.primitives.perception import PERCEPTION_MODES
    from policies.primitives.train_primitive import PrimitiveTrainConfig

    ppo = PrimitiveTrainConfig()  # the defaults live there
    p = sub.add_parser("train-primitive", help="train the learned approach primitive with PPO (Stable-Baselines3) in ManiSkill")
    p.add_argument("--out", default="runs/primitives/approach",
                   help="output folder (checkpoints, approach.pt, approach_ppo.zip for resuming, train_log.json)")
    p.add_argument("--timesteps", type=positive_int, default=ppo.timesteps, help="control steps of experience")
    p.add_argument("--workers", type=positive_int, default=ppo.n_envs, help="simulator processes (one env each)")
    p.add_argument("--backend", choices=backends(symbolic=False), default=ppo.backend)
    p.add_argument("--seed", type=int, default=ppo.seed)
    p.add_argument("--resume", action="store_true", help="continue from the last checkpoint in --out (a finished run is kept)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train_primitive)

    p = sub.add_parser("eval-primitive", help="learned vs scripted approach: success and steps over random targets")
    p.add_argument("--policy", default=SHIPPED_APPROACH, help="a weights-only policy .pt (default: the shipped approach.pt)")
    p.add_argument("--backend", choices=backends(symbolic=False), default="maniskill")
    p.add_argument("--targets", type=positive_int, default=200)
    p.add_argument("--seed", type=int, default=500_000, help="target k uses seed+k")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval_primitive)

    p = sub.add_parser("eval-perception", help="camera estimates of the cubes vs the simulator's positions")
    p.add_argument("--task", choices=["stack", "sort", "both"], default="both")
    p.add_argument("--backend", choices=backends(symbolic=False), default="maniskill")
    p.add_argument("--scenes", type=positive_int, default=200)
    p.add_argument("--seed", type=int, default=600_000, help="scene i uses seed+i")
    p.add_argument("--perception", choices=[m for m in PERCEPTION_MODES if m != "state"], default="camera",
                   help="the noise-free cameras or a noisy sensor (its frames corrupted as the primitives see them)")
    p.add_argument("--json", action="store_true", help="print one JSON object per task")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_eval_perception)
