"""Frame diagnostics: how distinct the frames of a counting sequence are, and what a linear readout of an encoder's
features can tell from them ("where the count is lost").

Inputs are plain arrays: ``X`` (n_frames, D), the real frames of every sequence one after another (pixels
flattened, or an encoder's features), and ``lengths`` (n_sequences,), the real frames per sequence (N + 1: the
home frame, then one per visited ball). Padding is rebuilt here as the DataModule pads: steps N+1 .. steps-1
repeat frame N. Nothing here reads files or plots.

**Distinctness** (`distinctness`), per validation sequence, averaged over its steps, then over sequences:

- ``visit_consecutive``: d(frame t-1, frame t) for t = 1..N (t = 1 is home frame -> first visit);
- ``visit_nearest_other``: min over the sequence's other visits s != t (1..N) of d(frame t, frame s), for sequences
  with N >= 2: whether a new visit looks new, or like one already made;
- ``padded_repeat``: d(frame t-1, frame t) for t = N+1..steps-1, computed on the padded frames (exact repeats);
- ``other_sequence``: d(frame t, frame t of another sequence), t = 1..N, the other drawn at random: the scale of
  two unrelated views.

Distances (`DISTANCES`): ``mean_abs`` = mean |a - b| over the D values (pixels: grey levels 0..255);
``normalised_l2`` = ||a - b|| / sqrt((||a||^2 + ||b||^2) / 2), scale-free (0: equal, sqrt(2): orthogonal).

**Probes** (`HeldOutProbe`): sklearn `LogisticRegression` on standardised features, fitted and scored on folds of
whole sequences (no sequence is in both the fit and the score part of a fold), so every sample gets a held-out
prediction; beside it the majority class of each fold's fit part. Intervals: bootstrap over sequences (a
sequence's samples are resampled together, since its frames are not independent), 95 % percentile.

- "new visit or repeat?" (`new_visit_pairs`): for every padded step t = 1..steps-1 the pair (t-1, t), label 1 at
  a real visit (t <= N), 0 at a padded repeat; the input is the feature difference f(t) - f(t-1) (``signed``) or
  its absolute value (``abs``). A repeat's difference is exactly 0; a signed difference of either sign at a
  visit is not linearly separable from 0 in general, its absolute value is.
- "how many balls in view?": one sample per real frame, label the simulation's ``visible_balls``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

DISTANCES = ("mean_abs", "normalised_l2")
DISTINCTNESS = ("visit_consecutive", "visit_nearest_other", "padded_repeat", "other_sequence")
PADDED_STEPS = 11  # steps 0..10, the DataModule's `max_len` for counts up to 10


def _frames(X: np.ndarray, name: str = "X") -> np.ndarray:
    X = np.asarray(X)
    if X.ndim < 2 or X.shape[0] == 0:
        raise ValueError(f"{name} must be (n_frames, ...) with at least one frame, got shape {X.shape}")
    X = X.reshape(X.shape[0], -1).astype(np.float64)
    if not np.isfinite(X).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    return X


def _lengths(lengths: np.ndarray | Sequence[int], n_frames: int, steps: int) -> np.ndarray:
    out = np.asarray(lengths)
    if out.ndim != 1 or out.size == 0 or not np.issubdtype(out.dtype, np.integer) or (out < 1).any():
        raise ValueError(f"lengths must be a non-empty 1-D array of integers >= 1, got shape {out.shape}")
    if int(out.sum()) != n_frames:
        raise ValueError(f"lengths sum to {int(out.sum())} frames but X has {n_frames}")
    if out.max() > steps:
        raise ValueError(f"lengths: a sequence has {int(out.max())} frames, more than steps={steps}")
    return out.astype(np.int64)


def padded_index(lengths: np.ndarray | Sequence[int], steps: int = PADDED_STEPS) -> np.ndarray:
    """``[n_sequences, steps]`` row of X at every padded step: real frames, then the last one repeated."""
    lengths = np.asarray(lengths, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    t = np.arange(steps)[None, :]
    return offsets[:-1, None] + np.minimum(t, lengths[:, None] - 1)


def distance(a: np.ndarray, b: np.ndarray, kind: str) -> np.ndarray:
    """Row-wise distance between ``a`` and ``b`` (same shape, (n, D)) of kind `DISTANCES`."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"a has shape {a.shape} but b {b.shape}")
    if kind == "mean_abs":
        return np.abs(a - b).mean(axis=-1)
    if kind == "normalised_l2":
        scale = np.sqrt(0.5 * ((a**2).sum(-1) + (b**2).sum(-1)))
        d = np.linalg.norm(a - b, axis=-1)
        return np.divide(d, scale, out=np.zeros_like(d), where=scale > 0)
    raise ValueError(f"kind must be one of {DISTANCES}, got {kind!r}")


