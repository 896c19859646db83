"""scripts/price_long_horizon_study.py on the committed records: its total is the sum of its lines,
its costs are the records' numbers, and the cut plan fits issue 51's target. The script prints
``experiments.long_horizon``'s declaration and price (tests/test_long_horizon.py: the section's side)."""

import json
import os
import re
import shutil

import pytest
from conftest import load_script

ROOT = os.path.join(os.path.dirname(__file__), "..")
RECORDS = os.path.join(ROOT, "docs", "records")


@pytest.fixture(scope="module")
def price():
    return load_script("price_long_horizon_study")


@pytest.fixture(scope="module")
def result(price):
    return price.report(RECORDS)


def test_total_is_the_sum_of_its_lines(result):
    assert result["lines"] and result["plan_lines"]
    assert result["total_cpu_hours"] == pytest.approx(sum(line["cpu_hours"] for line in result["lines"]))
    assert result["plan_cpu_hours"] == pytest.approx(sum(line["cpu_hours"] for line in result["plan_lines"]))
    for line in result["lines"]:
        assert line["cpu_hours"] == pytest.approx(line["count"] * line["unit_cpu_s"] / 3600)
        assert line["cpu_hours"] > 0


def test_the_cut_plan_fits_the_target(result):
    assert result["capacity_cpu_hours"] == result["target_hours"] * result["cores"]
    assert result["fits"] and result["plan_cpu_hours"] <= result["capacity_cpu_hours"]
    if result["cuts"]:  # each cut lowers the price, and the last total is the plan's
        totals = [result["total_cpu_hours"]] + [c["total_after_cpu_hours"] for c in result["cuts"]]
        assert all(a > b for a, b in zip(totals, totals[1:]))
        assert totals[-1] == pytest.approx(result["plan_cpu_hours"])


def test_the_primary_comparisons_keep_their_seeds_and_scenes(price, result):
    primary = [line for line in result["plan_lines"] if line["setting"] == price.STUDY[0].name]
    evaluations = {line["piece"].split(":")[0]: line for line in primary if line["piece"].startswith("evaluate")}
    for learner in ("mtgc_dt", "memoryless_twin", "bc_step_filtered", "cql"):  # a record per seed and N, of SCENES scenes
        line = evaluations[f"evaluate {learner}"]
        sizes = line["piece"].split("N = ")[1].split(",")
        assert f"{price.SEEDS} x {price.SCENES} scenes" in line["piece"]
        assert line["count"] == price.SEEDS * len(sizes)
    assert "8" in evaluations["evaluate mtgc_dt"]["piece"] and "10" in evaluations["evaluate mtgc_dt"]["piece"]


def test_the_step_cost_is_read_from_the_records(price):
    text = open(os.path.join(RECORDS, "rearrange_expert_heldout", "maniskill_n8_camera.txt")).read()
    user = float(re.search(r"user ([\d.]+) s", text).group(1))
    (n, per_step, _), _ = price.expert_step_points(RECORDS)
    assert n == 8 and per_step == pytest.approx(user / (900 + 239 + 435 + 226))


def test_a_costlier_record_raises_the_price(price, tmp_path):
    """The price moves with the records: doubling the probe's CPU seconds raises the total."""
    records = tmp_path / "records"
    for folder in ("rearrange_expert_heldout", "rearrange_maniskill_probe", "rearrange_learning_symbolic",
                   "rearrange_learning_symbolic_v2", "rearrange_contenders_symbolic", "long_horizon_freeze",
                   "hac_objects_probe"):
        shutil.copytree(os.path.join(RECORDS, folder), records / folder)
    before = price.report(str(records))["total_cpu_hours"]
    for n in (4, 8):
        path = records / "rearrange_maniskill_probe" / f"n{n}_time.txt"
        lines = path.read_text().splitlines()
        lines = [" ".join(str(2 * float(x)) for x in line.split()) if re.fullmatch(r"[\d. ]+", line) else line
                 for line in lines]
        path.write_text("\n".join(lines) + "\n")
    assert price.report(str(records))["total_cpu_hours"] > before


def test_the_command_line_prints_json(price, capsys):
    assert price.main(["--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["total_cpu_hours"] == pytest.approx(price.report(RECORDS)["total_cpu_hours"])


def test_the_page_quotes_the_current_output(price, capsys):
    """docs/rearrange.md's "Pricing the study" pastes the script's output: it must be today's."""
    assert price.main([]) == 0
    printed = [line.strip() for line in capsys.readouterr().out.splitlines() if line.strip()]
    page = [line.strip() for line in open(os.path.join(ROOT, "docs", "rearrange.md")).read().splitlines()]
    missing = [line for line in printed if line not in page]
    assert not missing, f"not on the page: {missing[:3]}"
