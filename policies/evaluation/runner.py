"""Running a high-level policy in either simulator (``dthrl eval``): episodes, seeds, worker
processes, learning-curve evaluations. Run k, episode i uses simulator seed ``base + 1000 k + i``
(with a goal split, the i-th seed from ``base + 1000 k`` on whose goal is in the split:
``episode_seeds``); the metrics are ``policies.evaluation.metrics``'.
"""

from __future__ import annotations

import os
import time
from typing import Optional

import numpy as np
import torch

from policies.core.executor import Workers, executor_of, one_torch_thread
from policies.core.geometry import NUM_CUBES
from policies.evaluation.metrics import EpisodeOutcome, TaskReport, summarize_runs
from policies.methods import load_policy
from policies.models.policy import (
    MacroPolicy,
    SkipRefused,
    greedy_policy,
    readable_cubes,
    readable_layout,
    with_temperature,
)

REARRANGE = "rearrange"
"""The rearrangement family's task name (``DTHRL-Rearrange-v0``; its own scene kwargs:
``num_cubes``, ``num_places``, ``state``, ``perception``)."""


def gym_id_of(task: str) -> str:
    """The registered id of ``task`` (stack, sort or rearrange)."""
    if task == REARRANGE:
        from policies.core.rearrange import RearrangeTask

        return RearrangeTask.gym_id
    from policies.core.tasks import get_task

    return get_task(task).gym_id


def episode_seeds(task: str, seeds: int, episodes: int, base_seed: int, goals: Optional[str] = None) -> list[list[int]]:
    """Per run k, its ``episodes`` simulator seeds: ``base + 1000 k + i``, or with ``goals``
    ("seen" | "held_out", ``policies.data.subsets``) the first ``episodes`` seeds from
    ``base + 1000 k`` on whose sampled goal lies in that split (read in the symbolic backend,
    which samples every seed's scene as the simulators do)."""
    if goals is None:
        return [[base_seed + 1000 * k + i for i in range(episodes)] for k in range(seeds)]
    if task == REARRANGE:
        raise ValueError("goal splits (--goals) are defined for stack and sort, not rearrange")
    from policies.core.controller import make_controller
    from policies.core.state import decode_state
    from policies.data.subsets import check_split, goal_split

    check_split(goals)
    if episodes > 1000:
        raise ValueError("at most 1000 episodes per run with a goal split")
    model = make_controller("symbolic", task)
    out = []
    for k in range(seeds):
        run, seed = [], base_seed + 1000 * k
        while len(run) < episodes:
            if goal_split(task, decode_state(model.reset(seed=seed)).goal_supports) == goals:
                run.append(seed)
            seed += 1
        out.append(run)
    return out


def run_policy_episode(env, policy: MacroPolicy, seed: int) -> EpisodeOutcome:
    obs, info = env.reset(seed=seed)
    policy.reset()
    if hasattr(policy, "seed_episode"):
        policy.seed_episode(seed)
    steps = control = inapplicable = failed = injected = disturbed = 0
    last: tuple = ()
    while True:
        action = policy.act(obs)
        obs, reward, terminated, truncated, step_info = env.step(action)
        steps += 1
        control += step_info["duration"]
        wasted = step_info["duration"] == 0
        inapplicable += wasted
        looping = wasted and last == (action, True)
        last = (action, wasted)
        was_injected = bool(step_info.get("injected", False))  # only the rearrangement family says
        failed += (not step_info["primitive_success"]) and (not wasted or was_injected)
        injected += was_injected
        disturbed += bool(step_info.get("disturbed"))
        if terminated or truncated:
            return EpisodeOutcome(seed, bool(terminated and step_info["success"]), steps, info["optimal_plan_length"],
                                  control, inapplicable, looping and not terminated, failed, injected, disturbed,
                                  int(step_info.get("hidden_misplaced", 0)))


