"""``dthrl collect``, ``convert``, ``inspect``, ``verify``: demonstrations in the simulators' native formats."""

from __future__ import annotations

import argparse

from policies.cli.common import (
    add_control_argument,
    add_failure_argument,
    add_rearrange_arguments,
    add_scene_arguments,
    backends,
    fraction,
    positive_int,
    print_report,
    refuse_rearrange_only,
)
from policies.core.executor import add_executor_arguments, executor_from_args

MIX_DEFAULTS = {"expert_fraction": 0.05, "suboptimal_fraction": 0.25, "detour_prob": 0.3, "noise": 0.0}
"""``dthrl collect``'s mix options and their defaults (the expert's collection; not with --checkpoint)."""


def _cmd_collect(args: argparse.Namespace) -> int:
    from demos.collect import CollectionSpec, collect
    from demos.summary import format_collect
    from policies.evaluation.rollouts import collect_policy

    if args.task == "rearrange":
        return _collect_rearrange(args)
    refuse_rearrange_only(args)
    if args.perception != "camera":
        raise ValueError("--perception: only for --task rearrange (collect records the simulator state)")
    if isinstance(args.num_cubes, tuple):
        raise ValueError("--num-cubes: one size for stack and sort (a range only for --task rearrange)")
    if args.backend == "symbolic":
        raise ValueError("the symbolic backend has no native demo format; collect stack and sort in maniskill or "
                         "robosuite (--task rearrange records symbolic training datasets)")

    given = [k for k, v in MIX_DEFAULTS.items() if getattr(args, k) != v]
    if args.checkpoint is not None and given:
        raise ValueError(f"--checkpoint records the policy's own episodes: "
                         f"{', '.join('--' + k.replace('_', '-') for k in given)} do not apply")
    if args.checkpoint is None and args.temperature != 0:
        raise ValueError("--temperature: with --checkpoint only (the expert's mix has its own options)")
    spec = CollectionSpec(
        task=args.task, backend=args.backend, episodes=args.episodes, expert_fraction=args.expert_fraction,
        suboptimal_fraction=args.suboptimal_fraction, detour_prob=args.detour_prob, noise=args.noise, seed=args.seed,
        control=args.control, failure_rate=args.failure_rate, num_cubes=args.num_cubes,
        initial_towers=args.initial_towers,
    )
    options = dict(out=args.out, workers=executor_from_args(args), resume=args.resume, overwrite=args.overwrite,
                   progress=not args.no_progress)
    if args.checkpoint is None:
        report = collect(spec, **options)
    else:
        from policies.checkpoints import policy_checkpoint

        report = collect_policy(policy_checkpoint(args.checkpoint), spec, args.temperature, **options)
    print_report(report, format_collect(report), args.json)
    return 0


def _collect_rearrange(args: argparse.Namespace) -> int:
    """``dthrl collect --task rearrange``: a mixed-quality training dataset of the family, from the
    symbolic backend (``demos.collect.collect_rearrange``), or with ``--backend maniskill|robosuite``
    the simulator's native demo file (``demos.rearrange.collect_rearrange``)."""
    from demos.collect import RearrangeCollectionSpec, collect_rearrange
    from demos.summary import format_collect

    if args.backend != "symbolic":
        return _collect_rearrange_native(args)
    refused = [name for name, given in (("--checkpoint", args.checkpoint is not None), ("--resume", args.resume),
                                        ("--structure", bool(args.structure)), ("--initial-towers", args.initial_towers),
                                        ("--control", args.control != "joint"),
                                        ("--workers", args.workers not in (None, 1)),
                                        ("--executor", args.executor != "local")) if given]
    if refused:
        raise ValueError(f"{', '.join(refused)}: not for --task rearrange (its collection is the expert's mix, seconds long)")
    sizes = args.num_cubes if isinstance(args.num_cubes, tuple) else (args.num_cubes,)
    spec = RearrangeCollectionSpec(
        episodes=args.episodes, sizes=sizes, num_places=args.num_places, expert_fraction=args.expert_fraction,
        suboptimal_fraction=args.suboptimal_fraction, detour_prob=args.detour_prob, noise=args.noise, seed=args.seed,
        state=args.state, perception=args.perception, failure_rate=args.failure_rate, backend=args.backend)
    report = collect_rearrange(spec, args.out, overwrite=args.overwrite, progress=not args.no_progress)
    print_report(report, format_collect(report), args.json)
    return 0


def _collect_rearrange_native(args: argparse.Namespace) -> int:
    """``dthrl collect --task rearrange --backend maniskill|robosuite``: one scene size, in one
    process, into the simulator's native file (``demos.rearrange``; default
    ``runs/demos/rearrange<N>_<backend>.h5|.hdf5``)."""
    import os

    from demos.native import NATIVE_SUFFIX
    from demos.rearrange import RearrangeDemoSpec, collect_rearrange

    refused = [name for name, given in (("--checkpoint", args.checkpoint is not None), ("--resume", args.resume),
                                        ("--initial-towers", args.initial_towers),
                                        ("--control", args.control != "joint"), ("--noise", args.noise != 0),
                                        ("--workers", args.workers not in (None, 1)),
                                        ("--executor", args.executor != "local")) if given]
    if refused:
        raise ValueError(f"{', '.join(refused)}: not for --task rearrange --backend {args.backend} (one process, "
                         "the expert's mix, no resume)")
    if isinstance(args.num_cubes, tuple):
        raise ValueError(f"--num-cubes: one size per {args.backend} demo file (a range only with --backend symbolic); "
                         "collect each size and merge them with dthrl convert merge")
    spec = RearrangeDemoSpec(
        num_cubes=args.num_cubes, num_places=args.num_places, episodes=args.episodes,
        expert_fraction=args.expert_fraction, suboptimal_fraction=args.suboptimal_fraction, detour_prob=args.detour_prob,
        seed=args.seed, state=args.state, perception=args.perception, failure_rate=args.failure_rate,
        structure=args.structure, backend=args.backend)
    out = args.out or os.path.join("runs", "demos", f"rearrange{args.num_cubes}_{args.backend}{NATIVE_SUFFIX[args.backend]}")
    report = collect_rearrange(spec, out, overwrite=args.overwrite, progress=not args.no_progress)
    mix = ", ".join(f"{q} {n} ({report.success_by_quality[q]:.0%} success)" for q, n in report.qualities.items())
    text = "\n".join([
        f"wrote {report.out} ({args.backend}, rearrange): {report.episodes} episodes, success {report.success_rate:.1%}",
        f"  quality mix      {mix}",
        f"  this run         {report.episodes} episodes in {report.seconds:.1f} s = {report.episodes_per_second:.2f} "
        "episodes/s in one process",
        f"  made as          {spec.describe()}",
    ])
    print_report(report, text, args.json)
    return 0


