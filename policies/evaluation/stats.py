"""Statistics over training seeds: a method trained with S seeds is S samples, not one.

Each training seed's episodes (on scenes of its own: ``plan.SCENE_OFFSET``) are pooled into one
number per seed (its success rate, say), so seed-to-seed differences hold both the training's and
the scenes' variance. A cell's figure is the mean over seeds with a percentile-bootstrap interval
that resamples seeds (``seed_interval``: rliable's stratified bootstrap with one task, vectorised;
a test checks the two agree). Across tasks, rliable's interquartile mean (``iqm_interval``) and
probability of improvement (``improvement_probability``) with its stratified bootstrap over seeds
within each task. Two methods trained with the same seeds and evaluated on the same episodes are
compared pairwise (``paired_difference``). The test behind every "apart" in the reports is
``differ``: a two-sided bootstrap test at level 0.05.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass

import numpy as np

CONFIDENCE = 0.95
BOOTSTRAP_SAMPLES = 10_000


@dataclass(frozen=True)
class Interval:
    """A mean over training seeds with its bootstrap interval (same units as the samples)."""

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


@dataclass(frozen=True)
class PairedDifference:
    """Method A minus method B over the same training seeds and evaluation episodes."""

    difference: Interval
    a_better: int
    b_better: int
    ties: int

    def to_dict(self) -> dict:
        return {"difference": self.difference.to_dict(), "a_better": self.a_better, "b_better": self.b_better,
                "ties": self.ties}


def paired_difference(a, b, confidence: float = CONFIDENCE, samples: int = BOOTSTRAP_SAMPLES) -> PairedDifference:
    """``a`` - ``b`` seed by seed ((S,) each, seed i of one paired with seed i of the other)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired samples need the same seeds: {a.shape} vs {b.shape}")
    d = a - b
    return PairedDifference(seed_interval(d, confidence, samples), int((d > 0).sum()), int((d < 0).sum()),
                            int((d == 0).sum()))


LEVEL = 1 - CONFIDENCE
"""The level of ``differ``'s two-sided test."""


def differ(a, b, paired: bool, level: float = LEVEL, samples: int = BOOTSTRAP_SAMPLES) -> bool:
    """The stated test behind every "apart": two-sided, at ``level``, by bootstrap over seeds.
    ``paired`` (seed i of ``a`` and of ``b`` share their scenes or checkpoint): the (1 - ``level``)
    percentile interval of the per-seed differences excludes 0; otherwise (independent samples,
    e.g. two machines): the interval of the difference of means, each side resampled on its own,
    excludes 0. One seed on a side gives no interval: never apart."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return False
    if paired:
        d = paired_difference(a, b, 1 - level, samples).difference
        return d.low > 0 or d.high < 0
    rng = np.random.default_rng(0)
    diff = (b[rng.integers(len(b), size=(samples, len(b)))].mean(1)
            - a[rng.integers(len(a), size=(samples, len(a)))].mean(1))
    low, high = np.percentile(diff, [100 * level / 2, 100 * (1 - level / 2)])
    return bool(low > 0 or high < 0)


def _rliable():
    import warnings

    try:
        from rliable import library, metrics
    except ImportError:
        raise ImportError("the results' aggregate statistics need rliable: pip install 'dthrl[results]' "
                          "(scripts/setup.sh installs it)") from None
    # rliable 1.2 hands arch a RandomState, which arch 7 deprecates (same draws; nothing to act on)
    warnings.filterwarnings("ignore", message="random_state is deprecated", category=FutureWarning)
    return library, metrics


@contextlib.contextmanager
def _numpy_global_seed(seed: int = 0):
    """The global numpy generator seeded for the block, and restored after it: rliable 1.2's
    stratified bootstrap draws from ``np.random`` whatever ``random_state`` says, so without this
    its intervals depend on what ran before in the process."""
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
compute estimate walks the protocol again without making anything; the bootstraps were nearly all
of a rebuild's time."""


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
    library, metrics = _rliable()
    with _numpy_global_seed():
        point, ci = library.get_interval_estimates({"x": x}, lambda s: np.array([metrics.aggregate_iqm(s)]), reps=reps,
                                                   confidence_interval_size=CONFIDENCE,
                                                   random_state=np.random.RandomState(0))
    return Interval(float(point["x"][0]), float(ci["x"][0, 0]), float(ci["x"][1, 0]), x.shape[0])


def improvement_probability(x, y, reps: int = RLIABLE_REPS) -> Interval:
    """rliable's probability that a run of ``x`` beats a run of ``y`` on a task, averaged over tasks
    (``x``, ``y``: S x T scores), with its 95 % stratified bootstrap interval; 0.5 is a tie."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    return _remembered("improvement", (x, y), reps, lambda: _improvement_probability(x, y, reps))


def _improvement_probability(x: np.ndarray, y: np.ndarray, reps: int) -> Interval:
    library, metrics = _rliable()
    with _numpy_global_seed():
        point, ci = library.get_interval_estimates({"p": [x, y]},
                                                   lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
                                                   reps=reps, confidence_interval_size=CONFIDENCE,
                                                   random_state=np.random.RandomState(0))
    return Interval(float(point["p"][0]), float(ci["p"][0, 0]), float(ci["p"][1, 0]), x.shape[0])
