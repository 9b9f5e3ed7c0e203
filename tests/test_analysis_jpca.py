"""Known-answer tests for repro.analysis.jpca (Methods "Rotational dynamics", Fig. 5h-k, Table 2).

The settings of the three methods are checked against values computed by hand (docs/analysis.md, "jPCA
settings"): a discrete rotation by omega per step is x_{t+1} = R x_t, so dx = (R - I) x. Regressed on the state
before the step (Churchland's preState), the best skew-symmetric fit of an isotropic cloud is sin(omega) J and
leaves the residual (cos(omega) - 1) x, hence R^2_skew = 1 - (1 - cos w)^2 / (2 - 2 cos w) = (1 + cos w) / 2
and Im lambda = sin w. Regressed on the midpoint (x_t + x_{t+1}) / 2, dx = 2 tan(w/2) J m exactly (Cayley).
"""

import numpy as np
import pytest
from scipy.linalg import expm

from repro.analysis.jpca import (
    JPCA,
    JPCA_METHODS,
    condition_mean_trajectories,
    fit_hidden_states,
    fit_skew_symmetric,
    rotation_quality,
)

N_UNITS, N_STEPS, N_COND = 50, 11, 10
COUNTS = np.arange(1, N_COND + 1)
OMEGA = 2 * np.pi / 11  # one full cycle over the 11 steps, so the data mean is the rotation centre


def _basis(seed=0):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(N_UNITS, 6)))
    return q


def _trajectories(generator, *, initial_phase=None, seed=0, noise=1e-3):
    """x_{t+1} = expm(generator) x_t in the plane Q[:, :2] of a 50-D space, with static condition offsets in
    four more dimensions (so PCA keeps 6 informative components) and small noise."""
    rng = np.random.default_rng(seed)
    q = _basis(seed)
    step = expm(generator)
    traj = np.zeros((N_COND, N_STEPS, N_UNITS))
    for c in range(N_COND):
        phase = 0.0 if initial_phase is None else initial_phase[c]
        x = (1.0 + 0.1 * c) * np.array([np.cos(phase), np.sin(phase)])
        offsets = rng.normal(0, 0.5, 4)
        for t in range(N_STEPS):
            traj[c, t] = q[:, :2] @ x + q[:, 2:] @ offsets
            x = step @ x
    return traj + rng.normal(0, noise, traj.shape), q


def _rotation(omega=OMEGA):
    return omega * np.array([[0.0, -1.0], [1.0, 0.0]])  # counter-clockwise from Q[:, 0] towards Q[:, 1]


def test_fit_skew_symmetric_recovers_a_known_matrix():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(5, 5))
    m_true = a - a.T
    x = rng.normal(size=(200, 5))
    m = fit_skew_symmetric(x, x @ m_true.T)
    np.testing.assert_allclose(m, m_true, atol=1e-10)
    np.testing.assert_allclose(m, -m.T)


def test_rotation_quality_forms():
    assert rotation_quality(np.full(5, 90.0)) == (1.0, 1.0)
    q_mean, q_mad = rotation_quality(np.array([0.0, 180.0]))
    assert q_mean == 1.0 and q_mad == 0.0  # the mean-angle form cannot tell decay+growth from rotation


def test_golden_rotation_midpoint():
    traj, q = _trajectories(_rotation())
    jp = JPCA(method="midpoint", n_null=200).fit(traj, terminal_step=COUNTS, ball_count=COUNTS)
    assert jp.n_components_ == 6
    assert jp.rotation_frequency_rad_per_step_ == pytest.approx(OMEGA, abs=5e-3)
    assert jp.r2_skew_ > 0.99 and jp.rotational_share_ > 0.99 and jp.r2_skew_ <= jp.r2_full_ + 1e-12
    assert jp.rotation_quality_ > 0.99 and jp.rotation_quality_mad_ > 0.98
    # The jPC plane is the rotation plane, oriented so the flow runs jPC1 -> jPC2, like Q0 -> Q1.
    overlap = jp.jpc_axes_ @ q[:, :2]
    assert abs(np.linalg.det(overlap)) > 0.99 and np.linalg.det(overlap) > 0
    assert jp.rotation_direction_ == 1
    # Conditions stop at successive steps, so terminal phase advances by omega per count.
    assert jp.phase_slope_deg_per_count_ == pytest.approx(np.degrees(OMEGA), abs=0.3)
    assert jp.phase_r_ > 0.999
    assert jp.p_value_r2_skew_ < 0.01 and jp.p_value_rotation_quality_ < 0.01
    assert jp.p_value_rotation_quality_mad_ < 0.01
    np.testing.assert_allclose(jp.transform(traj), jp.projections_, atol=1e-10)


