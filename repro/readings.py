"""How a counting run is read: which prediction is scored (the *reading*) at which epoch (the *selection*).

The paper's Table 1 gives one accuracy per run, "at best checkpoint", named `final_val_count_accuracy`. Three
predictions could be meant, and they have very different floors (docs/discrepancies.md "The read-out"):

- ``last_real``: the prediction at the sequence's last real frame (step N of a sequence with N balls). The
  paper's counting head reads "the final hidden state" of a sequence of length T (Methods, Eq. 1); the official
  aggregator ranks every model by this one (`best_val_true_final_count_accuracy`). The default.
- ``padded_final``: the prediction at padded step 10, after the model has held its count over the padded
  repeats of the last frame (the official `final_count_accuracy`).
- ``all_steps``: every padded step scored against its running count min(t, N) (the official `count_accuracy`;
  the aggregator's `final_val_count_accuracy` is this one at the last epoch). For the single-image baseline
  trained on every padded frame it is the official per-frame accuracy (`frame_accuracy`).

A model that makes one prediction per sequence (the single-image baseline on its final frame, sequence
pooling) reads the same on all three.

And four selections: ``best``, the validation of lowest validation loss (the checkpoint the paper and the
official code keep); ``last``, the last validation (the last epoch: `ValidateLastEpoch`); ``late``, the mean
over the last `LATE_SHARE` (20 %) of the validations (a robust one: no single epoch, no choice on the reported
set); ``max``, the best accuracy over all validations (optimistic: it selects on the reported set, and flatters
a volatile curve more than a steady one, so its excess over ``best`` is reported beside it, `OPTIMISTIC`).

Everything here is computed from what a run already logs (its per-epoch validation history, and the
per-sequence predictions of its hidden-state captures), so runs recorded before this module are read the same way.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np
import pandas as pd


@dataclasses.dataclass(frozen=True)
class Reading:
    name: str
    label: str  # as a table column says it
    history_keys: tuple[str, ...]  # validation metrics that hold it, first present wins


READINGS: dict[str, Reading] = {
    r.name: r
    for r in (
        Reading("last_real", "last real frame", ("val/true_final_accuracy", "val/final_accuracy")),
        Reading("padded_final", "padded step 10", ("val/final_accuracy",)),
        Reading(
            "all_steps",
            "all steps",
            ("val/count_accuracy", "val/frame_accuracy", "val/final_accuracy"),
        ),
    )
}
SELECTIONS: dict[str, str] = {
    "best": "lowest-loss validation",
    "last": "last epoch",
    "late": "mean of the last 20 % of validations",
    "max": "max over validations",
}
# The share of the validations, the last ones, whose mean the ``late`` selection reads (at least one).
LATE_SHARE = 0.2
# The selections that choose on the reported set: never a result alone, their excess over ``best`` shown beside.
OPTIMISTIC: tuple[str, ...] = ("max",)
# Which selection the paper's Table 1 most likely reports ("validation performance at best checkpoint"), and why.
# The official trainer keeps the lowest-loss checkpoint, but three facts point to the maximum: the authors' earlier
# trainers saved their best checkpoint on the highest validation count accuracy; the official aggregator records
# `max_val_*` columns beside `best_val_*` (lowest loss) and `final_val_*` (last epoch); and on the authors' own
# real-data logs of the earlier model at 10 % data only the maximum (87.5 %) comes near the paper's 90.1, where
# the lowest loss reads 59.8 and the last epoch 69.9 (repro/reference/real_curves.csv). The paper's small spread over
# seeds (2.7 points) fits a maximum over a plateau better than a last epoch on a volatile curve.
PAPER_SELECTION = "max"
PAPER_SELECTION_WHY = (
    f"the paper's numbers are most likely the {SELECTIONS[PAPER_SELECTION]}: the authors' earlier trainers kept the "
    "checkpoint of highest validation count accuracy, their aggregator records the maxima beside the lowest-loss "
    "and last-epoch values, and on their own real-data logs only the max (87.5 %) comes near the paper's 90.1 "
    "(lowest loss 59.8, last epoch 69.9)"
)
# The selections that pick one validated epoch (a checkpoint); ``late`` averages several.
CHECKPOINT_SELECTIONS: tuple[str, ...] = ("best", "last", "max")
DEFAULT_READING = "last_real"
# The reading no clock can pass: the prediction at the last real frame on the sequences of MANY_BALLS balls and up.
# A predictor of the step number alone scores 0 % on it on the paper's split (`repro.data.ceilings.floors`:
# its step-only prediction from step 5 on is the majority count, 1); logged as `val/true_final_accuracy_5up`
# (`repro.training.metrics`), a metric beside the readings above, not one of them.
MANY_BALLS = 5
LAST_REAL_MANY = "last_real_5up"
LAST_REAL_MANY_KEY = "val/true_final_accuracy_5up"
DEFAULT_SELECTION = "best"
LOSS_KEY = "val/loss"
# Every validation metric a reading may be read from, and the loss that selects the best epoch.
HISTORY_KEYS: tuple[str, ...] = (
    LOSS_KEY,
    *dict.fromkeys(k for r in READINGS.values() for k in r.history_keys),
)


def metric_label(metric: str) -> str:
    """How a figure names the validation metric ``metric``: the label of the reading it holds first (e.g.
    `val/true_final_accuracy` -> "last real frame"), else the metric's own name."""
    return next((r.label for r in READINGS.values() if r.history_keys[0] == metric), metric)


