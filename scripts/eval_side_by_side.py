"""One ``dthrl eval`` of a shipped policy, timed, with every episode's outcome, for a side-by-side
comparison of two checkouts (docs/tasks_and_primitives.md, "Fewer control steps": the issue's
``dthrl eval`` target against the code before the lean inner loop).

It uses only what both checkouts have (``evaluate_checkpoint``, ``TaskReport.runs``), so the same
file runs against either tree:

    PYTHONPATH=<checkout> .venv/bin/python scripts/eval_side_by_side.py --task stack --json out.json

One warm-up episode (a seed outside the evaluation's) is run first and left out of the timing, so
the figure is the steady rate (imports, the first scene build and the model load are not in it).
Success is paired by the caller: the same seeds give the same list of episodes in both files.
"""
import argparse
import json
import os
import time


def run(task: str, checkpoint: str, episodes: int, seeds: int, base_seed: int, early_stop) -> dict:
    """The evaluation's figures, its wall and CPU seconds (warm-up excluded) and per episode
    (seed, success, control steps)."""
    from policies.checkpoints import policy_checkpoint
    from policies.evaluation.runner import evaluate_checkpoint

    path = policy_checkpoint(checkpoint)
    kwargs = {} if early_stop is None else {"early_stop": early_stop}
    evaluate_checkpoint(path, task, episodes=1, seeds=1, base_seed=10**7, progress=False,
                        controller_kwargs=kwargs)  # warm-up, its own seed
    wall, cpu = time.perf_counter(), time.process_time()
    report = evaluate_checkpoint(path, task, episodes=episodes, seeds=seeds, base_seed=base_seed, progress=False,
                                 controller_kwargs=kwargs)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    outcomes = [(o.seed, bool(o.success), int(o.control_steps)) for r in report.runs for o in r]
    return {"tree": os.environ.get("PYTHONPATH", ""), "task": task, "checkpoint": checkpoint,
            "controller_kwargs": kwargs, "report": report.to_dict(), "wall_s": wall, "cpu_s": cpu,
            "episodes_per_wall_s": len(outcomes) / wall, "episodes_per_cpu_s": len(outcomes) / cpu,
            "outcomes": outcomes}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stack")
    p.add_argument("--checkpoint", default="default")
    p.add_argument("--episodes", type=int, default=5, help="per seed (the protocol's 5)")
    p.add_argument("--seeds", type=int, default=40, help="runs (the protocol's 40): 200 episodes in all")
    p.add_argument("--base-seed", type=int, default=100_000)
    p.add_argument("--early-stop", action=argparse.BooleanOptionalAction, default=None,
                   help="pass early_stop to the controller (default: not passed, the tree's own default)")
    p.add_argument("--json", metavar="PATH", required=True)
    args = p.parse_args()
    result = run(args.task, args.checkpoint, args.episodes, args.seeds, args.base_seed, args.early_stop)
    with open(args.json, "w") as f:
        json.dump(result, f)
    print(f"{result['tree']} {args.task}: success {result['report']['success_rate_mean']:.3f}, "
          f"{len(result['outcomes'])} episodes in {result['wall_s']:.1f} s wall, {result['cpu_s']:.1f} s CPU "
          f"({result['episodes_per_wall_s']:.3f} / {result['episodes_per_cpu_s']:.3f} episodes/s)", flush=True)
