"""Statistics over training seeds: a method trained with S seeds is S samples, not one.

Each training seed's episodes (on scenes of its own: ``plan.SCENE_OFFSET``) are pooled into one
number per seed (its success rate, say), so seed-to-seed differences hold both the training's and
the scenes' variance. A cell's figure is the mean over seeds with a percentile-bootstrap interval
that resamples seeds (``seed_interval``: rliable's stratified bootstrap with one task, vectorised;
a test checks the two agree). That interval is descriptive only: at 5 seeds it covers about 83 %,
not 95 % (a test measures it), so no verdict rests on it. Across tasks, rliable's interquartile
mean (``iqm_interval``) and probability of improvement (``improvement_probability``) with its
stratified bootstrap over seeds within each task: rliable's draws and numbers (a test checks them
to 1e-12), computed here for all replicates at once, without rliable's per-replicate scipy calls.

Two methods trained with the same seeds and evaluated on the same episodes are compared pairwise
(``paired_difference``): the difference with its Student-t interval over seeds (``t_interval``,
whose coverage a test checks by simulation at 5 seeds) and the p of the exact paired sign-flip
test (``sign_flip_p``: every one of the 2^S sign patterns; its size holds at any S, but its
smallest p is 2 / 2^S, 0.0625 at 5 seeds, so 5 seeds can never set two methods apart at 0.05).
Unpaired samples (two machines) use the exact two-sample permutation test (``permutation_p``).
A summary that makes several comparisons corrects them with Holm's step-down (``holm``). The test
behind every "apart" is ``differ``; every "ahead" and "behind" is ``experiments.blocks.verdict``
on the sign-flip p times the rows a best other row was picked from (``blocks.verdict_p``),
Holm-corrected across the comparisons its summary makes.
"""

from __future__ import annotations

import contextlib
import itertools
import math
from dataclasses import asdict, dataclass
from typing import Optional

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP_SAMPLES = 10_000


@dataclass(frozen=True)
class Interval:
    """A mean over training seeds with an interval (same units as the samples)."""

    mean: float
    low: float
    high: float
    seeds: int

    def to_dict(self) -> dict:
        return asdict(self)

    def format(self, scale: float = 100.0, spec: str = ".1f") -> str:
        """e.g. ``"97.5 [95.0, 99.0]"``; ``"97.5 (1 seed)"`` where one seed gives no interval."""
        if self.seeds == 1:
            return f"{scale * self.mean:{spec}} (1 seed)"
        return f"{scale * self.mean:{spec}} [{scale * self.low:{spec}}, {scale * self.high:{spec}}]"


def seed_interval(per_seed, confidence: float = CONFIDENCE, samples: int = BOOTSTRAP_SAMPLES,
                  rng_seed: int = 0) -> Interval:
    """Mean of ``per_seed`` (S,) with the percentile bootstrap interval over seeds (S resampled
    with replacement, ``samples`` times; deterministic for a given ``rng_seed``). With one seed the
    interval is that value: one seed says nothing about training variance."""
    x = np.asarray(per_seed, dtype=np.float64)
    if x.ndim != 1 or len(x) == 0:
        raise ValueError(f"per_seed must be a non-empty 1-D sequence, got shape {x.shape}")
    if len(x) == 1:
        return Interval(float(x[0]), float(x[0]), float(x[0]), 1)
    rng = np.random.default_rng(rng_seed)
    means = x[rng.integers(len(x), size=(samples, len(x)))].mean(1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(means, [tail, 100 - tail])
    return Interval(float(x.mean()), float(low), float(high), len(x))


def t_interval(per_seed, confidence: float = CONFIDENCE) -> Interval:
    """Mean of ``per_seed`` (S,) with the Student-t interval over seeds: mean +- t_{S-1} * sd / sqrt(S).
    Unlike the percentile bootstrap it widens for few seeds (at 5 seeds t_4 = 2.78 against 1.96);
    a test checks its coverage by simulation on a hierarchical seed x episode model. One seed: no
    interval (the value)."""
    from scipy import stats as scipy_stats

    x = np.asarray(per_seed, dtype=np.float64)
    if x.ndim != 1 or len(x) == 0:
        raise ValueError(f"per_seed must be a non-empty 1-D sequence, got shape {x.shape}")
    if len(x) == 1:
        return Interval(float(x[0]), float(x[0]), float(x[0]), 1)
    half = float(scipy_stats.t.ppf((1 + confidence) / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return Interval(float(x.mean()), float(x.mean() - half), float(x.mean() + half), len(x))


def sign_flip_p(differences) -> float:
    """The exact two-sided p of the paired sign-flip (permutation) test that the per-seed
    ``differences`` (S,) are symmetric about 0: the share of the 2^S sign patterns whose mean is at
    least as far from 0 as the observed one (the observed pattern counts). Its size holds at every
    S; its smallest value is ``smallest_sign_flip_p(S)``. All differences 0: p = 1."""
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 1 or len(d) == 0:
        raise ValueError(f"differences must be a non-empty 1-D sequence, got shape {d.shape}")
    if len(d) > 20:
        raise ValueError(f"sign_flip_p enumerates 2^S patterns; S = {len(d)} is too many")
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(d))))
    observed = abs(d.mean())
    flipped = np.abs(signs @ d) / len(d)
    return float(np.mean(flipped >= observed - 1e-12 * max(1.0, observed)))