def test_clockwise_rotation_is_reported_through_the_plane_orientation():
    traj, q = _trajectories(-_rotation())
    jp = JPCA(method="midpoint", n_null=0).fit(traj, terminal_step=COUNTS)
    assert np.linalg.det(jp.jpc_axes_ @ q[:, :2]) < 0  # plane flipped relative to (Q0, Q1)
    assert jp.phase_slope_deg_per_count_ == pytest.approx(np.degrees(OMEGA), abs=0.3)


def test_official_variant_known_biases():
    # Forward differences on a discrete rotation R: M = R - I exactly, its skew part is sin(omega) J, and the
    # angle between x_t and x_{t+1} - x_t is 90 + omega/2 degrees (chord vs radius).
    traj, _ = _trajectories(_rotation(), noise=0.0)
    jp = JPCA(method="official", n_null=0).fit(traj, terminal_step=COUNTS)
    assert jp.r2_full_ == pytest.approx(1.0, abs=1e-9)
    assert jp.rotation_frequency_rad_per_step_ == pytest.approx(np.sin(OMEGA), abs=1e-6)
    assert jp.mean_angle_deg_ == pytest.approx(90 + np.degrees(OMEGA) / 2, abs=1e-6)
    assert jp.rotation_quality_ == pytest.approx(1 - np.degrees(OMEGA) / 2 / 90, abs=1e-6)
    np.testing.assert_allclose(np.linalg.norm(jp.jpc_plane_, axis=1), 1 / np.sqrt(2))  # raw Re/Im parts
    assert 0.0 <= jp.rotation_variance_fraction_ <= 1.0
    ours = JPCA(method="midpoint", n_null=0).fit(traj, terminal_step=COUNTS)
    assert ours.rotation_quality_ > jp.rotation_quality_ and ours.r2_skew_ > jp.r2_skew_


def test_symmetric_dynamics_give_low_share_and_no_rejection():
    rng = np.random.default_rng(5)
    traj, _ = _trajectories(np.diag([-0.2, 0.1]), initial_phase=rng.uniform(0, 2 * np.pi, N_COND))
    jp = JPCA(method="midpoint", n_null=200).fit(traj)
    assert jp.r2_full_ > 0.9 and jp.rotational_share_ < 0.2
    assert jp.p_value_r2_skew_ > 0.05
    assert jp.p_values_["time_reversal"]["rotational_share"] > 0.05
    assert jp.p_values_["time_shuffle"]["rotation_quality_mad"] > 0.05


def test_cross_condition_mean_subtraction_keeps_condition_dependent_rotation():
    phases = np.linspace(0, 2 * np.pi, N_COND, endpoint=False)
    traj, _ = _trajectories(_rotation(0.5), initial_phase=phases)
    jp = JPCA(method="midpoint", subtract_cross_condition_mean=True, n_null=0).fit(traj)
    assert jp.rotation_frequency_rad_per_step_ == pytest.approx(0.5, abs=0.01) and jp.rotational_share_ > 0.99


def test_terminal_window_ignores_steps_after_the_terminal_step():
    traj, _ = _trajectories(_rotation())
    rng = np.random.default_rng(9)
    for c, end in enumerate(COUNTS):  # after the final count the state wanders at random
        traj[c, end + 1 :] = rng.normal(0, 1.0, traj[c, end + 1 :].shape)
    windowed = JPCA(method="midpoint", fit_window="terminal", n_null=0).fit(traj, terminal_step=COUNTS)
    padded = JPCA(method="midpoint", n_null=0).fit(traj, terminal_step=COUNTS)
    # Short windows cover part of a cycle, so the data mean (the PCA centre) is off the rotation centre and
    # R^2_skew stays a little below 1; the padded fit, fed the random steps, fails outright.
    assert windowed.rotation_frequency_rad_per_step_ == pytest.approx(OMEGA, abs=0.02)
    assert windowed.r2_skew_ > 0.9 and windowed.rotational_share_ > 0.99 and padded.r2_skew_ < 0.5


