"""Claims 5 and 6: the learning curves and the per-number accuracy, on the default reading.

Claim 5 reads each run's validation history (`readings.history_key`); claim 6 the per-number accuracy of its
epoch captures at the default reading (the history's `val/acc_number_<n>` is padded step 10). Both are gated on
the floor at the best capture, and judged against the null that puts the step-only predictor (a flat curve at
the floor, the counts it gets right), or the clock-only network, in place of E3.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

from repro import readings
from repro.reporting.claims.evidence import Evidence, fmt
from repro.reporting.claims.rules import (
    EARLY_SHARE,
    LATENT_ABOVE_FLOOR_PTS,
    LATENT_MAX_EPOCHS,
    LATENT_MIN_EPOCHS,
    ORDER_RHO,
    PARTIAL,
    PARTIAL_BOUND,
    SHARP_SHARE,
    SHARP_WINDOW_EPOCHS,
    SMOOTH,
    V_EARLY_FLOOR,
    V_EARLY_OF_PLATEAU,
    V_LATE_GAIN_PTS,
    NotTestable,
    Null,
    Outcome,
    Part,
    judge,
    null,
    threshold,
)
from repro.tracking.reader import RunRecord

DEFAULT = readings.DEFAULT_READING


# --- claim 5 -----------------------------------------------------------------------------------------------
def smoothed_curve(run: RunRecord) -> pd.Series:
    """The default reading's validation accuracy (`readings.history_key`), a centred moving mean over
    `SMOOTH` validations."""
    key = readings.history_key(run.history, DEFAULT)
    if key is None:
        raise NotTestable(f"{run.label}: no validation accuracy history")
    curve = run.history[key].dropna().sort_index()
    if len(curve) < 3:
        raise NotTestable(f"{run.label}: {len(curve)} validated epochs")
    return curve.rolling(SMOOTH, center=True, min_periods=1).mean()


def latent_period(curve: pd.Series, floor: float) -> float | None:
    """The last validated epoch at or below the clock's level (``floor``, the step-only floor: the clock-only
    null's accuracy) + `LATENT_ABOVE_FLOOR_PTS` before the curve first rises above it (0 when the first
    validation is already above); None when it never rises above it."""
    above = curve.to_numpy() > floor + LATENT_ABOVE_FLOOR_PTS / 100
    if not above.any():
        return None
    first = int(np.argmax(above))
    return float(curve.index[first - 1]) if first > 0 else 0.0


def sharp_share(curve: pd.Series) -> float:
    """The largest gain over any `SHARP_WINDOW_EPOCHS`-epoch window, as a share of the whole gain (the maximum
    minus the first validation); 0 for a curve that does not rise (no transition at all)."""
    v, e = curve.to_numpy(), curve.index.to_numpy(dtype=float)
    total = v.max() - v[0]
    if total <= 0:
        return 0.0
    best = max(
        v[j] - v[i] for i in range(len(v)) for j in range(i, len(v)) if e[j] - e[i] <= SHARP_WINDOW_EPOCHS
    )
    return float(best / total)


def early_plateau(curve: pd.Series) -> tuple[float, float]:
    """(the share of its plateau a curve reaches in the first `EARLY_SHARE` of the epochs, the points it gains
    after): plateau = the mean of the last `EARLY_SHARE` of the epochs."""
    last = float(curve.index[-1])
    early = curve[curve.index <= EARLY_SHARE * last]
    late = curve[curve.index >= (1 - EARLY_SHARE) * last]
    if early.empty:
        raise NotTestable(f"no validation in the first {round(100 * EARLY_SHARE)} % of the epochs")
    plateau = float(late.mean())
    return float(early.max() / plateau) if plateau > 0 else math.nan, 100 * (plateau - float(early.iloc[-1]))


def _seed_list(values: Sequence[float], digits: int = 0) -> str:
    return ", ".join(f"{v:.{digits}f}" for v in values)


def latent_in_window(epochs: float) -> bool:
    """The paper's "approximately 20-50 epochs": `LATENT_MIN_EPOCHS` <= ``epochs`` <= `LATENT_MAX_EPOCHS`."""
    return bool(LATENT_MIN_EPOCHS <= epochs <= LATENT_MAX_EPOCHS)


