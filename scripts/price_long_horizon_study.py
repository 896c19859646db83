"""The price of issue 51's long-horizon study: its declared protocol (``experiments.long_horizon``,
the same declaration ``dthrl reproduce --sections long-horizon`` lists the study's pieces from) times
the measured costs of committed records; how each cost is read is in that module's docstring.

    python scripts/price_long_horizon_study.py [--json] [--records DIR]

The target is issue 51's "about 30 h of compute on 2 cores": 60 CPU hours with both cores busy.
Cuts (secondary settings first, then HAC online to 5 seeds, as the issue allows) are applied in
order until the plan fits.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))  # experiments/ is not installed
from experiments.long_horizon import (  # noqa: E402, F401  (re-exported: tests/test_study_price.py reads them here)
    RECORDS,
    SCENES,
    SEEDS,
    STUDY,
    expert_step_points,
    report,
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--records", default=RECORDS)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    r = report(args.records)
    if args.json:
        print(json.dumps(r))
        return 0
    print("CPU s per ManiSkill macro step (camera state), a line in N through:")
    for source in r["step_sources"]:
        print(f"  {source}")
    print("  the line: " + ", ".join(f"N={n} {s:.3f}" for n, s in r["step_cpu_s"].items()))
    print(f"  start-up of one evaluation command: {r['eval_startup_s']:.1f} s")
    print(f"{'setting':<24} {'piece':<78} {'CPU h':>7}")
    for line in r["lines"]:
        print(f"{line['setting']:<24} {line['piece']:<78} {line['cpu_hours']:7.2f}")
    print(f"total {r['total_cpu_hours']:.1f} CPU h against {r['capacity_cpu_hours']:.0f} "
          f"({r['target_hours']:.0f} h on {r['cores']} cores)")
    print("proposed cuts, in order, until it fits:")
    for cut in r["cuts"]:
        print(f"  - {cut['cut']}: {cut['total_after_cpu_hours']:.1f} CPU h after")
    by_setting: dict = {}
    for line in r["plan_lines"]:
        by_setting[line["setting"]] = by_setting.get(line["setting"], 0.0) + line["cpu_hours"]
    print(f"plan: {r['plan_cpu_hours']:.1f} CPU h, {'fits' if r['fits'] else 'does NOT fit'} ("
          + "; ".join(f"{name} {hours:.1f}" for name, hours in by_setting.items()) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
