"""Episodes of mixed quality, run through the hierarchical env with native recording on.

Behaviours (``policies.data.dataset.QUALITIES``):
- ``expert``: the optimal symbolic plan, replanned before every macro-action.
- ``suboptimal``: the same expert, but before each macro-action with probability
  ``detour_prob`` a uniformly random macro-action instead (a detour such as picking the wrong
  cube and putting it down elsewhere, or a wasted inapplicable action).
- ``random``: uniform random macro-actions until success or the task's macro-step limit.
``noise`` additionally replaces any chosen macro-action by a random one with that probability.
A trained policy acts instead through any object with ``choose`` (and optionally ``start(seed)``):
``policies.evaluation.rollouts.PolicyBehaviour`` (``dthrl collect --checkpoint``).

The macro-level annotation (``MacroEpisode``) is stored in every native file as a group ``macro``
(datasets ``states, actions, start_step, end_step, durations, rewards, primitive_success, goal``;
attrs ``task, task_id, quality, success, optimal_plan_length, seed, episode_config,
failure_reasons``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from policies.core.hier_env import HierarchicalEnv
from policies.data.dataset import QUALITIES, MacroEpisode


@dataclass(frozen=True)
class Behaviour:
    """How the macro-actions of an episode are chosen (see the module docstring)."""

    detour_prob: float = 0.3
    noise: float = 0.0

    def __post_init__(self):
        for name in ("detour_prob", "noise"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")

    def choose(self, quality: str, task, state: np.ndarray, rng: np.random.Generator) -> int:
        random_action = int(rng.integers(task.num_actions))
        if quality == "random":
            return random_action
        plan = task.optimal_plan(state)
        action = plan[0] if plan else random_action  # no plan: the scene left the symbolic model
        if quality == "suboptimal" and rng.random() < self.detour_prob:
            action = random_action
        if self.noise > 0 and rng.random() < self.noise:
            action = int(rng.integers(task.num_actions))
        return int(action)


@dataclass
class EpisodeJob:
    """One episode to record.

    Attributes:
        index: position in the output file.
        seed: the simulator episode seed.
        quality: behaviour label.
        actions: a fixed macro-action sequence to replay instead of a behaviour (conversion).
        episode_config: the scene to set up instead of sampling it from the seed.
        source: where a converted episode came from (file, episode, success).
    """

    index: int
    seed: int
    quality: str
    actions: Optional[list[int]] = None
    episode_config: Optional[dict] = None
    source: dict[str, Any] = field(default_factory=dict)


def check_quality_mix(episodes: int, expert_fraction: float, suboptimal_fraction: float, **rates: float) -> None:
    """One-line ``ValueError``s for a collection's mix: a positive episode count, the fractions and
    every other named rate (``rates``, e.g. ``failure_rate``) in [0, 1], the fractions summing to
    at most 1."""
    if episodes <= 0:
        raise ValueError(f"episodes must be positive, got {episodes}")
    for name, value in {"expert_fraction": expert_fraction, "suboptimal_fraction": suboptimal_fraction, **rates}.items():
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name.replace('_', '-')} must lie in [0, 1], got {value}")
    if expert_fraction + suboptimal_fraction > 1.0 + 1e-9:
        raise ValueError("expert-fraction + suboptimal-fraction exceed 1")


def quality_jobs(episodes: int, expert_fraction: float, suboptimal_fraction: float, seed: int) -> list[EpisodeJob]:
    """The jobs of a mixed-quality collection: round(fraction x episodes) ``expert`` and
    ``suboptimal`` episodes, the rest ``random``, in a random order seeded by ``seed``; job ``i``
    has simulator seed ``seed + i``. One rule for every collection (stack/sort and rearrangement)."""
    n_expert = int(round(expert_fraction * episodes))
    n_sub = min(int(round(suboptimal_fraction * episodes)), episodes - n_expert)
    labels = ["expert"] * n_expert + ["suboptimal"] * n_sub + ["random"] * (episodes - n_expert - n_sub)
    order = np.random.default_rng(seed).permutation(episodes)
    return [EpisodeJob(i, seed + i, labels[j]) for i, j in enumerate(order)]


@dataclass
class RecordedEpisode:
    """A finished episode: native arrays and metadata, and its macro-level annotation."""

    index: int
    native: dict
    native_meta: dict
    macro: MacroEpisode
    source: dict[str, Any] = field(default_factory=dict)


def run_episode(env: HierarchicalEnv, job: EpisodeJob, behaviour, rng_seed: Sequence[int]) -> RecordedEpisode:
    """Run ``job`` in ``env`` (made with ``record=True``) and return its recording (through the
    controller's :class:`~policies.core.recording.EpisodeRecorder`, whatever the backend); the
    macro-actions come from ``behaviour`` (a :class:`Behaviour`, or anything with its ``choose`` and an
    optional ``start(seed)``, e.g. ``policies.evaluation.rollouts.PolicyBehaviour``)."""
    if job.quality not in QUALITIES:
        raise ValueError(f"unknown quality {job.quality!r}; one of {QUALITIES}")
    rng = np.random.default_rng(list(rng_seed))
    options = {"episode_config": job.episode_config} if job.episode_config is not None else None
    obs, info = env.reset(seed=job.seed, options=options)
    if hasattr(behaviour, "start"):
        behaviour.start(job.seed)
    recorder = env.controller.recorder
    states, actions, starts, durations, rewards, prim_ok, reasons = [obs], [], [], [], [], [], []
    optimal = info["optimal_plan_length"]
    terminated = truncated = False
    script = list(job.actions) if job.actions is not None else None
    while not (terminated or truncated):
        if script is not None:
            if len(actions) == len(script):
                break
            action = int(script[len(actions)])
        else:
            action = behaviour.choose(job.quality, env.task, obs, rng)
        starts.append(recorder.num_steps)
        obs, reward, terminated, truncated, info = env.step(action)
        states.append(obs)
        actions.append(action)
        durations.append(info["duration"])
        rewards.append(reward)
        prim_ok.append(info["primitive_success"])
        reasons.append(info["failure_reason"] or "")
    if recorder.num_steps == 0:
        # Every macro-action was inapplicable (0 control steps). ManiSkill's and robomimic's
        # tools skip or break on empty trajectories: hold still for one step so there is one.
        env.controller.hold(1)
    native, meta = recorder.take(truncated_at_end=bool(truncated))
    config = env.controller.episode_config.to_dict()
    macro = MacroEpisode(
        task=env.task.name,
        task_id=env.task.task_id,
        states=np.stack(states).astype(np.float32),
        actions=np.array(actions, dtype=np.int64),
        durations=np.array(durations, dtype=np.int64),
        rewards=np.array(rewards, dtype=np.float32),
        primitive_success=np.array(prim_ok, dtype=bool),
        quality=job.quality,
        success=bool(terminated),
        optimal_plan_length=-1 if optimal is None else int(optimal),
        seed=int(job.seed),
        backend=env.backend,
        start_step=np.array(starts, dtype=np.int64),
        episode_config=config,
        failure_reasons=reasons,
    )
    source = dict(job.source)
    if "success" in source:  # a converted episode: did it end as it did in its source simulator?
        source["reproduced"] = bool(source["success"]) == macro.success
    return RecordedEpisode(job.index, native, meta, macro, source)


# ---- the annotation group ------------------------------------------------------------------


def write_macro_group(parent, macro: MacroEpisode, name: str = "macro") -> None:
    """Store ``macro`` as the group ``parent[name]`` (layout in the module docstring)."""
    grp = parent.create_group(name)
    grp["states"] = macro.states.astype(np.float32)
    grp["actions"] = macro.actions.astype(np.int64)
    start = macro.start_step if macro.start_step is not None else np.zeros(macro.length, dtype=np.int64)
    grp["start_step"] = start
    grp["end_step"] = start + macro.durations
    grp["durations"] = macro.durations.astype(np.int64)
    grp["rewards"] = macro.rewards.astype(np.float32)
    grp["primitive_success"] = macro.primitive_success.astype(bool)
    grp["goal"] = macro.goal.astype(np.float32)
    a = grp.attrs
    a["task"], a["task_id"], a["quality"] = macro.task, macro.task_id, macro.quality
    a["success"], a["optimal_plan_length"], a["seed"] = macro.success, macro.optimal_plan_length, macro.seed
    a["backend"] = macro.backend
    a["episode_config"] = json.dumps(macro.episode_config)
    a["failure_reasons"] = json.dumps(macro.failure_reasons)


def read_macro_group(grp) -> MacroEpisode:
    """The :class:`MacroEpisode` stored by :func:`write_macro_group`."""
    a = grp.attrs
    return MacroEpisode(
        task=str(a["task"]),
        task_id=int(a["task_id"]),
        states=grp["states"][:],
        actions=grp["actions"][:],
        durations=grp["durations"][:],
        rewards=grp["rewards"][:],
        primitive_success=grp["primitive_success"][:],
        quality=str(a["quality"]),
        success=bool(a["success"]),
        optimal_plan_length=int(a["optimal_plan_length"]),
        seed=int(a["seed"]),
        backend=str(a["backend"]),
        start_step=grp["start_step"][:],
        episode_config=json.loads(a["episode_config"]),
        failure_reasons=json.loads(a["failure_reasons"]),
        # the rearrangement demos' true observation beside the estimate (demos.rearrange), so a
        # dataset converted from them keeps it
        true_states=grp["true_states"][:] if "true_states" in grp else None,
    )