def smallest_sign_flip_p(seeds: int) -> float:
    """The smallest p ``sign_flip_p`` can give over ``seeds`` paired seeds: 2 / 2^S (the observed
    pattern and its mirror), 0.0625 at 5 seeds, 0.002 at 10."""
    return 2.0 / 2 ** seeds


def seeds_to_detect(comparisons: int = 1, level: float = 0.05) -> int:
    """The fewest paired seeds at which ``sign_flip_p`` can set one of ``comparisons`` Holm-corrected
    comparisons apart at ``level`` (every seed's difference of one sign: its smallest p, 2 / 2^S,
    below ``level`` / ``comparisons``, Holm's first step): 6 for one comparison at 0.05, 10 for 20."""
    seeds = 1
    while smallest_sign_flip_p(seeds) * comparisons >= level:
        seeds += 1
    return seeds


def permutation_p(a, b) -> float:
    """The exact two-sided p of the two-sample permutation test of equal means (``a``, ``b``
    independent samples, e.g. the same runs on two machines): the share of the ways to split the
    pooled values into groups of their sizes whose difference of means is at least the observed one."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    pooled, n = np.concatenate([a, b]), len(a)
    if math.comb(len(pooled), n) > 200_000:
        raise ValueError(f"permutation_p enumerates every split; {len(a)} + {len(b)} values are too many")
    observed = abs(a.mean() - b.mean())
    total = pooled.sum()
    diffs = []
    for group in itertools.combinations(range(len(pooled)), n):
        in_a = pooled[list(group)].sum()
        diffs.append(abs(in_a / n - (total - in_a) / len(b)))
    return float(np.mean(np.asarray(diffs) >= observed - 1e-12 * max(1.0, observed)))


def holm(p_values) -> list[float]:
    """Holm's step-down adjusted p-values of ``p_values`` (same order): the k-th smallest times
    (m - k + 1), made monotone, at most 1. Rejecting where an adjusted p is below the level holds the
    family-wise error at that level across the m comparisons."""
    p = np.asarray(p_values, dtype=np.float64)
    m = len(p)
    order = np.argsort(p, kind="stable")
    adjusted = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        adjusted[i] = running
    return [float(x) for x in adjusted]


@dataclass(frozen=True)
class PairedDifference:
    """Method A minus method B over the same training seeds and evaluation episodes: the difference
    with its percentile bootstrap (``difference``, descriptive) and Student-t (``t``) intervals, the
    exact sign-flip test's ``p``, and the seeds each way."""

    difference: Interval
    a_better: int
    b_better: int
    ties: int
    t: Optional[Interval] = None
    p: float = 1.0

    def to_dict(self) -> dict:
        return {"difference": self.difference.to_dict(), "a_better": self.a_better, "b_better": self.b_better,
                "ties": self.ties, "t_interval": self.t.to_dict() if self.t else None, "p": self.p}


