"""The discrete CQL comparison table of docs/baselines.md ("Discrete CQL"): each run folder's
checkpoint evaluated again on the same test scenes as ``dthrl eval`` (symbolic backend, one run of
``--episodes`` episodes from ``--seed``), per-episode successes kept, so that contenders pair scene
by scene. Prints per-seed success, the mean over training seeds with a Student-t interval over
seeds and a Wilson interval over the pooled episodes, and CQL minus each other contender per scene
(averaged over seeds) with a percentile-bootstrap interval over scenes.

    .venv/bin/python scripts/cql_comparison.py --runs runs/cql --contenders cql_a1 hac_lr1e-3 bc_1000 --skip-refused
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

from policies.evaluation.runner import evaluate_checkpoint
from policies.evaluation.stats import t_interval


def wilson(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The 95 % Wilson score interval of a binomial proportion (successes of n)."""
    p = successes / n
    centre, half = p + z * z / (2 * n), z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


def scene_successes(checkpoint: str, args) -> np.ndarray:
    """(episodes,) bool: success on each test scene, in seed order."""
    report = evaluate_checkpoint(checkpoint, args.task, "symbolic", episodes=args.episodes, seeds=1, base_seed=args.seed,
                                 progress=False, skip_refused=args.skip_refused)
    return np.array([o.success for o in report.runs[0]], bool)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", required=True, help="folder of run folders NAME_sSEED/ckpt.pt")
    p.add_argument("--contenders", nargs="+", required=True, help="run names; the first is compared with the others")
    p.add_argument("--training-seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--task", default="stack")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=3_000_000)
    p.add_argument("--skip-refused", action="store_true")
    args = p.parse_args(argv)
    # (contenders, training seeds, scenes) successes
    wins = np.stack([np.stack([scene_successes(os.path.join(args.runs, f"{name}_s{s}", "ckpt.pt"), args)
                               for s in args.training_seeds]) for name in args.contenders])
    rows = {}
    for name, w in zip(args.contenders, wins):
        per_seed = w.mean(1)
        interval = t_interval(per_seed)
        rows[name] = {"per_seed": per_seed.tolist(), "mean": interval.mean, "t95": [interval.low, interval.high],
                      "wilson95_pooled": list(wilson(int(w.sum()), w.size))}
    rng = np.random.default_rng(0)
    for name, w in zip(args.contenders[1:], wins[1:]):
        per_scene = wins[0].mean(0) - w.mean(0)  # (scenes,) CQL minus the other, averaged over training seeds
        boot = per_scene[rng.integers(len(per_scene), size=(10_000, len(per_scene)))].mean(1)
        seed_diff = t_interval(wins[0].mean(1) - w.mean(1))
        rows[f"{args.contenders[0]} - {name}"] = {
            "mean": float(per_scene.mean()), "scene_bootstrap95": np.percentile(boot, [2.5, 97.5]).tolist(),
            "seed_t95": [seed_diff.low, seed_diff.high]}
    print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
