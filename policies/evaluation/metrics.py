"""Evaluation metrics of a high-level policy, per task, over ``seeds`` runs of ``episodes``
episodes each, reported as mean ± std across runs:

- ``success_rate``: share of episodes the simulator reports successful.
- ``normalized_return``: the sparse return (1 on success) discounted per macro step,
  ``gamma ** (steps - optimal)`` on success and 0 otherwise, so 1.0 means "succeeded along a
  shortest plan" (gamma = ``RETURN_DISCOUNT``).
- ``mean_macro_steps``: macro-actions per successful episode; ``optimal_ratio``: their mean
  ratio to the episode's optimal plan length.
- ``normalized_score`` = 100 * success_rate * min(1, optimal / steps) averaged over episodes
  (0 for failures): success weighted by path efficiency, in [0, 100].
- ``looping_failures``: failed episodes that ended repeating an inapplicable macro-action (the
  last two steps the same action, neither ran a control step): a memoryless policy in a state it
  cannot leave. ``inapplicable_share``: share of all macro steps that were inapplicable.
- ``failed_primitives``: executed macro-actions whose primitive failed (physically or injected;
  an inapplicable one is not executed), ``injected_failures`` the injected ones among them;
  ``recovery_rate``: of the episodes with at least one failed primitive, the share that still
  succeeded (None without such episodes); ``disturbed_steps``: macro steps that moved a cube they
  should not have (the rearrangement family's ``info["disturbed"]``; 0 elsewhere);
  ``hidden_misplaced_episodes``: episodes that ended with a cube the camera did not see off its
  goal support (a hidden cube left wrong: the rearrangement family's ``info["hidden_misplaced"]``).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Optional

import numpy as np

RETURN_DISCOUNT = 0.9


@dataclass
class EpisodeOutcome:
    seed: int
    success: bool
    macro_steps: int
    optimal_steps: Optional[int]
    control_steps: int
    inapplicable_steps: int = 0
    """Macro steps that ran no control step (an inapplicable macro-action)."""
    ended_looping: bool = False
    """Failed, and the last two steps were the same inapplicable macro-action."""
    failed_primitives: int = 0
    """Executed macro-actions whose primitive failed, physically or injected."""
    injected_failures: int = 0
    disturbed_steps: int = 0
    """Macro steps that moved a cube they should not have (rearrangement family)."""
    hidden_misplaced: int = 0
    """Cubes the camera did not see at the episode's end that were off their goal (rearrangement family)."""


@dataclass
class TaskReport:
    """The keys of ``dthrl eval --json`` (one object per task)."""

    task: str
    backend: str
    episodes: int
    seeds: int
    success_rate_mean: float
    success_rate_std: float
    normalized_return: float
    normalized_return_std: float
    mean_macro_steps: Optional[float]
    mean_optimal_steps: Optional[float]
    optimal_ratio: Optional[float]
    normalized_score: float
    normalized_score_std: float
    episodes_per_second: float
    looping_failures: int = 0
    inapplicable_share: float = 0.0
    failed_primitives: int = 0
    injected_failures: int = 0
    recovery_rate: Optional[float] = None
    disturbed_steps: int = 0
    hidden_misplaced_episodes: int = 0
    runs: Optional[list] = field(default=None, repr=False, compare=False)
    """The episodes behind the figures (per run, its ``EpisodeOutcome``s), for the record store;
    not one of the JSON keys."""

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "runs"}


def _episode_return(o: EpisodeOutcome) -> float:
    if not o.success or o.optimal_steps is None:
        return 0.0
    return RETURN_DISCOUNT ** max(0, o.macro_steps - o.optimal_steps)


def episode_score(success: bool, optimal_steps: Optional[int], macro_steps: int) -> float:
    """One episode's normalised score: 100 * min(1, optimal / steps) on success, else 0."""
    if not success or optimal_steps is None:
        return 0.0
    return 100.0 * min(1.0, optimal_steps / max(1, macro_steps))


def _episode_score(o: EpisodeOutcome) -> float:
    return episode_score(o.success, o.optimal_steps, o.macro_steps)


def summarize_runs(task: str, backend: str, runs: list[list[EpisodeOutcome]], seconds: float) -> TaskReport:
    per_run = lambda f: np.array([np.mean([f(o) for o in run]) for run in runs])
    wins = [o for run in runs for o in run if o.success]
    success, ret, score = per_run(lambda o: float(o.success)), per_run(_episode_return), per_run(_episode_score)
    ratio = [o.macro_steps / o.optimal_steps for o in wins if o.optimal_steps]
    n = sum(len(r) for r in runs)
    episodes = [o for run in runs for o in run]
    hit = [o for o in episodes if o.failed_primitives]
    return TaskReport(
        task=task, backend=backend, episodes=n, seeds=len(runs),
        success_rate_mean=float(success.mean()), success_rate_std=float(success.std()),
        normalized_return=float(ret.mean()), normalized_return_std=float(ret.std()),
        mean_macro_steps=float(np.mean([o.macro_steps for o in wins])) if wins else None,
        mean_optimal_steps=float(np.mean([o.optimal_steps for o in wins if o.optimal_steps is not None])) if wins else None,
        optimal_ratio=float(np.mean(ratio)) if ratio else None,
        normalized_score=float(score.mean()), normalized_score_std=float(score.std()),
        episodes_per_second=n / max(seconds, 1e-9),
        looping_failures=sum(o.ended_looping for o in episodes),
        inapplicable_share=sum(o.inapplicable_steps for o in episodes) / max(1, sum(o.macro_steps for o in episodes)),
        failed_primitives=sum(o.failed_primitives for o in episodes),
        injected_failures=sum(o.injected_failures for o in episodes),
        recovery_rate=float(np.mean([o.success for o in hit])) if hit else None,
        disturbed_steps=sum(o.disturbed_steps for o in episodes),
        hidden_misplaced_episodes=sum(o.hidden_misplaced > 0 for o in episodes),
        runs=runs,
    )