def _cmd_convert(args: argparse.Namespace) -> int:
    from demos import convert

    return convert.run(args)


def _cmd_inspect(args: argparse.Namespace) -> int:
    from demos.summary import format_inspect, inspect_file

    summary = inspect_file(args.file)
    print_report(summary, format_inspect(summary), args.json)
    return 0


def _cmd_verify(args: argparse.Namespace) -> int:
    from demos.native import MANISKILL, open_demo
    from demos.verify import format_verify, verify_maniskill, verify_robosuite

    fmt = open_demo(args.file).format
    if fmt == MANISKILL and args.use_actions:
        raise ValueError("--use-actions: robosuite only (ManiSkill's replay is by actions unless --use-env-states)")
    if fmt == MANISKILL:
        r = verify_maniskill(args.file, use_env_states=args.use_env_states, count=args.count, workers=args.workers)
    elif fmt == "robosuite":
        r = verify_robosuite(args.file, count=args.count, use_actions=args.use_actions)
    else:
        raise ValueError(f"{args.file}: a training dataset has no low-level data to verify")
    print_report(r, format_verify(r), args.json)
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("collect", help="record mixed-quality demonstrations (or a checkpoint's rollouts: --checkpoint) "
                                       "in the simulator's native HDF5 format")
    p.add_argument("--task", choices=["stack", "sort", "rearrange"], default="stack",
                   help="rearrange: DTHRL-Rearrange-v0 episodes with the true states beside the observed ones: with "
                        "--backend symbolic a training dataset (.h5, sizes in turn); with maniskill or robosuite "
                        "the simulator's native demo file (one size, one process; docs/rearrange.md)")
    p.add_argument("--backend", choices=backends(), default="maniskill")
    p.add_argument("--episodes", type=positive_int, default=100)
    p.add_argument("--checkpoint", default=None, metavar="CKPT",
                   help="record this checkpoint's policy (any method, dthrl eval's; a shipped one by name) instead of the expert's mix: "
                        "episodes labelled suboptimal; default out runs/demos/<task>_<backend>_<method>.h5|.hdf5")
    p.add_argument("--temperature", type=float, default=0.0,
                   help="with --checkpoint: 0 greedy (default); T > 0 sample from softmax(scores / T), reseeded per episode")
    p.add_argument("--expert-fraction", type=fraction, default=MIX_DEFAULTS["expert_fraction"],
                   help="share of optimal-plan episodes")
    p.add_argument("--suboptimal-fraction", type=fraction, default=MIX_DEFAULTS["suboptimal_fraction"],
                   help="share of expert-with-detours episodes; the rest explore at random")
    p.add_argument("--detour-prob", type=fraction, default=MIX_DEFAULTS["detour_prob"],
                   help="per-step detour probability of suboptimal episodes")
    p.add_argument("--noise", type=fraction, default=MIX_DEFAULTS["noise"],
                   help="probability that any chosen macro-action is replaced by a random one")
    p.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    add_executor_arguments(p)
    add_control_argument(p)
    add_failure_argument(p)
    add_scene_arguments(p, several=True)
    add_rearrange_arguments(p, "the episodes' states")
    from policies.core.rearrange_observation import PERCEPTION_GRADES

    p.add_argument("--perception", choices=PERCEPTION_GRADES, default="camera",
                   help="rearrange: the camera's noise grade (camera: noise-free)")
    p.add_argument("--out", default=None, help="output file (default runs/demos/<task>_<backend>.h5|.hdf5; rearrange: "
                                               "runs/datasets/rearrange_symbolic.h5, or "
                                               "runs/demos/rearrange<N>_<backend>.h5|.hdf5)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted run (OUT.parts/)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_collect)

    from demos import convert

    p = sub.add_parser("convert", help="demo files -> training dataset (dataset), into the other simulator (cross), or merged (merge)")
    convert.add_arguments(p, backends(symbolic=False))
    p.set_defaults(func=_cmd_convert)

    p = sub.add_parser("inspect", help="summarise a demo file or training dataset")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_inspect)

    p = sub.add_parser("verify", help="replay a native demo file with the simulator's own means and compare")
    p.add_argument("file")
    p.add_argument("--use-env-states", action="store_true", help="ManiSkill: replay with --use-env-states")
    p.add_argument("--use-actions", action="store_true",
                   help="robosuite: play the actions back from the first state (the playback script's --use-actions)")
    p.add_argument("--count", type=positive_int, default=None, help="only the first COUNT episodes")
    p.add_argument("--workers", type=positive_int, default=1, help="ManiSkill: replay processes (the tool's -n)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=_cmd_verify)