def evaluate_policy(
    policy: MacroPolicy,
    task: str,
    backend: str = "maniskill",
    episodes: int = 5,
    seeds: int = 40,
    base_seed: int = 100_000,
    progress: bool = True,
    env=None,
    controller_kwargs: Optional[dict] = None,
    goals: Optional[str] = None,
) -> TaskReport:
    """Evaluate ``policy`` on ``task`` in ``backend``: ``seeds`` runs of ``episodes`` episodes
    (``episode_seeds``; ``goals``: only goals of that split).
    ``controller_kwargs`` go to the primitive controller (e.g. ``approach``, ``perception``)."""
    import gymnasium as gym
    from tqdm import tqdm

    check_readable(policy, (controller_kwargs or {}).get("num_cubes", NUM_CUBES), task=task)
    own_env = env is None
    if own_env:
        env = gym.make(gym_id_of(task), backend=backend, disable_env_checker=True, **(controller_kwargs or {}))
    runs: list[list[EpisodeOutcome]] = []
    start = time.perf_counter()
    bar = tqdm(total=episodes * seeds, desc=f"eval {task}/{backend}", unit="ep", disable=not progress, leave=False)
    try:
        for run_seeds in episode_seeds(task, seeds, episodes, base_seed, goals):
            run = []
            for seed in run_seeds:
                run.append(run_policy_episode(env, policy, seed))
                bar.update()
            runs.append(run)
            bar.set_postfix(success=f"{np.mean([o.success for r in runs for o in r]):.0%}", refresh=False)
    finally:
        bar.close()
        if own_env:
            env.close()
    return summarize_runs(task, backend, runs, time.perf_counter() - start)


class learning_curve_evaluator:
    """``train(evaluate_fn=...)``: success and mean macro steps per task after a few episodes
    (fixed seeds, so the curve compares like with like); keeps one env per task open."""

    def __init__(self, backend: str = "maniskill", episodes: int = 10, base_seed: int = 900_000, progress: bool = False):
        import gymnasium as gym

        from policies.core.tasks import TASKS

        self.backend, self.episodes, self.base_seed, self.progress = backend, episodes, base_seed, progress
        self.envs = {name: gym.make(spec.gym_id, backend=backend, disable_env_checker=True) for name, spec in TASKS.items()}

    def __call__(self, model: torch.nn.Module, step: int) -> dict:
        """``model``: an MTGC-DT, or a network from states to scores (HAC's critic), acted on greedily."""
        out = {}
        for name, env in self.envs.items():
            policy = greedy_policy(model)
            r = evaluate_policy(policy, name, self.backend,
                                episodes=self.episodes, seeds=1, base_seed=self.base_seed, progress=self.progress, env=env)
            out[f"{name}_success"] = r.success_rate_mean
            out[f"{name}_macro_steps"] = r.mean_macro_steps
            out[f"{name}_return"] = r.normalized_return
        return out

    def close(self) -> None:
        for env in self.envs.values():
            env.close()


def _other_sizes() -> str:
    """What reads scenes of any size: the shipped object-centric checkpoint where installed."""
    from policies.checkpoints import policy_checkpoint

    try:
        policy_checkpoint("objects")  # ValueError where this install lacks its file
        return "--checkpoint objects (the shipped object-centric MTGC-DT, 3 to 6 cubes)"
    except ValueError:
        return "an object-centric MTGC-DT (dthrl train --architecture objects on scenes of several sizes, docs/mtgc_dt.md)"


def check_readable(policy: MacroPolicy, num_cubes: int, checkpoint: str = "", task: str = "stack") -> None:
    """ValueError (one line) when ``policy`` cannot read scenes of ``num_cubes`` cubes of ``task``
    (a fixed-size model elsewhere than at its size; a model of another state layout than the
    task's: the rearrangement family's observation is its own), before any simulator starts: its
    scores over an unreadable state would be evaluated as if they meant something."""
    layout = readable_layout(policy)
    if (task == REARRANGE) != (layout == REARRANGE):
        what = checkpoint or "this policy"
        if task == REARRANGE:
            reads = ("the 6-token object layout (stacking and sorting, up to 6 cubes)" if layout == "objects"
                     else "the fixed 66-float 3-cube state")
            raise ValueError(f"{what} reads {reads}, not DTHRL-Rearrange-v0's observation (10 cube and 6 place tokens); "
                             "a fixed-size checkpoint cannot act in this task: use an object-centric MTGC-DT trained on "
                             "rearrange data (docs/rearrange.md, 'Learning in the family')")
        raise ValueError(f"{what} reads the rearrangement family's observation; it acts in --task rearrange only, not {task}")
    if task == REARRANGE:
        return
    readable = readable_cubes(policy)
    if readable is not None and readable != num_cubes:
        what = f"{checkpoint} is a fixed-size model" if checkpoint else "this policy is fixed-size"
        raise ValueError(f"{what}: it reads scenes of {readable} cubes, not {num_cubes}; for other sizes use "
                         f"{_other_sizes()}")


