"""What a network that learned nothing gets: baselines beside every representational number of the headline.

Each quantity of `headline.csv` and of the figures' README gets three values (docs/analysis.md, "Baselines"):

- ``trained`` ("ours"): the capture the figures analyse (`FigureOptions.capture`) at `FigureOptions.state_step`;
- ``baseline``: the same runs' earliest hidden-state capture (`capture=first`), at the same state step;
- ``step_matched``: the trained capture at the padded last step (10), where every count has had the same number
  of steps, so the drift of the state with the step cannot pass for count.

The baseline is the earliest capture, not a freshly initialised network run over the validation set: the
capture is in the store for every run (the figure stage reads only the store; runs keep no initial weights),
it went through the same validation data, capture code and analysis, and in the cpu grid it is still at the
majority class. It is near-untrained rather than untrained: its epoch is printed beside it.

`repro.reporting.claims.kept.baseline_values(headline)` and `claim_check(...)` let a claims table ask whether the
baseline already meets a claim. The computation takes captures through plain callables (run -> capture arrays or
None), so it does not depend on how the figure stage caches them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from repro.aggregate import seed_stats
from repro.analysis import fit_jpca
from repro.figures import compute
from repro.figures.style import pct
from repro.readings import metric_label
from repro.reporting.claims.kept import KINDS

Capture = Mapping[str, np.ndarray]
CaptureOf = Callable[[Any], Capture | None]  # RunRecord -> capture arrays, None when the run has none

# Headline quantity -> attribute path into the unit / geometry analyses (compute.unit_analysis: top layer;
# compute.geometry_analysis: bottom layer, the paper's "Layer2").
UNIT_VALUES = ("positive", "negative", "non_selective", "log_pos", "lin_pos", "log_neg", "lin_neg")
GEOMETRY_VALUES = ("adj_log", "adj_lin", "ratio_lin", "ratio_weber")


def unit_geometry_values(capture: Capture, step: str) -> dict[str, float]:
    """Detector shares and their log / linear fits (top LSTM layer), adjacent-distance and ratio fits (bottom
    layer) of one capture at ``step``; NaN for what cannot be fitted. Raises ValueError like the analyses."""
    unit = compute.unit_analysis(capture, "hidden_layer2", step)
    det = unit.detectors
    out = {k: float(det.shares_[k]) for k in ("positive", "negative", "non_selective")}
    out["log_pos"] = det.fits_["positive"]["log"].r2
    out["lin_pos"] = det.fits_["positive"]["linear"].r2
    out["log_neg"] = det.fits_["negative"]["log"].r2
    out["lin_neg"] = det.fits_["negative"]["linear"].r2
    geom = compute.geometry_analysis(capture, "hidden_layer1", step)
    out["adj_log"] = geom.adjacent.log_fit.r2 if geom.adjacent is not None else math.nan
    out["adj_lin"] = geom.adjacent.linear_fit.r2 if geom.adjacent is not None else math.nan
    out["ratio_lin"] = geom.ratio.linear_fit.r2
    out["ratio_weber"] = geom.ratio.weber_fit.r2
    return {k: float(v) for k, v in out.items()}


def _stats(values: Iterable[float]) -> tuple[float, float, int]:
    s = seed_stats(values)
    return s.mean, s.std, s.n


class HeadlineRows:
    """Collects headline lines: the paper's value and ours, the baseline and the step-matched value."""

    def __init__(self) -> None:
        self.lines: list[dict[str, Any]] = []

    def add(
        self,
        quantity: str,
        paper: Any,
        values: Mapping[str, Iterable[float]],
        where: str,
        digits: int = 3,
    ) -> dict[str, Any]:
        """``values``: kind ("trained", "baseline", "step_matched") -> per-seed values; a kind left out is NaN
        (e.g. no step-matched value for a jPCA fit that uses every step)."""
        m, s, n = _stats(values.get("trained", []))
        b, bs, bn = _stats(values.get("baseline", []))
        sm, ss, _ = _stats(values.get("step_matched", []))
        line = {"quantity": quantity, "paper": paper, "ours": m, "ours_std": s, "n_seeds": n,
                "baseline": b, "baseline_std": bs, "baseline_n": bn, "step_matched": sm, "step_matched_std": ss,
                "where": where, "digits": digits}  # fmt: skip
        self.lines.append(line)
        return line

    def frame(self) -> pd.DataFrame:
        return pd.DataFrame(self.lines, columns=HEADLINE_COLUMNS)