def test_pca_states_and_condition_means():
    rng = np.random.default_rng(2)
    traj, _ = _trajectories(_rotation())
    H = np.repeat(traj, 3, axis=0) + rng.normal(0, 1e-3, (3 * N_COND, N_STEPS, N_UNITS))
    counts, means = condition_mean_trajectories(H, np.repeat(COUNTS, 3))
    assert counts.tolist() == COUNTS.tolist() and means.shape == traj.shape
    jp = JPCA(method="midpoint", n_null=0).fit(
        means, terminal_step=counts, ball_count=counts, pca_states=H.reshape(-1, N_UNITS)
    )
    assert jp.settings_.pca_basis == "all_states"
    assert jp.rotation_frequency_rad_per_step_ == pytest.approx(OMEGA, abs=0.01)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"trajectories": np.zeros((10, 11))}, "must be 3-D"),
        ({"trajectories": np.full((10, 11, 5), np.nan)}, "NaN"),
        ({"trajectories": np.zeros((2, 11, 5))}, ">= 3 conditions"),
        ({"terminal_step": np.full(10, 11)}, "must lie in"),
        ({"ball_count": np.ones(10)}, "distinct ball counts"),
    ],
)
def test_input_validation(kwargs, message):
    traj, _ = _trajectories(_rotation())
    args = {"trajectories": traj} | kwargs
    with pytest.raises(ValueError, match=message):
        JPCA(n_null=0).fit(**args)
    with pytest.raises(ValueError, match="method must be"):
        JPCA(method="other").fit(traj)
    for bad, message in (
        ({"derivative": "backward"}, "derivative must be"),
        ({"frequency": "hz"}, "frequency must be"),
        ({"soft_normalize": -1.0}, "soft_normalize must be"),
        ({"soft_normalize": "yes"}, "soft_normalize must be"),
        ({"subtract_cross_condition_mean": "yes"}, "subtract_cross_condition_mean must be"),
    ):
        with pytest.raises(ValueError, match=message):
            JPCA(n_null=0, **bad).fit(traj)


# --- the settings of the three methods, against values computed by hand -------------------------------
W = 0.5  # rad/step: preState gives sin(0.5) = 0.479 and R^2_skew = (1 + cos 0.5) / 2 = 0.939
N_RING = 8  # phases 2 pi c / 8 include 0, pi/2, pi, 3 pi/2: every unit's range is exactly 2


def _ring(drift_per_step=0.0, omega=W):
    """Eight conditions on the unit circle at evenly spaced phases, rotating by omega per step (units 0, 1),
    plus a drift shared by all conditions, drift_per_step * t (unit 2). The conditions' mean rotation is 0
    at every step, so the cross-condition mean is exactly the drift."""
    t = np.arange(N_STEPS)
    phase = 2 * np.pi * np.arange(N_RING)[:, None] / N_RING + omega * t
    drift = np.broadcast_to(drift_per_step * t, phase.shape)
    return np.stack([np.cos(phase), np.sin(phase), drift], axis=-1)


