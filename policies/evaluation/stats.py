"""Statistics over training seeds: a method trained with S seeds is S samples, not one.

Each training seed's episodes are pooled into one number per seed (its success rate, say); the
method's figure is the mean over seeds with a percentile-bootstrap confidence interval that
resamples seeds (``seed_interval``). Two methods trained with the same seeds and evaluated on the
same episodes are compared pairwise: the per-seed differences, their mean and bootstrap interval,
and how many seeds favour each (``paired_difference``).
"""

from __future__ import annotations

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
