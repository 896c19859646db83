"""The tests behind the page's verdicts hold their level at the number of training seeds used
(``policies.evaluation.stats``): the exact sign-flip and permutation tests, Holm's correction, and
the Student-t interval over seeds whose coverage is checked here by simulation on a known
hierarchical model (training seeds, then scenes), next to the percentile bootstrap that fails the
same check. Pure NumPy and SciPy: a few seconds."""

import numpy as np
import pytest

from policies.evaluation import stats

SEEDS, SCENES, REPS = 5, 100, 2000
"""The page's design (5 training seeds, 2 x 50 scenes per seed) and the simulation's repetitions:
a coverage's Monte-Carlo standard error is about 0.5 point."""


def _paired_seed_scene_model(rng, reps: int, seeds: int, a=(16, 4), b=(14, 6)) -> tuple[np.ndarray, float]:
    """``reps`` draws of a paired design with a known truth: training seed s of method A succeeds
    with probability p ~ Beta(*a) on each scene, of method B with q ~ Beta(*b), and both act on the
    same scenes (one uniform per scene decides both: success where it is below the seed's rate).
    Returns the per-seed differences in success (reps, seeds) and E[A - B] = a's mean - b's mean."""
    p = rng.beta(*a, size=(reps, seeds, 1))
    q = rng.beta(*b, size=(reps, seeds, 1))
    scene = rng.random((reps, seeds, SCENES))
    d = (scene < p).mean(-1) - (scene < q).mean(-1)
    return d, a[0] / sum(a) - b[0] / sum(b)


def _coverage(intervals, truth: float) -> float:
    return float(np.mean([i.low <= truth <= i.high for i in intervals]))


def test_the_t_interval_covers_at_5_seeds_where_the_percentile_bootstrap_does_not():
    """At 5 seeds the Student-t interval of a paired difference covers the known truth at least
    93 % of the time; the percentile bootstrap over seeds, checked the same way, covers about 83 %
    and fails the check: the check can fail, and the page's verdicts do not rest on that interval."""
    d, truth = _paired_seed_scene_model(np.random.default_rng(0), REPS, SEEDS)
    t = _coverage([stats.t_interval(x) for x in d], truth)
    bootstrap = _coverage([stats.seed_interval(x, samples=2000, rng_seed=i) for i, x in enumerate(d)], truth)
    assert t >= 0.93, f"t interval covers {t:.3f} at {SEEDS} seeds"
    assert bootstrap < 0.90, f"percentile bootstrap covers {bootstrap:.3f}: the check would not tell them apart"
    assert 0.78 < bootstrap < 0.88  # the page's label: about 83 %


def test_the_sign_flip_test_holds_its_size_and_cannot_reject_at_5_seeds():
    """Under the null (A and B the same model) the exact sign-flip test rejects at most 5 % of the
    time at 6 seeds, where it can reject at all; at 5 seeds its smallest p is 0.0625, so it never
    rejects; the old rule (a percentile-bootstrap interval excluding 0) rejects far more than 5 %."""
    rng = np.random.default_rng(1)
    null6, _ = _paired_seed_scene_model(rng, REPS, 6, a=(16, 4), b=(16, 4))
    rejected = np.mean([stats.sign_flip_p(x) < stats.LEVEL for x in null6])
    assert rejected <= 0.05 and rejected > 0.01  # 2 / 64 = 0.031 without ties
    null5, _ = _paired_seed_scene_model(rng, 500, SEEDS, a=(16, 4), b=(16, 4))
    assert min(stats.sign_flip_p(x) for x in null5) == pytest.approx(0.0625)
    old = np.mean([not (i.low <= 0 <= i.high) for i in (stats.seed_interval(x, samples=2000) for x in null5)])
    assert old > 0.10, f"the percentile-bootstrap rule rejects {old:.3f} under the null"


def test_sign_flip_and_permutation_p_are_exact():
    assert stats.sign_flip_p([0.1, 0.2, 0.3, 0.4, 0.5]) == pytest.approx(2 / 32)
    assert stats.sign_flip_p([-0.1, -0.2, -0.3, -0.4, -0.5]) == pytest.approx(2 / 32)
    assert stats.sign_flip_p([0.1, 0.1, 0.1, 0.1, 0.0]) == pytest.approx(4 / 32)  # the tie flips freely
    assert stats.sign_flip_p([0.1, -0.1, 0.2, -0.2]) == 1.0 and stats.sign_flip_p([0.0, 0.0]) == 1.0
    # one of 6 seeds the other way, but small: the patterns with |mean| >= 0.0833 (all-positive-like ones)
    d = np.array([0.1, 0.1, 0.1, 0.1, 0.1, -0.05])
    signs = np.array(np.meshgrid(*[[1, -1]] * 6)).reshape(6, -1).T
    assert stats.sign_flip_p(d) == pytest.approx(np.mean(np.abs(signs @ d) >= abs(d.sum()) - 1e-12))
    assert stats.smallest_sign_flip_p(5) == 0.0625 and stats.smallest_sign_flip_p(10) == pytest.approx(0.00195, abs=1e-5)
    assert stats.seeds_to_detect(1) == 6 and stats.seeds_to_detect(20) == 10 and stats.seeds_to_detect(2) == 7
    # two machines, 3 runs each, fully separated: the smallest two-sided p of C(6, 3) = 20 splits is 2 / 20
    assert stats.permutation_p([0.5, 0.6, 0.55], [0.8, 0.85, 0.9]) == pytest.approx(0.1)
    assert stats.permutation_p([0.5, 0.6, 0.7, 0.55], [0.5, 0.6, 0.7, 0.55]) == 1.0
    assert stats.differ([0.1] * 5, [0.9] * 5, paired=True) is False  # 5 seeds: never apart
    assert stats.differ([0.1, 0.2, 0.1, 0.2, 0.1, 0.2], [0.9] * 6, paired=True) is True
    assert stats.differ([0.1, 0.2, 0.15, 0.12], [0.9, 0.8, 0.85, 0.95], paired=False) is True  # 2 / 70
    with pytest.raises(ValueError, match="non-empty"):
        stats.sign_flip_p([])


