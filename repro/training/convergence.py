"""Has a run finished learning? A convergence diagnostic from its metric history, recorded in MLflow.

Every run ends with `repro.training.callbacks.ConvergenceDiagnostic` (a Lightning callback, after the last
validation; this module imports no Lightning, so that the tables read a store without it): it reads the
run's epoch history back from the store and logs

- `convergence/best_epoch`: the epoch of the lowest validation loss (the best checkpoint's epoch), and
  `convergence/epochs` the last epoch of the history diagnosed;
- `convergence/peak_epoch`, `convergence/peak_acc`: the epoch and value of the highest reported accuracy;
- `convergence/val_acc_change`: the rise of the *reported accuracy* over the patience window (the last
  `patience_fraction` of the epochs): its least-squares slope over the window's validations x the window's
  width in epochs, in accuracy units (0.05 = rose by 5 points);
- `convergence/val_acc_change_t`: that slope over its Newey-West (HAC) standard error, and
  `convergence/val_acc_change_t_critical` the value it must reach (`trend`);
- `convergence/floor_accuracy`: the reported reading's step-only floor on the validation counts
  (`repro.data.ceilings.floors`; NaN: unknown), and `convergence/best_acc_over_floor` the reported accuracy at
  the best checkpoint minus it;
- `convergence/chance_accuracy`, `convergence/best_acc_over_chance`: the majority-class rate of the validation
  counts and the distance from it (recorded, not judged);
- `convergence/train_loss_change_rel`: the training loss's least-squares change over the window as a fraction
  of its level there (-0.10 = fell by 10 %): recorded to show overfitting, not judged;
- `convergence/converged`: 1 or 0, by the rule below;

and tags `convergence` (converged | still learning | not learned), `convergence_reason` (one line) and
`convergence_rule` (`RULE_VERSION`).

The reported accuracy is the one the tables report: `repro.readings`'s default reading
(`val/true_final_accuracy`, the prediction at the last real frame; `val/final_accuracy` for a run that logged no
other). Its **floor** is what a predictor that knows only the step number scores on that reading
(`repro.data.ceilings.floors`, with the validation counts, the row sums of the last validation's confusion
matrix, standing for the training prior as well: on the paper's split both give 70.7 % at the last real frame).
A model that makes one prediction per sequence (it logs no `val/count_accuracy`: the single-image baseline, sequence
pooling) sees no step; its floor is the majority class (the step-10 floor) on every reading.

The rule (`ConvergenceRule`, version 5, docs/training.md "Convergence"), with the window = the last 35 % of
the epochs:

1. Too few validations: fewer than 6 validated epochs in the window cannot show a plateau: "still learning".
2. The best checkpoint (lowest validation loss) is the last validation: the loss was still falling when the
   training ended: "still learning".
3. Patience: the best checkpoint *and* the highest reported accuracy both lie before the window. Both have
   stood for the last 35 % of the training: a plateau (overfitting included: the validation loss rose while the
   training loss fell).
4. Otherwise (either is recent) a trend test on the reported accuracy over the window: "still learning" when its
   rise is both significant (the slope's HAC t at least its critical value, `trend`) and at least 2 points;
   anything less is a plateau whose best checkpoint or peak moved by noise.
5. A plateau is "converged" when the run learned: its reported accuracy at the best checkpoint is more than
   `min_acc_over_floor` (5 points) above the reading's step-only floor, else "not learned" (it does no better
   than a clock). Counts unknown (no confusion matrix), so the floor unknown: the rule fails closed, a plateau
   is a failed diagnosis (`DIAGNOSIS_FAILED`), never "converged", and the reason says so.

Why (version 5). Successive validations of one run are autocorrelated (the weights change little between them),
and an ordinary least-squares standard error reads a smooth drift as a steep one (version 4 read t = 13.5 on a
cosine tail of +2.6 points). The slope's standard error is Newey-West's (Bartlett kernel, lags half the window's
validations), and its critical value is the one-sided `trend_alpha` quantile of that t on flat curves of
independent noise at the same epochs (fixed-b, simulated once per set of epochs): a window of 18 validations is
far from the large-sample normal quantile. A recent peak matters as much as a recent best checkpoint: the
validation loss counts the padded steps, where it drifts, so its lowest epoch can be old while the reported
accuracy still rises. A best checkpoint at the last validation says the loss was still falling when training
stopped (E3 at 100 % data and 750 steps: best epoch 25 of 25). "Learned" asks what a reading can show: a number
at or under the step-only floor says the model does no more than count its steps. docs/training.md
"Convergence" gives the false-alarm and detection rates measured on simulated curves
(`python -m repro.training.convergence_rates`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.kinds import KINDS
from repro.tracking.settings import PATIENCE_FRACTION

PREFIX = "convergence/"
STATUS_TAG = "convergence"
REASON_TAG = "convergence_reason"
RULE_TAG = "convergence_rule"
# The rule's version: a diagnosis recorded under another version is made again from the run's history, so the
# tables always apply the current rule. 2: a falling training loss after the best validation epoch is overfitting.
# 3: the validation accuracy's change is the difference of the means of the last two fifths, not a slope.
# 4: the reported accuracy (the default reading), patience of the best checkpoint, a trend test scaled to the
# curve's noise, the majority class as chance; the training loss recorded, not judged.
# 5: the trend's standard error is Newey-West's with a fixed-b critical value; a best checkpoint at the last
# validation is not converged; patience asks the peak accuracy too; "learned" is above the step-only floor.
RULE_VERSION = "5"
CONVERGED, STILL_LEARNING, NOT_LEARNED = "converged", "still learning", "not learned"
# A diagnosis that could not be made (no usable history, an unreadable artifact): its reason is the error, and it
# counts as not converged (`Diagnosis.converged`, `run_converged`); the tables mark it `UNKNOWN_MARK`.
DIAGNOSIS_FAILED = "diagnosis failed"
TRAIN_LOSS, VAL_LOSS = "train/loss", readings.LOSS_KEY
STEP_KEY = "val/count_accuracy"  # logged by a model with a prediction per padded step only
REPORTED_KEYS = readings.READINGS[
    readings.DEFAULT_READING
].history_keys  # the reported accuracy, first present
HISTORY_KEYS = (TRAIN_LOSS, VAL_LOSS, *REPORTED_KEYS, STEP_KEY)  # what `diagnose` reads of a run's history
# The floor of each reported key (`repro.data.ceilings.floors`) for a model with a prediction per step.
FLOOR_OF_KEY = {"val/true_final_accuracy": "last_real", "val/final_accuracy": "padded_final"}
NULL_DRAWS, NULL_SEED = 20000, 20261223  # the flat curves a trend's critical value is read from


@dataclasses.dataclass(frozen=True)
class ConvergenceRule:
    # The window: the last 35 % of the epochs (88 of 250). A best checkpoint that has stood that long is the
    # plateau's; the window also holds 18 validations at every 5 epochs, enough for a slope's standard error.
    # Defined with the early stop's settings (`repro.tracking.settings`): its default patience, which a key holds.
    patience_fraction: float = PATIENCE_FRACTION
    trend_alpha: float = (
        0.025  # one-sided false-alarm rate of the trend test on a flat curve of independent noise
    )
    hac_lags: float = 0.5  # Newey-West lags as a fraction of the window's validations (Bartlett kernel)
    min_rise: float = 0.02  # a significant rise counts when it is at least 2 points over the window
    # Learned: the reported accuracy at the best checkpoint more than 5 points above the reading's step-only
    # floor, beyond the scatter of one validation at 10 % data (a binomial standard error of 2.9 points at 70 %
    # on 242 sequences).
    min_acc_over_floor: float = 0.05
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
    val_acc_change_t_critical: float = math.nan
    peak_epoch: int = 0
    peak_acc: float = math.nan
    floor_accuracy: float = math.nan
    best_acc_over_floor: float = math.nan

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
            f"{PREFIX}epochs": float(self.epochs),
            f"{PREFIX}peak_epoch": float(self.peak_epoch),
            f"{PREFIX}peak_acc": self.peak_acc,
            f"{PREFIX}train_loss_change_rel": self.train_loss_change_rel,
            f"{PREFIX}val_acc_change": self.val_acc_change,
            f"{PREFIX}val_acc_change_t": self.val_acc_change_t,
            f"{PREFIX}val_acc_change_t_critical": self.val_acc_change_t_critical,
            f"{PREFIX}best_acc_over_chance": self.best_acc_over_chance,
            f"{PREFIX}chance_accuracy": self.chance_accuracy,
            f"{PREFIX}floor_accuracy": self.floor_accuracy,
            f"{PREFIX}best_acc_over_floor": self.best_acc_over_floor,
        }

    def tags(self) -> dict[str, str]:
        return {STATUS_TAG: self.status, REASON_TAG: self.reason, RULE_TAG: RULE_VERSION}


# --- the trend test -----------------------------------------------------------------------------------
def hac_t(x: np.ndarray, y: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares slopes of each row of ``y`` (``[..., n]``) on ``x`` (``[n]``), and each slope over its
    Newey-West standard error with ``lags`` lags (Bartlett weights 1 - l / (lags + 1)). A row on an exact line
    has t = +-inf (0 when flat)."""
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    xc = x - x.mean()
    sxx = float(xc @ xc)
    slope = (y - y.mean(axis=-1, keepdims=True)) @ xc / sxx
    resid = y - y.mean(axis=-1, keepdims=True) - slope[..., None] * xc
    score = resid * xc
    s = (score * score).sum(axis=-1)
    for lag in range(1, lags + 1):
        s = s + 2 * (1 - lag / (lags + 1)) * (score[..., lag:] * score[..., :-lag]).sum(axis=-1)
    se = np.sqrt(np.clip(s, 0, None)) / sxx
    scale = np.maximum(np.abs(y).max(axis=-1), 1.0)
    exact = se <= 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(exact, np.where(np.abs(slope) > 1e-12, np.copysign(np.inf, slope), 0.0), slope / se)
    return slope, t