def check(reading: str, selection: str = DEFAULT_SELECTION) -> None:
    """A clear error for a reading or selection that does not exist."""
    if reading not in READINGS:
        raise ValueError(f"unknown reading {reading!r}; choose one of {', '.join(READINGS)}")
    if selection not in SELECTIONS:
        raise ValueError(f"unknown selection {selection!r}; choose one of {', '.join(SELECTIONS)}")


def metric_name(reading: str, selection: str) -> str:
    """The name under which a reading is written beside a run's metrics, e.g. ``last/val/last_real_accuracy``."""
    check(reading, selection)
    return f"{selection}/val/{reading}_accuracy"


def _validations(history: pd.DataFrame) -> pd.DataFrame:
    if LOSS_KEY not in history:
        return history.iloc[0:0]
    return history[history[LOSS_KEY].notna()].sort_index()


def history_key(history: pd.DataFrame | Mapping[str, object], reading: str) -> str | None:
    """The validation metric of ``history`` that holds ``reading`` (None: the run logged none)."""
    check(reading)
    if isinstance(history, pd.DataFrame):  # a column the run never logged may come back all NaN
        columns = [c for c in history.columns if history[c].notna().any()]
    else:
        columns = list(history.keys())
    return next((k for k in READINGS[reading].history_keys if k in columns), None)


def late_epochs(history: pd.DataFrame) -> list[int]:
    """The validated epochs whose mean the ``late`` selection reads: the last `LATE_SHARE` of the validations,
    ceil(20 % of them) and at least one (of 10 validations the last 2; of 12, the last 3)."""
    val = _validations(history)
    if val.empty:
        return []
    n = max(1, math.ceil(LATE_SHARE * len(val) - 1e-9))
    return [int(e) for e in val.index[-n:]]


def selected_epoch(history: pd.DataFrame, selection: str, reading: str = DEFAULT_READING) -> int | None:
    """The validated epoch that ``selection`` picks: lowest validation loss (the first, on a tie, as the best
    checkpoint is kept), the last one, or the one of highest accuracy under ``reading``; for ``late``, which
    averages the last validations (`late_epochs`), the first epoch of its window."""
    check(reading, selection)
    val = _validations(history)
    if val.empty:
        return None
    if selection == "late":
        return late_epochs(val)[0]
    if selection == "best":
        return int(val[LOSS_KEY].idxmin())
    if selection == "last":
        return int(val.index[-1])
    key = history_key(val, reading)
    return None if key is None or val[key].isna().all() else int(val[key].idxmax())


