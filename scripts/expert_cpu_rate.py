"""The expert's control steps per CPU second of this process, lean and legacy inner loops,
stacking at 3 and 6 cubes, with the physics' share of that CPU time; in ManiSkill (the default) also
the shipped default's in-process ``dthrl eval`` episodes per CPU second and a reset's CPU time;
``--backend robosuite`` for robosuite's expert. One JSON line.

CPU time (``time.process_time``), not wall time: on a machine whose cores other jobs share, a
process waits for a core a varying part of the time, and wall-time rates from two runs are not
comparable; CPU time moves much less with the load (the contention of caches remains). Run it on
an older checkout for the figure before a change, as ``scripts/profile_expert.py``:

    PYTHONPATH=<checkout> OMP_NUM_THREADS=1 .venv/bin/python scripts/expert_cpu_rate.py --label L
    PYTHONPATH=<checkout> OMP_NUM_THREADS=1 .venv/bin/python scripts/expert_cpu_rate.py --backend robosuite --loops lean

Even CPU time moved by a quarter between runs at a load average of 6-9 on 2 cores; for a
before/after figure alternate the two checkouts many times with ``--loops lean --no-eval`` and
compare the medians.

The expert's primitives run with the full waits (``early_stop`` off, through ``DTHRL_EARLY_STOP=0``,
which a checkout from before the option ignores), so that the figures of any two checkouts count
the same control steps; set ``DTHRL_EARLY_STOP=1`` for the default's.
"""
import argparse
import json
import os
import time

os.environ.setdefault("DTHRL_EARLY_STOP", "0")  # policies.primitives.waypoints.EARLY_STOP_ENV (module docstring)

import gymnasium as gym
import mujoco
from mani_skill.envs.scene import ManiSkillScene

from policies.core.expert import run_expert_episode
from policies.core.tasks import get_task

SCENES = ((3, 10), (6, 5))  # (cubes, expert episodes per repeat)
REPEATS = 2
EVAL_EPISODES = 10
EVAL_BASE_SEED = 100_000  # dthrl bench's
RESETS = 20


class _PhysicsCpuClock:
    """CPU seconds spent in the physics while entered: ManiSkill's ``scene.step``, or for
    robosuite MuJoCo's ``mj_step1`` and ``mj_step2`` (both inner loops call them from the ``mujoco``
    module: the lean loop directly, robosuite's ``MjSim.step1``/``step2`` through it)."""

    def __init__(self, backend: str = "maniskill"):
        self.targets = [(ManiSkillScene, "step")] if backend == "maniskill" else [(mujoco, "mj_step1"), (mujoco, "mj_step2")]

    def __enter__(self):
        self.seconds, self._originals, clock = 0.0, [getattr(owner, name) for owner, name in self.targets], self

        def clocked(original):
            def step(*args):
                start = time.process_time()
                try:
                    return original(*args)
                finally:
                    clock.seconds += time.process_time() - start
            return step

        for (owner, name), original in zip(self.targets, self._originals):
            setattr(owner, name, clocked(original))
        return self

    def __exit__(self, *exc):
        for (owner, name), original in zip(self.targets, self._originals):
            setattr(owner, name, original)


def expert_rates(num_cubes: int, episodes: int, loops: tuple, backend: str = "maniskill") -> dict:
    """{"stack@N/loop": figures} of the expert on seeds 0..episodes-1, the loops interleaved."""
    size = {} if num_cubes == 3 else {"num_cubes": num_cubes}
    envs = {loop: gym.make(get_task("stack").gym_id, backend=backend, disable_env_checker=True, inner_loop=loop, **size)
            for loop in loops}
    totals = {loop: dict(cpu=0.0, physics=0.0, steps=0) for loop in envs}
    try:
        for env in envs.values():
            run_expert_episode(env, 10**6)  # warm-up
        for _ in range(REPEATS):
            for loop, env in envs.items():
                with _PhysicsCpuClock(backend) as clock:
                    start = time.process_time()
                    steps = sum(run_expert_episode(env, seed).low_level_steps for seed in range(episodes))
                    totals[loop]["cpu"] += time.process_time() - start
                totals[loop]["physics"] += clock.seconds
                totals[loop]["steps"] += steps
    finally:
        for env in envs.values():
            env.close()
    return {f"stack@{num_cubes}/{loop}": dict(steps_per_cpu_s=round(t["steps"] / t["cpu"]),
                                              physics_cpu_share=round(t["physics"] / t["cpu"], 3), control_steps=t["steps"])
            for loop, t in totals.items()}


def eval_rates() -> dict:
    """The shipped default's in-process evaluation (its env start included), per task."""
    from policies.checkpoints import policy_checkpoint
    from policies.evaluation.runner import evaluate_checkpoint

    checkpoint, out = policy_checkpoint("default"), {}
    for task in ("stack", "sort"):
        evaluate_checkpoint(checkpoint, task, "maniskill", episodes=1, seeds=1, base_seed=10**6, progress=False)
        start = time.process_time()
        report = evaluate_checkpoint(checkpoint, task, "maniskill", episodes=EVAL_EPISODES, seeds=1,
                                     base_seed=EVAL_BASE_SEED, workers=1, progress=False)
        out[f"eval/{task}"] = dict(episodes_per_cpu_s=round(EVAL_EPISODES / (time.process_time() - start), 3),
                                   success=report.success_rate_mean)
    return out


def reset_cpu_ms() -> float:
    """CPU milliseconds of an exact reset (the scene rebuilt) of a warm controller, over ``RESETS``."""
    env = gym.make(get_task("stack").gym_id, backend="maniskill", disable_env_checker=True)
    controller = env.unwrapped.controller
    controller.reset(seed=0)
    start = time.process_time()
    for seed in range(RESETS):
        controller.reset(seed=seed)
    env.close()
    return round((time.process_time() - start) / RESETS * 1000, 1)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--label", default="")
    parser.add_argument("--backend", choices=["maniskill", "robosuite"], default="maniskill")
    parser.add_argument("--loops", nargs="+", default=["legacy", "lean"], choices=["legacy", "lean"])
    parser.add_argument("--no-eval", action="store_true", help="leave out the shipped default's evaluation")
    args = parser.parse_args()
    result = {"label": args.label, "backend": args.backend, "load": round(os.getloadavg()[0], 2)}
    for n, episodes in SCENES:
        result.update(expert_rates(n, episodes, tuple(args.loops), args.backend))
    if args.backend == "maniskill":  # the evaluation and reset figures are ManiSkill's
        if not args.no_eval:
            result.update(eval_rates())
        result["reset_cpu_ms"] = reset_cpu_ms()
    print(json.dumps(result))
