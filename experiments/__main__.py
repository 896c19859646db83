"""``python -m experiments reproduce|agreement ...``: the same commands as ``dthrl reproduce ...``
from a source checkout's root (an old command name gives ``dthrl``'s one-line "did you mean")."""

import argparse
import sys

from experiments.cli import add_parsers
from policies.cli import dispatch, renamed_command


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    renamed = renamed_command(argv)
    if renamed:
        print(renamed, file=sys.stderr)
        return 2
    parser = argparse.ArgumentParser(prog="python -m experiments", description="The results protocol behind docs/RESULTS.md.")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    return dispatch(parser.parse_args(argv), "python -m experiments")


if __name__ == "__main__":
    sys.exit(main())
