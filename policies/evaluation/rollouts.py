"""A trained policy's rollouts recorded as native demonstrations (``dthrl collect --checkpoint``):
the policy of any checkpoint acts where ``demos.collect`` lets the expert act, and the file is the
one ``collect`` writes. Here, above both, because it joins the demonstrations layer to the
methods' checkpoints (``demos`` does not import ``policies.methods``)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional

import numpy as np

from demos.collect import MIX_FIELDS, POLICY_QUALITY, CollectionSpec, CollectReport, record_jobs
from demos.episodes import EpisodeJob
from demos.native import NATIVE_SUFFIX
from policies.core.executor import Workers
from policies.evaluation.runner import check_readable, load_macro_policy
from policies.methods import get_method, load_checkpoint
from policies.methods.checkpoint import file_sha256

_POLICIES: dict = {}
"""This process's loaded policies, by (checkpoint, temperature)."""


@dataclass(frozen=True)
class PolicyBehaviour:
    """The policy of a checkpoint (any registered method: ``policies.methods``) as the actor of
    every episode, greedy or sampling at ``temperature`` and reseeded with each episode's seed as
    ``dthrl eval`` does, so an episode is a function of its seed. Loaded once per process (a
    worker loads it from the path)."""

    checkpoint: str
    temperature: float = 0.0

    def policy(self):
        key = (self.checkpoint, self.temperature)
        if key not in _POLICIES:
            _POLICIES[key] = load_macro_policy(self.checkpoint, self.temperature)
        return _POLICIES[key]

    def start(self, seed: int) -> None:
        """A new episode with simulator seed ``seed``."""
        policy = self.policy()
        policy.reset()
        if hasattr(policy, "seed_episode"):
            policy.seed_episode(seed)

    def choose(self, quality: str, task, state: np.ndarray, rng: np.random.Generator) -> int:
        return int(self.policy().act(state))


def collect_policy(checkpoint: str, spec: CollectionSpec, temperature: float = 0.0, out: Optional[str] = None,
                   workers: Workers = 1, resume: bool = False, overwrite: bool = False,
                   progress: bool = True) -> CollectReport:
    """Record ``spec.episodes`` rollouts of the policy of ``checkpoint`` (any registered method),
    greedy or sampling at ``temperature``, with ``spec``'s task, backend, seeds, control, failures
    and scene (its mix fields, ``MIX_FIELDS``, are not used) into the native file ``out`` (default
    ``runs/demos/<task>_<backend>_<method>.h5|.hdf5``): what ``collect`` writes for the expert,
    every episode labelled ``POLICY_QUALITY``."""
    ckpt = load_checkpoint(checkpoint)  # a clear error now, not in every worker
    method = get_method(ckpt["kind"])
    behaviour = PolicyBehaviour(os.path.abspath(checkpoint), float(temperature))
    check_readable(behaviour.policy(), spec.num_cubes, checkpoint)  # (policy(): refuses a temperature it cannot sample at)
    suffix = NATIVE_SUFFIX[spec.backend]
    out = out or os.path.join("runs", "demos", f"{spec.task}_{spec.backend}_{method.name}{suffix}")
    if not out.endswith(suffix):
        raise ValueError(f"{spec.backend} demo files end in {suffix}: got {out}")
    settings = {"kind": "collect_policy", **{k: v for k, v in spec.settings().items() if k not in MIX_FIELDS},
                "method": method.name, "checkpoint": os.path.basename(checkpoint),
                "checkpoint_sha256": file_sha256(checkpoint), "temperature": float(temperature)}
    jobs = [EpisodeJob(i, spec.seed + i, POLICY_QUALITY) for i in range(spec.episodes)]
    acting = "greedy" if temperature == 0 else f"sampling at temperature {temperature}"
    description = (f"{spec.episodes} {spec.task} episodes of the {method.label} policy {os.path.basename(checkpoint)} "
                   f"({acting}); seeds {spec.seed}..{spec.seed + spec.episodes - 1}"
                   + (f"; grasps and placements fail at {spec.failure_rate:.0%} (injected)" if spec.failure_rate else "")
                   + (f"; {spec.num_cubes} cubes" if spec.num_cubes != 3 else "")
                   + ("; starting in towers" if spec.initial_towers else ""))
    return record_jobs(spec.task, spec.backend, jobs, behaviour, spec.seed, out, settings, workers=workers,
                       resume=resume, overwrite=overwrite, progress=progress, description=description,
                       control=spec.control, failure_rate=spec.failure_rate, scene=spec.scene_kwargs())