HEADLINE_COLUMNS = ["quantity", "paper", "ours", "ours_std", "n_seeds", "baseline", "baseline_std", "baseline_n",
                    "step_matched", "step_matched_std", "where", "digits"]  # fmt: skip


def representational_rows(
    rows: HeadlineRows,
    table: pd.DataFrame,
    per_run: Mapping[str, pd.DataFrame],
    e3: Sequence[Any],
    capture_of: Mapping[str, CaptureOf],
    state_step: str,
    paper: Mapping[str, Any],
    methods: Sequence[str],
) -> None:
    """The representational headline lines (RSA, terminal phase, frequency, detectors, fits), each with its
    baseline and step-matched value.

    table: Table 2 with the `_baseline` / `_step_matched` columns (`table2.table2(..., baselines=...)`).
    per_run: kind -> per-run Table 2 lines ("trained", "baseline", "step_matched").
    e3: the E3 runs with a trained capture; capture_of: "trained" / "baseline" -> run -> capture.
    """
    have = table[table["n_seeds"] > 0]
    cells_where = (
        f"lowest / highest seed mean over the {len(have)} Table 2 cells run (condition x layer x fraction)"
    )
    for label, pick, ref in (("lowest", "min", 0.66), ("highest", "max", 0.76)):
        values = {
            kind: [getattr(have[col], pick)()] if len(have) and col in have else []
            for kind, col in (("trained", "rsa_rho"), ("baseline", "rsa_rho_baseline"),
                              ("step_matched", "rsa_rho_step_matched"))
        }  # fmt: skip
        line = rows.add(f"RSA ρ, {label} condition", ref, values, cells_where, 2)
        line["n_seeds"] = int(have["n_seeds"].max()) if len(have) else 0
        if "baseline_n_seeds" in have and len(have):
            line["baseline_n"] = int(have["baseline_n_seeds"].max())

    def e3_l1(kind: str) -> pd.DataFrame:
        frame = per_run.get(kind)
        if frame is None or frame.empty:
            return pd.DataFrame(columns=["fraction"])
        return frame[(frame["row"] == "E3") & (frame["layer"] == "L1") & (frame["note"] == "")]

    l1 = {kind: e3_l1(kind) for kind in KINDS}
    at_step = state_step.replace("_", " ")
    for frac in (1.0, 0.5, 0.1):
        ref = paper["phase_vs_count"][str(frac)]
        sub = {kind: frame[np.isclose(frame["fraction"].astype(float), frac)] for kind, frame in l1.items()}
        for method in methods:
            where = f"E3 {pct(frac)}, top layer, {method} jPCA, phase at the {at_step} step"
            for name, col, digits, key in (("phase vs count r", "phase_r", 3, "r"),
                                           ("phase slope deg/count", "phase_slope", 1, "slope_deg_per_count")):  # fmt: skip
                values = {kind: s[f"{col}_{method}"] for kind, s in sub.items() if f"{col}_{method}" in s}
                rows.add(f"{name} ({pct(frac)}, {method})", ref[key], values, where, digits)
    for method in methods:
        col = f"omega_{method}"
        values = {kind: l1[kind][col] for kind in ("trained", "baseline") if col in l1[kind]}
        rows.add(f"rotation frequency ω rad/step (E3, top layer, {method})", "0.6-0.8", values,
                 "E3, all fractions run, top layer; the fit uses all 11 steps (no step-matched value)", 2)  # fmt: skip

    # Detectors (top layer) and geometry fits (bottom layer): E3 at the largest fraction run.
    frac = max((r.fraction for r in e3), default=None)
    at = [r for r in e3 if frac is not None and math.isclose(r.fraction, frac)]
    sources = {
        "trained": (capture_of["trained"], state_step),
        "baseline": (capture_of["baseline"], state_step),
        "step_matched": (capture_of["trained"], "padded_last"),
    }
    collected: dict[str, dict[str, list[float]]] = {kind: {} for kind in KINDS}
    for kind, (get, step) in sources.items():
        for run in at:
            cap = get(run)
            if cap is None:
                continue
            try:
                values = unit_geometry_values(cap, step)
            except ValueError:
                continue
            for key, value in values.items():
                collected[kind].setdefault(key, []).append(value)

    def of(key: str) -> dict[str, list[float]]:
        return {kind: collected[kind].get(key, []) for kind in KINDS}

    where = f"E3 {pct(frac)} (paper: 100 %), top layer" if frac else "no E3 run"
    u = paper["number_selective_units"]
    rows.add("positive detector share", u["positive_share"], of("positive"), where)
    rows.add("negative detector share", u["negative_share"], of("negative"), where)
    rows.add("non-selective share", u["non_selective_share"], of("non_selective"), where)
    rows.add("positive detectors: log-fit R²", u["log_fit_r2_positive"], of("log_pos"), where, 2)
    rows.add("positive detectors: linear-fit R²", "-", of("lin_pos"), where, 2)
    rows.add("negative detectors: log-fit R²", u["log_fit_r2_negative"], of("log_neg"), where, 2)
    rows.add("negative detectors: linear-fit R²", "-", of("lin_neg"), where, 2)
    where2 = where.replace("top layer", 'bottom layer (paper "Layer2")')
    adj, ratio = paper["adjacent_distance_fit_r2"], paper["ratio_distance_fit_r2"]
    rows.add("adjacent distance: log-fit R²", adj["log"], of("adj_log"), where2, 2)
    rows.add("adjacent distance: linear-fit R²", adj["linear"], of("adj_lin"), where2, 2)
    rows.add("distance vs ratio: linear R²", ratio["linear"], of("ratio_lin"), where2, 2)
    rows.add("distance vs ratio: Weber R²", ratio["weber"], of("ratio_weber"), where2, 2)


