"""Number-selective units: tuning curves, selectivity index and monotonic (positive/negative) detectors.

Paper: Methods "Number-selective units" (S_h = sigma_h / (mu_h + eps), 90th-percentile criterion) and Results
"Number-selective units emerge spontaneously" with Fig. 5a-c (positive/negative detectors, logarithmic vs linear
tuning, preferred-count distribution). Choices where the paper is silent are listed in docs/analysis.md.

Inputs are one state per sequence: ``X`` (n_samples, n_units), e.g. the final-step LSTM state, and its
``ball_count`` (n_samples,). Only the counts present are used (the official code's empty count-0 class is an
option, ``empty_zero_count=True``; reference notes section 7 item 10).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from scipy import stats

MIN_COUNTS = 3  # fewer distinct counts cannot support a tuning curve, a trend test or a 2-parameter fit


class LineFit(NamedTuple):
    """Least-squares fit y = intercept + slope * x and its coefficient of determination."""

    intercept: float
    slope: float
    r2: float


def check_states_and_counts(
    X: np.ndarray, ball_count: np.ndarray, *, min_counts: int = MIN_COUNTS
) -> tuple[np.ndarray, np.ndarray]:
    """Validate a (n_samples, n_features) array and its integer ``ball_count`` labels; return them as arrays."""
    X = np.asarray(X, dtype=float)
    ball_count = np.asarray(ball_count)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (n_samples, n_units); got shape {X.shape}")
    if ball_count.ndim != 1 or ball_count.shape[0] != X.shape[0]:
        raise ValueError(
            f"ball_count must be 1-D with one entry per row of X ({X.shape[0]}); got shape {ball_count.shape}"
        )
    if not np.all(np.isfinite(X)):
        raise ValueError("X contains NaN or infinite values")
    if not np.all(np.isfinite(ball_count.astype(float))) or np.any(ball_count != np.round(ball_count)):
        raise ValueError("ball_count must hold integers")
    ball_count = ball_count.astype(int)
    n_distinct = np.unique(ball_count).size
    if n_distinct < min_counts:
        raise ValueError(f"need at least {min_counts} distinct ball counts; got {n_distinct}")
    return X, ball_count


def count_means(
    X: np.ndarray,
    ball_count: np.ndarray,
    *,
    empty_zero_count: bool = False,
    min_counts: int = MIN_COUNTS,
) -> tuple[np.ndarray, np.ndarray]:
    """Mean state per ball count: returns ``(counts, means)`` with means of shape (n_counts, n_units).

    Default: the counts present, sorted. ``empty_zero_count=True`` reproduces the official code: counts
    0..max(10, max count), with an all-zero mean for every count that has no samples (count 0 always).
    """
    X, ball_count = check_states_and_counts(X, ball_count, min_counts=min_counts)
    present = np.unique(ball_count)
    counts = np.arange(0, max(10, present.max()) + 1) if empty_zero_count else present
    means = np.zeros((counts.size, X.shape[1]))
    for i, n in enumerate(counts):
        rows = ball_count == n
        if rows.any():
            means[i] = X[rows].mean(axis=0)
    return counts, means


def selectivity_index(
    tuning_curves: np.ndarray, *, mean: Literal["abs", "signed", "abs_of_mean"] = "abs", eps: float = 1e-6
) -> np.ndarray:
    """Selectivity index S = sigma / (mu + eps) of each tuning curve (Methods, "Number-selective units").

    ``tuning_curves`` is (n_units, n_counts); sigma is the population std (ddof 0) across counts. LSTM states lie
    in (-1, 1), so the paper's mu can be zero or negative; ``mean`` chooses how mu is taken:
    "abs" = mean of |curve| (official code; a positive scale, invariant to the unit's sign), "signed" = the
    plain mean (the paper's formula read literally; unstable near 0), "abs_of_mean" = |mean of curve|.
    """
    curves = np.asarray(tuning_curves, dtype=float)
    if curves.ndim != 2:
        raise ValueError(f"tuning_curves must be 2-D (n_units, n_counts); got shape {curves.shape}")
    sigma = curves.std(axis=1)
    if mean == "abs":
        mu = np.abs(curves).mean(axis=1)
    elif mean == "signed":
        mu = curves.mean(axis=1)
    elif mean == "abs_of_mean":
        mu = np.abs(curves.mean(axis=1))
    else:
        raise ValueError(f"mean must be 'abs', 'signed' or 'abs_of_mean'; got {mean!r}")
    return sigma / (mu + eps)


def preferred_count(
    tuning_curves: np.ndarray, counts: np.ndarray, *, rule: Literal["signed", "abs"] = "signed"
) -> np.ndarray:
    """Preferred count of each unit: the count at the argmax of the tuning curve (Fig. 5a,c).

    "signed" (default) = count of the highest mean activation, the single-neuron definition (peak response);
    "abs" = argmax of |curve| (official code), which also picks the deepest trough of a negative-going unit.
    """
    curves = np.asarray(tuning_curves, dtype=float)
    counts = np.asarray(counts)
    if curves.ndim != 2 or curves.shape[1] != counts.size:
        raise ValueError(f"tuning_curves must be (n_units, {counts.size}); got shape {curves.shape}")
    if rule == "signed":
        return counts[np.argmax(curves, axis=1)]
    if rule == "abs":
        return counts[np.argmax(np.abs(curves), axis=1)]
    raise ValueError(f"rule must be 'signed' or 'abs'; got {rule!r}")


def preferred_count_histogram(
    preferred: np.ndarray, counts: np.ndarray, *, mask: np.ndarray | None = None
) -> np.ndarray:
    """Number of units preferring each count in ``counts`` (Fig. 5c, left); ``mask`` selects units."""
    preferred = np.asarray(preferred)
    if mask is not None:
        preferred = preferred[np.asarray(mask, dtype=bool)]
    return np.array([(preferred == n).sum() for n in np.asarray(counts)], dtype=int)


def linear_fit(x: np.ndarray, y: np.ndarray) -> LineFit:
    """Ordinary least squares y = a + b x with R^2 = 1 - SS_res / SS_tot (NaN when y is constant)."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"x and y must be 1-D of equal length; got {x.shape} and {y.shape}")
    if x.size < MIN_COUNTS:
        raise ValueError(f"need at least {MIN_COUNTS} points for a line fit; got {x.size}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("x and y must be finite")
    if np.ptp(x) == 0:
        raise ValueError("x is constant; the slope is undefined")
    slope, intercept = np.polyfit(x, y, 1)
    ss_tot = np.sum((y - y.mean()) ** 2)
    ss_res = np.sum((y - (intercept + slope * x)) ** 2)
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else np.nan
    return LineFit(float(intercept), float(slope), float(r2))


def log_and_linear_fits(counts: np.ndarray, y: np.ndarray) -> dict[str, LineFit]:
    """Fits y = a + b log(n) ("log") and y = a + b n ("linear") over counts n >= 1 (Fig. 5b, 5d)."""
    counts = np.asarray(counts, dtype=float)
    if np.any(counts <= 0):
        raise ValueError("log fit needs counts >= 1")
    return {"log": linear_fit(np.log(counts), y), "linear": linear_fit(counts, y)}


class NumberSelectivity:
    """Tuning curves, selectivity index, 90th-percentile number-selective units and preferred counts.

    Methods "Number-selective units": the tuning curve of unit h is its mean activation per count; S_h =
    sigma_h / (mu_h + eps); units with S above the ``percentile``-th percentile are number-selective. The
    official code is ``NumberSelectivity(empty_zero_count=True, preferred="abs")`` (its mu is mean |curve|, the
    default here too).
    """

    def __init__(
        self,
        percentile: float = 90.0,
        mean: Literal["abs", "signed", "abs_of_mean"] = "abs",
        eps: float = 1e-6,
        preferred: Literal["signed", "abs"] = "signed",
        empty_zero_count: bool = False,
    ) -> None:
        self.percentile = percentile
        self.mean = mean
        self.eps = eps
        self.preferred = preferred
        self.empty_zero_count = empty_zero_count

    def fit(self, X: np.ndarray, ball_count: np.ndarray) -> NumberSelectivity:
        if not 0.0 <= self.percentile <= 100.0:
            raise ValueError(f"percentile must be in [0, 100]; got {self.percentile}")
        self.counts_, means = count_means(X, ball_count, empty_zero_count=self.empty_zero_count)
        self.tuning_curves_ = means.T  # (n_units, n_counts)
        self.selectivity_index_ = selectivity_index(self.tuning_curves_, mean=self.mean, eps=self.eps)
        self.threshold_ = float(np.percentile(self.selectivity_index_, self.percentile))
        # Strictly above the percentile, as the official code counts "percent selective" (about 10 %).
        self.selective_ = self.selectivity_index_ > self.threshold_
        self.n_selective_ = int(self.selective_.sum())
        self.share_selective_ = self.n_selective_ / self.selective_.size
        self.preferred_count_ = preferred_count(self.tuning_curves_, self.counts_, rule=self.preferred)
        self.preferred_count_histogram_ = preferred_count_histogram(self.preferred_count_, self.counts_)
        return self


def _benjamini_hochberg(p: np.ndarray) -> np.ndarray:
    """Benjamini-Hochberg adjusted p-values (step-up, monotone, capped at 1): scipy's."""
    return stats.false_discovery_control(p, method="bh")


def trial_spearman(X: np.ndarray, ball_count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spearman rho of each unit's activation with ball_count across samples, and its two-sided p-value.

    Ranks use average ties; p from the t approximation with n - 2 degrees of freedom (as scipy.stats.spearmanr).
    A constant unit gets rho = 0, p = 1.
    """
    X, ball_count = check_states_and_counts(X, ball_count)
    n = X.shape[0]
    rx = stats.rankdata(X, axis=0)
    rc = stats.rankdata(ball_count)
    rx = rx - rx.mean(axis=0)
    rc = rc - rc.mean()
    denom = np.sqrt((rx**2).sum(axis=0) * (rc**2).sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(denom > 0, rc @ rx / np.where(denom > 0, denom, 1.0), 0.0)
    rho = np.clip(rho, -1.0, 1.0)
    with np.errstate(divide="ignore"):
        t = rho * np.sqrt((n - 2) / np.maximum(1.0 - rho**2, 1e-300))
    p = 2.0 * stats.t.sf(np.abs(t), df=n - 2)
    p[denom == 0] = 1.0
    return rho, p


class MonotonicDetectors:
    """Positive and negative numerosity detectors, their shares, and log vs linear population tuning (Fig. 5b,c).

    The paper gives the shares (E3 layer 1: 144 positive, 140 negative, 228 non-selective of 512) but not the
    test. Default: trial-level Spearman correlation of each unit's activation with ball_count, significant at
    ``alpha`` after a ``correction`` over units ("fdr_bh" Benjamini-Hochberg, "bonferroni" or "none") and with
    |rho| >= ``min_abs_rho``; the sign of rho makes the unit a positive (+1) or negative (-1) detector, otherwise
    non-selective (0). Population tuning: each detector's count tuning curve is normalised (``normalize``:
    "minmax" to [0, 1], "zscore", or "none"), averaged over the population, and fitted by a + b log(n) and
    a + b n (Fig. 5b: log R^2 = 0.90 positive, 0.89 negative).
    """

    def __init__(
        self,
        alpha: float = 0.05,
        correction: Literal["fdr_bh", "bonferroni", "none"] = "fdr_bh",
        min_abs_rho: float = 0.0,
        normalize: Literal["minmax", "zscore", "none"] = "minmax",
    ) -> None:
        self.alpha = alpha
        self.correction = correction
        self.min_abs_rho = min_abs_rho
        self.normalize = normalize

    def _normalised(self, curves: np.ndarray) -> np.ndarray:
        if self.normalize == "none":
            return curves
        if self.normalize == "minmax":
            lo, span = curves.min(axis=1, keepdims=True), np.ptp(curves, axis=1, keepdims=True)
            return (curves - lo) / np.where(span > 0, span, 1.0)
        if self.normalize == "zscore":
            sd = curves.std(axis=1, keepdims=True)
            return (curves - curves.mean(axis=1, keepdims=True)) / np.where(sd > 0, sd, 1.0)
        raise ValueError(f"normalize must be 'minmax', 'zscore' or 'none'; got {self.normalize!r}")

    def fit(self, X: np.ndarray, ball_count: np.ndarray) -> MonotonicDetectors:
        if not 0.0 < self.alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1); got {self.alpha}")
        self.rho_, self.p_value_ = trial_spearman(X, ball_count)
        if self.correction == "fdr_bh":
            self.p_adjusted_ = _benjamini_hochberg(self.p_value_)
        elif self.correction == "bonferroni":
            self.p_adjusted_ = np.minimum(self.p_value_ * self.p_value_.size, 1.0)
        elif self.correction == "none":
            self.p_adjusted_ = self.p_value_.copy()
        else:
            raise ValueError(f"correction must be 'fdr_bh', 'bonferroni' or 'none'; got {self.correction!r}")
        significant = (self.p_adjusted_ < self.alpha) & (np.abs(self.rho_) >= self.min_abs_rho)
        self.detector_type_ = np.where(significant, np.sign(self.rho_), 0).astype(int)
        self.positive_ = self.detector_type_ == 1
        self.negative_ = self.detector_type_ == -1
        self.non_selective_ = self.detector_type_ == 0
        n_units = self.detector_type_.size
        self.n_units_ = {
            "positive": int(self.positive_.sum()),
            "negative": int(self.negative_.sum()),
            "non_selective": int(self.non_selective_.sum()),
        }
        self.shares_ = {k: v / n_units for k, v in self.n_units_.items()}

        self.counts_, means = count_means(X, ball_count)
        curves = self._normalised(means.T)
        self.population_tuning_: dict[str, np.ndarray] = {}
        self.fits_: dict[str, dict[str, LineFit]] = {}
        nan_fit = LineFit(np.nan, np.nan, np.nan)
        for name, mask in (("positive", self.positive_), ("negative", self.negative_)):
            if mask.any():
                self.population_tuning_[name] = curves[mask].mean(axis=0)
                self.fits_[name] = log_and_linear_fits(self.counts_, self.population_tuning_[name])
            else:  # an empty population has no tuning; keep the keys so callers need no special case
                self.population_tuning_[name] = np.full(self.counts_.size, np.nan)
                self.fits_[name] = {"log": nan_fit, "linear": nan_fit}
        return self
