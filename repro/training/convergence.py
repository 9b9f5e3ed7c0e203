"""Has a run finished learning? A convergence diagnostic from its metric history, recorded in MLflow.

Every run ends with `ConvergenceDiagnostic` (a Lightning callback, after the last validation): it reads the
run's epoch history back from the store and logs

- `convergence/best_epoch`: the epoch of the lowest validation loss (the best checkpoint's epoch);
- `convergence/val_acc_change`: the rise of the *reported accuracy* over the patience window (the last
  `patience_fraction` of the epochs): its least-squares slope over the window's validations x the window's
  width in epochs, in accuracy units (0.05 = rose by 5 points);
- `convergence/val_acc_change_t`: that slope over its standard error (from the fit's residuals): the rise in
  units of the curve's own noise;
- `convergence/best_acc_over_chance`: the reported accuracy at the best checkpoint minus its chance level;
- `convergence/chance_accuracy`: that chance level (NaN: unknown);
- `convergence/train_loss_change_rel`: the training loss's least-squares change over the window as a fraction
  of its level there (-0.10 = fell by 10 %): recorded to show overfitting, not judged;
- `convergence/converged`: 1 or 0, by the rule below;

and tags `convergence` (converged | still learning | not learned) and `convergence_reason` (one line).

The reported accuracy is the one the tables report: `repro.readings`'s default reading
(`val/true_final_accuracy`, the prediction at the last real frame; `val/final_accuracy` for a model that makes
one prediction per sequence or a run that logged no other). Its chance level is the majority-class rate of the
validation counts (the row sums of the last validation's confusion matrix): what a network in its latent period,
which predicts the majority count at every step, scores on any reading. "Learned" asks only that the run left
that state; how a number compares with the reading's step-only floor (`repro.data.ceilings.floors`, 70.7 % at
the last real frame on the paper's split) is a finding about the number, read in the tables and claims, not a
reason to withhold it.

The rule (`ConvergenceRule`, version 4, docs/training.md "Convergence"), with the window = the last 35 % of
the epochs:

1. Too few validations: fewer than 6 validated epochs in the window cannot show a plateau: "still learning".
2. Patience: the best checkpoint (lowest validation loss) lies before the window, so it has stood for the last
   35 % of the training. The reported number is the one at that checkpoint, and more of the same training did
   not change it: a plateau (overfitting included: the validation loss rose while the training loss fell).
3. Otherwise (the best checkpoint is recent) a trend test on the reported accuracy over the window: "still
   learning" when its rise is both significant (t = slope / standard error >= 2) and at least 2 points; anything
   less is a plateau whose best checkpoint moved by noise.
4. A plateau is "converged" when the run learned: its reported accuracy at the best checkpoint is at least 5
   points above the chance level, else "not learned" (flat at chance, e.g. still in the latent period).
   Chance unknown (no confusion matrix): the test is skipped and the reason says so.

Why (version 4): validated every 5 epochs, a 300-epoch run's last fifth holds 12 validations, and on the 94
training sequences of the 10 % split the validation accuracy jumps 5-25 points between validations. Version 3's
difference of two window means of 12 such points has a standard error of about 2.5 points, against its 2-point
limit: it said "still learning" of the cpu grid's E6 (+3.6 and +3.8 points after a collapse near epoch 190 and
its recovery), whose best checkpoint (epoch 155) did not move when trained on to 450 epochs. Patience asks
the question the table's number depends on (does more training move the best checkpoint?), and it is not
fooled by the accuracy's noise. Where the best checkpoint is recent, the trend test measures the rise against
the curve's own scatter (a t of 2 is about a 3 % one-sided false alarm on a flat curve of 21 validations) and
asks for 2 points besides, so that a slow drift too small to matter in a table is not "still learning". Its
known weakness: a collapse within the window's first validations pulls the fitted line up (docs/training.md
"Convergence" gives the rates measured on simulated curves); patience decides first where the best checkpoint
precedes it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import pandas as pd

from repro import readings

PREFIX = "convergence/"
STATUS_TAG = "convergence"
REASON_TAG = "convergence_reason"
RULE_TAG = "convergence_rule"
# The rule's version: a diagnosis recorded under another version is made again from the run's history, so the
# tables always apply the current rule. 2: a falling training loss after the best validation epoch is overfitting.
# 3: the validation accuracy's change is the difference of the means of the last two fifths, not a slope.
# 4: the reported accuracy (the default reading), patience of the best checkpoint, a trend test scaled to the
# curve's noise, the majority class as chance; the training loss is no longer judged.
RULE_VERSION = "4"
CONVERGED, STILL_LEARNING, NOT_LEARNED = "converged", "still learning", "not learned"
# A diagnosis that could not be made (no usable history, an unreadable artifact): its reason is the error, and it
# counts as not converged (`Diagnosis.converged`, `run_converged`); the tables mark it `UNKNOWN_MARK`.
DIAGNOSIS_FAILED = "diagnosis failed"
TRAIN_LOSS, VAL_LOSS = "train/loss", readings.LOSS_KEY
REPORTED_KEYS = readings.READINGS[
    readings.DEFAULT_READING
].history_keys  # the reported accuracy, first present
HISTORY_KEYS = (TRAIN_LOSS, VAL_LOSS, *REPORTED_KEYS)  # what `diagnose` reads of a run's history


@dataclasses.dataclass(frozen=True)
class ConvergenceRule:
    # The window: the last 35 % of the epochs (105 of 300). A best checkpoint that has stood that long is the
    # plateau's; the window also holds 21 validations at every 5 epochs, enough for a slope's standard error.
    patience_fraction: float = 0.35
    min_rise_t: float = 2.0  # a rise is significant at t = slope / its standard error >= 2
    min_rise: float = 0.02  # and counts when it is at least 2 points over the window
    min_acc_over_chance: float = (
        0.05  # the best reported accuracy is at least 5 points above its chance level
    )
    min_window_points: int = 6  # validated epochs in the window needed to see a plateau


@dataclasses.dataclass(frozen=True)
class Diagnosis:
    status: str  # converged | still learning | not learned | diagnosis failed
    reason: str
    best_epoch: int
    train_loss_change_rel: float
    val_acc_change: float
    best_acc_over_chance: float
    epochs: int
    val_acc_change_t: float = math.nan
    chance_accuracy: float = math.nan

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
            f"{PREFIX}val_acc_change_t": self.val_acc_change_t,
            f"{PREFIX}best_acc_over_chance": self.best_acc_over_chance,
            f"{PREFIX}chance_accuracy": self.chance_accuracy,
        }

    def tags(self) -> dict[str, str]:
        return {STATUS_TAG: self.status, REASON_TAG: self.reason, RULE_TAG: RULE_VERSION}


def _trend(series: pd.Series, width: int) -> tuple[float, float]:
    """The least-squares slope of ``series`` (index: epoch) x ``width`` epochs, and the slope over its standard
    error from the residuals (inf for an exact rise, 0 for an exact plateau; NaN under 3 points)."""
    s = series.dropna()
    if len(s) < 3:
        return math.nan, math.nan
    x, y = s.index.to_numpy(dtype=float), s.to_numpy(dtype=float)
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    se = math.sqrt(float(residual @ residual) / (len(s) - 2) / float(((x - x.mean()) ** 2).sum()))
    # An exact line (no residual) is its own evidence: any rise on it is certain, a flat one is none.
    t = slope / se if se > 1e-12 else (math.copysign(math.inf, slope) if abs(slope) > 1e-12 else 0.0)
    return float(slope * width), float(t)


def reported_key(history: pd.DataFrame) -> str:
    """The history column of the reported accuracy (`repro.readings`'s default reading), among the columns that
    hold a value (the store gives an all-NaN column for a key the run never logged)."""
    logged = history.loc[:, history.notna().any()] if len(history) else history
    key = readings.history_key(logged, readings.DEFAULT_READING)
    if key is None:
        raise ValueError(
            f"history lacks the reported accuracy {list(REPORTED_KEYS)}; columns: {sorted(history)}"
        )
    return key


def confusion_counts(confusion: Any) -> np.ndarray:
    """The validation sequences' ball counts from a confusion matrix (rows: true count 0..C-1): its row sums."""
    c = np.asarray(confusion, dtype=np.int64)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or (c < 0).any():
        raise ValueError(f"a confusion matrix must be square with non-negative entries, got shape {c.shape}")
    return np.repeat(np.arange(len(c)), c.sum(1))


def chance_accuracy(key: str, val_counts: np.ndarray | Sequence[int] | None) -> float:
    """The chance level of the reported accuracy ``key`` (any reading): the majority-class rate of the validation
    counts, what a network that predicts the majority count at every step scores (NaN: counts unknown)."""
    if val_counts is None or len(val_counts) == 0:
        return math.nan
    counts = np.asarray(val_counts, dtype=np.int64)
    return float(np.bincount(counts).max() / len(counts))


def diagnose(
    history: pd.DataFrame, val_counts: np.ndarray | Sequence[int] | None, rule: ConvergenceRule | None = None
) -> Diagnosis:
    """The diagnosis of one run from its epoch history (index: epoch, 1-based; columns `val/loss` and the
    reported accuracy, `val/true_final_accuracy` or `val/final_accuracy`, NaN on epochs without validation;
    `train/loss` if logged) and the ball counts of its validation sequences (`confusion_counts`; None: unknown,
    the "learned" test is skipped and the reason says so)."""
    rule = rule or ConvergenceRule()
    if VAL_LOSS not in history.columns:
        raise ValueError(f"history lacks {VAL_LOSS!r}; columns: {sorted(history.columns)}")
    key = reported_key(history)
    history = history.sort_index()
    epochs = int(history.index.max())
    width = max(1, math.ceil(rule.patience_fraction * epochs))
    start = epochs - width + 1
    window = history.loc[history.index >= start]
    val = history[VAL_LOSS].dropna()
    if val.empty:
        raise ValueError(f"history has no {VAL_LOSS!r} value: no validation to diagnose")
    best_epoch = int(val.idxmin())
    best_acc = float(history.loc[best_epoch, key])
    rise, t = _trend(window[key], width)
    loss_rel = math.nan
    if TRAIN_LOSS in window and window[TRAIN_LOSS].notna().sum() >= 3:
        loss_change, _ = _trend(window[TRAIN_LOSS], width)
        loss_rel = loss_change / float(window[TRAIN_LOSS].mean())
    chance = chance_accuracy(key, val_counts)
    over = best_acc - chance
    values = dict(best_epoch=best_epoch, train_loss_change_rel=loss_rel, val_acc_change=rise,
                  best_acc_over_chance=over, epochs=epochs, val_acc_change_t=t, chance_accuracy=chance)  # fmt: skip
    window_txt = f"the last {round(100 * rule.patience_fraction)} % (epochs {start}-{epochs})"
    n_val = int(window[key].notna().sum())
    if n_val < rule.min_window_points:
        return Diagnosis(STILL_LEARNING, f"only {n_val} validated epochs in {window_txt}", **values)
    if best_epoch < start:
        plateau = f"best epoch {best_epoch} has stood through {window_txt}"
    elif t >= rule.min_rise_t and rise >= rule.min_rise:
        return Diagnosis(
            STILL_LEARNING,
            f"best epoch {best_epoch} in {window_txt}, and {key} rose {100 * rise:+.1f} points over it (t = {t:.1f})",
            **values,
        )
    else:
        plateau = (
            f"best epoch {best_epoch} in {window_txt}, but {key} shows no rise over it "
            f"({100 * rise:+.1f} points, t = {t:.1f})"
        )
    if math.isnan(over):
        return Diagnosis(CONVERGED, f"{plateau} (chance level unknown)", **values)
    if over < rule.min_acc_over_chance:
        return Diagnosis(
            NOT_LEARNED,
            f"{plateau}; best accuracy {100 * best_acc:.1f} % is {100 * over:+.1f} points from the majority class "
            f"{100 * chance:.1f} %",
            **values,
        )
    return Diagnosis(CONVERGED, plateau, **values)


def recorded(tags: Mapping[str, str], metrics: Mapping[str, float]) -> Diagnosis | None:
    """The diagnosis a run recorded (its tags and latest metrics), or None for a run from before it or recorded
    under another version of the rule (`RULE_VERSION`)."""
    if STATUS_TAG not in tags or tags.get(RULE_TAG) != RULE_VERSION:
        return None

    def m(name: str) -> float:
        return float(metrics.get(f"{PREFIX}{name}", math.nan))

    return Diagnosis(
        tags[STATUS_TAG], tags.get(REASON_TAG, ""), int(m("best_epoch")) if not math.isnan(m("best_epoch")) else 0,
        m("train_loss_change_rel"), m("val_acc_change"), m("best_acc_over_chance"), 0, m("val_acc_change_t"),
        m("chance_accuracy"),
    )  # fmt: skip


class ConvergenceDiagnostic(L.Callback):
    """At the end of fit: the run's diagnosis (`diagnose`) from its history in the store, logged to the run.
    The validation counts are the row sums of the last validation's confusion matrix."""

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
            counts = confusion_counts(pl_module.metrics["val"].confusion)
            self.diagnosis = diagnose(history, counts, self.rule)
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
    diagnostic or recorded under another version of the rule, `diagnose` on its history with the validation
    counts of its last validation confusion matrix. When that cannot be made (no usable history, an unreadable
    artifact), a DIAGNOSIS_FAILED diagnosis whose reason is the error (`Diagnosis.of_error`): never None, never an exception."""
    cached = getattr(run, "_convergence", None)
    if cached is not None:
        return cached
    found = recorded(getattr(run, "tags", None) or {}, {})
    if found is None:
        try:
            counts = None
            if "metrics/val_confusion.json" in run.artifacts:
                import json

                confusions = json.loads(run.artifact_file("metrics/val_confusion.json").read_text())
                counts = confusion_counts(confusions[max(confusions, key=int)])
            found = diagnose(run.history, counts)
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