def hac_lags(n: int, rule: ConvergenceRule) -> int:
    """The Newey-West lags of a window of ``n`` validations: ``rule.hac_lags`` of them, at least 1."""
    return max(1, min(n - 2, int(rule.hac_lags * n)))


@functools.lru_cache(maxsize=256)
def critical_t(x: tuple[float, ...], lags: int, alpha: float) -> float:
    """The one-sided ``1 - alpha`` quantile of `hac_t` on flat curves of independent Gaussian noise at epochs
    ``x`` (fixed-b: the t's distribution with its own lags, not the normal one), from NULL_DRAWS simulated
    curves with a fixed seed."""
    rng = np.random.default_rng(NULL_SEED)
    _, t = hac_t(np.asarray(x), rng.standard_normal((NULL_DRAWS, len(x))), lags)
    return float(np.quantile(t, 1 - alpha))


def trend(series: pd.Series, width: int, rule: ConvergenceRule | None = None) -> tuple[float, float, float]:
    """The least-squares slope of ``series`` (index: epoch) x ``width`` epochs, its HAC t (`hac_t`, lags
    `hac_lags`) and the t a significant rise needs (`critical_t`); NaN under 3 points."""
    rule = rule or ConvergenceRule()
    s = series.dropna()
    if len(s) < 3:
        return math.nan, math.nan, math.nan
    x, y = s.index.to_numpy(dtype=float), s.to_numpy(dtype=float)
    lags = hac_lags(len(s), rule)
    slope, t = hac_t(x, y, lags)
    crit = critical_t(tuple(x - x[0]), lags, rule.trend_alpha)
    return float(slope * width), float(t), crit


