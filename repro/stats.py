"""Intervals for accuracies and their differences: a bootstrap over validation sequences and seeds.

Every run of a dataset condition is scored on the same validation sequences, so two rows are compared *paired*:
each bootstrap replicate draws one set of sequences (with replacement) and scores both rows on it, and, in each
row apart, draws its seeds with replacement. The interval so holds both sources of spread: which sequences the
validation set happens to hold (one accuracy on 242 sequences has a binomial standard error of about 3 points)
and which seeds were run. With one seed per row only the sequences vary, and the interval says nothing of seeds;
`Interval.seeds` records how many there were.

    a = [scores_seed1, scores_seed2, scores_seed3]   # per-sequence scores in [0, 1], same order in every array
    paired_difference(a, b).low                     # lower 95 % bound of mean(a) - mean(b), in points
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

N_BOOT = 4000
LEVEL = 0.95
SEED = 20261217  # the bootstrap's own generator: the same data give the same interval


@dataclasses.dataclass(frozen=True)
class Interval:
    """A point estimate with its bootstrap interval, in percentage points."""

    estimate: float
    low: float
    high: float
    se: float  # the bootstrap standard error
    seeds: tuple[int, ...]  # seeds per side (one side for a single row)
    sequences: int

    def text(self, digits: int = 1) -> str:
        return f"{self.estimate:+.{digits}f} [{self.low:+.{digits}f}, {self.high:+.{digits}f}]"

    def detectable(self, power: float = 0.8) -> float:
        """The smallest true difference this design detects with ``power`` at the interval's level (normal
        approximation, two-sided): (z_{1-a/2} + z_power) x se."""
        from scipy.stats import norm

        return float((norm.ppf(0.5 + LEVEL / 2) + norm.ppf(power)) * self.se)


def _stack(side: Sequence[np.ndarray], name: str) -> np.ndarray:
    if not side:
        raise ValueError(f"{name}: no seed to bootstrap")
    arrays = [np.asarray(x, dtype=np.float64) for x in side]
    if len({a.shape for a in arrays}) != 1 or arrays[0].ndim != 1:
        raise ValueError(f"{name}: every seed needs one score per validation sequence, in the same order")
    return np.stack(arrays)  # [seeds, sequences]


def _replicates(scores: np.ndarray, rows: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    n_seeds = scores.shape[0]
    seeds = rng.integers(0, n_seeds, size=(rows.shape[0], n_seeds))
    # mean over the drawn seeds of the mean over the drawn sequences
    per_seed = scores[seeds[:, :, None], rows[:, None, :]].mean(axis=2)
    return per_seed.mean(axis=1)


def _interval(
    point: float, boot: np.ndarray, seeds: tuple[int, ...], sequences: int, level: float = LEVEL
) -> Interval:
    tail = 100 * (1 - level) / 2
    low, high = np.percentile(boot, [tail, 100 - tail])
    return Interval(
        100 * float(point),
        100 * float(low),
        100 * float(high),
        100 * float(boot.std(ddof=1)),
        seeds,
        sequences,
    )


def paired_difference(
    a: Sequence[np.ndarray],
    b: Sequence[np.ndarray],
    n_boot: int = N_BOOT,
    seed: int = SEED,
    level: float = LEVEL,
) -> Interval:
    """mean(a) - mean(b) over seeds and sequences, with a paired bootstrap interval (points) at ``level`` (0.90
    for the two one-sided tests of an equivalence at 0.05)."""
    sa, sb = _stack(a, "a"), _stack(b, "b")
    if sa.shape[1] != sb.shape[1]:
        raise ValueError(
            f"the rows were scored on different validation sets ({sa.shape[1]} vs {sb.shape[1]} sequences)"
        )
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, sa.shape[1], size=(n_boot, sa.shape[1]))
    boot = _replicates(sa, rows, rng) - _replicates(sb, rows, rng)
    return _interval(sa.mean() - sb.mean(), boot, (sa.shape[0], sb.shape[0]), sa.shape[1], level)


def mean_interval(a: Sequence[np.ndarray], n_boot: int = N_BOOT, seed: int = SEED) -> Interval:
    """The mean of one row over seeds and sequences, with its bootstrap interval (points)."""
    sa = _stack(a, "a")
    rng = np.random.default_rng(seed)
    rows = rng.integers(0, sa.shape[1], size=(n_boot, sa.shape[1]))
    return _interval(sa.mean(), _replicates(sa, rows, rng), (sa.shape[0],), sa.shape[1])
