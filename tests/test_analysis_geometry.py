"""Known-answer tests for repro.analysis.geometry (Methods "RSA", Fig. 5d-f, Table 2 RSA rho)."""

import numpy as np
import pytest
from scipy import stats

from repro.analysis.geometry import (
    RepresentationalSimilarity,
    adjacent_distance_fits,
    numerical_distance,
    ratio_distance_fits,
    representational_dissimilarity,
    spearman_rho_a,
)

COUNTS = np.arange(1, 11)


def _samples(position, seed=0, n_per_count=20, n_units=30, noise=0.05):
    """Samples whose count means lie at position(n) along a random direction, plus isotropic noise."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=n_units)
    direction /= np.linalg.norm(direction)
    ball_count = np.repeat(COUNTS, n_per_count)
    X = position(ball_count)[:, None] * direction + rng.normal(0, noise, (ball_count.size, n_units))
    return X, ball_count


def test_rdm_of_known_points():
    means = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0]])
    np.testing.assert_allclose(representational_dissimilarity(means), [[0, 5, 10], [5, 0, 5], [10, 5, 0]])
    assert representational_dissimilarity(means, normalize=True).max() == pytest.approx(1.0)
    np.testing.assert_allclose(numerical_distance(np.array([1, 2, 4])), [[0, 1, 3], [1, 0, 2], [3, 2, 0]])


def test_rho_a_equals_spearman_without_ties_and_differs_with_ties():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=20), rng.normal(size=20)
    assert spearman_rho_a(x, y) == pytest.approx(stats.spearmanr(x, y).statistic)
    model = np.array([1, 1, 1, 2, 2, 3], dtype=float)
    neural = np.array([0.1, 0.2, 0.3, 0.5, 0.6, 0.9])
    assert spearman_rho_a(neural, model) < stats.spearmanr(neural, model).statistic


def test_number_line_gives_rho_near_one_and_small_p():
    X, ball_count = _samples(lambda n: n.astype(float))
    rsa = RepresentationalSimilarity(n_permutations=2000).fit(X, ball_count)
    assert rsa.rdm_.shape == (10, 10)
    assert rsa.rho_ > 0.97 and rsa.rho_a_ > 0.95 and rsa.p_value_ < 1e-10
    assert rsa.permutation_p_value_ == pytest.approx(1 / 2001)


def test_unstructured_means_are_not_significant():
    rng = np.random.default_rng(3)
    ball_count = np.repeat(COUNTS, 5)
    X = rng.normal(size=(10, 30))[ball_count - 1] + rng.normal(0, 0.01, (50, 30))
    rsa = RepresentationalSimilarity(n_permutations=2000).fit(X, ball_count)
    assert abs(rsa.rho_) < 0.3 and rsa.permutation_p_value_ > 0.05


def test_exact_permutation_p_for_few_counts():
    # 4 counts on a line: only the identity and the reversal of labels keep the RDM, so p = 2 / 4! exactly.
    X, ball_count = _samples(lambda n: n.astype(float), noise=0.0)
    keep = ball_count <= 4
    rsa = RepresentationalSimilarity().fit(X[keep], ball_count[keep])
    assert rsa.null_rho_.size == 24 and rsa.permutation_p_value_ == pytest.approx(2 / 24)


def test_official_zero_count_adds_an_empty_class():
    X, ball_count = _samples(lambda n: n.astype(float))
    official = RepresentationalSimilarity(empty_zero_count=True, normalize_rdm=True, n_permutations=0).fit(
        X, ball_count
    )
    assert official.counts_.tolist() == list(range(11)) and official.rdm_.max() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="counts >= 1"):
        ratio_distance_fits(official.rdm_, official.counts_)


def test_log_number_line_adjacent_distances_and_weber_fit():
    X, ball_count = _samples(np.log, noise=0.0)
    rsa = RepresentationalSimilarity(n_permutations=0).fit(X, ball_count)
    adj = adjacent_distance_fits(rsa.rdm_, rsa.counts_)
    np.testing.assert_allclose(adj.distance, np.log((COUNTS[:-1] + 1) / COUNTS[:-1]), rtol=1e-9)
    assert adj.log_fit.r2 > 0.9 and adj.log_fit.r2 > adj.linear_fit.r2 + 0.1 and adj.log_fit.slope < 0
    ratio = ratio_distance_fits(rsa.rdm_, rsa.counts_)
    assert ratio.distance.size == 45
    assert ratio.weber_fit.r2 == pytest.approx(1.0) and ratio.weber_fit.slope == pytest.approx(1.0)
    assert ratio.linear_fit.r2 < ratio.weber_fit.r2 and ratio.linear_fit.slope < 0


def test_adjacent_pairs_skip_gaps():
    counts = np.array([1, 2, 3, 5, 6, 8])
    rdm = numerical_distance(counts) * 2.0
    adj = adjacent_distance_fits(rdm, counts)
    assert adj.magnitude.tolist() == [1, 2, 5]
    with pytest.raises(ValueError, match="adjacent count pairs"):
        adjacent_distance_fits(numerical_distance(np.array([1, 3, 5])), np.array([1, 3, 5]))


def test_rdm_shape_is_checked():
    with pytest.raises(ValueError, match="to match counts"):
        ratio_distance_fits(np.zeros((3, 3)), np.arange(1, 5))