def history_readings(history: pd.DataFrame) -> dict[str, float]:
    """Every reading at every selection of one run's validation history (index: epoch), as fractions, keyed by
    `metric_name`; plus ``<selection>/epoch``. Readings the run did not log are left out."""
    out: dict[str, float] = {}
    for selection in SELECTIONS:
        for reading in READINGS:
            epoch = selected_epoch(history, selection, reading)
            value = selected_value(history, selection, reading)
            if epoch is None or value is None:
                continue
            out[metric_name(reading, selection)] = value
            if selection in ("best", "last") and reading == DEFAULT_READING:
                out[f"{selection}/epoch"] = float(epoch)
    return out


def selected_value(history: pd.DataFrame, selection: str, reading: str = DEFAULT_READING) -> float | None:
    """``reading`` (a fraction) at ``selection`` of one run's validation history: its value at the selected
    epoch (`selected_epoch`), or for ``late`` the mean over `late_epochs` (the validations that logged it);
    None when the run logged no finite value of it there."""
    check(reading, selection)
    key = history_key(history, reading)
    if key is None:
        return None
    if selection == "late":
        window = late_epochs(history)
        values = history.loc[window, key].astype(float).dropna() if window else pd.Series(dtype=float)
        return float(values.mean()) if len(values) else None
    epoch = selected_epoch(history, selection, reading)
    if epoch is None:
        return None
    value = float(history.loc[epoch, key])
    return value if np.isfinite(value) else None


def logged_best(best: Mapping[str, float], reading: str) -> float | None:
    """``reading`` at the best validation from a run's logged ``best/*`` metrics (the validation metrics of its
    lowest-loss epoch), without its history; None when the run logged none of its keys."""
    check(reading)
    for key in READINGS[reading].history_keys:
        value = best.get(f"best/{key}")
        if value is not None and np.isfinite(value):
            return float(value)
    return None


def running_counts(ball_count: np.ndarray, steps: int) -> np.ndarray:
    """The per-step count labels min(t, N) of sequences with ``ball_count`` balls, ``[n, steps]``."""
    return np.minimum(np.arange(steps)[None, :], np.asarray(ball_count)[:, None])


def sequence_scores(capture: Mapping[str, np.ndarray], reading: str) -> np.ndarray:
    """Per validation sequence, the share of its scored predictions that are right under ``reading``, from a
    hidden-state capture (`ball_count`, `sequence_length`, `final_pred`, and `step_pred` for the embodied model,
    `frame_pred` for the single-image baseline on every frame). A model without per-step predictions is scored
    on its one prediction per sequence, as `history_readings` reads it."""
    check(reading)
    truth = np.asarray(capture["ball_count"]).astype(np.int64)
    final = np.asarray(capture["final_pred"]).astype(np.int64)
    steps = capture.get("step_pred")
    if steps is None:
        steps = capture.get("frame_pred")
        if steps is not None and reading == "last_real":
            steps = (
                None  # a single image's frames all predict the count: its final frame is its real last one
            )
    if steps is None or reading == "padded_final":
        return (final == truth).astype(np.float64)
    steps = np.asarray(steps).astype(np.int64)
    if reading == "last_real":
        last = np.asarray(capture["sequence_length"]).astype(np.int64) - 1
        return (steps[np.arange(len(truth)), last] == truth).astype(np.float64)
    labels = running_counts(truth, steps.shape[1]) if "step_pred" in capture else truth[:, None]
    return (steps == labels).mean(axis=1)


def aligned_scores(capture: Mapping[str, np.ndarray], reading: str) -> tuple[np.ndarray, np.ndarray]:
    """(sample ids, `sequence_scores`) of one capture, sorted by sample id, so that runs scored on one
    validation set line up; KeyError ``sample_id`` when the capture has none."""
    ids = np.asarray(capture["sample_id"]).astype(str)
    order = np.argsort(ids, kind="stable")
    return ids[order], sequence_scores(capture, reading)[order]
