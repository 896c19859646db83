"""Issue 51's freeze on tuning scenes: the table script decides by the rule design.json declares."""

import json
import os
import re
import shutil

import pytest
from conftest import load_script

ROOT = os.path.join(os.path.dirname(__file__), "..")
FREEZE = os.path.join(ROOT, "docs", "records", "long_horizon_freeze")


def _table():
    return load_script("long_horizon_freeze_table")


def _design() -> dict:
    with open(os.path.join(FREEZE, "design.json")) as f:
        return json.load(f)


def test_the_script_and_the_driver_follow_the_declared_design():
    table, design = _table(), _design()
    assert set(table.CONTENDERS) == set(design["contenders"])
    assert list(table.BUDGETS) == list(design["candidate_grid"]["candidates"])
    assert set(table.RULES) == set(design["decoding_options"])
    assert "none < skip_refused < mask" in design["selection"]["decoding"] and table.RULES == ("none", "skip_refused", "mask")
    assert "within 1 point" in design["selection"]["decoding"] and table.TIE_POINTS == 1.0
    with open(os.path.join(FREEZE, "freeze.sh")) as f:
        driver = f.read()
    encoder = design["shared_architecture"]["set_encoder"]
    shared = re.search(r'^SHARED="(.*)"$', driver, re.M).group(1)
    assert f"--embed-dim {encoder['embed_dim']} --set-layers {encoder['set_layers']} --heads {encoder['heads']}" in shared
    for contender, command in design["contenders"].items():
        flags = re.search(rf'^  \[{contender}\]="(.*)"$', driver, re.M).group(1).split() + shared.split()
        declared = (design["contenders"]["mtgc_dt"] + " --no-history") if "the same plus" in command else command
        run = " ".join(flags) + " "
        for flag in re.findall(r"--[\w-]+(?: [^-\s(][^\s(]*)?", declared):  # every declared flag, with its value
            assert flag + " " in run, f"{contender}: {flag} declared, not run"
    for budget in table.BUDGETS:
        assert re.search(rf"\b{budget[1:]}\b", driver), f"budget {budget} not run"


def _records(folder, scores: dict) -> None:
    """Writes eval records: (contender, rule, budget) -> success at every size."""
    for (contender, rule, budget), success in scores.items():
        training, decoding = {"mask": ("mask", "greedy"), "none": ("nomask", "greedy"),
                              "skip_refused": ("nomask", "skip_refused")}[rule]
        for n in (4, 6, 8, 10):
            record = {"success_rate_mean": success, "mean_macro_steps": 9.0, "inapplicable_share": 0.0}
            with open(os.path.join(folder, f"{contender}_{training}_{budget}_s0_n{n}_{decoding}.json"), "w") as f:
                json.dump(record, f)


@pytest.mark.parametrize("mask_lead, chosen", [(0.005, "none"), (0.02, "mask")])
def test_a_rule_within_one_point_of_the_best_goes_to_the_simpler(tmp_path, monkeypatch, mask_lead, chosen):
    table = _table()
    shutil.copy(os.path.join(FREEZE, "design.json"), tmp_path)
    monkeypatch.setattr(table, "RECORDS", str(tmp_path))
    scores = {}
    for contender in table.CONTENDERS:
        scores[(contender, "none", "u600")] = 0.5
        scores[(contender, "skip_refused", "u600")] = 0.4
        scores[(contender, "mask", "u600")] = 0.5 + mask_lead
    _records(tmp_path, scores)
    rule, averaged = table.decoding_decision(table.load_cells(), [4, 6, 8, 10])
    assert rule == chosen and averaged["mask"] == pytest.approx(50 + 100 * mask_lead)


def test_the_decision_waits_for_every_contender(tmp_path, monkeypatch):
    table = _table()
    monkeypatch.setattr(table, "RECORDS", str(tmp_path))
    _records(tmp_path, {(c, r, "u600"): 0.5 for c in list(table.CONTENDERS)[:3] for r in table.RULES})
    assert table.decoding_decision(table.load_cells(), [4, 6, 8, 10])[0] is None
    assert table.pick({"u600": 40.0, "u1800": 40.9}, table.BUDGETS) == "u600"
    assert table.pick({"u600": 40.0, "u1800": 41.5}, table.BUDGETS) == "u1800"