def _latent_parts(
    e: Sequence[tuple[str, pd.Series, float]], v: Sequence[pd.Series]
) -> tuple[list[Part], str]:
    """Claim 5's parts on E3's (label, curve, floor) and V1's curves."""
    latent = []
    for label, curve, floor in e:
        got = latent_period(curve, floor)
        if got is None:
            raise NotTestable(
                f"{label}: its curve never rises above the clock's level + {LATENT_ABOVE_FLOOR_PTS:g} points (the "
                f"step-only floor, {100 * floor:.1f} + {LATENT_ABOVE_FLOOR_PTS:g} %): no latent period to measure"
            )
        latent.append(got)
    latent_a = np.array(latent)
    sharp = np.array([sharp_share(c) for _, c, _ in e])
    vv = np.array([early_plateau(c) for c in v])
    parts = [
        threshold(latent_a.mean(), latent_in_window(latent_a.mean()),
                  f"E3 latent period (smoothed accuracy ≤ the clock's level, the step-only floor that the clock-only "
                  f"null reaches, + {LATENT_ABOVE_FLOOR_PTS:g} points) {latent_a.mean():.0f} epochs (seeds "
                  f"{_seed_list(latent_a)}; {LATENT_MIN_EPOCHS}-{LATENT_MAX_EPOCHS} needed, the paper's "
                  '"approximately 20-50")'),
        threshold(sharp.mean(), bool(sharp.mean() >= SHARP_SHARE),
                  f"E3 largest {SHARP_WINDOW_EPOCHS}-epoch gain {sharp.mean():.2f} of its whole gain "
                  f"(seeds {_seed_list(sharp, 2)}; ≥ {SHARP_SHARE:g} needed)"),
        threshold(vv[:, 0].mean(), bool(vv[:, 0].mean() >= V_EARLY_OF_PLATEAU),
                  f"V1 reaches {vv[:, 0].mean():.2f} of its plateau in the first {round(100 * EARLY_SHARE)} % "
                  f"of the epochs (≥ {V_EARLY_OF_PLATEAU:g} needed)"),
        threshold(vv[:, 1].mean(), bool(vv[:, 1].mean() < V_LATE_GAIN_PTS),
                  f"V1 gains {vv[:, 1].mean():+.1f} points after (< {V_LATE_GAIN_PTS:g} needed)"),
    ]  # fmt: skip
    ours = (
        f"E3 latent {fmt(latent_a, 0)} epochs, sharp share {fmt(sharp, 2)}; V1 early share {fmt(vv[:, 0], 2)}"
    )
    return parts, ours


def latent_period_claim(ev: Evidence) -> Outcome:
    e_runs, v_runs = ev.seeds("E3"), ev.seeds("V1")
    floor = ev.floor(("E3", "V1"), DEFAULT)
    e_floor = {r.run_id: float(ev.step_only_scores(r, DEFAULT).mean()) for r in e_runs}
    ours: list[str] = []

    def parts() -> list[Part]:
        e = [(r.label, smoothed_curve(r), e_floor[r.run_id]) for r in e_runs]
        got, text = _latent_parts(e, [smoothed_curve(r) for r in v_runs])
        ours.append(text)
        return got

    def nulls() -> Null:
        v = [smoothed_curve(r) for r in v_runs]
        clock = ev.clock_runs()
        if clock:
            e = [(r.label, smoothed_curve(r), e_floor[e_runs[0].run_id]) for r in clock]
        else:  # the step-only predictor scores its floor at every epoch
            c = smoothed_curve(e_runs[0])
            e = [
                ("step-only predictor", pd.Series(e_floor[r.run_id], c.index), e_floor[r.run_id])
                for r in e_runs
            ]
        return null(ev.null_name().replace("rows", "row E3"), lambda: _latent_parts(e, v))

    out = judge(parts, "-", floor, nulls, ev.still_learning([*e_runs, *v_runs]))
    return dataclasses.replace(out, ours=ours[0]) if ours else out


# --- claim 6 -----------------------------------------------------------------------------------------------
def per_number(ev: Evidence, run: RunRecord, reading: str = DEFAULT) -> pd.DataFrame:
    """Accuracy per number (columns) at each epoch capture of ``run`` (index: epoch) under ``reading``."""

    def of(cap: dict[str, np.ndarray]) -> pd.Series:
        counts = cap["ball_count"].astype(np.int64)
        return pd.Series(readings.sequence_scores(cap, reading)).groupby(counts).mean()

    names = sorted(n for n in run.hidden_state_names() if n.startswith("epoch_"))
    if len(names) < 2:
        raise NotTestable(f"{run.label}: {len(names)} epoch capture(s), 2 needed for per-number curves")
    try:
        lines = {int(n.removeprefix("epoch_")): of(ev.capture(run, n)) for n in names}
    except KeyError as err:
        raise NotTestable(f"{run.label}: a capture lacks {err}") from None
    return pd.DataFrame(lines).T.sort_index()


def step_only_per_number(
    ev: Evidence, run: RunRecord, epochs: pd.Index, reading: str = DEFAULT
) -> pd.DataFrame:
    """The step-only predictor's accuracy per number on ``run``'s validation sequences, the same at every epoch."""
    cap = ev.step_only_capture(run)
    line = (
        pd.Series(readings.sequence_scores(cap, reading)).groupby(cap["ball_count"].astype(np.int64)).mean()
    )
    return pd.DataFrame([line] * len(epochs), index=epochs)


