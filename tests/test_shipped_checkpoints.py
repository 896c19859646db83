"""The shipped checkpoints load (``torch.load(weights_only=True)``, strict state dicts) and act as
they did when ``tests/data/shipped_actions.json`` was written: the same macro-actions on fixed
seeds in the symbolic backend, and logits within ``LOGIT_TOLERANCE``. Also the parameter layout
(keys and shapes) and the seed-0 initialisation of each model the methods build, so a change of
the model code that renames a key or reorders the initialisation fails here, not in a user's
``load_state_dict``.

The reference was written with the models as they were before issue 48's simplification (the
seed plumbing of ``policies.models.layers``). Write it again only for a deliberate change of what
a shipped file does, and say so in the commit:

    PYTHONPATH=. .venv/bin/python tests/test_shipped_checkpoints.py
"""

from __future__ import annotations

import hashlib
import json
import os
from typing import Any, Callable, Optional

import numpy as np
import pytest
import torch

REFERENCE = os.path.join(os.path.dirname(__file__), "data", "shipped_actions.json")
DECIMALS = 5
"""Logits and approach actions are stored rounded to this many decimals."""
LOGIT_TOLERANCE = 1e-5
"""Largest |recomputed - stored| allowed for a logit or an approach action, the recomputed value
unrounded: the stored value's rounding (at most 0.5e-5) plus float reordering across torch thread
counts and CPUs (the shipped models' logits move by up to 2e-6 between 1 and 2 threads). Rounding
the recomputed value too would fail a logit that moved by 1e-7 across a rounding boundary."""

FAILING = 0.3
"""Probability that an applicable primitive fails, in the episodes that have failures."""

EPISODES: dict[str, list[tuple[str, int, float, list[int]]]] = {
    "default": [("stack", 3, 0.0, [0, 1, 2]), ("sort", 3, 0.0, [0, 1, 2]), ("stack", 3, FAILING, [3, 4]),
                ("sort", 3, FAILING, [3, 4])],
    "objects": [("stack", 3, 0.0, [0, 1]), ("sort", 3, 0.0, [0, 1]), ("stack", 5, 0.0, [0, 1]),
                ("stack", 4, FAILING, [3, 4])],
}
"""Per shipped policy (``SHIPPED_POLICIES`` name): (task, cubes, failure probability of every
primitive, simulator seeds) of its episodes."""

APPROACH_INPUTS = 8
"""Fixed (TCP, target) pairs the shipped approach policy is run on."""


def _rounded(values: "torch.Tensor | np.ndarray", decimals: Optional[int]) -> list:
    """(A,) scores -> their values rounded to ``decimals`` (None: as they are; None for a score of
    -inf: a left-out action)."""
    return [(float(v) if decimals is None else round(float(v), decimals)) if np.isfinite(float(v)) else None
            for v in values]


def policy_episodes(name: str, decimals: Optional[int] = DECIMALS) -> list[dict[str, Any]]:
    """Per episode of ``EPISODES[name]``: its task, cubes and seed, the macro-actions the shipped
    policy chose (the scene's own indices), the scores it chose each from ((A,) per step, rounded
    to ``decimals``) and whether the episode succeeded. The policy is the one ``dthrl eval --backend symbolic
    --checkpoint NAME`` runs (``load_macro_policy``, ``run_policy_episode``)."""
    import gymnasium as gym

    from policies.checkpoints import policy_checkpoint
    from policies.core.tasks import get_task
    from policies.evaluation.runner import load_macro_policy, run_policy_episode
    from policies.models.policy import SkipRefused

    policy = load_macro_policy(policy_checkpoint(name))
    chooser = policy.policy if isinstance(policy, SkipRefused) else policy
    steps: list[tuple[int, list]] = []
    choose: Callable[[torch.Tensor], int] = chooser.choose

    def recording_choose(scores: torch.Tensor) -> int:
        action = choose(scores)
        steps.append((action, _rounded(scores, decimals)))
        return action

    chooser.choose = recording_choose
    out = []
    for task, cubes, failing, seeds in EPISODES[name]:
        failures = {p: failing for p in ("pick", "place_on", "place_in", "put_down")} if failing else None
        env = gym.make(get_task(task).gym_id, backend="symbolic", num_cubes=cubes, failure_probs=failures,
                       disable_env_checker=True)
        try:
            for seed in seeds:
                steps.clear()
                outcome = run_policy_episode(env, policy, seed)
                out.append({"task": task, "cubes": cubes, "failing": failing, "seed": seed, "success": outcome.success,
                            "actions": [a for a, _ in steps], "scores": [s for _, s in steps]})
        finally:
            env.close()
    return out


def approach_actions(decimals: Optional[int] = DECIMALS) -> list[list[float]]:
    """(APPROACH_INPUTS, 4) actions of the shipped approach policy for fixed (TCP, target) pairs
    (drawn from ``np.random.default_rng(0)``), rounded to ``decimals`` (None: as they are)."""
    from policies.primitives.approach import ApproachPolicy, approach_observation, sample_target

    rng = np.random.default_rng(0)
    policy = ApproachPolicy()
    obs = np.stack([approach_observation(sample_target(rng), sample_target(rng)) for _ in range(APPROACH_INPUTS)])
    return [_rounded(row, decimals) for row in policy.predict(obs)]


