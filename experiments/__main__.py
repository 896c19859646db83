"""``python -m experiments reproduce|compare|generalize|agreement ...``: the same commands as
``dthrl reproduce ...`` from a source checkout's root."""

import argparse
import sys

from experiments.cli import add_parsers
from policies.cli import dispatch


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m experiments", description="The results protocol behind docs/RESULTS.md.")
    add_parsers(parser.add_subparsers(dest="command", required=True))
    return dispatch(parser.parse_args(argv), "python -m experiments")


if __name__ == "__main__":
    sys.exit(main())