def test_method_presets_are_the_documented_settings():
    c = JPCA_METHODS["churchland"]
    assert (c.derivative, c.subtract_cross_condition_mean, c.soft_normalize, c.pca_basis, c.frequency) == (
        "forward", True, 10.0, "condition_means", "imag",
    )  # fmt: skip
    assert (c.skew_fit, c.r2, c.plane) == ("constrained", "uncentred", "orthonormal")
    m = JPCA_METHODS["midpoint"]
    assert (m.derivative, m.subtract_cross_condition_mean, m.soft_normalize, m.frequency) == (
        "midpoint", False, None, "cayley",
    )  # fmt: skip
    o = JPCA_METHODS["official"]
    assert (o.derivative, o.subtract_cross_condition_mean, o.soft_normalize, o.pca_basis) == (
        "forward", False, None, "all_states",
    )  # fmt: skip
    assert (o.skew_fit, o.r2, o.plane) == ("antisymmetric_part", "pooled_variance", "eigenvector_parts")
    assert JPCA().method == "churchland"
    jp = JPCA(method="churchland", derivative="midpoint", soft_normalize=False, n_null=0).fit(
        _ring()[:, :, :2]
    )
    assert jp.settings_.derivative == "midpoint" and jp.settings_.soft_normalize is None
    assert jp.settings_.subtract_cross_condition_mean  # the other settings stay Churchland's


def test_prestate_regressor_gives_sin_omega_and_the_chord_r2():
    ring = _ring()[:, :, :2]
    pre = JPCA(method="churchland", n_null=0).fit(ring)
    assert pre.rotation_frequency_rad_per_step_ == pytest.approx(np.sin(W), abs=1e-9)  # 0.479
    assert pre.r2_skew_ == pytest.approx((1 + np.cos(W)) / 2, abs=1e-9)  # 0.939
    assert pre.rotation_frequency_rad_per_step_ == pytest.approx(0.479, abs=5e-4)
    assert pre.r2_skew_ == pytest.approx(0.939, abs=5e-4)
    assert pre.r2_full_ == pytest.approx(1.0, abs=1e-9)  # M = R - I fits exactly
    # Angle between x_t and x_{t+1} - x_t: 90 deg + omega / 2 (chord against radius).
    assert pre.mean_angle_deg_ == pytest.approx(90 + np.degrees(W) / 2, abs=1e-9)
    mid = JPCA(method="midpoint", n_null=0).fit(ring)
    assert mid.rotation_frequency_rad_per_step_ == pytest.approx(W, abs=1e-9)  # 0.500
    assert mid.r2_skew_ == pytest.approx(1.0, abs=1e-9)  # 1.000
    assert mid.mean_angle_deg_ == pytest.approx(90.0, abs=1e-9) and mid.rotation_quality_ == pytest.approx(
        1.0
    )
    off = JPCA(method="official", n_null=0).fit(ring)  # the same preState fit, pooled-variance R^2
    assert off.rotation_frequency_rad_per_step_ == pytest.approx(np.sin(W), abs=1e-9)


def test_reported_frequency_setting():
    ring = _ring()[:, :, :2]
    # preState: Im lambda = sin w; "cayley" maps it to 2 atan(sin(w) / 2), not back to w.
    cay = JPCA(method="churchland", frequency="cayley", n_null=0).fit(ring)
    assert cay.rotation_frequency_rad_per_step_ == pytest.approx(2 * np.arctan(np.sin(W) / 2), abs=1e-9)
    # midpoint: Im lambda = 2 tan(w / 2) = 0.5106; "cayley" gives w back.
    imag = JPCA(method="midpoint", frequency="imag", n_null=0).fit(ring)
    assert imag.rotation_frequency_rad_per_step_ == pytest.approx(2 * np.tan(W / 2), abs=1e-9)
    assert imag.rotation_period_steps_ == pytest.approx(2 * np.pi / (2 * np.tan(W / 2)))


