"""A mixed-quality macro-level training dataset collected in the symbolic backend (no simulator):
``dthrl collect``'s mix (``demos.collect.CollectionSpec``: its quality labels and seeds, the
expert / suboptimal / random behaviours of ``demos.episodes.Behaviour``), run through the symbolic
model's gym env instead of a simulator, written with ``policies.data.dataset.write_dataset``.

    .venv/bin/python scripts/symbolic_dataset.py --task stack --episodes 300 --out runs/datasets/symbolic_stack.h5

The symbolic model records no native demo file (``dthrl collect`` refuses it), so this writes the
training dataset directly; the file format names a simulator for every episode, and these are
labelled ``maniskill`` (the scenes are ManiSkill's, seed for seed). For quick comparisons of the
offline methods on the same data (docs/baselines.md, "Discrete CQL").
"""

from __future__ import annotations

import argparse
import json

import gymnasium as gym
import numpy as np

import policies  # noqa: F401  (registers the env ids)
from demos.collect import CollectionSpec
from policies.core.tasks import get_task
from policies.data.dataset import MacroEpisode, write_dataset


def symbolic_episode(env, behaviour, quality: str, seed: int, rng: np.random.Generator) -> MacroEpisode:
    """One episode of ``behaviour`` (``quality``) in the symbolic ``env`` from the scene of ``seed``."""
    obs, info = env.reset(seed=seed)
    task = env.unwrapped.task
    optimal = info["optimal_plan_length"]
    states, actions, durations, rewards, ok = [obs], [], [], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = behaviour.choose(quality, task, obs, rng)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(obs)
        actions.append(action)
        durations.append(info["duration"])
        rewards.append(reward)
        ok.append(info["primitive_success"])
    return MacroEpisode(task.name, task.task_id, np.stack(states).astype(np.float32), np.array(actions, np.int64),
                        np.array(durations, np.int64), np.array(rewards, np.float32), np.array(ok, bool), quality,
                        bool(terminated), -1 if optimal is None else int(optimal), seed, "maniskill")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", choices=["stack", "sort"], default="stack")
    p.add_argument("--episodes", type=int, default=300)
    p.add_argument("--expert-fraction", type=float, default=CollectionSpec.expert_fraction)
    p.add_argument("--suboptimal-fraction", type=float, default=CollectionSpec.suboptimal_fraction)
    p.add_argument("--detour-prob", type=float, default=CollectionSpec.detour_prob)
    p.add_argument("--seed", type=int, default=0, help="first episode seed; episode i uses seed+i")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    spec = CollectionSpec(args.task, episodes=args.episodes, expert_fraction=args.expert_fraction,
                          suboptimal_fraction=args.suboptimal_fraction, detour_prob=args.detour_prob, seed=args.seed)
    env = gym.make(get_task(args.task).gym_id, backend="symbolic", disable_env_checker=True)
    episodes = [symbolic_episode(env, spec.behaviour, job.quality, job.seed, np.random.default_rng([args.seed, job.index]))
                for job in spec.jobs()]
    env.close()
    write_dataset(args.out, episodes)
    by_quality = {q: sum(ep.quality == q for ep in episodes) for q in ("expert", "suboptimal", "random")}
    print(json.dumps({"out": args.out, "episodes": len(episodes), "qualities": by_quality,
                      "success_rate": float(np.mean([ep.success for ep in episodes])),
                      "macro_steps": int(sum(ep.length for ep in episodes))}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
