"""Where a short ``dthrl expert`` command's wall time goes: the imports (ManiSkill, SAPIEN, torch and
the project), building the env (``gym.make`` and its first reset), the episodes, and the same episodes again on the warm
env; the start-up share is the part of the command's time that is not the warm episodes'. One
process, in-process like ``dthrl expert --workers 1``; one JSON line.

    PYTHONPATH=. OMP_NUM_THREADS=1 .venv/bin/python scripts/expert_startup.py --episodes 6
"""
import argparse
import json
import time

STARTED = time.perf_counter()  # before any import of the project (the interpreter's own start is not in it)


def measure(task: str, episodes: int) -> dict:
    """Seconds of each phase (see the module docstring) and the start-up share."""
    import gymnasium as gym

    import maniskill_dthrl.controller  # noqa: F401 (ManiSkill, SAPIEN, torch: imported here, not in the build)
    import policies  # noqa: F401 (registers the ids)
    from policies.core.expert import run_expert_episode
    from policies.core.tasks import get_task

    imported = time.perf_counter()
    env = gym.make(get_task(task).gym_id, backend="maniskill", disable_env_checker=True)
    env.reset(seed=0)
    built = time.perf_counter()
    for seed in range(episodes):
        run_expert_episode(env, seed)
    ran = time.perf_counter()
    for seed in range(episodes):
        run_expert_episode(env, seed)
    warm = time.perf_counter() - ran
    env.close()
    command = ran - STARTED  # what `dthrl expert --episodes N` does after the interpreter starts (time it for that)
    return {"task": task, "episodes": episodes, "imports_s": imported - STARTED, "build_s": built - imported,
            "episodes_s": ran - built, "warm_episodes_s": warm, "command_s": command,
            "startup_share": (command - warm) / command}


if __name__ == "__main__":
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="stack")
    p.add_argument("--episodes", type=int, default=6)
    args = p.parse_args()
    print(json.dumps(measure(args.task, args.episodes)))