def acquisition_order(frame: pd.DataFrame, counts: Sequence[int]) -> float:
    """Spearman ρ of number vs the first epoch its accuracy reaches 50 % (never: after the last); NaN when
    none of ``counts`` ever reaches it."""
    epochs = []
    for n in counts:
        hit = frame[n][frame[n] >= 0.5]
        epochs.append(float(hit.index[0]) if len(hit) else float(frame.index.max() + 1))
    if len(set(epochs)) < 2:
        return math.nan
    return float(sps.spearmanr(counts, epochs).statistic)


def partial_share(frame: pd.DataFrame, counts: Sequence[int]) -> float:
    """The share of (number, capture) cells with an accuracy strictly inside `PARTIAL`."""
    v = frame[list(counts)].to_numpy(dtype=float)
    v = v[~np.isnan(v)]
    return float(((v > PARTIAL[0]) & (v < PARTIAL[1])).mean())


def early_accuracy(frame: pd.DataFrame, n: int) -> float:
    """The mean accuracy on number ``n`` over the captures in the first `EARLY_SHARE` of the epochs."""
    col = frame[n].dropna() if n in frame else pd.Series(dtype=float)
    early = col[col.index <= EARLY_SHARE * float(frame.index.max())]
    return float(early.mean()) if len(early) else math.nan


def _per_number_parts(
    e: Sequence[pd.DataFrame], v: Sequence[pd.DataFrame], beyond: Sequence[int]
) -> tuple[list[Part], str]:
    """Claim 6's parts on E3's and V1's per-number frames, E3's over the numbers ``beyond`` the null's."""
    if not beyond:
        raise NotTestable("the step-only predictor gets every number right: no number to acquire beyond it")
    span = f"{beyond[0]}-{beyond[-1]}" if len(beyond) > 1 else str(beyond[0])
    order = np.array([acquisition_order(f, beyond) for f in e])
    if np.isnan(order).all():
        raise NotTestable(
            f"E3 reaches 50 % on none of {span}: it acquires no number the step-only predictor misses"
        )
    e_partial = np.array([partial_share(f, beyond) for f in e])
    v_partial = np.array([partial_share(f, beyond) for f in v])
    v_early = {n: np.array([early_accuracy(f, n) for f in v]) for n in (9, 10)}
    lo, hi = PARTIAL
    parts = [
        threshold(np.nanmean(order), bool(np.nanmean(order) >= ORDER_RHO),
                  f"E3 number ({span}) vs first epoch at 50 % ρ {np.nanmean(order):+.2f} (≥ {ORDER_RHO:g} needed)"),
        threshold(e_partial.mean(), bool(e_partial.mean() < PARTIAL_BOUND),
                  f"E3 share of partial cells ({lo:g} < accuracy < {hi:g}) on {span} {e_partial.mean():.2f} "
                  f"(< {PARTIAL_BOUND:g} needed: all-or-none)"),
        *(threshold(x.mean(), bool(x.mean() > V_EARLY_FLOOR),
                    f"V1 early accuracy on {n} (first {round(100 * EARLY_SHARE)} % of the epochs) {x.mean():.2f} "
                    f"(> {V_EARLY_FLOOR:g} needed)")
          for n, x in v_early.items()),
        threshold(e_partial.mean() - v_partial.mean(), bool(e_partial.mean() < v_partial.mean()),
                  f"E3 partial share on {span} {e_partial.mean():.2f} below V1's {v_partial.mean():.2f}"),
    ]  # fmt: skip
    ours = f"E3 ρ {fmt(order, 2)}, partial {fmt(e_partial, 2)}; V1 partial {fmt(v_partial, 2)} (on {span})"
    return parts, ours


def per_number_claim(ev: Evidence) -> Outcome:
    e_runs, v_runs = ev.seeds("E3"), ev.seeds("V1")
    floor = ev.floor(("E3", "V1"), DEFAULT)
    ours: list[str] = []

    def beyond(frame: pd.DataFrame) -> list[int]:
        # the numbers the step-only predictor gets wrong at this reading (5-10 at the last real frame)
        return [int(n) for n in frame.columns if frame[n].iloc[0] < 0.5]

    def parts() -> list[Part]:
        e = [per_number(ev, r) for r in e_runs]
        got, text = _per_number_parts(e, [per_number(ev, r) for r in v_runs], beyond(null_e(e)[0]))
        ours.append(text)
        return got

    def null_e(e: list[pd.DataFrame]) -> list[pd.DataFrame]:
        return [step_only_per_number(ev, r, f.index) for r, f in zip(e_runs, e, strict=True)]

    def nulls() -> Null:
        e = [per_number(ev, r) for r in e_runs]
        numbers = beyond(null_e(e)[0])
        clock = ev.clock_runs()
        swap = [per_number(ev, r) for r in clock] if clock else null_e(e)
        v = [per_number(ev, r) for r in v_runs]
        return null(ev.null_name().replace("rows", "row E3"), lambda: _per_number_parts(swap, v, numbers))

    out = judge(parts, "-", floor, nulls, ev.still_learning([*e_runs, *v_runs]))
    return dataclasses.replace(out, ours=ours[0]) if ours else out
