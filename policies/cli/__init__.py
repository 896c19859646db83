"""The ``dthrl`` command line.

    dthrl expert --task stack --backend maniskill --episodes 20 --seed 0 [--json]
    dthrl expert --task rearrange --num-cubes 10 --backend symbolic [--state camera|true] [--structure F.json]
    dthrl parity --task both --episodes 50 [--json]
    dthrl bench [--steps 500] [--json]
    dthrl collect --task stack --backend maniskill --episodes 1000 --expert-fraction 0.05 --workers 2 --out F.h5
    dthrl collect --checkpoint CKPT [--temperature 1] --task stack --backend maniskill --episodes 100   (a policy's rollouts)
    dthrl convert dataset F.h5 G.hdf5 --out D.h5 | cross F.h5 --to robosuite --out G.hdf5 | merge A B --out C
    dthrl inspect FILE [--json]
    dthrl verify FILE [--use-env-states] [--json]
    dthrl train [--method mtgc_dt|bc|hac_offline|hac_online|...] --dataset D.h5 --out runs/train/goal_pel [--eval-every 500] [--resume]
    dthrl eval [--checkpoint CKPT] --backend maniskill --task both --episodes 5 --seeds 40 [--workers 2] [--json]
    dthrl export checkpoint CKPT --out SMALL.pt | minari DATASET --out DIR | approach SB3.zip --out P.pt
    dthrl bench-model [--dataset D.h5] [--json]
    dthrl train-primitive [--timesteps 100000] [--out runs/primitives/approach] [--resume]
    dthrl eval-primitive [--policy P.pt] [--targets 200]
    dthrl eval-perception [--task both] [--backend maniskill] [--scenes 200]
    dthrl expert|eval ... [--approach scripted|learned|P.pt] [--perception state|camera]
    dthrl reproduce [--quick] [--no-robosuite] [--store-only] [--rerun PATTERN] [--sections NAMES]
    dthrl records [--json]                            (the committed record store: valid? what holds it?)
    dthrl --import MODULE COMMAND ...                 (any command: a module that registers methods; also DTHRL_IMPORT)

Progress bars go to stderr; results (text or ``--json``) to stdout. Bad input ends with a one-line
error and exit status 2; so does a command's old name (``RENAMED``), with the command that replaced it.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import Optional, Sequence

from policies.cli import demos, experiments, export, learn, primitives, records, simulate

GROUPS = (simulate, demos, learn, export, primitives, experiments, records)
"""The command groups, one module each, in the order of ``dthrl --help``."""

EXPERIMENT_COMMANDS = ("reproduce", "agreement")
"""The commands of the results protocol: ``experiments/`` beside the library in a source checkout
(``python -m experiments``), never installed with it. ``dthrl`` adds them when that package is
importable (from the checkout's root), else each says where it lives."""


def experiments_group():
    """``experiments.cli`` of the checkout in the current folder (or on the path), None when there is
    none: the library itself never imports it (tests/test_layering.py)."""
    if os.path.isfile(os.path.join("experiments", "cli.py")) and os.path.abspath(os.curdir) not in map(os.path.abspath, sys.path):
        sys.path.insert(0, os.path.abspath(os.curdir))
    try:
        return importlib.import_module("experiments.cli")
    except ModuleNotFoundError as exc:
        if exc.name != "experiments":
            raise
        return None


def _outside_a_checkout(args: argparse.Namespace) -> int:
    print(f"dthrl {args.command}: error: the results protocol lives in experiments/ of a source checkout, not in "
          "the installed library: run it from the repository's root (`python -m experiments` works too)", file=sys.stderr)
    return 2

RENAMED = {
    "train-bc": "dthrl train --method bc",
    "train-hac": "dthrl train --method hac_online|hac_offline",
    "results": "dthrl reproduce",
    "export-approach": "dthrl export approach",
    "compare": "dthrl reproduce --sections main-comparison,settings-with-headroom",
    "generalize": "dthrl reproduce --sections generalization",
}
"""Old command names, each removed for the one command that does its job: the name gives a
one-line error that names the new command, instead of argparse's list of every choice."""


def renamed_command(argv: Sequence[str]) -> Optional[str]:
    """The one-line error for an old command name in ``argv`` (after ``--import``), else None."""
    command = next((arg for arg in argv if not arg.startswith("-")), None)
    if command not in RENAMED:
        return None
    return f"dthrl: error: there is no command {command!r}; did you mean `{RENAMED[command]}`?"


def build_parser(argv: Optional[Sequence[str]] = None) -> argparse.ArgumentParser:
    """The whole command line; ``argv`` lets ``dthrl train --method NAME`` offer that method's settings."""
    parser = argparse.ArgumentParser(
        prog="dthrl", description="DT-HRL: hierarchical policies over action primitives in ManiSkill3 and robosuite.")
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                        help="import MODULE first: a module that registers methods (docs/bring_your_own_policy.md); "
                             "repeatable, before or after the command; also DTHRL_IMPORT=MOD1,MOD2 and the entry-point "
                             "group dthrl.methods of installed packages")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in GROUPS:
        if group is learn:
            group.add_parsers(sub, argv)
        else:
            group.add_parsers(sub)
    command = next((arg for arg in argv or () if not arg.startswith("-")), None)
    group = experiments_group() if command in EXPERIMENT_COMMANDS or "-h" in (argv or ()) or "--help" in (argv or ()) else None
    if group is not None:
        group.add_parsers(sub)
    else:
        for name in EXPERIMENT_COMMANDS:
            stub = sub.add_parser(name, help="the results protocol (a source checkout's experiments/)", add_help=False,
                                  prefix_chars="\0")
            stub.add_argument("rest", nargs=argparse.REMAINDER)
            stub.set_defaults(func=_outside_a_checkout)
    return parser


def main(argv: Optional[Sequence[str]] = None) -> int:
    from policies.methods import registry
    from policies.methods.outside import import_modules, imports_in

    try:  # before the parser: the modules decide which methods (and options) there are
        argv, modules = imports_in(sys.argv[1:] if argv is None else list(argv))
        if modules:
            import_modules(modules, registry)
    except ValueError as exc:
        print(f"dthrl: error: {exc}", file=sys.stderr)
        return 2
    renamed = renamed_command(argv)
    if renamed:
        print(renamed, file=sys.stderr)
        return 2
    return dispatch(build_parser(argv).parse_args(argv), "dthrl")


def dispatch(args: argparse.Namespace, prog: str) -> int:
    """Run a parsed command: a bad input, a missing backend or executor ends in one line, exit 2."""
    from policies.core.controller import BackendNotAvailableError
    from policies.core.executor import ExecutorNotAvailableError

    try:
        return args.func(args)
    except (BackendNotAvailableError, ExecutorNotAvailableError, ValueError, FileNotFoundError) as exc:
        print(f"{prog} {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"{prog} {args.command}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
