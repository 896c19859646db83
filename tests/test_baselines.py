"""The flat behaviour-cloning baselines on a tiny hand-made dataset."""

import numpy as np
import pytest
import torch

from policies.dataset import MacroEpisode, load_dataset, write_dataset
from policies.state import STATE_DIM


def _episode(length, success, quality, seed, action=0):
    states = np.zeros((length + 1, STATE_DIM), np.float32)
    states[:, 0] = 1.0  # task one-hot: stack
    states[:, 2] = np.arange(length + 1)  # something that tells the steps apart
    actions = np.full(length, action, np.int64)
    rewards = np.zeros(length, np.float32)
    rewards[-1] = float(success)
    return MacroEpisode("stack", 0, states, actions, np.full(length, 40, np.int32), rewards, np.ones(length, bool),
                        quality, success, 4, seed, "maniskill")


@pytest.fixture
def tiny(tmp_path):
    eps = [_episode(4, True, "expert", 0, action=1), _episode(9, True, "suboptimal", 1, action=2),
           _episode(6, False, "random", 2, action=3), _episode(5, True, "suboptimal", 3, action=4)]
    path = str(tmp_path / "tiny.h5")
    write_dataset(path, eps)
    return path


def test_filtered_bc_keeps_the_best_episodes_by_return_then_length(tiny):
    from policies.bc import step_pairs, top_episodes

    d = load_dataset(tiny)
    assert top_episodes(d, 1.0).tolist() == [0, 1, 2, 3]
    assert top_episodes(d, 0.5).tolist() == [0, 3]  # the two shortest successes
    assert top_episodes(d, 0.75).tolist() == [0, 1, 3]  # a failure ranks below every success
    assert top_episodes(d, 0.01).tolist() == [0]
    states, actions = step_pairs(d, np.array([0, 3]))
    assert states.shape == (9, STATE_DIM) and actions.tolist() == [1] * 4 + [4] * 5


def test_bc_clones_the_data_and_plugs_into_the_evaluation(tiny, tmp_path):
    from policies.bc import BCConfig, train_bc
    from policies.evaluate import load_macro_policy

    r = train_bc(tiny, str(tmp_path / "bc"), BCConfig(filter_fraction=0.25, hidden=32, steps=200, batch_size=16, dropout=0.0),
                 progress=False)
    assert r["episodes_used"] == 1 and r["pairs"] == 4 and r["final_loss"] < 0.05
    policy = load_macro_policy(str(tmp_path / "bc" / "ckpt.pt"))
    policy.reset()
    state = np.zeros(STATE_DIM, np.float32)
    state[0], state[2] = 1.0, 2.0
    assert policy.act(state) == 1  # the only episode kept always picked macro-action 1
    with pytest.raises(ValueError):
        BCConfig(filter_fraction=0.0)
    torch.save({"something": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an MTGC-DT checkpoint"):
        load_macro_policy(str(tmp_path / "other.pt"))