def _trend(series: pd.Series, width: int) -> tuple[float, float]:
    """The least-squares slope of ``series`` x ``width`` epochs and its HAC t (the training loss's change)."""
    change, t, _ = trend(series, width)
    return change, t


# --- the floor -----------------------------------------------------------------------------------------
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
    """The majority-class rate of the validation counts, what a network that predicts the majority count at
    every step scores on any reading ``key`` (NaN: counts unknown)."""
    if val_counts is None or len(val_counts) == 0:
        return math.nan
    counts = np.asarray(val_counts, dtype=np.int64)
    return float(np.bincount(counts).max() / len(counts))


def reading_floors(
    val_counts: np.ndarray | Sequence[int] | None,
    per_step: bool = True,
    train_counts: np.ndarray | Sequence[int] | None = None,
) -> dict[str, float]:
    """The step-only floor of every reading (`repro.readings.READINGS`) on the validation counts
    (`repro.data.ceilings.floors`, the training prior from ``train_counts``, else the validation counts). A model
    without a prediction per step (``per_step`` False) sees no step: its floor is the majority class, the
    step-10 floor, on every reading. NaN everywhere when the counts are unknown."""
    from repro.data.ceilings import floors

    if val_counts is None or len(val_counts) == 0:
        return {name: math.nan for name in readings.READINGS}
    val = np.asarray(val_counts, dtype=np.int64)
    prior = (
        val if train_counts is None or len(train_counts) == 0 else np.asarray(train_counts, dtype=np.int64)
    )
    steps = max(int(val.max()), int(prior.max())) + 1
    found = floors(prior, val, steps)
    return {name: found[name] if per_step else found["padded_final"] for name in readings.READINGS}


def floor_accuracy(
    key: str,
    val_counts: np.ndarray | Sequence[int] | None,
    per_step: bool = True,
    train_counts: np.ndarray | Sequence[int] | None = None,
) -> float:
    """The step-only floor of the reported accuracy ``key`` (a history key, `FLOOR_OF_KEY`'s reading; another
    key: the majority class) on the validation counts: `reading_floors`."""
    reading = FLOOR_OF_KEY.get(key, "padded_final") if per_step else "padded_final"
    return reading_floors(val_counts, per_step, train_counts)[reading]


