"""Has a run finished learning? A convergence diagnostic from its metric history, recorded in MLflow.

Every run ends with `ConvergenceDiagnostic` (a Lightning callback, after the last validation): it reads the
run's epoch history back from the store and logs

- `convergence/best_epoch`: the epoch of the lowest validation loss (the best checkpoint's epoch);
- `convergence/train_loss_change_rel`: the change of the training loss over the last fifth of the epochs, as a
  fraction of its mean there (least-squares slope x the span of the tail; -0.10 = it fell by 10 %);
- `convergence/val_acc_change`: the change of the validation accuracy (`val/final_accuracy`, a fraction) over
  the last fifth: its mean over the last fifth of the epochs minus its mean over the fifth before, in accuracy
  units (0.05 = rose by 5 points);
- `convergence/best_acc_over_chance`: the best checkpoint's validation accuracy minus the majority-class rate
  of the validation set (what a network that learned nothing but the class prior gets);
- `convergence/converged`: 1 or 0, by the rule below;

and tags `convergence` (converged | still learning | not learned) and `convergence_reason` (one line).

The rule (`ConvergenceRule`, docs/training.md "Convergence"): a run has converged when

1. it has plateaued: the validation accuracy of the last fifth of its epochs is on average less than 2 points
   above that of the fifth before (a
   falling validation accuracy, overfitting, is a plateau: the best checkpoint is chosen by validation loss
   before it), and the training loss fell by less than 5 % of its level, unless the lowest validation loss lies
   before the last fifth (then a falling training loss only fits the training set: overfitting, a plateau), and
2. it learned: its best validation accuracy is at least 5 points above the majority-class rate.

A run that fails 1 is "still learning" (it stopped while its curves were moving: its numbers are not a
result); one that passes 1 and fails 2 is "not learned" (flat at chance, e.g. still in the latent period).
Fewer than 3 validated epochs in either window cannot show a plateau: "still learning".

Why window means and not a slope for the validation accuracy (version 3): validated every 5 epochs, the last
fifth of a 300-epoch run holds 12 points, and on the 94 training sequences of the 10 % split the validation
accuracy jumps by 5-25 points between validations (a transient collapse and recovery is common). A
least-squares slope over 12 such points has a standard error of about 7 points over the span, so version 2
called plateaued runs "still rising" whenever a low point fell early in the tail (the cpu grid's shuffled E3 and
V2: +5 to +12 points by the slope, while their tail means were 0-3 points *below* the fifth before and their
validation loss had been rising for 100+ epochs). The difference of two window means has a third of that
error, and reads a real rise of r points per fifth as r.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import lightning as L
import numpy as np
import pandas as pd

PREFIX = "convergence/"
STATUS_TAG = "convergence"
REASON_TAG = "convergence_reason"
RULE_TAG = "convergence_rule"
# The rule's version: a diagnosis recorded under another version is made again from the run's history, so the
# tables always apply the current rule. 2: a falling training loss after the best validation epoch is overfitting.
# 3: the validation accuracy's change is the difference of the means of the last two fifths, not a slope.
RULE_VERSION = "3"
CONVERGED, STILL_LEARNING, NOT_LEARNED = "converged", "still learning", "not learned"
# A diagnosis that could not be made (no usable history, an unreadable artifact): its reason is the error, and it
# counts as not converged (`Diagnosis.converged`, `run_converged`); the tables mark it `UNKNOWN_MARK`.
DIAGNOSIS_FAILED = "diagnosis failed"
TRAIN_LOSS, VAL_LOSS, VAL_ACC = "train/loss", "val/loss", "val/final_accuracy"
HISTORY_KEYS = (TRAIN_LOSS, VAL_LOSS, VAL_ACC)  # what `diagnose` reads of a run's history


@dataclasses.dataclass(frozen=True)
class ConvergenceRule:
    tail_fraction: float = 0.2  # the last fifth of the epochs
    max_train_loss_drop_rel: float = 0.05  # the training loss may fall by less than 5 % over the tail
    max_val_acc_rise: float = 0.02  # the validation accuracy may rise by less than 2 points over the tail
    min_acc_over_chance: float = 0.05  # the best accuracy is at least 5 points above the majority class
    min_tail_points: int = 3  # validated epochs in the tail needed to see a plateau


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    status: str  # converged | still learning | not learned | diagnosis failed
    reason: str
    best_epoch: int
    train_loss_change_rel: float
    val_acc_change: float
    best_acc_over_chance: float
    epochs: int

    @property
    def converged(self) -> bool:
        """True only for a run that passed the rule; False for every other status, a failed diagnosis included."""
        return self.status == CONVERGED

    @property
    def failed(self) -> bool:
        """The diagnosis could not be made; `reason` says why."""
        return self.status == DIAGNOSIS_FAILED

    @classmethod
    def of_error(cls, err: BaseException) -> Diagnosis:
        """The diagnosis of a run whose diagnosis raised ``err``: DIAGNOSIS_FAILED, the error as the reason."""
        reason = f"{type(err).__name__}: {err}".split("\n")[0][:500]
        return cls(DIAGNOSIS_FAILED, reason, 0, math.nan, math.nan, math.nan, 0)

    def metrics(self) -> dict[str, float]:
        return {
            f"{PREFIX}converged": float(self.converged),
            f"{PREFIX}best_epoch": float(self.best_epoch),
            f"{PREFIX}train_loss_change_rel": self.train_loss_change_rel,
            f"{PREFIX}val_acc_change": self.val_acc_change,
            f"{PREFIX}best_acc_over_chance": self.best_acc_over_chance,
        }

    def tags(self) -> dict[str, str]:
        return {STATUS_TAG: self.status, REASON_TAG: self.reason, RULE_TAG: RULE_VERSION}


def _tail_change(series: pd.Series) -> tuple[float, int]:
    """Least-squares slope x span of ``series`` (index: epoch), and how many points it rests on."""
    s = series.dropna()
    if len(s) < 2:
        return math.nan, len(s)
    x = s.index.to_numpy(dtype=float)
    slope = np.polyfit(x, s.to_numpy(dtype=float), 1)[0]
    return float(slope * (x[-1] - x[0])), len(s)


def _window_change(series: pd.Series, start: int, width: int) -> tuple[float, int]:
    """Mean of ``series`` over epochs [start, start + width) minus its mean over the ``width`` epochs before,
    and the number of points in the smaller window."""
    s = series.dropna()
    tail = s[(s.index >= start) & (s.index < start + width)]
    before = s[(s.index >= start - width) & (s.index < start)]
    n = min(len(tail), len(before))
    if n == 0:
        return math.nan, n
    return float(tail.mean() - before.mean()), n


def diagnose(history: pd.DataFrame, chance_accuracy: float, rule: ConvergenceRule | None = None) -> Diagnosis:
    """The diagnosis of one run from its epoch history (index: epoch, 1-based; columns `train/loss`,
    `val/loss`, `val/final_accuracy`, NaN on epochs without validation) and the majority-class rate of its
    validation set (NaN: unknown, the "learned" test is skipped and the reason says so)."""
    rule = rule or ConvergenceRule()
    missing = {TRAIN_LOSS, VAL_LOSS, VAL_ACC} - set(history.columns)
    if missing:
        raise ValueError(f"history lacks {sorted(missing)}; columns: {sorted(history.columns)}")
    history = history.sort_index()
    epochs = int(history.index.max())
    width = max(1, math.ceil(rule.tail_fraction * epochs))
    start = epochs - width + 1
    tail = history.loc[history.index >= start]
    val = history[VAL_LOSS].dropna()
    best_epoch = int(val.idxmin()) if len(val) else 0
    best_acc = float(history.loc[best_epoch, VAL_ACC]) if best_epoch else math.nan
    loss_change, _ = _tail_change(tail[TRAIN_LOSS])
    level = float(tail[TRAIN_LOSS].dropna().mean()) if tail[TRAIN_LOSS].notna().any() else math.nan
    loss_rel = loss_change / level if level and not math.isnan(level) else math.nan
    acc_change, n_val = _window_change(history[VAL_ACC], start, width)
    over = best_acc - chance_accuracy if not math.isnan(chance_accuracy) else math.nan
    values = dict(best_epoch=best_epoch, train_loss_change_rel=loss_rel, val_acc_change=acc_change,
                  best_acc_over_chance=over, epochs=epochs)  # fmt: skip
    tail_txt = f"epochs {start}-{epochs}"
    if n_val < rule.min_tail_points or math.isnan(loss_rel):
        return Diagnosis(
            STILL_LEARNING,
            f"only {n_val} validated epochs in the tail ({tail_txt}) or the fifth before",
            **values,
        )
    moving = []
    # A falling training loss is learning only while the validation loss still improves: once the lowest
    # validation loss (the best checkpoint) lies before the tail, more training only fits the training set.
    overfitting = 0 < best_epoch < start
    if loss_rel <= -rule.max_train_loss_drop_rel and not overfitting:
        moving.append(f"training loss {100 * loss_rel:+.0f} %")
    if acc_change >= rule.max_val_acc_rise:
        moving.append(f"validation accuracy {100 * acc_change:+.1f} points on the fifth before")
    if moving:
        return Diagnosis(STILL_LEARNING, f"over {tail_txt}: {', '.join(moving)}", **values)
    if math.isnan(over):
        return Diagnosis(CONVERGED, f"plateau over {tail_txt} (chance level unknown)", **values)
    if over < rule.min_acc_over_chance:
        return Diagnosis(
            NOT_LEARNED,
            f"best accuracy {100 * best_acc:.1f} % is {100 * over:+.1f} points from the majority class",
            **values,
        )
    if overfitting and loss_rel <= -rule.max_train_loss_drop_rel:
        return Diagnosis(
            CONVERGED,
            f"validation plateau over {tail_txt}, best epoch {best_epoch}; the training loss still falls "
            f"({100 * loss_rel:+.0f} %) but the validation loss has not improved since: overfitting",
            **values,
        )
    return Diagnosis(CONVERGED, f"plateau over {tail_txt}, best epoch {best_epoch}", **values)


def majority_rate(confusion: Any) -> float:
    """The majority-class rate of a confusion matrix (rows: true labels)."""
    c = np.asarray(confusion, dtype=float)
    total = c.sum()
    return float(c.sum(1).max() / total) if total > 0 else math.nan


def recorded(tags: Mapping[str, str], metrics: Mapping[str, float]) -> Diagnosis | None:
    """The diagnosis a run recorded (its tags and latest metrics), or None for a run from before it or recorded
    under another version of the rule (`RULE_VERSION`)."""
    if STATUS_TAG not in tags or tags.get(RULE_TAG) != RULE_VERSION:
        return None

    def m(name: str) -> float:
        return float(metrics.get(f"{PREFIX}{name}", math.nan))

    return Diagnosis(
        tags[STATUS_TAG], tags.get(REASON_TAG, ""), int(m("best_epoch")) if not math.isnan(m("best_epoch")) else 0,
        m("train_loss_change_rel"), m("val_acc_change"), m("best_acc_over_chance"), 0,
    )  # fmt: skip


class ConvergenceDiagnostic(L.Callback):
    """At the end of fit: the run's diagnosis (`diagnose`) from its history in the store, logged to the run.
    The chance level is the majority-class rate of the last validation's confusion matrix."""

    def __init__(self, run: Any, rule: ConvergenceRule | None = None) -> None:
        # run: a `repro.training.callbacks.TrainingRun` (its store and run id)
        self.tracker = run.tracker
        self.run_id = str(run.run_id)
        self.rule = rule or ConvergenceRule()
        self.diagnosis: Diagnosis | None = None

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.interrupted:
            return
        history = self.tracker.history(self.run_id, HISTORY_KEYS)
        if history.empty:
            return
        try:
            chance = majority_rate(pl_module.metrics["val"].confusion)
            self.diagnosis = diagnose(history, chance, self.rule)
        except Exception as err:  # noqa: BLE001 - the run trained; its diagnosis says why it could not be made
            self.diagnosis = Diagnosis.of_error(err)
        self.tracker.log_metrics(self.run_id, self.diagnosis.metrics(), step=int(history.index.max()))
        self.tracker.set_tags(self.run_id, self.diagnosis.tags())
        print(f"[train] convergence: {self.diagnosis.status} ({self.diagnosis.reason})", flush=True)


