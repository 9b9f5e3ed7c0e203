"""jPCA of condition-mean trajectories (Churchland et al. 2012): Churchland's method, a midpoint variant and the
official code's variant, each a named preset of settings that can be overridden one by one.

Paper: Methods "Rotational dynamics" (PCA to K dimensions, fit dx = M x, M_skew = (M - M^T)/2, eigenfrequencies,
top jPC plane, rotation quality from position-velocity perpendicularity), Results "Rotational dynamics during
counting", Fig. 5h-k (terminal phase vs count: r = 0.974, slope 30.6 deg/count; omega 0.6-0.8 rad/step) and
Table 2 (R^2, quality). ``method="churchland"`` follows Churchland et al.'s MATLAB toolbox (``jPCA.m``,
``skewSymRegress.m``, ``getPhase.m``), ``method="official"`` the released code of the paper (reference notes
section 6, jPCA; section 7 item 9), ``method="midpoint"`` the package's earlier default. Settings and their
sources: docs/analysis.md.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal

import numpy as np
from scipy import stats
from sklearn.decomposition import PCA

from repro.analysis.selectivity import MIN_COUNTS, check_states_and_counts

_TINY = 1e-12


@dataclasses.dataclass(frozen=True)
class JPCASettings:
    """Every choice of a jPCA fit (docs/analysis.md gives each one's source).

    derivative: "forward" regresses dx_t = x_{t+1} - x_t on the state before the step, x_t (Churchland's
        ``preState``); "midpoint" on (x_t + x_{t+1}) / 2, exact for a discrete rotation.
    subtract_cross_condition_mean: subtract the mean over conditions at each step (after normalising).
    soft_normalize: None (off) or c: each unit divided by its range over all conditions and steps + c.
    pca_basis: "condition_means" (PCA on the condition-mean states) or "all_states" (on every single-sequence
        state; needs the states, see :func:`fit_hidden_states` or ``JPCA.fit(pca_states=...)``).
    frequency: "imag" reports |Im lambda| of M_skew; "cayley" 2 atan(|Im lambda| / 2), the exact per-step angle
        of a discrete rotation under the midpoint regression.
    skew_fit: "constrained" (least squares over skew-symmetric M, ``skewSymRegress``) or "antisymmetric_part"
        ((M - M^T) / 2 of the unconstrained fit).
    r2: "uncentred" (1 - SS(residual) / SS(dx)) or "pooled_variance" (1 - var(residual) / var(dx), elements
        pooled).
    plane: "orthonormal" (Im v, Re v of the +i omega eigenvector, orthonormalised: the flow runs jPC1 -> jPC2)
        or "eigenvector_parts" (Re v, Im v of the top eigenvector, not normalised).
    """

    derivative: Literal["forward", "midpoint"]
    subtract_cross_condition_mean: bool
    soft_normalize: float | None
    pca_basis: Literal["condition_means", "all_states"]
    frequency: Literal["imag", "cayley"]
    skew_fit: Literal["constrained", "antisymmetric_part"]
    r2: Literal["uncentred", "pooled_variance"]
    plane: Literal["orthonormal", "eigenvector_parts"]

    def __post_init__(self) -> None:
        choices = {
            "derivative": ("forward", "midpoint"),
            "pca_basis": ("condition_means", "all_states"),
            "frequency": ("imag", "cayley"),
            "skew_fit": ("constrained", "antisymmetric_part"),
            "r2": ("uncentred", "pooled_variance"),
            "plane": ("orthonormal", "eigenvector_parts"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}; got {getattr(self, name)!r}")
        if not isinstance(self.subtract_cross_condition_mean, bool | np.bool_):
            raise ValueError(
                f"subtract_cross_condition_mean must be True or False; got {self.subtract_cross_condition_mean!r}"
            )
        c = self.soft_normalize
        if c is not None and (isinstance(c, bool) or not np.isfinite(c) or c < 0):
            raise ValueError(f"soft_normalize must be None (off) or a number >= 0; got {c!r}")


# Named presets (docs/analysis.md, "jPCA settings"): Churchland et al. 2012's toolbox defaults, the package's
# earlier midpoint default, and the paper's released analysis code.
JPCA_METHODS: dict[str, JPCASettings] = {
    "churchland": JPCASettings(
        derivative="forward",
        subtract_cross_condition_mean=True,
        soft_normalize=10.0,
        pca_basis="condition_means",
        frequency="imag",
        skew_fit="constrained",
        r2="uncentred",
        plane="orthonormal",
    ),
    "midpoint": JPCASettings(
        derivative="midpoint",
        subtract_cross_condition_mean=False,
        soft_normalize=None,
        pca_basis="condition_means",
        frequency="cayley",
        skew_fit="constrained",
        r2="uncentred",
        plane="orthonormal",
    ),
    "official": JPCASettings(
        derivative="forward",
        subtract_cross_condition_mean=False,
        soft_normalize=None,
        pca_basis="all_states",
        frequency="imag",
        skew_fit="antisymmetric_part",
        r2="pooled_variance",
        plane="eigenvector_parts",
    ),
}


def condition_mean_trajectories(H: np.ndarray, ball_count: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean trajectory per ball count: ``H`` (n_sequences, n_steps, n_units) -> (counts, (n_counts, n_steps, n_units)).

    One condition per count (Fig. 5h-k). The true final step of count n is step n (sequence_length = n + 1);
    pass ``terminal_step=counts`` to :meth:`JPCA.fit` for it, or leave the default (last padded step).
    """
    H = np.asarray(H, dtype=float)
    if H.ndim != 3:
        raise ValueError(f"H must be 3-D (n_sequences, n_steps, n_units); got shape {H.shape}")
    _, ball_count = check_states_and_counts(H.reshape(H.shape[0], -1), ball_count)
    counts = np.unique(ball_count)
    return counts, np.stack([H[ball_count == n].mean(axis=0) for n in counts])


@functools.lru_cache(maxsize=16)
def _skew_basis(k: int) -> np.ndarray:
    """The K(K-1)/2 generators E_ij - E_ji (i < j) of the skew-symmetric K x K matrices, shape (P, K, K)."""
    i, j = np.triu_indices(k, k=1)
    basis = np.zeros((i.size, k, k))
    basis[np.arange(i.size), i, j] = 1.0
    basis[np.arange(i.size), j, i] = -1.0
    basis.flags.writeable = False
    return basis


def fit_skew_symmetric(x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """Least-squares M_skew minimising ||dx - x M^T||_F over skew-symmetric M (Churchland et al. 2012).

    Solved exactly as ordinary least squares over the K(K-1)/2 free parameters beta of M = sum_p beta_p G_p:
    the design column of G_p is vec(x G_p^T), so the normal equations are A beta = b with
    A_pq = tr(G_p C G_q^T), b_p = tr(G_p D), C = x^T x, D = x^T dx (cheaper than forming the design).
    """
    x = np.asarray(x, dtype=float)
    dx = np.asarray(dx, dtype=float)
    if x.ndim != 2 or x.shape != dx.shape:
        raise ValueError(f"x and dx must be 2-D of equal shape; got {x.shape} and {dx.shape}")
    basis = _skew_basis(x.shape[1])
    c, d = x.T @ x, x.T @ dx
    a = np.einsum("pij,jk,qik->pq", basis, c, basis)
    b = np.einsum("pij,ji->p", basis, d)
    beta = np.linalg.lstsq(a, b, rcond=None)[0]
    return np.einsum("p,pij->ij", beta, basis)


def _r2(dx: np.ndarray, pred: np.ndarray, form: str) -> float:
    """ "uncentred": 1 - SS(residual) / SS(dx) (Churchland's ``R2_Mskew_kD``); "pooled_variance": 1 -
    var(residual) / var(dx) over all elements (official code)."""
    if form == "pooled_variance":
        return float(1.0 - np.var(dx - pred) / np.var(dx))
    return float(1.0 - np.sum((dx - pred) ** 2) / np.sum(dx**2))


def _angles_deg(pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """Unsigned angle between each position and velocity vector (0-180 deg); degenerate pairs dropped."""
    norms = np.linalg.norm(pos, axis=1) * np.linalg.norm(vel, axis=1)
    ok = norms > _TINY
    cos = np.sum(pos[ok] * vel[ok], axis=1) / norms[ok]
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def rotation_quality(angles_deg: np.ndarray) -> tuple[float, float]:
    """Rotation quality from position-velocity angles: (mean-angle form, mean-absolute-deviation form).

    Official jPCA "rotation_quality" = clip(1 - |90 - mean angle| / 90, 0, 1) (Table 2 "Quality"); the official
    2-D "rotation_score" = clip(1 - mean |angle - 90| / 90, 0, 1) is stricter: angles of 0 and 180 deg average
    to 90 and score 1 in the first form, 0 in the second.
    """
    angles_deg = np.asarray(angles_deg, dtype=float)
    if angles_deg.size == 0:
        return np.nan, np.nan
    q_mean = 1.0 - abs(90.0 - angles_deg.mean()) / 90.0
    q_mad = 1.0 - np.mean(np.abs(angles_deg - 90.0)) / 90.0
    return float(np.clip(q_mean, 0.0, 1.0)), float(np.clip(q_mad, 0.0, 1.0))


def _fit_core(y: np.ndarray, pair_mask: np.ndarray, settings: JPCASettings) -> dict:
    """Dynamics fit, jPC plane and rotation quality on reduced trajectories y (n_cond, n_steps, K)."""
    k = y.shape[2]
    midpoint = settings.derivative == "midpoint"
    step = y[:, 1:] - y[:, :-1]
    state = 0.5 * (y[:, 1:] + y[:, :-1]) if midpoint else y[:, :-1]
    x, dx = state[pair_mask], step[pair_mask]
    m_full = dx.T @ np.linalg.pinv(x.T)  # M = dX^T pinv(X^T): the unconstrained least-squares fit
    if settings.skew_fit == "antisymmetric_part":
        m_skew = (m_full - m_full.T) / 2.0
    else:
        m_skew = fit_skew_symmetric(x, dx)
    r2_full = _r2(dx, x @ m_full.T, settings.r2)
    r2_skew = _r2(dx, x @ m_skew.T, settings.r2)
    frac = float(np.var(x @ m_skew.T) / np.var(dx))

    eigvals, eigvecs = np.linalg.eig(m_skew)
    order = np.argsort(-np.abs(eigvals.imag), kind="stable")
    eigvals, eigvecs = eigvals[order], eigvecs[:, order]
    if abs(eigvals[0].imag) <= _TINY:  # no rotation at all: fall back to the top two PCs
        plane = np.eye(k)[:2]
    elif settings.plane == "eigenvector_parts":
        # Official: jPC1 = Re, jPC2 = Im of the top eigenvector, not re-orthonormalised (notes section 6 (7)).
        plane = np.stack([eigvecs[:, 0].real, eigvecs[:, 0].imag])
    else:
        # Eigenvector v = a + ib of +i*omega: M a = -omega b, M b = omega a, so the orthonormalised basis
        # (b, a) turns counter-clockwise (jPC1 -> jPC2) under M_skew, as Churchland's getRealVs orients it.
        v = eigvecs[:, 0] if eigvals[0].imag > 0 else eigvecs[:, 0].conj()
        q, r = np.linalg.qr(np.stack([v.imag, v.real], axis=1))
        plane = (q * np.sign(np.diag(r))).T

    proj = y @ plane.T
    pstep = proj[:, 1:] - proj[:, :-1]
    ppos = 0.5 * (proj[:, 1:] + proj[:, :-1]) if midpoint else proj[:, :-1]
    pos, vel = ppos[pair_mask], pstep[pair_mask]
    angles = _angles_deg(pos, vel)
    q_mean, q_mad = rotation_quality(angles)
    cross = pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0]
    return {
        "M": m_full,
        "M_skew": m_skew,
        "r2_full": r2_full,
        "r2_skew": r2_skew,
        "rotational_share": r2_skew / r2_full if r2_full > 0 else np.nan,
        "rotation_variance_fraction_unclipped": frac,
        "eigenvalues": eigvals,
        "plane": plane,
        "projections": proj,
        "angles_deg": angles,
        "rotation_quality": q_mean,
        "rotation_quality_mad": q_mad,
        "rotation_direction": int(np.sign(np.mean(cross))) if cross.size else 0,
    }


_NULL_STATS = ("r2_skew", "rotational_share", "rotation_quality", "rotation_quality_mad")


_OFF = "off"  # soft_normalize=False or "off": no normalisation whatever the method


class JPCA:
    """jPCA of condition-mean trajectories (Churchland et al. 2012; Methods "Rotational dynamics"; Fig. 5h-k).

    Parameters
    ----------
    n_components : K, PCA dimensions before the dynamics fit (paper, official code and Churchland: 6).
    method : the preset of settings (:data:`JPCA_METHODS`; docs/analysis.md):
        "churchland" (default) is Churchland et al.'s toolbox: forward difference on the state before the step
        (``preState``), cross-condition mean subtracted, soft normalisation range + 10, PCA on the condition
        means, constrained skew-symmetric fit, uncentred R^2, omega = Im lambda, orthonormal plane.
        "midpoint" is the package's earlier default: dx regressed on the midpoint (x_t + x_{t+1})/2, which is
        exact for a discrete rotation (omega reported as 2 atan(|Im lambda|/2)); nothing subtracted or normalised.
        "official" reproduces the released code: forward difference, unconstrained M = dX^T pinv(X^T), M_skew =
        (M - M^T)/2 afterwards, R^2 from pooled-element variances, jPC1/jPC2 = Re/Im of the top eigenvector,
        PCA on all N*T states (pass them as ``pca_states``).
    derivative, subtract_cross_condition_mean, soft_normalize, frequency, skew_fit, r2, plane : override one
        setting of the preset (None keeps the method's; meanings in :class:`JPCASettings`). ``soft_normalize``
        takes a number c (divide each unit by its range + c), or False / "off" to switch it off.
    fit_window : "all" uses every step of every condition (official, Churchland: all analysed times);
        "terminal" only steps <= terminal_step.
    n_null, null, random_state : surrogate tests on the reduced trajectories (PCA kept; ``n_null=0`` skips).
        "time_reversal" reverses time in each condition with probability 1/2: a rotation then turns both ways
        and its skew fit collapses, while symmetric (decay/growth) dynamics stay symmetric and perpendicularity
        is kept, so it is the null for R^2_skew and the rotational share. "time_shuffle" permutes the steps
        within each condition (inside the fit window): it breaks temporal order, so it is the null for rotation
        quality. "both" (default) runs both; p = (1 + #{null >= observed}) / (1 + n_null), one-sided.
        ``p_value_r2_skew_`` uses time reversal, ``p_value_rotation_quality_`` (and ``_mad_``) time shuffling;
        ``p_values_[null][statistic]`` holds every combination. Shuffled steps give angles spread around 90 deg,
        so the mean-angle quality is often near 1 under the null: read it with its p-value, or use the MAD form.

    The settings used are ``settings_`` (a :class:`JPCASettings`; ``pca_basis`` says which states the PCA saw).
    Terminal phase: atan2(jPC2, jPC1) of each condition's state at ``terminal_step``, times
    ``rotation_direction_`` (so it increases along the flow whatever the plane's orientation), unwrapped in count
    order and regressed on count (``phase_slope_deg_per_count_``, ``phase_r_``). Phase is measured about the PCA
    centre (the data mean; after mean subtraction, the cross-condition mean), which is the rotation centre only
    if the trajectories cover whole cycles.
    """

    def __init__(
        self,
        n_components: int = 6,
        method: Literal["churchland", "midpoint", "official"] = "churchland",
        derivative: Literal["midpoint", "forward"] | None = None,
        subtract_cross_condition_mean: bool | None = None,
        fit_window: Literal["all", "terminal"] = "all",
        soft_normalize: float | bool | str | None = None,
        n_null: int = 1000,
        null: Literal["both", "time_reversal", "time_shuffle"] = "both",
        random_state: int | None = 0,
        frequency: Literal["imag", "cayley"] | None = None,
        skew_fit: Literal["constrained", "antisymmetric_part"] | None = None,
        r2: Literal["uncentred", "pooled_variance"] | None = None,
        plane: Literal["orthonormal", "eigenvector_parts"] | None = None,
    ) -> None:
        self.n_components = n_components
        self.method = method
        self.derivative = derivative
        self.subtract_cross_condition_mean = subtract_cross_condition_mean
        self.fit_window = fit_window
        self.soft_normalize = soft_normalize
        self.n_null = n_null
        self.null = null
        self.random_state = random_state
        self.frequency = frequency
        self.skew_fit = skew_fit
        self.r2 = r2
        self.plane = plane

    def resolved_settings(self, pca_states_given: bool | None = None) -> JPCASettings:
        """The method's preset with this estimator's overrides; ``pca_basis`` from whether states are given."""
        if self.method not in JPCA_METHODS:
            raise ValueError(f"method must be one of {tuple(JPCA_METHODS)}; got {self.method!r}")
        preset = JPCA_METHODS[self.method]
        changes: dict = {
            name: getattr(self, name)
            for name in (
                "derivative",
                "subtract_cross_condition_mean",
                "frequency",
                "skew_fit",
                "r2",
                "plane",
            )
            if getattr(self, name) is not None
        }
        if self.soft_normalize is False or self.soft_normalize == _OFF:
            changes["soft_normalize"] = None
        elif self.soft_normalize is not None:
            if isinstance(self.soft_normalize, bool | str):
                raise ValueError(
                    f"soft_normalize must be a number, False or 'off'; got {self.soft_normalize!r}"
                )
            changes["soft_normalize"] = float(self.soft_normalize)
        if pca_states_given is not None:
            changes["pca_basis"] = "all_states" if pca_states_given else "condition_means"
        return dataclasses.replace(preset, **changes)

    def _check_params(self) -> None:
        if self.fit_window not in ("all", "terminal"):
            raise ValueError(f"fit_window must be 'all' or 'terminal'; got {self.fit_window!r}")
        if self.null not in ("both", "time_reversal", "time_shuffle"):
            raise ValueError(f"null must be 'both', 'time_reversal' or 'time_shuffle'; got {self.null!r}")
        if self.n_components < 2:
            raise ValueError(f"n_components must be >= 2; got {self.n_components}")

    def _preprocess(self, trajectories: np.ndarray) -> np.ndarray:
        data = trajectories / self.scale_
        return data - self.cross_condition_mean_ if self.cross_condition_mean_ is not None else data

    def fit(
        self,
        trajectories: np.ndarray,
        terminal_step: np.ndarray | None = None,
        ball_count: np.ndarray | None = None,
        pca_states: np.ndarray | None = None,
    ) -> JPCA:
        """Fit on ``trajectories`` (n_conditions, n_steps, n_units), one condition per count.

        terminal_step : per-condition final step index (default: last step); the terminal phase is read there.
        ball_count : the count of each condition (default 1..n_conditions), the regressor of terminal phase.
        pca_states : optional (n_states, n_units) states to fit the PCA basis and centre on instead of the
            condition means, e.g. all N*T hidden states as the official code does.
        """
        self._check_params()
        traj = np.asarray(trajectories, dtype=float)
        if traj.ndim != 3:
            raise ValueError(f"trajectories must be 3-D (n_conditions, n_steps, n_units); got {traj.shape}")
        if not np.all(np.isfinite(traj)):
            raise ValueError("trajectories contain NaN or infinite values")
        n_cond, n_steps, n_units = traj.shape
        if n_cond < MIN_COUNTS or n_steps < 3:
            raise ValueError(f"need >= {MIN_COUNTS} conditions and >= 3 steps; got {n_cond} and {n_steps}")
        settings = self.resolved_settings(pca_states_given=pca_states is not None)
        self.settings_ = settings
        self.derivative_ = settings.derivative

        terminal = np.full(n_cond, n_steps - 1) if terminal_step is None else np.asarray(terminal_step)
        if terminal.shape != (n_cond,) or np.any(terminal != np.round(terminal)):
            raise ValueError(f"terminal_step must hold {n_cond} integers; got {terminal!r}")
        terminal = terminal.astype(int)
        if np.any((terminal < 1) | (terminal > n_steps - 1)):
            raise ValueError(f"terminal_step must lie in 1..{n_steps - 1}; got {terminal}")
        counts = np.arange(1, n_cond + 1) if ball_count is None else np.asarray(ball_count, dtype=float)
        if counts.shape != (n_cond,) or not np.all(np.isfinite(counts)):
            raise ValueError(f"ball_count must hold {n_cond} finite values; got {counts!r}")
        if np.unique(counts).size < MIN_COUNTS:
            raise ValueError(f"need at least {MIN_COUNTS} distinct ball counts for the phase regression")
        self.terminal_step_, self.ball_count_ = terminal, counts

        # Churchland's jPCA.m: normFactors = range(bigA) + softenNorm over all conditions and times, applied
        # before the cross-condition mean is computed and subtracted.
        self.scale_ = np.ones(n_units)
        if settings.soft_normalize is not None:
            self.scale_ = np.ptp(traj.reshape(-1, n_units), axis=0) + settings.soft_normalize
            if np.any(self.scale_ <= 0):
                raise ValueError(
                    "soft_normalize=0 divides by each unit's range, and a unit is constant: give c > 0"
                )
        self.cross_condition_mean_ = None
        if settings.subtract_cross_condition_mean:
            if pca_states is not None:
                raise ValueError("pca_states cannot be combined with subtract_cross_condition_mean")
            self.cross_condition_mean_ = (traj / self.scale_).mean(axis=0)
        data = self._preprocess(traj)

        steps = np.arange(n_steps)
        if self.fit_window == "all":
            valid = np.ones((n_cond, n_steps), dtype=bool)
        else:
            valid = steps[None, :] <= terminal[:, None]
        self.pair_mask_ = valid[:, 1:] & valid[:, :-1]

        if pca_states is None:
            fit_states = data[valid]
        else:
            fit_states = np.asarray(pca_states, dtype=float)
            if fit_states.ndim != 2 or fit_states.shape[1] != n_units or not np.all(np.isfinite(fit_states)):
                raise ValueError(f"pca_states must be finite with shape (n_states, {n_units})")
            fit_states = fit_states / self.scale_
        k = min(self.n_components, n_units, fit_states.shape[0] - 1)
        if k < 2:
            raise ValueError("too few states or units for a 2-D jPC plane")
        self.n_components_ = k
        self.pca_ = PCA(n_components=k, svd_solver="full").fit(fit_states)
        self.explained_variance_ratio_ = self.pca_.explained_variance_ratio_
        self.trajectories_pca_ = self.pca_.transform(data.reshape(-1, n_units)).reshape(n_cond, n_steps, k)

        core = _fit_core(self.trajectories_pca_, self.pair_mask_, settings)
        self.M_, self.M_skew_ = core["M"], core["M_skew"]
        self.r2_full_, self.r2_skew_ = core["r2_full"], core["r2_skew"]
        self.rotational_share_ = core["rotational_share"]
        self.rotation_variance_fraction_unclipped_ = core["rotation_variance_fraction_unclipped"]
        self.rotation_variance_fraction_ = float(
            np.clip(self.rotation_variance_fraction_unclipped_, 0.0, 1.0)
        )
        self.eigenvalues_ = core["eigenvalues"]
        imag = np.sort(np.abs(self.eigenvalues_.imag[self.eigenvalues_.imag > _TINY]))[::-1]
        rate = 2.0 * np.arctan(imag / 2.0) if settings.frequency == "cayley" else imag
        self.eigenfrequencies_rad_per_step_ = rate
        self.rotation_frequency_rad_per_step_ = float(rate[0]) if rate.size else 0.0
        self.rotation_period_steps_ = (
            2.0 * np.pi / self.rotation_frequency_rad_per_step_ if rate.size else np.inf
        )
        self.jpc_plane_ = core["plane"]  # (2, K), rows jPC1, jPC2 in PCA coordinates
        self.jpc_axes_ = self.jpc_plane_ @ self.pca_.components_  # (2, n_units) in (normalised) unit space
        self.projections_ = core["projections"]  # (n_cond, n_steps, 2)
        self.angles_deg_ = core["angles_deg"]
        self.mean_angle_deg_ = float(self.angles_deg_.mean()) if self.angles_deg_.size else np.nan
        self.rotation_quality_, self.rotation_quality_mad_ = (
            core["rotation_quality"],
            core["rotation_quality_mad"],
        )
        self.rotation_direction_ = core[
            "rotation_direction"
        ]  # +1 counter-clockwise jPC1 -> jPC2, -1 clockwise

        self._terminal_phase()
        self._null_test()
        return self

    def _terminal_phase(self) -> None:
        """Terminal phase per count, unwrapped along count order, regressed on count (Fig. 5j,k)."""
        order = np.argsort(self.ball_count_, kind="stable")
        end = self.projections_[order, self.terminal_step_[order]]
        direction = self.rotation_direction_ or 1
        phase = np.unwrap(direction * np.arctan2(end[:, 1], end[:, 0]))
        self.terminal_phase_rad_ = np.empty_like(phase)
        self.terminal_phase_rad_[order] = phase  # in the caller's condition order
        self.terminal_phase_deg_ = np.degrees(self.terminal_phase_rad_)
        fit = stats.linregress(self.ball_count_[order], np.degrees(phase))
        self.phase_slope_deg_per_count_ = float(fit.slope)
        self.phase_intercept_deg_ = float(fit.intercept)
        self.phase_r_ = float(fit.rvalue)
        self.phase_p_value_ = float(fit.pvalue)

    def _null_test(self) -> None:
        """Surrogate distributions of the rotation statistics and one-sided p-values (see class docstring)."""
        kinds = ("time_reversal", "time_shuffle") if self.null == "both" else (self.null,)
        observed = {name: getattr(self, name + "_") for name in _NULL_STATS}
        self.null_ = {kind: {name: np.empty(0) for name in _NULL_STATS} for kind in kinds}
        self.p_values_ = {kind: dict.fromkeys(_NULL_STATS, np.nan) for kind in kinds}
        rng = np.random.default_rng(self.random_state)
        y = self.trajectories_pca_
        n_cond, n_steps, _ = y.shape
        last = self.terminal_step_ if self.fit_window == "terminal" else np.full(n_cond, n_steps - 1)
        for kind in kinds if self.n_null > 0 else ():
            draws = {name: np.empty(self.n_null) for name in _NULL_STATS}
            for i in range(self.n_null):
                surrogate = y.copy()
                for c in range(n_cond):
                    window = np.arange(last[c] + 1)
                    if kind == "time_shuffle":
                        surrogate[c, window] = y[c, rng.permutation(window)]
                    elif rng.random() < 0.5:
                        surrogate[c, window] = y[c, window[::-1]]
                core = _fit_core(surrogate, self.pair_mask_, self.settings_)
                for name in _NULL_STATS:
                    draws[name][i] = core[name]
            for name in _NULL_STATS:
                values = draws[name]
                self.null_[kind][name] = values
                finite = values[np.isfinite(values)]
                if np.isfinite(observed[name]) and finite.size:
                    hits = np.sum(finite >= observed[name] - 1e-12)
                    self.p_values_[kind][name] = float((1 + hits) / (1 + finite.size))
        # Headline p-values: consistent rotation direction (R^2_skew) against time reversal, and
        # perpendicularity (quality) against time shuffling; each null is blind to the other property.
        reversal = self.p_values_.get("time_reversal", self.p_values_.get("time_shuffle"))
        shuffle = self.p_values_.get("time_shuffle", self.p_values_.get("time_reversal"))
        self.p_value_r2_skew_ = reversal["r2_skew"]
        self.p_value_rotation_quality_ = shuffle["rotation_quality"]
        self.p_value_rotation_quality_mad_ = shuffle["rotation_quality_mad"]

    def transform(self, trajectories: np.ndarray) -> np.ndarray:
        """Project trajectories (n_conditions, n_steps, n_units) onto the fitted jPC plane -> (..., 2)."""
        traj = np.asarray(trajectories, dtype=float)
        if traj.ndim != 3 or traj.shape[2] != self.scale_.size:
            raise ValueError(f"trajectories must be (n_conditions, n_steps, {self.scale_.size})")
        if self.cross_condition_mean_ is not None and traj.shape[1] != self.cross_condition_mean_.shape[0]:
            raise ValueError("trajectories must have as many steps as the fitted ones")
        data = self._preprocess(traj)
        reduced = self.pca_.transform(data.reshape(-1, traj.shape[2])).reshape(*traj.shape[:2], -1)
        return reduced @ self.jpc_plane_.T


def fit_hidden_states(
    H: np.ndarray,
    ball_count: np.ndarray,
    method: Literal["churchland", "midpoint", "official"] = "churchland",
    *,
    terminal: Literal["true_final", "padded_last"] = "true_final",
    pca_basis: Literal["condition_means", "all_states"] | None = None,
    n_null: int = 0,
    **overrides: object,
) -> JPCA:
    """jPCA of the count-mean trajectories of hidden states ``H`` (n_sequences, n_steps, n_units).

    One condition per count (:func:`condition_mean_trajectories`). ``terminal``: read the terminal phase at
    step n for count n (the last real frame; "true_final") or at the last padded step ("padded_last").
    ``pca_basis`` (default: the method's) fits the PCA on the condition means or on all n_sequences * n_steps
    states (the official code). ``overrides`` are :class:`JPCA` settings (``derivative=...`` etc.).
    """
    if terminal not in ("true_final", "padded_last"):
        raise ValueError(f"terminal must be 'true_final' or 'padded_last'; got {terminal!r}")
    H = np.asarray(H, dtype=float)
    counts, traj = condition_mean_trajectories(H, ball_count)
    jp = JPCA(method=method, n_null=n_null, **overrides)  # type: ignore[arg-type]
    basis = pca_basis or jp.resolved_settings().pca_basis
    if basis not in ("condition_means", "all_states"):
        raise ValueError(f"pca_basis must be 'condition_means' or 'all_states'; got {basis!r}")
    if terminal == "true_final" and np.any((counts < 1) | (counts > H.shape[1] - 1)):
        raise ValueError(
            f"ball counts must lie in 1..{H.shape[1] - 1} to read the phase at step n; got {counts}"
        )
    return jp.fit(
        traj,
        terminal_step=counts.astype(int) if terminal == "true_final" else None,
        ball_count=counts,
        pca_states=H.reshape(-1, H.shape[2]) if basis == "all_states" else None,
    )