def _models() -> dict[str, Callable[[], torch.nn.Module]]:
    """The networks the methods build, by name: each MTGC-DT variant, the object-centric MTGC-DT
    and the MLPs of BC and HAC, at their default sizes."""
    from policies.models.mlp import state_mlp
    from policies.models.mtgc_dt import MTGCDT, VARIANTS, ModelConfig
    from policies.models.object_dt import ObjectDT, ObjectModelConfig

    models: dict[str, Callable[[], torch.nn.Module]] = {
        f"mtgc_dt_{v}": (lambda v=v: MTGCDT(ModelConfig(v, rtg_sees_goal=v == "rtg"))) for v in VARIANTS}
    models["object_dt"] = lambda: ObjectDT(ObjectModelConfig())
    models["mlp_dropout"] = lambda: state_mlp(256, 2, dropout=0.1)
    models["mlp_normalized"] = lambda: state_mlp(256, 2, normalized=True)
    return models


def model_layout(build: Callable[[], torch.nn.Module]) -> dict[str, str]:
    """SHA-256 of a model's state-dict layout (one "key shape" line per entry, in order) and of
    its parameters' bytes when built right after ``torch.manual_seed(0)``."""
    torch.manual_seed(0)
    state = build().state_dict()
    layout = "\n".join(f"{k} {tuple(v.shape)}" for k, v in state.items())
    weights = hashlib.sha256()
    for v in state.values():
        weights.update(v.detach().contiguous().numpy().tobytes())
    return {"keys": len(state), "layout_sha256": hashlib.sha256(layout.encode()).hexdigest(),
            "init_sha256": weights.hexdigest()}


def compute_reference() -> dict[str, Any]:
    """Everything the reference file holds, computed with the code as it is now."""
    return {"policies": {name: policy_episodes(name) for name in EPISODES}, "approach": approach_actions(),
            "models": {name: model_layout(build) for name, build in _models().items()}}


@pytest.fixture(scope="module")
def reference() -> dict[str, Any]:
    with open(REFERENCE) as f:
        return json.load(f)


def _largest_difference(new: list, old: list) -> float:
    """max |new - old| over two equally long lists of scores (None for -inf on both sides)."""
    assert [v is None for v in new] == [v is None for v in old], "a different set of left-out actions"
    return max((abs(a - b) for a, b in zip(new, old) if a is not None), default=0.0)


@pytest.mark.parametrize("name", sorted(EPISODES))
def test_a_shipped_policy_acts_as_recorded(name, reference):
    from policies.checkpoints import SHIPPED_POLICIES, load_weights_only, policy_checkpoint

    assert name in SHIPPED_POLICIES
    load_weights_only(policy_checkpoint(name))  # plain data: the file itself loads weights-only
    episodes, recorded = policy_episodes(name, decimals=None), reference["policies"][name]
    def key(e: dict) -> tuple:
        return e["task"], e["cubes"], e["failing"], e["seed"]

    assert [key(e) for e in episodes] == [key(e) for e in recorded]
    for new, old in zip(episodes, recorded):
        where = f"{name} {new['task']} {new['cubes']} cubes, failing {new['failing']}, seed {new['seed']}"
        assert new["actions"] == old["actions"], where
        assert new["success"] == old["success"], where
        assert len(new["scores"]) == len(old["scores"]) == len(new["actions"]), where
        for t, (a, b) in enumerate(zip(new["scores"], old["scores"])):
            assert len(a) == len(b), f"{where} step {t}"
            assert _largest_difference(a, b) <= LOGIT_TOLERANCE, f"{where} step {t}"


def test_the_reference_episodes_are_not_trivial(reference):
    """The recorded episodes exercise the policies: at least 30 decisions per policy, among more
    than 5 distinct actions, episodes with failed primitives among them (a history longer than the
    plan) and successes (a reference of empty or one-action episodes would let any model pass)."""
    assert set(reference["policies"]) == set(EPISODES)
    for name, episodes in reference["policies"].items():
        assert sum(len(e["actions"]) for e in episodes) >= 30, name
        assert len({a for e in episodes for a in e["actions"]}) > 5, name
        assert max(len(e["actions"]) for e in episodes if e["failing"]) > 8, name
        assert any(e["success"] for e in episodes), name


def test_the_shipped_approach_policy_acts_as_recorded(reference):
    new, old = np.array(approach_actions(decimals=None)), np.array(reference["approach"])
    assert new.shape == old.shape == (APPROACH_INPUTS, 4)
    assert np.abs(new - old).max() <= LOGIT_TOLERANCE


@pytest.mark.parametrize("name", sorted(_models()))
def test_a_model_keeps_its_state_dict_layout_and_initialisation(name, reference):
    assert model_layout(_models()[name]) == reference["models"][name]


def test_a_changed_action_or_logit_fails_the_comparison():
    """The comparison's own check: one logit moved by twice the tolerance is caught."""
    scores = [1.0, None, -2.5]
    assert _largest_difference(scores, scores) == 0.0
    assert _largest_difference([1.0, None, -2.5 + 2 * LOGIT_TOLERANCE], scores) > LOGIT_TOLERANCE
    with pytest.raises(AssertionError):
        _largest_difference([1.0, 0.0, -2.5], scores)


if __name__ == "__main__":
    os.makedirs(os.path.dirname(REFERENCE), exist_ok=True)
    with open(REFERENCE, "w") as f:
        json.dump(compute_reference(), f, separators=(",", ":"))
        f.write("\n")
    print(f"wrote {REFERENCE} ({os.path.getsize(REFERENCE)} bytes)")