# --- reading it back: the tables and figures ----------------------------------------------------------
NOT_CONVERGED_MARK = "†"  # a cell with a seed that has not converged
UNKNOWN_MARK = "?"  # a cell with a seed whose convergence cannot be told (the diagnosis failed: it says why)


def run_convergence(run: Any) -> Diagnosis:
    """A stored run's diagnosis (a `repro.store.RunRecord`): the one it recorded, or for a run from before the
    diagnostic, `diagnose` on its history with the chance level of its last validation confusion matrix. When
    that cannot be made (no usable history, an unreadable artifact), a DIAGNOSIS_FAILED diagnosis whose reason is
    the error (`Diagnosis.of_error`): never None, never an exception."""
    cached = getattr(run, "_convergence", None)
    if cached is not None:
        return cached
    found = recorded(getattr(run, "tags", None) or {}, {})
    if found is None:
        try:
            chance = math.nan
            if "metrics/val_confusion.json" in run.artifacts:
                import json

                confusions = json.loads(run.artifact_file("metrics/val_confusion.json").read_text())
                chance = majority_rate(confusions[max(confusions, key=int)])
            found = diagnose(run.history, chance)
        except Exception as err:  # noqa: BLE001 - a diagnosis that cannot be made says why, never raises
            found = Diagnosis.of_error(err)
    try:
        run._convergence = found
    except AttributeError:  # a frozen or slotted stand-in: read again next time
        pass
    return found


def run_converged(run: Any) -> bool:
    """Has this stored run converged? `run_convergence(run).converged`: False for a run still learning, one that
    has not learned, and one whose diagnosis failed. What the claims and the tables ask."""
    return run_convergence(run).converged


def cell_convergence(runs: Any) -> tuple[str, str, int]:
    """The mark of a cell (its runs: the seeds of one row and fraction), a note naming each seed that has not
    converged or whose diagnosis failed (with why), and how many have converged. Mark: "" (every seed
    converged), `NOT_CONVERGED_MARK` (a seed has not), else `UNKNOWN_MARK` (a seed's diagnosis failed)."""
    notes, mark, n = [], "", 0
    for run in runs:
        d = run_convergence(run)
        if d.converged:
            n += 1
        elif d.failed:
            notes.append(f"s{run.seed}: convergence unknown ({d.reason})")
            mark = mark or UNKNOWN_MARK
        else:
            notes.append(f"s{run.seed}: {d.status} ({d.reason})")
            mark = NOT_CONVERGED_MARK
    return mark, "; ".join(notes), n
