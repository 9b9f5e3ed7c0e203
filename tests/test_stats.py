"""The paired bootstrap over validation sequences and seeds; t quantiles, the two one-sided tests and power
against a rule's margin, checked on textbook values and against scipy's own tests."""

import math

import numpy as np
import pytest
from scipy import stats as sps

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
    assert out.df == 241  # one seed: the sequences' degrees of freedom
    assert out.detectable() == pytest.approx((1.970 + 0.843) * out.se, rel=1e-3)


def test_t_quantiles_use_the_seeds_degrees_of_freedom():
    # textbook t table: t_.975 on 2 df 4.303, t_.95 on 2 df 2.920, t_.80 on 2 df 1.061; normal 1.960
    assert stats.t_quantile(0.975, 2) == pytest.approx(4.303, abs=1e-3)
    assert stats.t_quantile(0.95, 2) == pytest.approx(2.920, abs=1e-3)
    assert stats.t_quantile(0.80, 2) == pytest.approx(1.061, abs=1e-3)
    assert stats.t_quantile(0.975, math.inf) == pytest.approx(1.960, abs=1e-3)
    assert stats.seed_df((3, 3)) == 2 and stats.seed_df((3, 5)) == 2 and stats.seed_df((3, 1), 242) == 2
    assert stats.seed_df((1, 1), 242) == 241 and stats.seed_df((1,), 1) == math.inf
    iv = stats.Interval(10.0, 5.0, 15.0, 2.0, (3, 3), 242)
    assert iv.df == 2
    # 3 seeds a side: (t_.975,2 + t_.80,2) x se = 5.364 x se, not the normal 2.80 x se
    assert iv.detectable(0.8) == pytest.approx(5.364 * 2.0, abs=0.01)
    assert iv.detectable(0.8, margin=5.0) == pytest.approx(5.0 + 5.364 * 2.0, abs=0.01)
    with pytest.raises(ValueError, match="degrees of freedom"):
        stats.t_quantile(0.9, 0)
    with pytest.raises(ValueError, match="quantile p"):
        stats.t_quantile(1.5, 2)


def test_tost_holds_when_both_one_sided_tests_reject():
    # estimate 1, se 1, 10 df, margin 3: t = 4 and -2, p = 0.00126 and 0.0367 (t table: t_.95,10 = 1.812)
    out = stats.tost(1.0, 1.0, 10, 3.0)
    assert out.p_lower == pytest.approx(0.001259, abs=1e-5)
    assert out.p_upper == pytest.approx(0.03669, abs=1e-4)
    assert out.equivalent and out.p == out.p_upper
    assert (out.low, out.high) == pytest.approx((1 - 1.8125, 1 + 1.8125), abs=1e-3)  # the 90 % interval
    # one test fails: estimate 1.5, p_upper = P(T <= -1.5) = 0.082 > 0.05, the 90 % interval reaches 3.31
    near = stats.tost(1.5, 1.0, 10, 3.0)
    assert not near.equivalent and near.p_upper == pytest.approx(0.0823, abs=1e-3) and near.high > 3
    # a 95 % interval inside the margin is stricter than TOST at 0.05: here the 95 % one (1 +- 2.228) pokes out
    wide = stats.tost(0.8, 1.0, 10, 3.0)
    assert wide.equivalent and 0.8 + sps.t.ppf(0.975, 10) > 3
    # the duality, on a grid: equivalent exactly when the 1 - 2 alpha interval lies inside +-margin
    for est in np.linspace(-4, 4, 33):
        for df in (2, 10, math.inf):
            t = stats.tost(float(est), 1.0, df, 3.0)
            assert t.equivalent == (-3 < t.low and t.high < 3)
    with pytest.raises(ValueError, match="margin"):
        stats.tost(0.0, 1.0, 2, 0.0)


def test_tost_on_seed_values_matches_scipys_one_sided_welch_tests():
    a = np.array([61.2, 58.4, 63.0])
    b = np.array([60.1, 59.5, 57.9])
    out = stats.tost_welch(a, b, 5.0)
    lower = sps.ttest_ind(a + 5.0, b, equal_var=False, alternative="greater").pvalue
    upper = sps.ttest_ind(a - 5.0, b, equal_var=False, alternative="less").pvalue
    assert (out.p_lower, out.p_upper) == pytest.approx((lower, upper), rel=1e-9)
    t, p, df, se = stats.welch(a, b)
    ref = sps.ttest_ind(a, b, equal_var=False)
    assert (t, p) == pytest.approx((ref.statistic, ref.pvalue), rel=1e-9) and 2 <= df <= 4
    assert stats.tost_welch(a[:1], b, 5.0) is None


def test_power_is_computed_against_the_rules_margin():
    z95, z90, z975, z80 = (sps.norm.ppf(p) for p in (0.95, 0.90, 0.975, 0.80))
    # TOST at 0.05 against +-5 has 80 % power at a true difference of 0 when 5 = (z.95 + z.90) x se
    se = 5.0 / (z95 + z90)
    assert stats.power_equivalence(5.0, se, math.inf) == pytest.approx(0.80, abs=1e-9)
    assert stats.power_equivalence(5.0, se, 2) < 0.2  # on 2 df the same se is far from it
    assert stats.power_equivalence(5.0, 10.0, math.inf) == 0.0  # the design cannot show equivalence
    assert stats.power_equivalence(5.0, se, math.inf, true_diff=3.0) < 0.8
    # superiority over a margin of 5: 80 % power when the true difference is 5 + (z.975 + z.80) x se
    assert stats.power_superiority(5.0 + (z975 + z80) * 2.0, 5.0, 2.0, math.inf) == pytest.approx(0.8)
    assert stats.power_superiority(5.0 + (z975 + z80) * 2.0, 0.0, 2.0, math.inf) > 0.99  # margin ignored
    # on 2 df: the noncentral t, checked by simulation of the estimate and its estimated standard error
    rng = np.random.default_rng(0)
    shift, df = 3.0, 2
    sim = (rng.standard_normal(200000) + shift) / np.sqrt(rng.chisquare(df, 200000) / df)
    expected = np.mean(sim > sps.t.ppf(0.975, df))
    assert stats.power_superiority(5.0 + shift * 2.0, 5.0, 2.0, df) == pytest.approx(expected, abs=0.005)


def test_the_seed_level_helpers():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 3.0, 4.0, 5.0])
    # Hedges' g: (mean difference / pooled SD) x (1 - 3 / (4 x 8 - 9)); pooled SD = sd of 1..4 = 1.291
    assert stats.hedges_g(a, b) == pytest.approx(-1 / 1.290994 * (1 - 3 / 23), rel=1e-6)
    assert math.isnan(stats.hedges_g(a[:1], b)) and math.isnan(stats.hedges_g(np.ones(3), np.ones(3)))
    assert math.isnan(stats.welch(np.ones(3), np.ones(3))[0])
