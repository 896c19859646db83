"""The long-horizon study's results (experiments/long_horizon_results.py) on stores of known outcomes:
the verdict follows issue 51's rule and waits for every seed, the comparisons are the paired
sign-flip test Holm-corrected across the primary family, the "detectable" difference is detected
with the power it claims, and the page shows what is partial."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from experiments import long_horizon as lh
from experiments import long_horizon_results as lhr
from experiments.figures import plot_success_against_n
from policies.evaluation.stats import sign_flip_p

PRIMARY = replace(lh.STUDY[0], learners=lh.LEARNERS[:4], narrow_learners=(), sizes=(3, 4, 5, 6, 8, 10))
SCENES = 100


class KnownStore:
    """``store.find`` over episode columns made from a success rate per (contender, seed, N)."""

    def __init__(self, rate, setting=PRIMARY, missing=()):
        self.records = {}
        for contender in (*setting.learners, *lh.PLANNERS):
            for seed in range(setting.runs_of(contender)):
                for n in setting.sizes_of(contender):
                    if (contender, seed, n) in missing:
                        continue
                    wins = round(SCENES * rate(contender, seed, n))
                    success = [i < wins for i in range(SCENES)]
                    piece = lh.eval_piece(setting, contender, seed, n)
                    self.records[piece.name] = {"data": {"episodes": {
                        "success": success, "macro_steps": [2 * n] * SCENES, "optimal_steps": [n] * SCENES,
                        "failed_primitives": [i % 2 for i in range(SCENES)],
                        "hidden_misplaced": [int(not won) for won in success]}}}

    def find(self, kind, name, key):
        return self.records.get(name)


def _rates(ours_gain: float, twin_gain: float, planner: float = 0.95):
    def rate(contender, seed, n):
        # seed-to-seed spread: the contenders' own at the zero-shot sizes, one for all in distribution
        wobble = 0.01 * ((seed * 7 + n + (len(contender) if n in lh.ZERO_SHOT else 0)) % 5)
        if contender.startswith("planner"):
            return planner
        base = 0.5 + wobble
        if n in lh.ZERO_SHOT:
            base += {"mtgc_dt": ours_gain, "memoryless_twin": twin_gain}.get(contender, 0.0)
        return base
    return rate


def test_a_clear_gain_at_every_seed_is_a_win():
    """Ours +20 points over BC and CQL and +10 over its twin at every seed of N = 8 and 10, level in
    distribution, half the planner's gap closed: a win; each comparison's p is the sign-flip p of
    its per-seed differences, Holm-adjusted across the six."""
    r = lhr.study_results(KnownStore(_rates(0.20, 0.10, planner=0.80)), (PRIMARY,))[PRIMARY.name]
    family = [c for c in r["comparisons"] if c["family"]]
    assert len(family) == 6 and all(c["complete"] for c in family)
    for c in family:
        assert c["p"] == sign_flip_p(np.subtract(c["ours_per_seed"], c["other_per_seed"]))
        assert c["holm_p"] == pytest.approx(min(1.0, 6 * 2 / 2 ** 10))  # every seed one way: the smallest p, x 6
    v = r["verdict"]
    assert v["state"] == "win" and v["in_distribution"] == pytest.approx(0.0)
    assert {c["best"] for c in v["checks"].values()} == {"memoryless_twin"}
    mean = {c: r["cells"][c]["8"]["success"]["mean"] for c in ("mtgc_dt", "memoryless_twin", "planner_camera")}
    assert v["checks"][8]["gap_closed"] == pytest.approx(
        (mean["mtgc_dt"] - mean["memoryless_twin"]) / (mean["planner_camera"] - mean["memoryless_twin"]))
    assert v["checks"][8]["gap_closed"] >= 0.5
    assert "history helps" in lhr.verdict_line(v)


@pytest.mark.parametrize("ours_gain, twin_gain, planner, why", [
    (0.10, 0.10, 0.80, "level with the twin"),
    (0.12, 0.10, 0.80, "+2 over the twin, under the +3 the rule asks"),
    (0.20, 0.10, 0.99, "under half of the gap to the planner"),
])
def test_anything_short_of_the_rule_is_no_win(ours_gain, twin_gain, planner, why):
    v = lhr.study_results(KnownStore(_rates(ours_gain, twin_gain, planner)), (PRIMARY,))[PRIMARY.name]["verdict"]
    assert v["state"] == "no win", why
    line = lhr.verdict_line(v)
    assert "no win for history" in line and "could have detected" in line


def test_the_verdict_waits_for_every_seed_and_the_page_says_partial(tmp_path):
    store = KnownStore(_rates(0.20, 0.10, 0.80), missing={("cql", 9, 10)})
    results = lhr.study_results(store, (PRIMARY,))
    r = results[PRIMARY.name]
    assert r["verdict"]["state"] == "pending" and r["verdict"]["complete"] == 5
    partial = [c for c in r["comparisons"] if not c["complete"]]
    assert [(c["other"], c["n"], len(c["seeds"])) for c in partial] == [("cql", 10, 9)]
    figure = plot_success_against_n(results, str(tmp_path / "figures" / "long_horizon.png"))
    lines = lhr.results_lines(results, str(tmp_path / "RESULTS.md"), figure)
    assert any("| ours - discrete CQL | 10 | 9 (partial) |" in line for line in lines)
    assert any(line.startswith("**Verdict: pending.** 5 of the 6") for line in lines)
    assert "![success against N](figures/long_horizon.png)" in lines and (tmp_path / "figures" / "long_horizon.png").exists()
    cell = r["cells"]["mtgc_dt"]["8"]
    # half the episodes had a failed primitive; every failure left a hidden cube; a win took 2 N steps for N
    wins = float(np.mean(cell["per_seed"]))
    assert cell["recovery_rate"] is not None and cell["hidden_left_wrong"] == pytest.approx(1 - wins)
    assert cell["normalized_score"] == pytest.approx(50 * wins) and cell["steps_over_planner"] == pytest.approx(1.0)
    assert any(line.startswith("| MTGC-DT with history (ours) | 8 | ") for line in lines)


def test_the_detectable_difference_is_detected_with_its_stated_power():
    """Simulated: 10 paired seeds whose differences are normal with the spread of a sample, shifted
    by the difference ``detectable_difference`` reports for it (6 comparisons). The exact sign-flip
    test at Holm's strictest step (0.05 / 6) rejects in about 80 % of the draws, as stated."""
    rng = np.random.default_rng(0)
    seeds, comparisons, draws = 10, 6, 2000
    sample = rng.normal(0.0, 0.04, seeds)
    shift = lhr.detectable_difference(sample, comparisons)
    sd = sample.std(ddof=1)
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=seeds)))
    d = rng.normal(shift, sd, (draws, seeds))
    observed = np.abs(d.mean(1))
    p = (np.abs(d @ signs.T) / seeds >= observed[:, None] - 1e-12).mean(1)
    power = float((p < lhr.LEVEL / comparisons).mean())
    assert 0.70 <= power <= 0.90, power
    assert lhr.detectable_difference(2 * sample, comparisons) == pytest.approx(2 * shift)
    assert lhr.detectable_difference(sample, 1) < shift  # fewer comparisons, smaller detectable difference