def paired_difference(a, b, confidence: float = CONFIDENCE, samples: int = BOOTSTRAP_SAMPLES) -> PairedDifference:
    """``a`` - ``b`` seed by seed ((S,) each, seed i of one paired with seed i of the other)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need the same seeds: {a.shape} vs {b.shape}")
    d = a - b
    return PairedDifference(seed_interval(d, confidence, samples), int((d > 0).sum()), int((d < 0).sum()),
                            int((d == 0).sum()), t_interval(d, confidence), sign_flip_p(d))


LEVEL = 1 - CONFIDENCE
"""The level of every test behind a verdict (``differ``, ``holm``-corrected ``sign_flip_p``), two-sided."""


def differ(a, b, paired: bool, level: float = LEVEL) -> bool:
    """The stated test behind every "apart": two-sided, exact, at ``level``. ``paired`` (seed i of
    ``a`` and of ``b`` share their scenes or checkpoint): the sign-flip test of the per-seed
    differences (``sign_flip_p``; at 5 seeds its smallest p is 0.0625, so never apart at 0.05);
    otherwise (independent samples, e.g. two machines) the two-sample permutation test
    (``permutation_p``). One seed on a side: never apart."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return False
    p = sign_flip_p(a - b) if paired else permutation_p(a, b)
    return p < level


@contextlib.contextmanager
def _numpy_global_seed(seed: int = 0):
    """The global numpy generator seeded for the block, and restored after it: rliable 1.2's
    stratified bootstrap draws from ``np.random`` whatever ``random_state`` says, and ours repeats
    its draws; without this the intervals would depend on what ran before in the process."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


RLIABLE_REPS = 2000
"""rliable's bootstrap replications (its interquartile mean and probability of improvement): enough
for a 95 % interval to two digits, and a report rebuilt in seconds."""


_INTERVALS: dict = {}
"""rliable's intervals computed in this process, by their inputs (each is a function of them: the
bootstrap is seeded). ``dthrl reproduce`` asks for most of them twice, the second time when its
compute estimate walks the protocol again without making anything."""


def _remembered(kind: str, arrays: tuple, reps: int, compute) -> Interval:
    key = (kind, reps) + tuple((a.shape, a.tobytes()) for a in arrays)
    if key not in _INTERVALS:
        _INTERVALS[key] = compute()
    return _INTERVALS[key]


def iqm_interval(scores, reps: int = RLIABLE_REPS) -> Interval:
    """rliable's interquartile mean of ``scores`` (S seeds x T tasks) with its 95 % stratified
    bootstrap interval (seeds resampled within each task); ``Interval.seeds`` is S."""
    x = np.asarray(scores, dtype=np.float64)
    return _remembered("iqm", (x,), reps, lambda: _iqm_interval(x, reps))


def _iqm_interval(x: np.ndarray, reps: int) -> Interval:
    """rliable 1.2's ``get_interval_estimates({"x": x}, aggregate_iqm, reps)``, the same numbers (a
    test checks them against rliable to 1e-12) without importing rliable and arch (seconds on 2
    cores) or calling scipy once per replicate: rliable's ``StratifiedBootstrap`` draws, in its
    order (per replicate, S x T run indices from ``np.random.choice`` on the global generator),
    and scipy's ``trim_mean`` (a quarter cut off each end of the S * T scores) for all at once."""
    _check_scores("scores", x)
    with _numpy_global_seed():  # one call draws what rliable's one call per replicate does (_run_draws)
        runs = np.random.choice(len(x), (reps,) + x.shape, replace=True)
    replicates = _interquartile_mean(x[runs, np.arange(x.shape[1])])
    return Interval(float(_interquartile_mean(x[None])[0]), *_percentile_interval(replicates), x.shape[0])


def _interquartile_mean(scores: np.ndarray) -> np.ndarray:
    """scipy's ``trim_mean(s, 0.25, axis=None)`` for a batch: ``scores`` (B, S, T) -> (B,). The same
    partition and the same slice per row as scipy's, so the same sum order and the same bits."""
    flat = scores.reshape(len(scores), -1)
    cut = int(0.25 * flat.shape[1])
    kept = np.partition(flat, (cut, flat.shape[1] - cut - 1), axis=1)[:, cut:flat.shape[1] - cut]
    return kept.mean(axis=1)