def load_macro_policy(checkpoint: str, temperature: float = 0.0, skip_refused: bool = False) -> MacroPolicy:
    """The policy of any checkpoint ``dthrl eval`` takes (any registered method), greedy or
    sampling at ``temperature``; ``skip_refused``: never choosing again an action refused in the
    same state (``SkipRefused``)."""
    policy = with_temperature(load_policy(checkpoint), temperature)
    return SkipRefused(policy) if skip_refused and not isinstance(policy, SkipRefused) else policy


# ---- a checkpoint, in parallel worker processes ------------------------------------------------

_WORKER: dict = {}


def _init_eval_worker(checkpoint: str, task: str, backend: str, controller_kwargs: dict, temperature: float,
                      skip_refused: bool = False) -> None:
    import gymnasium as gym

    _close_eval_worker()
    env = gym.make(gym_id_of(task), backend=backend, disable_env_checker=True, **controller_kwargs)
    _WORKER.update(policy=load_macro_policy(checkpoint, temperature, skip_refused), env=env)


def _eval_episode(job: tuple[int, int]) -> tuple[int, EpisodeOutcome]:
    run, seed = job
    return run, run_policy_episode(_WORKER["env"], _WORKER["policy"], seed)


def _close_eval_worker() -> None:
    if "env" in _WORKER:
        _WORKER.pop("env").close()


def evaluate_checkpoint(
    checkpoint: str,
    task: str,
    backend: str = "maniskill",
    episodes: int = 5,
    seeds: int = 40,
    base_seed: int = 100_000,
    workers: Workers = 1,
    progress: bool = True,
    controller_kwargs: Optional[dict] = None,
    temperature: float = 0.0,
    goals: Optional[str] = None,
    skip_refused: bool = False,
) -> TaskReport:
    """:func:`evaluate_policy` for a checkpoint file, on ``workers`` (a process count or an
    :class:`~policies.core.executor.Executor`; the same result whatever runs it: every episode
    is a function of its seed); actions greedy, or sampled at ``temperature``; ``goals``: only
    goals of that split; ``skip_refused``: ``SkipRefused``'s rule. Ray workers read the checkpoint
    from the same path: on a cluster it must lie on storage every node sees."""
    controller_kwargs = dict(controller_kwargs or {})
    from tqdm import tqdm

    executor = executor_of(workers)
    policy = load_macro_policy(checkpoint, temperature, skip_refused)
    check_readable(policy, controller_kwargs.get("num_cubes", NUM_CUBES), checkpoint, task)  # here, not in every worker
    if executor.in_process:
        with one_torch_thread():
            return evaluate_policy(policy, task, backend, episodes, seeds, base_seed, progress,
                                   controller_kwargs=controller_kwargs, goals=goals)
    jobs = [(k, seed) for k, run in enumerate(episode_seeds(task, seeds, episodes, base_seed, goals)) for seed in run]
    runs: list[list[EpisodeOutcome]] = [[] for _ in range(seeds)]
    start = time.perf_counter()
    bar = tqdm(total=len(jobs), desc=f"eval {task}/{backend}", unit="ep", disable=not progress, leave=False)
    try:
        for run, outcome in executor.map(_init_eval_worker, (os.path.abspath(checkpoint), task, backend, controller_kwargs, temperature,
                                                             skip_refused),
                                         _eval_episode, jobs, close=_close_eval_worker):
            runs[run].append(outcome)
            bar.update()
    finally:
        bar.close()
    for run in runs:
        run.sort(key=lambda o: o.seed)
    return summarize_runs(task, backend, runs, time.perf_counter() - start)
