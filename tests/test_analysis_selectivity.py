"""Known-answer tests for repro.analysis.selectivity (Methods "Number-selective units", Fig. 5a-c)."""

import numpy as np
import pytest

from repro.analysis.selectivity import (
    MonotonicDetectors,
    NumberSelectivity,
    count_means,
    linear_fit,
    log_and_linear_fits,
    preferred_count,
    selectivity_index,
    trial_spearman,
)

COUNTS = np.arange(1, 11)


def _population(seed=0, n_per_count=30, n_pos=60, n_neg=50, n_noise=90, tuning="log"):
    """Units built as positive/negative detectors (log- or linear-tuned) plus pure-noise units."""
    rng = np.random.default_rng(seed)
    ball_count = np.repeat(COUNTS, n_per_count)
    shape = np.log(ball_count) / np.log(10) if tuning == "log" else (ball_count - 1) / 9
    pos = 0.1 + rng.uniform(0.3, 0.8, n_pos) * shape[:, None]
    neg = 0.6 - rng.uniform(0.3, 0.8, n_neg) * shape[:, None]
    noise = rng.uniform(-0.5, 0.5, n_noise) + np.zeros((ball_count.size, 1))
    X = np.hstack([pos, neg, noise]) + rng.normal(0, 0.15, (ball_count.size, n_pos + n_neg + n_noise))
    return X, ball_count, np.r_[np.ones(n_pos), -np.ones(n_neg), np.zeros(n_noise)].astype(int)


def test_count_means_uses_counts_present_and_official_zero_count():
    X = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]])
    counts, means = count_means(X, np.array([2, 2, 5, 7]))
    assert counts.tolist() == [2, 5, 7]
    np.testing.assert_allclose(means, [[2, 3], [5, 6], [7, 8]])
    counts0, means0 = count_means(X, np.array([2, 2, 5, 7]), empty_zero_count=True)
    assert counts0.tolist() == list(range(11))
    np.testing.assert_allclose(means0[[0, 1, 3]], 0.0)  # empty classes stay at zero, as in the official code
    np.testing.assert_allclose(means0[[2, 5, 7]], means)


def test_selectivity_index_formula_and_sign_invariance():
    curve = np.array([[0.2, 0.4, 0.6, 0.8]])
    assert selectivity_index(curve)[0] == pytest.approx(curve.std() / (0.5 + 1e-6))
    assert selectivity_index(-curve)[0] == pytest.approx(selectivity_index(curve)[0])  # "abs" mu
    assert selectivity_index(-curve, mean="signed")[0] < 0  # the literal formula breaks for negative units
    with pytest.raises(ValueError, match="mean must be"):
        selectivity_index(curve, mean="median")


def test_preferred_count_signed_vs_abs():
    curve = np.full((1, 10), 0.2)
    curve[0, 2], curve[0, 6] = -0.9, 0.5  # deep trough at 3, peak at 7
    assert preferred_count(curve, COUNTS)[0] == 7
    assert preferred_count(curve, COUNTS, rule="abs")[0] == 3


def test_number_selectivity_finds_peaked_units_and_their_preferred_count():
    rng = np.random.default_rng(1)
    ball_count = np.repeat(COUNTS, 20)
    prefs = rng.integers(1, 11, 10)
    peaked = 0.1 + 0.8 * np.exp(-0.5 * ((ball_count[:, None] - prefs[None, :]) / 0.8) ** 2)
    weak = 0.5 + 0.02 * rng.normal(size=(1, 90)) * ball_count[:, None] / 10
    X = np.hstack([peaked, weak]) + rng.normal(0, 0.05, (ball_count.size, 100))
    sel = NumberSelectivity().fit(X, ball_count)
    assert sel.tuning_curves_.shape == (100, 10)
    assert np.flatnonzero(sel.selective_).tolist() == list(range(10))  # top 10 % = the peaked units
    assert sel.share_selective_ == pytest.approx(0.10)
    np.testing.assert_array_equal(sel.preferred_count_[:10], prefs)
    assert sel.preferred_count_histogram_.sum() == 100


def test_official_zero_count_changes_the_index():
    X, ball_count, _ = _population(n_pos=5, n_neg=5, n_noise=5)
    ours = NumberSelectivity().fit(X, ball_count)
    official = NumberSelectivity(empty_zero_count=True, preferred="abs").fit(X, ball_count)
    assert official.counts_.tolist() == list(range(11)) and ours.counts_.tolist() == list(range(1, 11))
    assert not np.allclose(official.selectivity_index_, ours.selectivity_index_)