def test_mean_subtraction_removes_a_drift_shared_by_all_conditions():
    # Drift 0.2 per step over 10 steps: range 2 like the rotating units, so range + 10 scales all alike.
    traj = _ring(drift_per_step=0.2)
    sub = JPCA(method="churchland", n_null=0).fit(traj)
    np.testing.assert_allclose(sub.scale_, [12.0, 12.0, 12.0])
    np.testing.assert_allclose(sub.cross_condition_mean_[:, 2], 0.2 * np.arange(N_STEPS) / 12.0, atol=1e-12)
    np.testing.assert_allclose(sub.cross_condition_mean_[:, :2], 0.0, atol=1e-12)
    assert sub.r2_skew_ == pytest.approx((1 + np.cos(W)) / 2, abs=1e-9)  # as the pure rotation
    assert sub.rotation_frequency_rad_per_step_ == pytest.approx(np.sin(W), abs=1e-9)
    # Not subtracted, the drift (d = a t, centred) adds a constant step a that no skew-symmetric M can predict:
    # with r = 1 and c = 1 - cos w, R^2_skew = 1 - (c^2 + a^2) / (2c + a^2) (the cross terms vanish because
    # the ring sums to zero at every step); a = 0.2 / 12 after normalisation, r = 1 / 12 -> a' = 0.2 in r units.
    kept = JPCA(method="churchland", subtract_cross_condition_mean=False, n_null=0).fit(traj)
    c, a = 1 - np.cos(W), 0.2
    assert kept.r2_skew_ == pytest.approx(1 - (c**2 + a**2) / (2 * c + a**2), abs=1e-9)  # 0.807
    assert kept.r2_skew_ < sub.r2_skew_ - 0.1
    assert kept.rotation_frequency_rad_per_step_ == pytest.approx(np.sin(W), abs=1e-9)


def test_soft_normalisation_divides_each_unit_by_its_range_plus_c():
    rng = np.random.default_rng(3)
    traj = _ring()[:, :, :2] * np.array([50.0, 1.0])  # unit 0 spans 100, unit 1 spans 2
    traj = np.concatenate([traj, rng.normal(0, 0.1, traj.shape[:2] + (1,))], axis=-1)
    jp = JPCA(method="churchland", subtract_cross_condition_mean=False, n_null=0).fit(traj)
    by_hand = np.ptp(traj.reshape(-1, 3), axis=0) + 10.0
    np.testing.assert_allclose(jp.scale_, by_hand)
    np.testing.assert_allclose(jp.scale_[:2], [110.0, 12.0])
    np.testing.assert_allclose(jp.transform(traj), jp.projections_, atol=1e-10)
    # The soft-normalised data is what the PCA saw: its total variance is that of traj / (range + 10).
    assert jp.pca_.explained_variance_.sum() == pytest.approx(
        np.var(traj.reshape(-1, 3) / by_hand, axis=0, ddof=1).sum(), rel=1e-9
    )
    full = JPCA(method="churchland", subtract_cross_condition_mean=False, soft_normalize=0.0, n_null=0).fit(
        traj
    )
    np.testing.assert_allclose(full.scale_, np.ptp(traj.reshape(-1, 3), axis=0))  # 0: complete normalisation
    off = JPCA(method="churchland", soft_normalize="off", n_null=0).fit(traj)
    np.testing.assert_allclose(off.scale_, 1.0)


def test_pca_basis_condition_means_against_all_states():
    # Single sequences = condition mean +- 3 in unit 2: the noise cancels in the means, but dominates the
    # variance of the single states (9 against 0.5 per rotating unit).
    ring = _ring()  # unit 2 = 0 (no drift)
    H = np.concatenate([ring + [0, 0, 3.0], ring - [0, 0, 3.0]])
    counts = np.tile(np.arange(1, N_RING + 1), 2)
    means = fit_hidden_states(
        H, counts, "churchland", terminal="padded_last", soft_normalize=False, n_components=2
    )
    assert means.settings_.pca_basis == "condition_means"
    assert means.r2_skew_ == pytest.approx((1 + np.cos(W)) / 2, abs=1e-9)
    # The all-states basis keeps unit 2 and one direction of the ring: a 1-D slice of a rotation plus a
    # constant has no skew-symmetric part to fit, so R^2_skew = 0 and there is no rotation frequency.
    every = fit_hidden_states(
        H, counts, "churchland", terminal="padded_last", soft_normalize=False, n_components=2,
        pca_basis="all_states", subtract_cross_condition_mean=False,
    )  # fmt: skip
    assert every.settings_.pca_basis == "all_states"
    assert abs(every.pca_.components_[0, 2]) == pytest.approx(1.0)
    assert every.r2_skew_ == pytest.approx(0.0, abs=1e-9)
    assert every.rotation_frequency_rad_per_step_ == 0.0
    with pytest.raises(ValueError, match="pca_basis must be"):
        fit_hidden_states(H, counts, pca_basis="trials")
