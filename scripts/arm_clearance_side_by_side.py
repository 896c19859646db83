"""The rearrangement expert in ManiSkill with and without the collision-aware picks, side by side in
one process: each seed runs in both settings (alternating which goes first), and the report gives
per setting the success, macro steps against optimal, failures and other cubes moved per primitive,
and wall seconds per macro step; then what the clearance checks did and cost
(``ManiSkillRearrangeController.clearance_stats``).

    PYTHONPATH=. python scripts/arm_clearance_side_by_side.py --num-cubes 3 --episodes 20 --seed 0
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import gymnasium as gym

import maniskill_dthrl  # noqa: F401
import policies  # noqa: F401
from policies.core.rearrange_expert import disturbances_by_primitive, failures_by_primitive, run_rearrange_episode


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-cubes", type=int, default=3)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    settings = {"unplanned": False, "clearance": True}
    envs = {name: gym.make("DTHRL-Rearrange-v0", backend="maniskill", num_cubes=args.num_cubes, state="true",
                           arm_clearance=on, disable_env_checker=True) for name, on in settings.items()}
    records = {name: [] for name in settings}
    seconds = Counter()
    for i, seed in enumerate(range(args.seed, args.seed + args.episodes)):
        order = list(settings) if i % 2 == 0 else list(reversed(settings))
        for name in order:
            started = time.perf_counter()
            records[name].append(run_rearrange_episode(envs[name], seed=seed))
            seconds[name] += time.perf_counter() - started
    vocab = envs["clearance"].unwrapped.task.vocabulary
    print(f"ManiSkill rearrangement expert, N = {args.num_cubes}, seeds {args.seed}-{args.seed + args.episodes - 1}, "
          f"state true, both settings in one process:")
    per_step = {}
    for name in settings:
        rs = records[name]
        wins = [r for r in rs if r.success]
        steps = sum(r.macro_steps for r in rs)
        per_step[name] = seconds[name] / steps
        attempts = Counter(vocab[a].primitive for r in rs for a in r.actions)
        failed, moved = failures_by_primitive(rs), disturbances_by_primitive(rs)
        print(f"  {name:10s} success {len(wins)}/{len(rs)}, macro steps {sum(r.macro_steps for r in wins) / max(len(wins), 1):.2f}"
              f" vs optimal {sum(r.optimal_steps for r in wins) / max(len(wins), 1):.2f}, {seconds[name]:.1f} s,"
              f" {1000 * per_step[name]:.1f} ms per macro step")
        for primitive in sorted(attempts):
            cubes = sum(int(n) * k for n, k in moved.get(primitive, Counter()).items())
            print(f"    {primitive:9s} failed {sum(failed.get(primitive, Counter()).values())} / {attempts[primitive]},"
                  f" moved others {sum(moved.get(primitive, Counter()).values())} ({cubes} cubes)")
        disturbing = [f"{r.seed}: {', '.join(r.disturbances)}" for r in rs if r.disturbances]
        if disturbing:
            print(f"    disturbing episodes: {'; '.join(disturbing)}")
    print(f"  macro-step time, clearance / unplanned: {per_step['clearance'] / per_step['unplanned']:.3f}")
    stats = envs["clearance"].unwrapped.controller.clearance_stats
    print(f"  clearance checks: {dict(sorted(stats.items()))}")
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
