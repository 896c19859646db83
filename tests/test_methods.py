"""The method registry: a new method is one module plus its registration, and then trains, saves,
loads and evaluates through the same commands as the built-in ones."""

import json
from dataclasses import dataclass

import numpy as np
import pytest
import torch

from policies.core.macro_actions import NUM_MACRO_ACTIONS
from policies.core.state import STATE_DIM
from policies.data.dataset import load_dataset
from policies.methods import get_method, load_policy, method_names
from policies.methods.checkpoint import file_sha256, load_checkpoint, make_checkpoint, save_checkpoint
from policies.methods.registry import Method, register, setting, unregister
from policies.models.policy import GreedyStatePolicy

# ---- a whole method in a few lines: always the dataset's most frequent macro-action --------------


@dataclass
class MajorityConfig:
    smoothing: float = setting(1.0, "added to every action's count")
    seed: int = 0


def _net(bias: torch.Tensor) -> torch.nn.Linear:
    net = torch.nn.Linear(STATE_DIM, NUM_MACRO_ACTIONS)
    with torch.no_grad():
        net.weight.zero_()
        net.bias.copy_(bias)
    return net


def train_majority(cfg, out, dataset=None, *, resume=False, progress=True, evaluate_fn=None, backend="maniskill"):
    counts = np.bincount(np.concatenate([ep.actions for ep in load_dataset(dataset).episodes()]),
                         minlength=NUM_MACRO_ACTIONS) + cfg.smoothing
    net = _net(torch.as_tensor(np.log(counts / counts.sum()), dtype=torch.float32))
    save_checkpoint(f"{out}/ckpt.pt", make_checkpoint("majority", cfg.__dict__, net.state_dict(), file_sha256(dataset)))
    return {"steps": 1, "final_loss": 0.0, "seconds": 0.0, "history": []}


def majority_policy(ckpt):
    net = _net(torch.zeros(NUM_MACRO_ACTIONS))
    net.load_state_dict(ckpt["model"])
    return GreedyStatePolicy(net)


@pytest.fixture
def majority():
    register(Method("majority", "Majority", MajorityConfig, train=train_majority, load_policy=majority_policy))
    yield get_method("majority")
    unregister("majority")


# -------------------------------------------------------------------------------------------------


def test_the_built_in_methods_are_registered():
    assert set(method_names()) >= {"mtgc_dt", "bc", "hac_offline", "hac_online", "cql"}
    assert not get_method("hac_online").needs_dataset
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        get_method("nope")
    with pytest.raises(ValueError, match="has no setting"):
        get_method("bc").config(hiden=3)


def test_cli_options_and_defaults_come_from_the_config_dataclass(capsys):
    from policies.cli import build_parser
    from policies.methods.mtgc_dt import TrainConfig

    args = build_parser(["train", "--method", "bc"]).parse_args(["train", "--method", "bc", "--out", "x", "--hidden", "8",
                                                                   "--relabel"])
    assert args.hidden == 8 and args.relabel is True and args.steps == get_method("bc").config().steps
    args = build_parser().parse_args(["train", "--out", "x", "--no-relabel"])
    assert args.method == "mtgc_dt" and args.relabel is False and args.pel_coef == TrainConfig().pel_coef
    with pytest.raises(SystemExit):  # validation from the field's check
        build_parser().parse_args(["train", "--out", "x", "--dropout", "2"])


def test_a_registered_method_trains_saves_loads_and_plugs_into_reproduce(majority, tiny_macro_dataset, tmp_path, capsys):
    from experiments import ResultsPlan, RunSpec, run_config
    from policies.cli import main

    assert "majority" in method_names()
    out = tmp_path / "run"
    assert main(["train", "--method", "majority", "--dataset", tiny_macro_dataset, "--out", str(out),
                 "--smoothing", "0.5", "--json", "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 1
    ckpt = load_checkpoint(str(out / "ckpt.pt"))
    assert ckpt["kind"] == "majority" and ckpt["config"] == {"smoothing": 0.5, "seed": 0}
    assert ckpt["dataset_sha256"] == file_sha256(tiny_macro_dataset)
    # the dataset's actions 1-4 appear 4, 9, 6 and 5 times: the policy always picks 2
    assert load_policy(str(out / "ckpt.pt")).act(np.zeros(STATE_DIM, np.float32)) == 2
    assert run_config(RunSpec("m", "maniskill", "majority"), ResultsPlan()) == MajorityConfig()
    assert majority.describe({"smoothing": 0.5, "seed": 0}) == "smoothing 0.5"


@pytest.mark.sim
def test_a_registered_method_is_evaluated_by_dthrl_eval(majority, tiny_macro_dataset, tmp_path, capsys):
    from policies.cli import main

    out = tmp_path / "run"
    assert main(["train", "--method", "majority", "--dataset", tiny_macro_dataset, "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(out / "ckpt.pt"), "--task", "stack", "--episodes", "1", "--seeds", "1",
                 "--json", "--no-progress"]) == 0
    report = json.loads(capsys.readouterr().out)
    # always place_on(red) from an empty hand: every step inapplicable, the episode runs to its limit
    assert report["episodes"] == 1 and report["success_rate_mean"] == 0.0
