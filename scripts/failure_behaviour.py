"""What a trained policy does after a primitive fails: progress per macro step before and after
the first failure, and the macro-actions of a few failed episodes.

    python scripts/failure_behaviour.py CKPT [CKPT ...] [--rate 0.3] [--episodes 250]
        [--backend symbolic] [--traces 4] [--json OUT]

For each checkpoint, runs ``--episodes`` episodes per task with grasps and placements failing
at ``--rate`` (seeds from 3,000,000, as the failing-primitives setting's evaluation) and
classifies every macro step by the optimal plan length d before and after it (the symbolic
planner's): failed (its primitive failed), inapplicable, progress (d falls by 1), stalled (d
unchanged) or regress (d grows). The symbolic backend by default: it injects the same failures
per seed as the simulators and runs dozens of episodes per second. ``--traces N`` prints the
macro-actions of the first N failed episodes per task ("!F": the primitive failed, "!I": the
macro-action did not apply; then d before > after).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter

import numpy as np

from policies.core.controller import injected_failures
from policies.core.tasks import TASK_NAMES, get_task
from policies.evaluation.runner import load_macro_policy

FIRST_SEED = 3_000_000


def run_episode(env, task, policy, seed: int) -> dict:
    """One episode: success, whether a primitive failed, and per step (phase, kind, text); phase:
    before or after the first failure."""
    obs, _ = env.reset(seed=seed)
    policy.reset()
    d = task.optimal_plan_length(obs)
    failed_once, steps = False, []
    while True:
        action = policy.act(obs)
        obs, _, terminated, truncated, step = env.step(action)
        after = 0 if terminated else task.optimal_plan_length(obs)
        kind = "progress" if after == d - 1 else "stalled" if after == d else "regress"
        if step["duration"] == 0:
            kind = "inapplicable"
        elif not step["primitive_success"]:
            kind = "failed"
        text = f"{step['macro_action']}{'' if step['primitive_success'] else '!F'}{'' if step['duration'] else '!I'} {d}>{after}"
        steps.append(("after" if failed_once else "before", kind, text))
        failed_once |= kind == "failed"
        d = after
        if terminated or truncated:
            return {"success": bool(terminated), "failed": failed_once, "steps": steps}


def measure(checkpoint: str, backend: str, rate: float, episodes: int, traces: int = 0) -> dict:
    """Per task: success, success of the episodes with a failure, and the step kinds per phase."""
    import gymnasium as gym

    policy = load_macro_policy(checkpoint)
    out = {}
    for name in TASK_NAMES:
        task = get_task(name)
        env = gym.make(task.gym_id, backend=backend, disable_env_checker=True, failure_probs=injected_failures(rate))
        eps = [run_episode(env, task, policy, FIRST_SEED + i) for i in range(episodes)]
        env.close()
        for e in [e for e in eps if not e["success"]][:traces]:
            print(f"{name}: " + " | ".join(text for _, _, text in e["steps"]))
        kinds = {phase: Counter(k for e in eps for p, k, _ in e["steps"] if p == phase) for phase in ("before", "after")}
        with_failure = [e for e in eps if e["failed"]]
        out[name] = {
            "success": float(np.mean([e["success"] for e in eps])),
            "success_after_a_failure": float(np.mean([e["success"] for e in with_failure])) if with_failure else None,
            "episodes_with_a_failure": len(with_failure),
            "steps": {phase: dict(c) for phase, c in kinds.items()},
        }
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--rate", type=float, default=0.3, help="injected failure rate of grasps and placements")
    p.add_argument("--episodes", type=int, default=250, help="per task")
    p.add_argument("--backend", default="symbolic")
    p.add_argument("--traces", type=int, default=0, help="print the macro-actions of this many failed episodes per task")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    results = {}
    for ckpt in args.checkpoints:
        results[ckpt] = r = measure(ckpt, args.backend, args.rate, args.episodes, args.traces)
        for name, t in r.items():
            share = {phase: {k: round(v / max(1, sum(c.values())), 3) for k, v in sorted(c.items())}
                     for phase, c in t["steps"].items()}
            print(f"{ckpt} {name}: success {t['success']:.1%}, with a failure {t['success_after_a_failure'] or 0:.1%} "
                  f"({t['episodes_with_a_failure']} episodes); steps before the first failure {share['before']}, "
                  f"after {share['after']}", flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
