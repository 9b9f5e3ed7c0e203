"""Intervals for accuracies and their differences: a bootstrap over validation sequences and seeds.

Every run of a dataset condition is scored on the same validation sequences, so two rows are compared *paired*:
each bootstrap replicate draws one set of sequences (with replacement) and scores both rows on it, and, in each
row apart, draws its seeds with replacement. The interval so holds both sources of spread: which sequences the
validation set happens to hold (one accuracy on 242 sequences has a binomial standard error of about 3 points)
and which seeds were run. With one seed per row only the sequences vary, and the interval says nothing of seeds;
`Interval.seeds` records how many there were.

    a = [scores_seed1, scores_seed2, scores_seed3]   # per-sequence scores in [0, 1], same order in every array
    paired_difference(a, b).low                     # lower 95 % bound of mean(a) - mean(b), in points

The tests and power of a difference read its standard error on `Interval.df` degrees of freedom, from the
seeds: the smaller side's seeds - 1 (Welch-Satterthwaite's lower bound; 3 seeds a side: 2), or the sequences - 1
when no side has two seeds (only the sequences vary). `tost` is the equivalence test (two one-sided tests: both
one-sided p below alpha, the same as the 1 - 2 alpha interval inside +-margin), `power_superiority` and
`power_equivalence` the power of a rule against its own margin, `Interval.detectable` the smallest true
difference a superiority rule with a margin detects. The seed-level helpers of the tables (Welch's t,
Hedges' g, a bootstrap over seeds within each arm) are here too.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy import stats as sps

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

    @property
    def df(self) -> float:
        """The degrees of freedom of a t on this interval's standard error: the smaller side's seeds - 1 among
        the sides with two or more (Welch-Satterthwaite's lower bound), else the sequences - 1."""
        return seed_df(self.seeds, self.sequences)

    def detectable(self, power: float = 0.8, margin: float = 0.0, alpha: float = (1 - LEVEL) / 2) -> float:
        """The smallest true difference a rule "difference > ``margin``" at one-sided ``alpha`` (the lower bound of
        the interval at `LEVEL`) detects with ``power``: margin + (t_{1-alpha} + t_power) x se on `df`."""
        return float(margin + (t_quantile(1 - alpha, self.df) + t_quantile(power, self.df)) * self.se)

    def tost(self, margin: float, alpha: float = 0.05) -> Tost:
        """The two one-sided tests of |difference| < ``margin`` on this estimate and standard error (`tost`)."""
        return tost(self.estimate, self.se, self.df, margin, alpha)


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


# --- t quantiles, equivalence and power --------------------------------------------------------------
def seed_df(seeds: Sequence[int], sequences: int = 0) -> float:
    """The degrees of freedom of a difference of seed means with ``seeds`` per side: min(n - 1) over the sides
    with two or more seeds (Welch-Satterthwaite's lower bound), else ``sequences`` - 1 (inf for fewer than 2)."""
    many = [int(n) - 1 for n in seeds if int(n) >= 2]
    if many:
        return float(min(many))
    return float(sequences - 1) if sequences >= 2 else math.inf


def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t on ``df`` degrees of freedom (the normal one at df = inf)."""
    if not 0 < p < 1:
        raise ValueError(f"quantile p must lie in (0, 1), not {p!r}")
    if not df > 0:
        raise ValueError(f"degrees of freedom must be positive, not {df!r}")
    return float(sps.norm.ppf(p) if math.isinf(df) else sps.t.ppf(p, df))


def _t_cdf(x: float, df: float) -> float:
    return float(sps.norm.cdf(x) if math.isinf(df) else sps.t.cdf(x, df))


@dataclasses.dataclass(frozen=True)
class Tost:
    """Two one-sided tests of -margin < difference < margin."""

    estimate: float
    se: float
    df: float
    margin: float
    alpha: float
    p_lower: float  # H0: difference <= -margin
    p_upper: float  # H0: difference >= +margin
    low: float  # the 1 - 2 alpha interval
    high: float

    @property
    def p(self) -> float:
        """The TOST p-value: the larger one-sided p."""
        return max(self.p_lower, self.p_upper)

    @property
    def equivalent(self) -> bool:
        """Both one-sided p below alpha; the same as the 1 - 2 alpha interval inside +-margin."""
        return self.p < self.alpha


def tost(estimate: float, se: float, df: float, margin: float, alpha: float = 0.05) -> Tost:
    """The two one-sided tests (Schuirmann) of |difference| < ``margin`` for an ``estimate`` with standard
    error ``se`` on ``df`` degrees of freedom: t_lower = (estimate + margin) / se, t_upper = (estimate - margin)
    / se, p_lower = P(T >= t_lower), p_upper = P(T <= t_upper)."""
    if not margin > 0:
        raise ValueError(f"an equivalence margin must be positive, not {margin!r}")
    if not 0 < alpha < 0.5:
        raise ValueError(f"alpha must lie in (0, 0.5), not {alpha!r}")
    if not se > 0:
        raise ValueError(f"a standard error must be positive, not {se!r}")
    p_lower = 1 - _t_cdf((estimate + margin) / se, df)
    p_upper = _t_cdf((estimate - margin) / se, df)
    half = t_quantile(1 - alpha, df) * se
    return Tost(estimate, se, df, margin, alpha, p_lower, p_upper, estimate - half, estimate + half)


def welch(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    """Welch's two-sample t of mean(a) - mean(b): (t, two-sided p, Welch-Satterthwaite df, standard error);
    NaN under two values a side or with no spread."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(a) < 2 or len(b) < 2:
        return math.nan, math.nan, math.nan, math.nan
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    if va + vb == 0:
        return math.nan, math.nan, math.nan, math.nan
    se = math.sqrt(va + vb)
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    t = (a.mean() - b.mean()) / se
    return float(t), float(2 * sps.t.sf(abs(t), df)), float(df), se


def tost_welch(a: np.ndarray, b: np.ndarray, margin: float, alpha: float = 0.05) -> Tost | None:
    """`tost` of mean(a) - mean(b) on the seed values, with Welch's standard error and df (None where `welch`
    has none)."""
    _, _, df, se = welch(a, b)
    if math.isnan(se):
        return None
    return tost(float(np.mean(a) - np.mean(b)), se, df, margin, alpha)


def power_superiority(true_diff: float, margin: float, se: float, df: float, alpha: float = 0.025) -> float:
    """The power of the rule "difference > ``margin``" at one-sided ``alpha`` when the true difference is
    ``true_diff``: P(estimate / se > margin / se + t_{1-alpha}), the estimate's t being noncentral with
    noncentrality (true_diff - margin) / se on ``df`` (normal at df = inf)."""
    crit = t_quantile(1 - alpha, df)
    shift = (true_diff - margin) / se
    if math.isinf(df):
        return float(sps.norm.sf(crit - shift))
    return float(sps.nct.sf(crit, df, shift))


def power_equivalence(
    margin: float, se: float, df: float, alpha: float = 0.05, true_diff: float = 0.0
) -> float:
    """The power of `tost` at ``alpha`` against +-``margin`` when the true difference is ``true_diff``:
    P(both one-sided tests reject) = F((margin - true_diff) / se - t_{1-alpha}) + F((margin + true_diff) / se -
    t_{1-alpha}) - 1, F the t distribution on ``df`` (at 0 when the design cannot reach it)."""
    crit = t_quantile(1 - alpha, df)
    p = _t_cdf((margin - true_diff) / se - crit, df) + _t_cdf((margin + true_diff) / se - crit, df) - 1
    return float(max(0.0, p))


# --- seed-level helpers of the tables ------------------------------------------------------------------
def hedges_g(a: np.ndarray, b: np.ndarray) -> float:
    """Hedges' g of mean(a) - mean(b): the pooled-SD standardised difference with the small-sample correction
    1 - 3 / (4 (na + nb) - 9); NaN under two values a side or with no spread."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        return math.nan
    pooled = math.sqrt(((na - 1) * a.var(ddof=1) + (nb - 1) * b.var(ddof=1)) / (na + nb - 2))
    if pooled == 0:
        return math.nan
    correction = 1 - 3 / (4 * (na + nb) - 9)
    return float((a.mean() - b.mean()) / pooled * correction)


def bootstrap_ci(a: np.ndarray, b: np.ndarray, n: int = 10000, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap 95 % interval of mean(a) - mean(b), each arm resampled on its own (scipy)."""
    if len(a) < 2 or len(b) < 2:
        return math.nan, math.nan
    ci = sps.bootstrap(
        (a, b),
        lambda x, y, axis=-1: x.mean(axis) - y.mean(axis),
        n_resamples=n,
        method="percentile",
        confidence_level=0.95,
        vectorized=True,
        rng=np.random.default_rng(seed),
    ).confidence_interval
    return float(ci.low), float(ci.high)
