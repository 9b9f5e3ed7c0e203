"""The paired bootstrap over validation sequences and seeds."""

import numpy as np
import pytest

from repro import stats


def test_identical_rows_differ_by_exactly_zero():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 2, 200).astype(float)
    out = stats.paired_difference([x, x, x], [x])
    assert out.estimate == 0 and abs(out.low) < 1e-9 and abs(out.high) < 1e-9
    # the same three seeds on both sides: each side draws its own seeds, so the interval is not a point, but it
    # is centred on zero
    a = [rng.integers(0, 2, 200).astype(float) for _ in range(3)]
    out = stats.paired_difference(a, a)
    assert out.estimate == 0 and out.low < 0 < out.high


def test_all_right_against_all_wrong_is_100_points():
    out = stats.paired_difference([np.ones(50)], [np.zeros(50)])
    assert (out.estimate, out.low, out.high) == (100.0, 100.0, 100.0)


def test_one_seed_interval_matches_the_paired_standard_error():
    rng = np.random.default_rng(2)
    n = 242
    a = rng.random(n) < 0.7
    b = np.where(rng.random(n) < 0.8, a, ~a)  # correlated with a: pairing narrows the interval
    out = stats.paired_difference([a.astype(float)], [b.astype(float)])
    d = a.astype(float) - b.astype(float)
    expected_se = 100 * d.std(ddof=1) / np.sqrt(n)
    assert out.se == pytest.approx(expected_se, rel=0.1)
    unpaired_se = 100 * np.sqrt(a.var() / n + b.var() / n)
    assert out.se < 0.8 * unpaired_se
    assert out.low < out.estimate < out.high


def test_seed_spread_widens_the_interval():
    rng = np.random.default_rng(3)
    base = (rng.random(242) < 0.6).astype(float)
    same = [base, base, base]
    spread = [base, np.roll(base, 1) * 0 + (rng.random(242) < 0.3), (rng.random(242) < 0.9).astype(float)]
    b = [(rng.random(242) < 0.5).astype(float)]
    narrow = stats.paired_difference(same, b)
    wide = stats.paired_difference(spread, b)
    assert wide.high - wide.low > 1.5 * (narrow.high - narrow.low)
    assert wide.seeds == (3, 1) and wide.sequences == 242


def test_the_same_data_give_the_same_interval():
    rng = np.random.default_rng(4)
    a = [(rng.random(100) < 0.6).astype(float) for _ in range(2)]
    b = [(rng.random(100) < 0.5).astype(float) for _ in range(2)]
    assert stats.paired_difference(a, b) == stats.paired_difference(a, b)


def test_rows_on_different_validation_sets_are_refused():
    with pytest.raises(ValueError, match="different validation sets"):
        stats.paired_difference([np.ones(10)], [np.ones(11)])
    with pytest.raises(ValueError, match="no seed"):
        stats.mean_interval([])


def test_detectable_difference_scales_with_the_standard_error():
    out = stats.mean_interval([(np.arange(242) % 2).astype(float)])
    assert out.estimate == pytest.approx(50.0)
    assert out.detectable() == pytest.approx(2.80 * out.se, rel=0.01)
