"""``dthrl export checkpoint|minari|approach``: files for other uses and other tools.

    dthrl export checkpoint CKPT --out SMALL.pt          # without its training state
    dthrl export minari DATASET.h5 --out DIR [--id ID]   # the macro-level dataset as a Minari dataset
    dthrl export approach SB3.zip --out POLICY.pt        # a Stable-Baselines3 approach zip as a weights-only policy
"""

from __future__ import annotations

import argparse
import json


def _cmd_export_checkpoint(args: argparse.Namespace) -> int:
    from policies.methods.checkpoint import export_checkpoint

    export_checkpoint(args.checkpoint, args.out, skip_refused=args.skip_refused)  # None: as the source
    print(f"wrote {args.out}")
    return 0


def _cmd_export_minari(args: argparse.Namespace) -> int:
    from demos.minari_export import export_minari

    summary = export_minari(args.dataset, args.out, dataset_id=args.id, overwrite=args.overwrite)
    print(json.dumps(summary) if args.json else f"wrote {', '.join(summary['ids'])} under {summary['out_dir']}\n"
                                                   f"load: {summary['load']}")
    return 0


def _cmd_export_approach(args: argparse.Namespace) -> int:
    from policies.primitives.approach import export_approach

    h = export_approach(args.zip, args.out)
    print(f"wrote {args.out} (weights only: MLP {h['net_arch']} {h['activation']}, "
          f"{h['source']['num_timesteps']} steps, from {args.zip})")
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("export", help="a checkpoint without its training state, a dataset for Minari, or an approach "
                                      "policy as weights only")
    kinds = p.add_subparsers(dest="kind", required=True)

    k = kinds.add_parser("checkpoint", help="copy a checkpoint without its optimiser state (for evaluation and shipping)")
    k.add_argument("checkpoint")
    k.add_argument("--out", required=True)
    k.add_argument("--skip-refused", action=argparse.BooleanOptionalAction, default=None,
                   help="whether the copy's policy never chooses again a macro-action refused in the same state, "
                   "wherever it is loaded (dthrl eval --skip-refused; default: as the source)")
    k.set_defaults(func=_cmd_export_checkpoint)

    k = kinds.add_parser("minari", help="a macro-level training dataset as Minari datasets, one per task (needs the minari extra)")
    k.add_argument("dataset", help="a training dataset (dthrl convert dataset)")
    k.add_argument("--out", required=True, help="the Minari datasets root (what MINARI_DATASETS_PATH names when loading)")
    k.add_argument("--id", default=None,
                   help="(NAMESPACE/)NAME(-vN); each task's id is NAMESPACE/TASK/NAME-vN (default dthrl/<file stem>-v0)")
    k.add_argument("--overwrite", action="store_true", help="replace existing Minari datasets of those ids")
    k.add_argument("--json", action="store_true", help="print one JSON object")
    k.set_defaults(func=_cmd_export_minari)

    k = kinds.add_parser("approach", help="a Stable-Baselines3 approach .zip as a weights-only .pt (read without unpickling)")
    k.add_argument("zip")
    k.add_argument("--out", required=True)
    k.set_defaults(func=_cmd_export_approach)
