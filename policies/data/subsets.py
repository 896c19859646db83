"""Subsets of a training dataset for the settings with headroom (``dthrl reproduce``): held-out
goals and low data.

Held-out goals (``GOAL_SPLITS``): of the 6 stacking orders, ``HELD_OUT_STACK_ORDERS`` (2 of them)
are never commanded in the training data; of the sorting goals (which cube goes into which slot,
the cubes without a matching container "any"), every third in sorted order is held out. An
episode belongs to the split of the goal it was commanded (hindsight relabelling may still turn a
failed episode's end into a held-out configuration: that is the data's, not an oracle's).
Evaluation on held-out goals uses the episode seeds whose sampled goal is held out
(``policies.evaluation.runner.episode_seeds``).
"""

from __future__ import annotations

import itertools
from functools import lru_cache
from typing import Optional, Sequence

import numpy as np

from policies.core import geometry as g
from policies.core.tasks import TASK_NAMES, EpisodeConfig, get_task, goal_of
from policies.data.dataset import MacroEpisode, load_dataset, write_dataset

GOAL_SPLITS = ("seen", "held_out")
HELD_OUT_STACK_ORDERS = ((0, 2, 1), (2, 1, 0))
"""Stacking orders (cube indices, bottom first) that the held-out-goal setting trains without."""
HELD_OUT_SORT_EVERY = 3
"""Every third sorting goal (in sorted order) is held out."""


def _goal(task: str, slots=(0, 0, 0), order=None) -> tuple[int, ...]:
    zeros = np.zeros((g.NUM_CUBES, 3))
    config = EpisodeConfig(task, zeros, np.zeros(g.NUM_CUBES), np.asarray(slots, np.int64),
                           None if order is None else np.asarray(order, np.int64))
    return tuple(int(c) for c in get_task(task).goal_supports(config))


@lru_cache(maxsize=None)
def all_goals(task: str) -> tuple[tuple[int, ...], ...]:
    """Every goal the task samples (support code per cube), sorted."""
    if get_task(task).has_containers:
        types = range(1, g.NUM_CONTAINER_TYPES)
        goals = {_goal(task, slots) for slots in itertools.permutations(types, g.NUM_SLOTS)}
    else:
        goals = {_goal(task, order=order) for order in itertools.permutations(range(g.NUM_CUBES))}
    return tuple(sorted(goals))


@lru_cache(maxsize=None)
def held_out_goals(task: str) -> frozenset:
    if get_task(task).has_containers:
        return frozenset(goal for i, goal in enumerate(all_goals(task)) if i % HELD_OUT_SORT_EVERY == HELD_OUT_SORT_EVERY - 1)
    return frozenset(_goal(task, order=order) for order in HELD_OUT_STACK_ORDERS)


def goal_split(task: str, goal_supports: Sequence[int]) -> str:
    """"held_out" or "seen": the split of a goal (support code per cube)."""
    return "held_out" if tuple(int(c) for c in goal_supports) in held_out_goals(task) else "seen"


def episode_goal_split(ep: MacroEpisode) -> str:
    """The split of the goal ``ep`` was commanded (its first state's goal, either layout). The
    held-out goals are 3-cube scenes' goals: an episode of another size is "seen"."""
    if ep.num_cubes != g.NUM_CUBES:
        return "seen"
    return goal_split(ep.task, goal_of(ep.states[0]))


def check_split(goals: Optional[str]) -> None:
    if goals is not None and goals not in GOAL_SPLITS:
        raise ValueError(f"goals must be one of {', '.join(GOAL_SPLITS)} (or None: all), got {goals!r}")


def subset_episodes(episodes: Sequence[MacroEpisode], per_task: Optional[int] = None,
                    goals: Optional[str] = None) -> list[MacroEpisode]:
    """The episodes whose commanded goal is in split ``goals`` (None: all), then the first
    ``per_task`` of each task in the dataset's order (None: all). Collections draw each
    episode's quality in a seeded random order, so a prefix keeps the mix up to rounding."""
    check_split(goals)
    if per_task is not None and per_task <= 0:
        raise ValueError(f"per_task must be positive, got {per_task}")
    kept, counts = [], dict.fromkeys(TASK_NAMES, 0)
    for ep in episodes:
        if goals is not None and episode_goal_split(ep) != goals:
            continue
        if per_task is not None and counts[ep.task] >= per_task:
            continue
        counts[ep.task] += 1
        kept.append(ep)
    return kept


def write_subset(source: str, out: str, per_task: Optional[int] = None, goals: Optional[str] = None) -> int:
    """Write the subset (``subset_episodes``) of the dataset ``source`` to ``out``; returns its size."""
    dataset = load_dataset(source)
    kept = subset_episodes(dataset.episodes(), per_task, goals)
    if not kept:
        raise ValueError(f"{source}: no episode left in the subset (per_task={per_task}, goals={goals})")
    write_dataset(out, kept, sources=list(dataset.sources))
    return len(kept)