def _percentile_interval(replicates: np.ndarray) -> tuple[float, float]:
    """arch's percentile interval at ``CONFIDENCE`` (its arithmetic kept, for the same bits)."""
    alpha = (1.0 - CONFIDENCE) / 2
    low, high = np.percentile(replicates, [100 * alpha, 100 * (1.0 - alpha)])
    return float(low), float(high)


def _check_scores(name: str, scores: np.ndarray) -> None:
    if scores.ndim != 2 or 0 in scores.shape or np.isnan(scores).any():
        raise ValueError(f"{name} must be non-empty runs x tasks scores without NaN, got shape {scores.shape}")


def improvement_probability(x, y, reps: int = RLIABLE_REPS) -> Interval:
    """rliable's probability that a run of ``x`` beats a run of ``y`` on a task, averaged over tasks
    (``x``, ``y``: S x T scores), with its 95 % stratified bootstrap interval; 0.5 is a tie."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return _remembered("improvement", (x, y), reps, lambda: _improvement_probability(x, y, reps))


def _improvement_probability(x: np.ndarray, y: np.ndarray, reps: int) -> Interval:
    """rliable 1.2's ``get_interval_estimates({"p": [x, y]}, probability_of_improvement, reps)``,
    the same numbers (a test checks them against rliable to 1e-12) without rliable's call of
    scipy's Mann-Whitney U per task and replicate, whose overhead was nearly all of a page rebuild.
    The draws are rliable's own, in its order (``_run_draws``); the statistic is vectorised."""
    _check_scores("x", x)
    _check_scores("y", y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"x and y need the same tasks: {x.shape} vs {y.shape}")
    with _numpy_global_seed():
        x_runs, y_runs = _run_draws(x, y, reps)
    tasks = np.arange(x.shape[1])
    replicates = _probability_of_improvement(x[x_runs, tasks], y[y_runs, tasks])
    point = _probability_of_improvement(x[None], y[None])[0]
    return Interval(float(point), *_percentile_interval(replicates), x.shape[0])


def _run_draws(x: np.ndarray, y: np.ndarray, reps: int) -> tuple[np.ndarray, np.ndarray]:
    """rliable's run indices, (reps, Sx, T) and (reps, Sy, T), as its ``StratifiedIndependentBootstrap``
    draws them from the global generator: per replicate ``np.random.choice(Sx, (Sx, T))`` then
    ``choice(Sy, (Sy, T))``. The legacy generator's ``choice`` with replacement draws
    bounded integers one after another from one stream, so where Sx = Sy a single call of the
    whole size gives the same draws in the same order (262,000 calls were most of a page rebuild)."""
    if x.shape == y.shape:
        both = np.random.choice(len(x), (reps, 2) + x.shape, replace=True)
        return both[:, 0], both[:, 1]
    x_runs = np.empty((reps,) + x.shape, dtype=np.intp)
    y_runs = np.empty((reps,) + y.shape, dtype=np.intp)
    for rep in range(reps):
        x_runs[rep] = np.random.choice(len(x), x.shape, replace=True)
        y_runs[rep] = np.random.choice(len(y), y.shape, replace=True)
    return x_runs, y_runs


def _probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """rliable's ``probability_of_improvement`` for a batch: ``x`` (B, Sx, T), ``y`` (B, Sy, T) ->
    (B,), per task P(X > Y) + P(X = Y) / 2 over all run pairs (the Mann-Whitney U over Sx * Sy,
    exact in floats: U is a count of halves), 0.5 where the two columns are equal, averaged over
    tasks as rliable's ``np.mean`` does (the same pairwise sum along a row)."""
    greater = (x[:, :, None, :] > y[:, None, :, :]).sum(axis=(1, 2))
    ties = (x[:, :, None, :] == y[:, None, :, :]).sum(axis=(1, 2))
    per_task = (greater + 0.5 * ties) / (x.shape[1] * y.shape[1])
    if x.shape == y.shape:
        per_task[(x == y).all(axis=1)] = 0.5
    return np.ascontiguousarray(per_task).mean(axis=1)