def test_trial_spearman_matches_scipy():
    from scipy import stats

    X, ball_count, _ = _population(n_pos=3, n_neg=3, n_noise=3)
    rho, p = trial_spearman(X, ball_count)
    for u in range(X.shape[1]):
        ref = stats.spearmanr(X[:, u], ball_count)
        assert rho[u] == pytest.approx(ref.statistic) and p[u] == pytest.approx(
            ref.pvalue, rel=1e-6, abs=1e-300
        )


def test_detectors_recover_shares_and_log_tuning():
    X, ball_count, truth = _population()
    det = MonotonicDetectors(correction="bonferroni").fit(X, ball_count)
    np.testing.assert_array_equal(det.detector_type_, truth)
    assert det.n_units_ == {"positive": 60, "negative": 50, "non_selective": 90}
    assert det.shares_["positive"] == pytest.approx(0.30)
    fdr = MonotonicDetectors().fit(X, ball_count)  # BH admits a few false positives among 90 noise units
    assert fdr.n_units_["positive"] >= 60 and fdr.n_units_["negative"] >= 50
    assert fdr.n_units_["non_selective"] >= 85
    for name in ("positive", "negative"):
        fits = det.fits_[name]
        assert fits["log"].r2 > 0.98 and fits["log"].r2 > fits["linear"].r2 + 0.03
    assert det.fits_["positive"]["log"].slope > 0 > det.fits_["negative"]["log"].slope


def test_linear_tuning_prefers_the_linear_fit():
    X, ball_count, _ = _population(tuning="linear")
    det = MonotonicDetectors(correction="bonferroni").fit(X, ball_count)
    fits = det.fits_["positive"]
    assert fits["linear"].r2 > 0.98 and fits["linear"].r2 > fits["log"].r2 + 0.03


def test_empty_detector_population_gives_nan_fits():
    X, ball_count, _ = _population(n_pos=0, n_neg=4, n_noise=4)
    det = MonotonicDetectors(correction="bonferroni").fit(X, ball_count)
    assert det.n_units_["positive"] == 0 and np.isnan(det.fits_["positive"]["log"].r2)


def test_subset_of_counts_is_handled():
    X, ball_count, _ = _population(n_pos=4, n_neg=4, n_noise=4)
    keep = np.isin(ball_count, [1, 2, 4, 8])
    det = MonotonicDetectors().fit(X[keep], ball_count[keep])
    assert det.counts_.tolist() == [1, 2, 4, 8]
    assert NumberSelectivity().fit(X[keep], ball_count[keep]).tuning_curves_.shape == (12, 4)


def test_fits_known_values():
    n = np.arange(1.0, 11.0)
    fit = linear_fit(n, 2.0 + 3.0 * n)
    assert (fit.intercept, fit.slope, fit.r2) == pytest.approx((2.0, 3.0, 1.0))
    both = log_and_linear_fits(n, 1.0 + 0.5 * np.log(n))
    assert both["log"].r2 == pytest.approx(1.0) and both["linear"].r2 < 0.95
    with pytest.raises(ValueError, match="x is constant"):
        linear_fit(np.ones(4), n[:4])


@pytest.mark.parametrize(
    ("X", "ball_count", "message"),
    [
        (np.ones((4, 2)), np.array([1, 2, 3]), "one entry per row"),
        (np.ones(4), np.array([1, 2, 3, 4]), "must be 2-D"),
        (np.array([[np.nan], [1.0], [2.0]]), np.array([1, 2, 3]), "NaN"),
        (np.ones((4, 2)), np.array([1, 1, 2, 2]), "at least 3 distinct"),
        (np.ones((3, 2)), np.array([1.0, 2.5, 3.0]), "integers"),
    ],
)
def test_input_validation(X, ball_count, message):
    with pytest.raises(ValueError, match=message):
        NumberSelectivity().fit(X, ball_count)


def test_fdr_is_benjamini_hochberg():
    """The adjusted p-values are the step-up BH values p_(i) m / i, made monotone and capped at 1."""
    from repro.analysis.selectivity import _benjamini_hochberg

    p = np.array([0.01, 0.04, 0.03, 0.20, 0.04, 0.9])
    m = p.size
    order = np.argsort(p)
    by_hand = np.minimum.accumulate((p[order] * m / np.arange(1, m + 1))[::-1])[::-1]
    expected = np.empty(m)
    expected[order] = np.minimum(by_hand, 1.0)
    np.testing.assert_allclose(_benjamini_hochberg(p), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(_benjamini_hochberg(p)[[0, 2]], [0.06, 0.06])
