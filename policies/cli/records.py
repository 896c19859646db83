"""``dthrl records``: what the committed record store holds (``policies.experiments.records``).

    dthrl records [--records results/records] [--json]

Reads and validates every record (a malformed one is refused with one line naming it) and says
how many each kind, machine and commit made and how large the store is."""

from __future__ import annotations

import argparse
import json


def _cmd_records(args: argparse.Namespace) -> int:
    from policies.experiments.records import RecordStore

    summary = RecordStore(args.records).summary()
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    print(f"{args.records}: {sum(summary['kinds'].values())} records, {summary['bytes'] / 2**20:.2f} MiB, all valid")
    for table in ("kinds", "machines", "commits"):
        for name, count in sorted(summary[table].items()):
            print(f"  {table[:-1]:8} {name}: {count}")
    return 0


def add_parsers(sub) -> None:
    from policies.experiments.records import DEFAULT_ROOT

    p = sub.add_parser("records", help="validate the committed record store and count its records by kind, machine "
                                       "and commit")
    p.add_argument("--records", default=DEFAULT_ROOT, help=f"the store (default {DEFAULT_ROOT})")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_records)