def jpca_or_reason(capture: Capture | None, layer: str, method: str, step: str) -> Any:
    """The jPCA fit of a baseline capture (`repro.analysis.captures.fit_jpca`), or why there is none (a string)."""

    if capture is None:
        return "no earliest capture"
    try:
        return fit_jpca(capture, layer, method, step)
    except ValueError as err:
        return str(err)


def accuracy_rows(rows: HeadlineRows, runs: Sequence[Any], capture_of: Mapping[str, CaptureOf],
                  paper_acc: Mapping[tuple[str, float], float], best_metric: str, curve_metric: str) -> None:  # fmt: skip
    """Accuracy at 10 % data of E9, V3, E3, V1 (%): the best checkpoint, and as baseline the validation accuracy
    at the epoch of each run's earliest capture."""
    for row in ("E9", "V3", "E3", "V1"):
        at = [r for r in runs if r.row == row and math.isclose(r.fraction, 0.1)]
        values = {
            "trained": [100 * r.best[best_metric] for r in at if best_metric in r.best],
            "baseline": [
                100 * first_capture_accuracy(r, capture_of["baseline"](r), curve_metric) for r in at
            ],
        }
        rows.add(f"accuracy at 10 % data, {row} (%)", paper_acc.get((row, 0.1)), values,
                 f"best checkpoint, {metric_label(curve_metric)}; baseline: the epoch of the earliest capture", 1)  # fmt: skip


def first_capture_accuracy(run: Any, capture: Capture | None, metric: str) -> float:
    """``metric`` (e.g. val/final_accuracy, a fraction) at the epoch of ``capture`` (the baseline's epoch), from
    the run's logged history; NaN when either is missing."""
    if capture is None or "epoch" not in capture or metric not in run.history:
        return math.nan
    epoch = int(capture["epoch"])
    if epoch not in run.history.index:
        return math.nan
    value = run.history.loc[epoch, metric]
    return float(value) if value is not None and not pd.isna(value) else math.nan