def distinctness(
    X: np.ndarray,
    lengths: np.ndarray | Sequence[int],
    kind: str = "normalised_l2",
    steps: int = PADDED_STEPS,
    seed: int = 0,
) -> dict[str, np.ndarray]:
    """Per sequence, the mean distance of each quantity of `DISTINCTNESS` (module docstring); NaN where a
    sequence has none (no padded step at N = steps-1, no other visit at N = 1)."""
    X = _frames(X)
    lengths = _lengths(lengths, X.shape[0], steps)
    if kind not in DISTANCES:
        raise ValueError(f"kind must be one of {DISTANCES}, got {kind!r}")
    n = lengths.size
    idx = padded_index(lengths, steps)
    out = {k: np.full(n, np.nan) for k in DISTINCTNESS}
    rng = np.random.default_rng(seed)
    for i in range(n):
        visits = lengths[i] - 1  # N
        rows = idx[i]
        d_step = distance(X[rows[:-1]], X[rows[1:]], kind)  # d(t-1, t), t = 1..steps-1
        if visits >= 1:
            out["visit_consecutive"][i] = d_step[:visits].mean()
        if visits < steps - 1:
            out["padded_repeat"][i] = d_step[visits:].mean()
        if visits >= 2:
            v = X[rows[1 : visits + 1]]
            pair = distance(v[:, None, :].repeat(visits, 1), v[None, :, :].repeat(visits, 0), kind)
            np.fill_diagonal(pair, np.inf)
            out["visit_nearest_other"][i] = pair.min(axis=1).mean()
        if visits >= 1 and n > 1:
            others = rng.choice(np.delete(np.arange(n), i), size=visits)
            t = np.arange(1, visits + 1)
            out["other_sequence"][i] = distance(X[rows[t]], X[idx[others, t]], kind).mean()
    return out


