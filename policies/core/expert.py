"""The expert: the optimal symbolic plan, executed through the primitives, replanned every step.

Before each macro-action the expert reads the live abstract state, finds the shortest plan to the
goal (``TaskSpec.optimal_plan``) and takes its first action, so a failed primitive is recovered
from rather than followed blindly. Without failures its episodes are exactly optimal.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Iterable, Optional

import gymnasium as gym
import numpy as np

from policies.core.executor import Workers, executor_of
from policies.core.tasks import TaskSpec, get_task


class SymbolicExpert:
    """Optimal macro-level policy from the abstract state."""

    def __init__(self, task: TaskSpec):
        self.task = task

    def act(self, state: np.ndarray) -> Optional[int]:
        """The next macro-action index, or None when the goal is reached or unreachable."""
        plan = self.task.optimal_plan(state)
        return plan[0] if plan else None


@dataclass
class EpisodeRecord:
    seed: int
    success: bool
    macro_steps: int
    optimal_steps: Optional[int]
    low_level_steps: int
    actions: list[int]
    durations: list[int]
    failure: Optional[str] = None
    """Why the episode failed (None on success)."""
    primitive_failures: list[str] = field(default_factory=list)
    """``"macro_action: reason"`` per failed primitive; ``" (injected)"`` ends the reason of an injected one."""
    disturbances: list[str] = field(default_factory=list)
    """``"macro_action: n"`` per primitive that moved ``n`` cubes it should not have (rearrangement only)."""
    hidden_misplaced: int = 0
    """Cubes the camera did not see at the end that were off their goal (rearrangement only)."""


def run_expert_episode(env: gym.Env, seed: int) -> EpisodeRecord:
    """One expert episode in a hierarchical env (``DTHRL-*-v0``)."""
    task = env.unwrapped.task
    obs, info = env.reset(seed=seed)
    record = EpisodeRecord(seed, False, 0, info["optimal_plan_length"], 0, [], [])
    while True:
        plan = task.optimal_plan(obs)  # what SymbolicExpert.act reads; the whole plan tells why it is empty
        if not plan:
            if plan is None:
                record.failure = "goal unreachable from the current scene"
            else:
                record.failure = "symbolic goal reached but the simulator reports no success"
            break
        action = plan[0]
        obs, reward, terminated, truncated, info = env.step(action)
        record.actions.append(action)
        record.durations.append(info["duration"])
        record.macro_steps += 1
        record.low_level_steps += info["duration"]
        if not info["primitive_success"]:
            record.primitive_failures.append(f"{info['macro_action']}: {info['failure_reason']}")
        if terminated:
            record.success = True
            break
        if truncated:
            record.failure = "macro-step limit reached"
            break
    return record


@dataclass
class ExpertReport:
    """Summary of expert episodes (the keys of ``dthrl expert --json``)."""

    task: str
    backend: str
    episodes: int
    success_rate: float
    mean_macro_steps: Optional[float]
    """Mean macro-actions per successful episode."""
    mean_optimal_steps: float
    """Mean optimal plan length over all episodes (from each initial state)."""
    optimal_on_successes: Optional[float]
    """Fraction of successes that used exactly the optimal number of macro-actions."""
    mean_low_level_steps: Optional[float]
    episodes_per_second: float
    failures: dict[str, int]
    """Episode failure reasons and failed primitives ("<macro>: <reason>"), with counts."""

    def to_dict(self) -> dict:
        return asdict(self)


def summarize(task: str, backend: str, records: list[EpisodeRecord], seconds: float) -> ExpertReport:
    wins = [r for r in records if r.success]
    failures = Counter()
    for r in records:
        if r.failure:
            failures[f"episode: {r.failure}"] += 1
        failures.update(r.primitive_failures)
    opt = [r.optimal_steps for r in records if r.optimal_steps is not None]
    return ExpertReport(
        task=task,
        backend=backend,
        episodes=len(records),
        success_rate=len(wins) / max(1, len(records)),
        mean_macro_steps=float(np.mean([r.macro_steps for r in wins])) if wins else None,
        mean_optimal_steps=float(np.mean(opt)) if opt else float("nan"),
        optimal_on_successes=float(np.mean([r.macro_steps == r.optimal_steps for r in wins])) if wins else None,
        mean_low_level_steps=float(np.mean([r.low_level_steps for r in wins])) if wins else None,
        episodes_per_second=len(records) / max(seconds, 1e-9),
        failures=dict(failures.most_common()),
    )


_WORKER: dict = {}


def _init_expert_worker(gym_id: str, backend: str, env_kwargs: dict) -> None:
    _close_expert_worker()
    _WORKER["env"] = gym.make(gym_id, backend=backend, disable_env_checker=True, **env_kwargs)


def _expert_episode(seed: int) -> EpisodeRecord:
    return run_expert_episode(_WORKER["env"], seed)


def _close_expert_worker() -> None:
    if "env" in _WORKER:
        _WORKER.pop("env").close()


def run_expert(
    task: str,
    backend: str = "maniskill",
    episodes: int = 10,
    seed: int = 0,
    progress: bool = True,
    seeds: Optional[Iterable[int]] = None,
    workers: Workers = 1,
    **env_kwargs,
) -> tuple[ExpertReport, list[EpisodeRecord]]:
    """Run the expert on ``episodes`` consecutive seeds starting at ``seed``, on ``workers`` (a
    process count or an :class:`~policies.core.executor.Executor`; the same records whatever
    runs them: an episode is a function of its seed); ``env_kwargs`` go to the env's controller
    (e.g. ``approach``, ``perception``)."""
    from tqdm import tqdm

    spec = get_task(task)
    seeds = list(seeds) if seeds is not None else list(range(seed, seed + episodes))
    records = []
    bar = tqdm(total=len(seeds), desc=f"expert {task}/{backend}", unit="ep", disable=not progress, leave=False)
    start = time.perf_counter()
    try:
        for r in executor_of(workers).map(_init_expert_worker, (spec.gym_id, backend, env_kwargs), _expert_episode,
                                          seeds, close=_close_expert_worker):
            records.append(r)
            bar.update()
            bar.set_postfix(success=f"{sum(x.success for x in records)}/{len(records)}")
    finally:
        bar.close()
    records.sort(key=lambda r: seeds.index(r.seed))
    return summarize(task, backend, records, time.perf_counter() - start), records
