"""A lone training run is a function of its seed, with dropout on: the same seed gives bitwise the
same weights, another seed other weights, and an MTGC-DT run stopped halfway and resumed ends
bitwise where the uninterrupted one ends. For the fixed and the object-centric MTGC-DT and the BC
MLP, on a small dataset of symbolic episodes (no simulator)."""

from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import rollout_episode

from policies.methods.bc import BCConfig, train_bc
from policies.methods.checkpoint import load_checkpoint
from policies.methods.mtgc_dt import TrainConfig, train

STEPS = 4
# no warm-up and a large learning rate, so that every step moves the weights
_DT = dict(embed_dim=16, layers=1, heads=2, set_layers=1, dropout=0.1, steps=STEPS, batch_size=6, warmup_steps=1,
           lr=1e-3, checkpoint_every=STEPS)
CONFIGS = {
    "fixed": TrainConfig(**_DT),
    "objects": TrainConfig(architecture="objects", **_DT),
    "bc": BCConfig(hidden=16, layers=2, dropout=0.1, steps=STEPS, batch_size=16),
}


def _symbolic_episode(task: str, seed: int, detour: int):
    """A 3-cube symbolic episode from the scene of ``seed``: ``detour`` applicable macro-actions
    drawn at random, then the optimal plan from where they left it."""
    from policies.core.symbolic_backend import SymbolicPrimitiveController
    from policies.core.tasks import get_task

    spec = get_task(task)
    controller = SymbolicPrimitiveController(spec)
    rng = np.random.default_rng(seed)
    states, actions = [controller.reset(seed=seed)], []
    for _ in range(detour):
        actions.append(int(rng.choice([a for a in range(spec.num_actions)
                                       if spec.inapplicable_reason(states[-1], a) is None])))
        controller.execute(actions[-1])
        states.append(controller.abstract_state())
    for a in spec.optimal_plan(states[-1]):
        actions.append(int(a))
        controller.execute(a)
        states.append(controller.abstract_state())
    return rollout_episode(task, spec, states, actions, seed, "random" if detour else "expert")


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> str:
    from policies.data.dataset import write_dataset

    path = str(tmp_path_factory.mktemp("data") / "symbolic.h5")
    write_dataset(path, [_symbolic_episode(task, seed, detour) for task in ("stack", "sort")
                         for seed, detour in ((1, 0), (2, 2), (3, 4))])
    return path


def _trained(name: str, seed: int, out, data: str, steps: int = STEPS, resume: bool = False) -> dict[str, torch.Tensor]:
    """The weights ``CONFIGS[name]`` with ``seed`` ends with after ``steps`` (a state dict)."""
    cfg = replace(CONFIGS[name], seed=seed, steps=steps)
    (train_bc if name == "bc" else train)(cfg, str(out), data, progress=False, **({"resume": True} if resume else {}))
    return load_checkpoint(str(out / "ckpt.pt"))["model"]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    assert a.keys() == b.keys()
    return all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_the_same_seed_gives_the_same_weights_and_another_seed_others(name, dataset, tmp_path):
    first = _trained(name, 0, tmp_path / "a", dataset)
    assert _same(first, _trained(name, 0, tmp_path / "b", dataset))
    assert not _same(first, _trained(name, 1, tmp_path / "c", dataset))
    assert not _same(first, _trained(name, 0, tmp_path / "d", dataset, steps=1))  # the steps move the weights


@pytest.mark.parametrize("name", ["fixed", "objects"])
def test_a_run_stopped_halfway_and_resumed_ends_where_the_uninterrupted_one_ends(name, dataset, tmp_path):
    whole = _trained(name, 0, tmp_path / "whole", dataset)
    _trained(name, 0, tmp_path / "parts", dataset, steps=STEPS // 2)
    assert _same(whole, _trained(name, 0, tmp_path / "parts", dataset, resume=True))
