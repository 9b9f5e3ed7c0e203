"""Representational geometry of count means: RDM, RSA against |i - j|, adjacent distances and ratio effects.

Paper: Methods "Representational similarity analysis" and Fig. 5d-f (adjacent-number distance vs magnitude,
log fit R^2 = 0.45 vs linear 0.25; RDM; distance vs ratio min/max, linear R^2 = 0.85, Weber 0.84), Table 2 (RSA rho).
The official code adds an empty count-0 class to the RDM (reference notes section 7 item 10); that is the option
``empty_zero_count=True`` here, off by default.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple

import numpy as np
from scipy import stats

from repro.analysis.selectivity import MIN_COUNTS, LineFit, count_means, linear_fit, log_and_linear_fits


def representational_dissimilarity(means: np.ndarray, *, normalize: bool = False) -> np.ndarray:
    """RDM of Euclidean distances between the rows of ``means`` (n_counts, n_units).

    ``normalize=True`` divides by the largest distance, as the official code does (no effect on Spearman rho).
    """
    means = np.asarray(means, dtype=float)
    if means.ndim != 2:
        raise ValueError(f"means must be 2-D (n_counts, n_units); got shape {means.shape}")
    if not np.all(np.isfinite(means)):
        raise ValueError("means contain NaN or infinite values")
    diff = means[:, None, :] - means[None, :, :]
    rdm = np.sqrt((diff**2).sum(axis=-1))
    if normalize and rdm.max() > 0:
        rdm = rdm / rdm.max()
    return rdm


def numerical_distance(counts: np.ndarray) -> np.ndarray:
    """Model RDM D_ij = |i - j| (Methods, RSA)."""
    counts = np.asarray(counts, dtype=float)
    return np.abs(counts[:, None] - counts[None, :])


def _upper(m: np.ndarray) -> np.ndarray:
    return m[np.triu_indices(m.shape[0], k=1)]


def spearman_rho_a(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rho-a: 12 sum (r_i - mean r)(s_i - mean s) / (n^3 - n) on average-tie ranks r, s.

    The covariance of ranks over the variance of untied ranks, i.e. Spearman without tie correction, as in
    Nili et al. (2014) and rsatoolbox ``compare_rho_a``. The tie-corrected rho rewards a model RDM for
    predicting ties, which |i - j| does heavily; rho-a does not (it equals rho when there are no ties).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    n = x.size
    if x.shape != y.shape or x.ndim != 1 or n < MIN_COUNTS:
        raise ValueError(f"x and y must be 1-D of equal length >= {MIN_COUNTS}; got {x.shape}, {y.shape}")
    rx, ry = stats.rankdata(x), stats.rankdata(y)
    return float(12.0 * np.sum((rx - rx.mean()) * (ry - ry.mean())) / (n**3 - n))


def _row_spearman(rows: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """Tie-corrected Spearman rho of every row of ``rows`` with the vector ``ref``."""
    r = stats.rankdata(rows, axis=1)
    r = r - r.mean(axis=1, keepdims=True)
    q = stats.rankdata(ref)
    q = q - q.mean()
    return (r @ q) / np.sqrt((r**2).sum(axis=1) * (q**2).sum())


class RepresentationalSimilarity:
    """RSA of count means against numerical distance |i - j| (Methods "RSA", Fig. 5e, Table 2 RSA rho).

    Fitted attributes: ``counts_``, ``means_`` (n_counts, n_units), ``rdm_`` (Euclidean), ``numerical_distance_``,
    ``rho_`` (Spearman with tie correction, as scipy and the official code), ``p_value_`` (its parametric p),
    ``rho_a_`` (Nili et al. 2014) and ``permutation_p_value_``: the count labels of the means are permuted
    (rows and columns of the RDM together) and rho recomputed; all n! permutations when n! <= ``n_permutations``
    (exact p), else ``n_permutations`` random ones with p = (1 + #{rho* >= rho}) / (1 + n_permutations).
    """

    def __init__(
        self,
        n_permutations: int = 10000,
        random_state: int | None = 0,
        empty_zero_count: bool = False,
        normalize_rdm: bool = False,
    ) -> None:
        self.n_permutations = n_permutations
        self.random_state = random_state
        self.empty_zero_count = empty_zero_count
        self.normalize_rdm = normalize_rdm

    def fit(self, X: np.ndarray, ball_count: np.ndarray) -> RepresentationalSimilarity:
        self.counts_, self.means_ = count_means(X, ball_count, empty_zero_count=self.empty_zero_count)
        self.rdm_ = representational_dissimilarity(self.means_, normalize=self.normalize_rdm)
        self.numerical_distance_ = numerical_distance(self.counts_)
        neural, model = _upper(self.rdm_), _upper(self.numerical_distance_)
        res = stats.spearmanr(neural, model)
        self.rho_, self.p_value_ = float(res.statistic), float(res.pvalue)
        self.rho_a_ = spearman_rho_a(neural, model)

        n = self.counts_.size
        if self.n_permutations < 1:
            self.null_rho_ = np.empty(0)
            self.permutation_p_value_ = np.nan
            return self
        iu = np.triu_indices(n, k=1)
        if math.factorial(n) <= self.n_permutations:
            perms = np.array(list(itertools.permutations(range(n))))
            exact = True
        else:
            rng = np.random.default_rng(self.random_state)
            perms = np.argsort(rng.random((self.n_permutations, n)), axis=1)
            exact = False
        permuted = self.rdm_[perms[:, :, None], perms[:, None, :]][:, iu[0], iu[1]]
        self.null_rho_ = _row_spearman(permuted, model)
        hits = int(np.sum(self.null_rho_ >= self.rho_ - 1e-12))
        self.permutation_p_value_ = hits / perms.shape[0] if exact else (1 + hits) / (1 + perms.shape[0])
        return self


class AdjacentDistances(NamedTuple):
    """d(n, n+1) against magnitude n with log and linear fits (Fig. 5d)."""

    magnitude: np.ndarray
    distance: np.ndarray
    log_fit: LineFit
    linear_fit: LineFit


def _check_rdm(rdm: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rdm = np.asarray(rdm, dtype=float)
    counts = np.asarray(counts)
    if rdm.ndim != 2 or rdm.shape != (counts.size, counts.size):
        raise ValueError(f"rdm must be ({counts.size}, {counts.size}) to match counts; got {rdm.shape}")
    if not np.all(np.isfinite(rdm)):
        raise ValueError("rdm contains NaN or infinite values")
    if np.unique(counts).size != counts.size:
        raise ValueError("counts must be distinct")
    return rdm, counts


def adjacent_distance_fits(rdm: np.ndarray, counts: np.ndarray) -> AdjacentDistances:
    """Neural distance between numerically adjacent counts, d(n, n+1), vs n, fitted by a + b log n and a + b n.

    Only pairs whose counts differ by exactly 1 are used (with a subset of counts, gaps are skipped, not bridged);
    at least 3 such pairs are needed. Paper Fig. 5d: log R^2 = 0.45 vs linear 0.25.
    """
    rdm, counts = _check_rdm(rdm, counts)
    index = {int(n): i for i, n in enumerate(counts)}
    magnitude = np.array(sorted(n for n in index if n + 1 in index))
    if magnitude.size < MIN_COUNTS:
        raise ValueError(f"need at least {MIN_COUNTS} adjacent count pairs (n, n+1); got {magnitude.size}")
    distance = np.array([rdm[index[n], index[n + 1]] for n in magnitude])
    fits = log_and_linear_fits(magnitude, distance)
    return AdjacentDistances(magnitude, distance, fits["log"], fits["linear"])


class RatioDistances(NamedTuple):
    """Distance for every pair i < j against the ratio min/max, with linear and Weber-law fits (Fig. 5f)."""

    ratio: np.ndarray
    log_ratio: np.ndarray
    distance: np.ndarray
    linear_fit: LineFit
    weber_fit: LineFit


def ratio_distance_fits(rdm: np.ndarray, counts: np.ndarray) -> RatioDistances:
    """Distance vs numerical ratio r = min/max over all pairs, fitted by d = a + b r and a Weber-law model.

    Weber-law model (the paper does not give one): on a logarithmically compressed number line the distance
    between i and j is proportional to |log i - log j| = log(max/min) = -log r, so d = a + b * log(max/min)
    (``weber_fit`` is fitted against ``log_ratio`` = log(max/min)). Both models have two parameters, so their
    R^2 are comparable. Paper Fig. 5f: linear R^2 = 0.85, Weber 0.84. Counts must be >= 1.
    """
    rdm, counts = _check_rdm(rdm, counts)
    if np.any(counts < 1):
        raise ValueError("ratio analysis needs counts >= 1 (drop the empty count-0 class)")
    i, j = np.triu_indices(counts.size, k=1)
    lo = np.minimum(counts[i], counts[j]).astype(float)
    hi = np.maximum(counts[i], counts[j]).astype(float)
    ratio, log_ratio, distance = lo / hi, np.log(hi / lo), rdm[i, j]
    return RatioDistances(
        ratio, log_ratio, distance, linear_fit(ratio, distance), linear_fit(log_ratio, distance)
    )
