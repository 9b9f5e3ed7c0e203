"""Known-answer tests for repro.analysis.jpca (Methods "Rotational dynamics", Fig. 5h-k, Table 2)."""

import numpy as np
import pytest
from scipy.linalg import expm

from repro.analysis.jpca import JPCA, condition_mean_trajectories, fit_skew_symmetric, rotation_quality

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


def test_golden_rotation():
    traj, q = _trajectories(_rotation())
    jp = JPCA(n_null=200).fit(traj, terminal_step=COUNTS, ball_count=COUNTS)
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
    jp = JPCA(n_null=0).fit(traj, terminal_step=COUNTS)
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
    ours = JPCA(n_null=0).fit(traj, terminal_step=COUNTS)
    assert ours.rotation_quality_ > jp.rotation_quality_ and ours.r2_skew_ > jp.r2_skew_


def test_symmetric_dynamics_give_low_share_and_no_rejection():
    rng = np.random.default_rng(5)
    traj, _ = _trajectories(np.diag([-0.2, 0.1]), initial_phase=rng.uniform(0, 2 * np.pi, N_COND))
    jp = JPCA(n_null=200).fit(traj)
    assert jp.r2_full_ > 0.9 and jp.rotational_share_ < 0.2
    assert jp.p_value_r2_skew_ > 0.05
    assert jp.p_values_["time_reversal"]["rotational_share"] > 0.05
    assert jp.p_values_["time_shuffle"]["rotation_quality_mad"] > 0.05


def test_cross_condition_mean_subtraction_keeps_condition_dependent_rotation():
    phases = np.linspace(0, 2 * np.pi, N_COND, endpoint=False)
    traj, _ = _trajectories(_rotation(0.5), initial_phase=phases)
    jp = JPCA(subtract_cross_condition_mean=True, n_null=0).fit(traj)
    assert jp.rotation_frequency_rad_per_step_ == pytest.approx(0.5, abs=0.01) and jp.rotational_share_ > 0.99


def test_terminal_window_ignores_steps_after_the_terminal_step():
    traj, _ = _trajectories(_rotation())
    rng = np.random.default_rng(9)
    for c, end in enumerate(COUNTS):  # after the final count the state wanders at random
        traj[c, end + 1 :] = rng.normal(0, 1.0, traj[c, end + 1 :].shape)
    windowed = JPCA(fit_window="terminal", n_null=0).fit(traj, terminal_step=COUNTS)
    padded = JPCA(n_null=0).fit(traj, terminal_step=COUNTS)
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
    jp = JPCA(n_null=0).fit(means, terminal_step=counts, ball_count=counts, pca_states=H.reshape(-1, N_UNITS))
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