def _per_step(history: pd.DataFrame) -> bool:
    return STEP_KEY in history and bool(history[STEP_KEY].notna().any())


# --- the rule ------------------------------------------------------------------------------------------
def diagnose(
    history: pd.DataFrame,
    val_counts: np.ndarray | Sequence[int] | None,
    rule: ConvergenceRule | None = None,
    per_step: bool | None = None,
    train_counts: np.ndarray | Sequence[int] | None = None,
) -> Diagnosis:
    """The diagnosis of one run from its epoch history (index: epoch, 1-based; columns `val/loss` and the
    reported accuracy, `val/true_final_accuracy` or `val/final_accuracy`, NaN on epochs without validation;
    `train/loss` and `val/count_accuracy` if logged) and the ball counts of its validation sequences
    (`confusion_counts`; None: unknown, the "learned" test is skipped and the reason says so). ``per_step``:
    whether the model predicts at every step (None: it logged `val/count_accuracy`); ``train_counts``: the
    training split's counts for the floor's prior (None: the validation counts)."""
    rule = rule or ConvergenceRule()
    if VAL_LOSS not in history.columns:
        raise ValueError(f"history lacks {VAL_LOSS!r}; columns: {sorted(history.columns)}")
    key = reported_key(history)
    history = history.sort_index()
    per_step = _per_step(history) if per_step is None else per_step
    epochs = int(history.index.max())
    width = max(1, math.ceil(rule.patience_fraction * epochs))
    start = epochs - width + 1
    window = history.loc[history.index >= start]
    val = history[VAL_LOSS].dropna()
    if val.empty:
        raise ValueError(f"history has no {VAL_LOSS!r} value: no validation to diagnose")
    best_epoch = int(val.idxmin())
    best_acc = float(history.loc[best_epoch, key])
    acc = history.loc[val.index, key].dropna()
    peak_epoch = int(acc.idxmax()) if len(acc) else best_epoch
    peak_acc = float(acc.max()) if len(acc) else math.nan
    rise, t, crit = trend(window[key], width, rule)
    loss_rel = math.nan
    if TRAIN_LOSS in window and window[TRAIN_LOSS].notna().sum() >= 3:
        loss_change, _ = _trend(window[TRAIN_LOSS], width)
        loss_rel = loss_change / float(window[TRAIN_LOSS].mean())
    chance = chance_accuracy(key, val_counts)
    floor = floor_accuracy(key, val_counts, per_step, train_counts)
    values = dict(best_epoch=best_epoch, train_loss_change_rel=loss_rel, val_acc_change=rise,
                  best_acc_over_chance=best_acc - chance, epochs=epochs, val_acc_change_t=t,
                  chance_accuracy=chance, val_acc_change_t_critical=crit, peak_epoch=peak_epoch,
                  peak_acc=peak_acc, floor_accuracy=floor, best_acc_over_floor=best_acc - floor)  # fmt: skip
    window_txt = f"the last {round(100 * rule.patience_fraction)} % (epochs {start}-{epochs})"
    n_val = int(window[key].notna().sum())
    if n_val < rule.min_window_points:
        return Diagnosis(STILL_LEARNING, f"only {n_val} validated epochs in {window_txt}", **values)
    if best_epoch == int(val.index.max()):
        return Diagnosis(
            STILL_LEARNING,
            f"best epoch {best_epoch} is the last validation: the validation loss was still falling",
            **values,
        )
    recent = [
        f"{what} {e} in {window_txt}"
        for what, e in (("best epoch", best_epoch), (f"highest {key}", peak_epoch))
        if e >= start
    ]
    if not recent:
        plateau = (
            f"best epoch {best_epoch} and highest {key} (epoch {peak_epoch}) have stood through {window_txt}"
        )
    elif t >= crit and rise >= rule.min_rise:
        return Diagnosis(
            STILL_LEARNING,
            f"{' and '.join(recent)}, and {key} rose {100 * rise:+.1f} points over it (HAC t = {t:.1f} >= {crit:.1f})",
            **values,
        )
    else:
        plateau = (
            f"{' and '.join(recent)}, but {key} shows no rise over it "
            f"({100 * rise:+.1f} points, HAC t = {t:.1f}, {crit:.1f} needed)"
        )
    if math.isnan(floor):  # fails closed: a plateau whose floor is unknown may be a clock's
        return Diagnosis(
            DIAGNOSIS_FAILED,
            f"{plateau}, but the step-only floor is unknown (no validation counts): learned cannot be told",
            **values,
        )
    if best_acc - floor <= rule.min_acc_over_floor:
        return Diagnosis(
            NOT_LEARNED,
            f"{plateau}; best accuracy {100 * best_acc:.1f} % is {100 * (best_acc - floor):+.1f} points from the "
            f"step-only floor {100 * floor:.1f} % (more than {100 * rule.min_acc_over_floor:+.1f} needed)",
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

    def epoch(name: str) -> int:
        return int(m(name)) if not math.isnan(m(name)) else 0

    return Diagnosis(
        tags[STATUS_TAG], tags.get(REASON_TAG, ""), epoch("best_epoch"), m("train_loss_change_rel"),
        m("val_acc_change"), m("best_acc_over_chance"), epoch("epochs"), m("val_acc_change_t"), m("chance_accuracy"),
        m("val_acc_change_t_critical"), epoch("peak_epoch"), m("peak_acc"), m("floor_accuracy"),
        m("best_acc_over_floor"),
    )  # fmt: skip


# --- reading it back: the tables and figures ----------------------------------------------------------
NOT_CONVERGED_MARK = "†"  # a cell with a seed that has not converged
UNKNOWN_MARK = "?"  # a cell with a seed whose convergence cannot be told (the diagnosis failed: it says why)
PER_STEP_KINDS = {name: k.per_step for name, k in KINDS.items()}  # repro/kinds.py


def run_convergence(run: Any) -> Diagnosis:
    """A stored run's diagnosis (a `repro.tracking.reader.RunRecord`): the one it recorded, or for a run from before
    the diagnostic or recorded under another version of the rule, `diagnose` on its history with the validation
    counts of its last validation confusion matrix (its model kind saying whether it predicts per step). When
    that cannot be made (no usable history, an unreadable artifact), a DIAGNOSIS_FAILED diagnosis whose reason
    is the error (`Diagnosis.of_error`): never None, never an exception."""
    cached = getattr(run, "_convergence", None)
    if cached is not None:
        return cached
    found = recorded(getattr(run, "tags", None) or {}, recorded_metrics(run))
    if found is None:
        try:
            counts = run_val_counts(run)
            found = diagnose(run.history, counts, per_step=PER_STEP_KINDS.get(getattr(run, "model_kind", "")))
        except Exception as err:  # noqa: BLE001 - a diagnosis that cannot be made says why, never raises
            found = Diagnosis.of_error(err)
    try:
        run._convergence = found
    except AttributeError:  # a frozen or slotted stand-in: read again next time
        pass
    return found


def recorded_metrics(run: Any) -> dict[str, float]:
    """A stored run's `convergence/*` metrics (their latest values, `RunRecord.summary`), and for a diagnosis
    recorded before `convergence/epochs` was logged, its epochs from the run's `trainer.max_epochs` (the epochs
    it was set to train: an early-stopped run of that time trained fewer)."""
    out = {k: float(v) for k, v in (getattr(run, "summary", None) or {}).items() if k.startswith(PREFIX)}
    if f"{PREFIX}epochs" not in out:
        epochs = (getattr(run, "params", None) or {}).get("trainer.max_epochs")
        try:
            out[f"{PREFIX}epochs"] = float(epochs) if epochs is not None else math.nan
        except ValueError:
            pass
    return out


def run_val_counts(run: Any) -> np.ndarray | None:
    """A stored run's validation counts: the row sums of its last validation confusion matrix
    (`metrics/val_confusion.json`), None when it has none."""
    if "metrics/val_confusion.json" not in (run.artifacts or []):
        return None
    import json

    confusions = json.loads(run.artifact_file("metrics/val_confusion.json").read_text())
    return confusion_counts(confusions[max(confusions, key=int)])


def run_floors(run: Any) -> dict[str, float]:
    """A stored run's step-only floor of every reading (`reading_floors`) on its validation counts
    (`run_val_counts`), its model kind saying whether it predicts per step (unknown kind: per step); NaN
    everywhere when the counts cannot be read."""
    cached = getattr(run, "_floors", None)
    if cached is not None:
        return cached
    try:
        counts = run_val_counts(run)
    except (OSError, ValueError, KeyError, LookupError):
        counts = None
    per_step = PER_STEP_KINDS.get(getattr(run, "model_kind", ""), True)
    found = reading_floors(counts, per_step)
    try:
        run._floors = found
    except AttributeError:  # a frozen or slotted stand-in: computed again next time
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