def new_visit_pairs(
    X: np.ndarray,
    lengths: np.ndarray | Sequence[int],
    form: str = "signed",
    steps: int = PADDED_STEPS,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The "new visit or repeat?" samples: for every sequence and padded step t = 1..steps-1, the difference
    f(t) - f(t-1) (``form="signed"``) or its absolute value (``"abs"``), label 1 for t <= N, 0 for a padded
    repeat, and the sequence index. Returns ``(Z [n*(steps-1), D], y, groups)``."""
    X = _frames(X)
    lengths = _lengths(lengths, X.shape[0], steps)
    if form not in ("signed", "abs"):
        raise ValueError(f"form must be 'signed' or 'abs', got {form!r}")
    idx = padded_index(lengths, steps)
    Z = X[idx[:, 1:]] - X[idx[:, :-1]]  # [n, steps-1, D]
    if form == "abs":
        Z = np.abs(Z)
    t = np.arange(1, steps)[None, :]
    y = (t <= (lengths[:, None] - 1)).astype(np.int64)
    groups = np.repeat(np.arange(lengths.size), steps - 1)
    return Z.reshape(-1, X.shape[1]), y.ravel(), groups


def sequence_folds(
    groups: np.ndarray, n_splits: int = 5, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(fit_rows, score_rows)`` per fold: whole groups (sequences) assigned to folds at random."""
    groups = np.asarray(groups)
    if groups.ndim != 1:
        raise ValueError(f"groups must be 1-D, got shape {groups.shape}")
    unique = np.unique(groups)
    if unique.size < n_splits:
        raise ValueError(f"groups: {unique.size} sequences cannot fill n_splits={n_splits} folds")
    fold_of = dict(
        zip(np.random.default_rng(seed).permutation(unique), np.arange(unique.size) % n_splits, strict=True)
    )
    fold = np.array([fold_of[g] for g in groups])
    return [(np.flatnonzero(fold != k), np.flatnonzero(fold == k)) for k in range(n_splits)]


def bootstrap_interval(
    values: np.ndarray,
    groups: np.ndarray | None = None,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> tuple[float, float, float]:
    """``(mean, low, high)`` of ``values``; the interval resamples whole groups (all samples of one sequence
    together) when ``groups`` is given, single values otherwise; NaNs are left out."""
    values = np.asarray(values, dtype=np.float64)
    groups = np.arange(values.size) if groups is None else np.asarray(groups)
    if values.ndim != 1 or groups.shape != values.shape:
        raise ValueError(
            f"values must be 1-D with one group each, got shapes {values.shape} and {groups.shape}"
        )
    keep = ~np.isnan(values)
    values, groups = values[keep], groups[keep]
    if values.size == 0:
        return (np.nan, np.nan, np.nan)
    _, inverse = np.unique(groups, return_inverse=True)
    sums = np.bincount(inverse, weights=values)
    counts = np.bincount(inverse).astype(np.float64)
    draw = np.random.default_rng(seed).integers(0, sums.size, size=(n_boot, sums.size))
    boot = sums[draw].sum(1) / counts[draw].sum(1)
    alpha = (1 - level) / 2
    return (float(values.mean()), float(np.quantile(boot, alpha)), float(np.quantile(boot, 1 - alpha)))


class HeldOutProbe:
    """A linear probe scored on held-out sequences. ``fit(X, y, groups)`` fits one standardised
    `LogisticRegression` per fold of `sequence_folds` and predicts that fold's held-out samples.

    Learned: ``pred_`` (held-out prediction per sample), ``correct_``, ``majority_correct_`` (the fold's fit-part
    majority class), ``accuracy_`` and ``majority_accuracy_`` as ``(mean, low, high)`` with the sequence
    bootstrap, ``folds_`` (fit_rows, score_rows), ``n_samples_``, ``n_sequences_``."""

    def __init__(self, n_splits: int = 5, C: float = 1.0, max_iter: int = 2000, seed: int = 0) -> None:
        self.n_splits, self.C, self.max_iter, self.seed = n_splits, C, max_iter, seed

    def fit(self, X: np.ndarray, y: np.ndarray, groups: np.ndarray) -> HeldOutProbe:
        from sklearn.linear_model import LogisticRegression
        from sklearn.pipeline import make_pipeline
        from sklearn.preprocessing import StandardScaler

        X = _frames(X)
        y, groups = np.asarray(y), np.asarray(groups)
        if y.shape != (X.shape[0],):
            raise ValueError(f"y must have one label per row of X ({X.shape[0]}), got shape {y.shape}")
        if groups.shape != (X.shape[0],):
            raise ValueError(
                f"groups must have one sequence per row of X ({X.shape[0]}), got shape {groups.shape}"
            )
        self.folds_ = sequence_folds(groups, self.n_splits, self.seed)
        pred = np.empty_like(y)
        majority = np.empty_like(y)
        for fit_rows, score_rows in self.folds_:
            classes, counts = np.unique(y[fit_rows], return_counts=True)
            majority[score_rows] = classes[counts.argmax()]
            if classes.size == 1:
                pred[score_rows] = classes[0]
                continue
            model = make_pipeline(StandardScaler(), LogisticRegression(C=self.C, max_iter=self.max_iter))
            model.fit(X[fit_rows], y[fit_rows])
            pred[score_rows] = model.predict(X[score_rows])
        self.pred_ = pred
        self.correct_ = (pred == y).astype(np.float64)
        self.majority_correct_ = (majority == y).astype(np.float64)
        self.accuracy_ = bootstrap_interval(self.correct_, groups, seed=self.seed)
        self.majority_accuracy_ = bootstrap_interval(self.majority_correct_, groups, seed=self.seed)
        self.n_samples_, self.n_sequences_ = int(y.size), int(np.unique(groups).size)
        return self