def test_holm_adjusts_in_step_down_order_and_holds_the_family():
    adjusted = stats.holm([0.01, 0.04, 0.03, 0.2])
    assert adjusted == pytest.approx([0.04, 0.09, 0.09, 0.2])  # 4 x 0.01, max(3 x 0.03, ...), 2 x 0.04 -> 0.09
    assert stats.holm([0.0625]) == [0.0625] and stats.holm([]) == []
    assert stats.holm([0.5, 0.6, 0.9]) == pytest.approx([1.0, 1.0, 1.0])
    # the family-wise error under a global null of 5 independent comparisons at 10 seeds stays below 5 %
    rng = np.random.default_rng(2)
    d = rng.normal(size=(400, 5, 10))
    rejected = [min(stats.holm([stats.sign_flip_p(x) for x in family])) < stats.LEVEL for family in d]
    assert np.mean(rejected) <= 0.05 + 2 * np.sqrt(0.05 * 0.95 / 400)


def test_the_paired_difference_carries_its_t_interval_and_exact_p():
    d = stats.paired_difference([0.9, 1.0, 0.8, 0.95, 0.85], [0.8, 0.9, 0.7, 0.85, 0.85])
    assert d.p == pytest.approx(4 / 32) and d.t.mean == pytest.approx(0.08)
    assert d.t.low < d.difference.low and d.t.high > d.difference.high  # wider than the bootstrap at 5 seeds
    assert d.to_dict()["p"] == d.p and d.to_dict()["t_interval"]["seeds"] == 5
    one = stats.t_interval([0.4])
    assert (one.low, one.mean, one.high) == (0.4, 0.4, 0.4)


def _null_main_comparison(rng, others: int, seeds: int) -> dict:
    """A main comparison's ``summary`` (``seeded.best_other``'s input) under the global null: ours
    and ``others`` other rows of one information class, every row's training seed succeeding with
    p ~ Beta(16, 4) on each of ``SCENES`` scenes (one uniform per scene, shared by the rows)."""
    p = rng.beta(16, 4, size=(others + 1, seeds, 1))
    success = (rng.random((1, seeds, SCENES)) < p).mean(-1)  # (rows, seeds)
    keys = ["goal_pel", *(f"other{i}" for i in range(others))]
    return {k: {"both": {"per_seed_success": list(s), "success": {"mean": float(s.mean())}}} for k, s in zip(keys, success)}


@pytest.mark.parametrize("others", [1, 6])
def test_the_pages_verdict_against_the_best_other_row_holds_its_level_under_the_null(others):
    """The page's own rule (``seeded.best_other`` picks the other row with the highest mean on the
    same scenes, ``blocks.verdict_p`` corrects the sign-flip p for that pick, ``blocks.verdict``
    decides) says "ahead" or "behind" at most 5 % of the time when every row is the same model, at 10
    seeds, where the test can reject. Without the pick's correction the best of 6 is "behind" about
    10 % of the time: the check can fail."""
    from experiments.blocks import verdict, verdict_p
    from experiments.seeded import best_other

    rng = np.random.default_rng(3)
    reps, seeds = 1000, 10
    said, uncorrected = [], []
    for _ in range(reps):
        summary = _null_main_comparison(rng, others, seeds)
        best, picked_from = best_other(summary, None)
        assert picked_from == others
        d = np.subtract(summary["goal_pel"]["both"]["per_seed_success"], summary[best]["both"]["per_seed_success"])
        # the verdict reads the exact p and the t interval; the bootstrap interval beside them is
        # drawn from 10 resamples, not 10,000 (2.3 s of CPU a case at 1000 repetitions)
        paired = {**stats.paired_difference(d, np.zeros(seeds), samples=10).to_dict(), "picked_from": picked_from}
        said.append(verdict(paired, verdict_p(paired)) != "not apart")
        uncorrected.append(paired["p"] < stats.LEVEL)
    error = 2 * np.sqrt(0.05 * 0.95 / reps)  # two Monte-Carlo standard errors
    assert np.mean(said) <= stats.LEVEL + error, f"the page's rule rejects {np.mean(said):.3f} under the null"
    if others == 6:
        assert np.mean(uncorrected) > stats.LEVEL + error, "the pick's correction would not be needed"
    else:
        assert np.mean(said) > 0.02  # one other: no pick, the exact test's own size (about 0.04 at 10 seeds)
