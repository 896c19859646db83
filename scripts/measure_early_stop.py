"""The expert with ``early_stop`` off and on, side by side in one process (docs/tasks_and_primitives.md,
"Fewer control steps"): the same seeds, the two warm envs interleaved episode by episode, so the
ratio of their rates holds on a loaded machine. Per option: success, control steps per episode,
episodes/s, the primitive failures by primitive and, for the rearrangement family, the primitives
that disturbed other cubes (and how many cubes they moved).

    PYTHONPATH=. .venv/bin/python scripts/measure_early_stop.py --task stack --num-cubes 3 --episodes 200
    PYTHONPATH=. .venv/bin/python scripts/measure_early_stop.py --task rearrange --num-cubes 8 --episodes 50

``--task rearrange`` is ``DTHRL-Rearrange-v0`` with its defaults (the camera state: one frame of
the perception cameras per macro step) and its expert (``rearrange_expert.run_rearrange_episode``).
"""
import argparse
import collections
import json
import re
import time

OPTIONS = {"off": {"early_stop": False}, "on": {"early_stop": True}}
"""Env keyword arguments per option, both explicit (whatever the controllers' default is)."""


def measure(backend: str, task: str, num_cubes: int, episodes: int, seed: int, checkpoint=None) -> dict:
    """Per option ("off", "on"): episodes, successes, control steps, seconds, failures by primitive.

    ``checkpoint(result)``, if given, is called with the result so far after every 10th episode, so a
    long run cut short still leaves its completed episodes."""
    import gymnasium as gym

    if task == "rearrange":
        from policies.core.rearrange_expert import run_rearrange_episode as run_episode
        gym_id = "DTHRL-Rearrange-v0"
    else:
        from policies.core.expert import run_expert_episode as run_episode
        from policies.core.tasks import get_task
        gym_id = get_task(task, num_cubes).gym_id

    envs = {name: gym.make(gym_id, backend=backend, disable_env_checker=True, num_cubes=num_cubes, **kwargs)
            for name, kwargs in OPTIONS.items()}
    rows = {name: {"episodes": 0, "successes": 0, "control_steps": 0, "seconds": 0.0, "macro_steps": 0,
                   "failures": collections.Counter(), "episode_failures": collections.Counter(),
                   "disturbing_primitives": 0, "disturbed_cubes": 0} for name in envs}
    same_outcome = 0
    try:
        for env in envs.values():
            run_episode(env, 10**6)  # warm-up: imports, first scene, caches
        for s in range(seed, seed + episodes):
            outcome = {}
            for name, env in envs.items():
                start = time.perf_counter()
                record = run_episode(env, s)
                row = rows[name]
                row["seconds"] += time.perf_counter() - start
                row["episodes"] += 1
                row["successes"] += record.success
                row["control_steps"] += record.low_level_steps
                row["macro_steps"] += record.macro_steps
                # "pick(...): reason" -> the primitive's name
                row["failures"].update(re.match(r"[a-z_]+", f).group(0) for f in record.primitive_failures)
                # "place_on(2): 3" -> a primitive that moved 3 cubes it should not have
                row["disturbing_primitives"] += len(record.disturbances)
                row["disturbed_cubes"] += sum(int(d.rsplit(": ", 1)[1]) for d in record.disturbances)
                if record.failure:
                    row["episode_failures"][record.failure] += 1
                outcome[name] = (record.success, tuple(record.actions))
            same_outcome += outcome["off"] == outcome["on"]
            if checkpoint and (s - seed + 1) % 10 == 0:
                checkpoint(_result(backend, task, num_cubes, seed, s - seed + 1, same_outcome, rows))
    finally:
        for env in envs.values():
            env.close()
    return _result(backend, task, num_cubes, seed, episodes, same_outcome, rows)


def _result(backend, task, num_cubes, seed, episodes_done, same_outcome, rows) -> dict:
    """The JSON-ready result after ``episodes_done`` episodes per option (counters as plain dicts)."""
    plain = {name: {**row, "failures": dict(row["failures"]), "episode_failures": dict(row["episode_failures"])}
             for name, row in rows.items()}
    return {"backend": backend, "task": task, "num_cubes": num_cubes, "seeds": [seed, seed + episodes_done - 1],
            "same_actions_and_success": same_outcome, **plain}


def summary(result: dict) -> str:
    lines = [f"{result['backend']} {result['task']} N={result['num_cubes']}, seeds {result['seeds'][0]}-{result['seeds'][1]}:"]
    for name in OPTIONS:
        r = result[name]
        lines.append(f"  early_stop {name:3s}: success {100 * r['successes'] / r['episodes']:5.1f} %, "
                     f"{r['control_steps'] / r['episodes']:6.1f} control steps/episode, "
                     f"{r['episodes'] / r['seconds']:.3f} episodes/s, macro steps {r['macro_steps'] / r['episodes']:.2f}, "
                     f"primitive failures {r['failures'] or 'none'}, episode failures {r['episode_failures'] or 'none'}, "
                     f"disturbing primitives {r['disturbing_primitives']} ({r['disturbed_cubes']} cubes)")
    off, on = result["off"], result["on"]
    lines.append(f"  on/off: control steps x{on['control_steps'] / off['control_steps']:.3f}, "
                 f"episodes/s x{(on['episodes'] / on['seconds']) / (off['episodes'] / off['seconds']):.3f}; "
                 f"same actions and success in {result['same_actions_and_success']}/{off['episodes']} episodes")
    return "\n".join(lines)


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--backend", default="maniskill")
    p.add_argument("--task", default="stack", help="stack, sort or rearrange")
    p.add_argument("--num-cubes", type=int, default=3)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args()

    def write_json(result: dict) -> None:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)

    result = measure(args.backend, args.task, args.num_cubes, args.episodes, args.seed,
                     checkpoint=write_json if args.json else None)
    if args.json:
        write_json(result)
    print(summary(result), flush=True)
