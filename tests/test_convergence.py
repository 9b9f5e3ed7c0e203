"""The convergence rule (version 5) on constructed metric histories.

No run store is at hand in the tests, so the recorded curves it was validated on are constructed to match what
was recorded of them (cpu profile, 300 epochs validated every 5, accuracy jumping 5-25 points between
validations at 10 % data): E6's false alarm under version 3 (best epoch 155, a collapse near epoch 190 and its
recovery, +3.6 / +3.8 points over the last fifth; trained on to 450 epochs, the same best epoch) must read
"converged"; E1's real late rise (leaves the majority class at about epoch 150, still rising at 300, best epochs
265 and 290 at 52.5 and 62.0 %) must read "still learning". Version 5's own cases: autocorrelated validations,
a best checkpoint at the last validation, an accuracy that rises late behind an old lowest-loss checkpoint, and
"learned" as above the reading's step-only floor."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.data.ceilings import floors
from repro.training import convergence_rates
from repro.training.convergence import (
    CONVERGED,
    DIAGNOSIS_FAILED,
    HISTORY_KEYS,
    NOT_LEARNED,
    RULE_VERSION,
    STILL_LEARNING,
    UNKNOWN_MARK,
    ConvergenceRule,
    Diagnosis,
    cell_convergence,
    confusion_counts,
    critical_t,
    diagnose,
    floor_accuracy,
    hac_t,
    recorded,
    run_converged,
    run_convergence,
    run_floors,
)

REPORTED, PADDED, STEP = "val/true_final_accuracy", "val/final_accuracy", "val/count_accuracy"
# A 242-sequence validation set whose step-only predictor is f = (0, 1, 2, 3, 4, 1, 1, ...), as on the official
# 10 % split: many one-ball sequences. Its floors: 60.3 % at the last real frame, 40.5 % (the majority) at step 10.
# The official validation set itself (counts 1..10) has the last real frame's floor of 70.7 %.
VAL_COUNTS = np.repeat(np.arange(11), [0, 98] + [16] * 9)
FLOOR = floors(VAL_COUNTS, VAL_COUNTS)
OFFICIAL_VAL = np.repeat(np.arange(1, 11), [81, 42, 27, 21, 17, 14, 12, 11, 9, 8])
NOISE = 0.07  # the validation accuracy's scatter between validations at 10 % data (jumps of 5-25 points)


def history(
    epochs, train_loss, val_loss, reported, padded=None, every: int = 5, per_step: bool = True
) -> pd.DataFrame:
    """Per-epoch training loss; validation every ``every`` epochs and at the last (NaN between), as the store
    gives it. ``reported``: `val/true_final_accuracy` (None: the run logged none); ``padded``: `val/final_accuracy`;
    ``per_step``: the model predicts at every step, so it logs `val/count_accuracy` too (the embodied model)."""
    e = np.asarray(epochs)
    validated = (e % every == 0) | (e == e[-1])
    steps = np.full(len(e), 0.5) if per_step else None
    columns = {
        "train/loss": train_loss,
        "val/loss": val_loss,
        REPORTED: reported,
        PADDED: padded,
        STEP: steps,
    }
    frame = pd.DataFrame(
        {
            k: np.where(validated, v, np.nan) if k != "train/loss" else v
            for k, v in columns.items()
            if v is not None
        },
        index=pd.Index(e.astype(int), name="epoch"),
    )
    return frame


def sigmoid(x):
    return 1 / (1 + np.exp(-x))


def v3_change(h: pd.DataFrame, epochs: int) -> float:
    """What version 3 read: mean `val/final_accuracy` of the last fifth minus that of the fifth before."""
    acc, w = h[PADDED].dropna(), epochs // 5
    return (
        acc[acc.index > epochs - w].mean()
        - acc[(acc.index > epochs - 2 * w) & (acc.index <= epochs - w)].mean()
    )


def e6_like(seed: int, v3_reading: float, epochs: int = 300) -> pd.DataFrame:
    """E6 as recorded (10 %): the validation accuracy risen by epoch ~120 and flat after, with a collapse at
    epochs 190-195 and its recovery; the validation loss lowest at epoch 155 and rising slowly after (the
    training loss still falls). The 300 epochs are the first of the same 450-epoch curve; the last fifth is
    shifted so that version 3 reads ``v3_reading`` on it, as it did."""
    e = np.arange(1, 451, dtype=float)
    rng = np.random.default_rng(seed)
    rise = sigmoid((e - 80) / 15)
    padded = 0.40 + 0.15 * rise + NOISE * rng.standard_normal(len(e))
    padded[(e == 190) | (e == 195)] -= 0.25
    val_loss = 1.9 - 1.0 * rise + 0.002 * np.maximum(e - 155, 0) + 0.01 * np.abs(rng.standard_normal(len(e)))
    val_loss[e == 155] -= 0.05
    h300 = history(e[:300], 1.9 * np.exp(-e[:300] / 80), val_loss[:300], padded[:300] + 0.25, padded[:300])
    padded[(e > 240) & (e <= 300)] += v3_reading - v3_change(h300, 300)
    keep = e <= epochs
    return history(e[keep], 1.9 * np.exp(-e[keep] / 80), val_loss[keep], padded[keep] + 0.25, padded[keep])


@pytest.mark.parametrize(("seed", "v3_reading"), [(1, 0.036), (2, 0.038)])
def test_e6s_false_alarm_under_version_3_has_converged(seed, v3_reading):
    h = e6_like(seed, v3_reading)
    assert v3_change(h, 300) == pytest.approx(v3_reading)  # version 3: >= 2 points, "still learning"
    d = diagnose(h, VAL_COUNTS)
    assert d.status == CONVERGED and d.best_epoch == 155
    longer = diagnose(e6_like(seed, v3_reading, epochs=450), VAL_COUNTS)  # trained on: the same best epoch
    assert longer.status == CONVERGED and longer.best_epoch == 155
    assert h.loc[155, REPORTED] == e6_like(seed, v3_reading, epochs=450).loc[155, REPORTED]  # the same number


def e1_like(seed: int, best_epoch: int, best_acc: float) -> pd.DataFrame:
    """E1 (sorted curriculum, 10 %): at the majority class until about epoch 150, then a steady rise through
    epoch 300 to ``best_acc`` at step 10 (and 20 points more at the last real frame), scattered by NOISE; the
    validation loss falls with it, lowest at ``best_epoch``."""
    e = np.arange(1, 301, dtype=float)
    rng = np.random.default_rng(seed)
    ramp = np.clip((e - 150) / (best_epoch - 150), 0, None)
    padded = (
        FLOOR["padded_final"] + (best_acc - FLOOR["padded_final"]) * ramp + NOISE * rng.standard_normal(300)
    )
    val_loss = 1.9 - 0.5 * sigmoid((e - 20) / 5) - 0.4 * np.clip((e - 150) / 150, 0, None)
    val_loss = val_loss + 0.03 * rng.standard_normal(300)
    val_loss[e == best_epoch] = val_loss.min() - 0.02
    padded[e == best_epoch] = best_acc
    return history(e, 1.9 * np.exp(-e / 80), val_loss, padded + 0.2, padded)


@pytest.mark.parametrize(("seed", "best_epoch", "best_acc"), [(1, 265, 0.525), (2, 290, 0.620)])
def test_e1s_late_rise_is_still_learning(seed, best_epoch, best_acc):
    d = diagnose(e1_like(seed, best_epoch, best_acc), VAL_COUNTS)
    assert d.best_epoch == best_epoch >= 196  # in the window: patience does not decide
    assert d.status == STILL_LEARNING and "rose" in d.reason and "HAC t" in d.reason
    assert d.val_acc_change_t >= d.val_acc_change_t_critical and d.val_acc_change >= 0.02


def test_the_rise_is_read_without_bias_and_against_the_curves_own_noise():
    # The same scatter on a flat and a rising curve: the rise reads as the true one, its t grows with it.
    e = np.arange(1, 301, dtype=float)
    scatter = NOISE * np.random.default_rng(3).standard_normal(300)
    val_loss = 1.0 - 0.001 * e + 0.01 * (e == 300)  # lowest near the end, not at it: the trend test decides
    flat = diagnose(history(e, np.ones(300), val_loss, 0.8 + scatter), VAL_COUNTS)
    rising = diagnose(history(e, np.ones(300), val_loss, 0.8 + scatter + 0.002 * e), VAL_COUNTS)
    assert rising.val_acc_change == pytest.approx(flat.val_acc_change + 0.21)  # 0.2 points/epoch x 105 epochs
    assert rising.val_acc_change_t > flat.val_acc_change_t + 2
    assert flat.status == CONVERGED and rising.status == STILL_LEARNING
    quiet = diagnose(history(e, np.ones(300), val_loss, 0.8 + scatter / 10 + 0.0002 * e), VAL_COUNTS)
    assert quiet.val_acc_change_t > quiet.val_acc_change_t_critical and quiet.val_acc_change < 0.03
    assert quiet.status == STILL_LEARNING  # significant, and 2.1 points
    tiny = diagnose(history(e, np.ones(300), val_loss, 0.8 + scatter / 10 + 0.0001 * e), VAL_COUNTS)
    assert tiny.val_acc_change_t > tiny.val_acc_change_t_critical and tiny.val_acc_change < 0.02
    assert tiny.status == CONVERGED  # significant, but too small to matter


def test_the_trend_t_is_newey_west_and_its_critical_value_holds_the_false_alarm_rate():
    # hac_t with no lags is the heteroscedasticity-robust t; by hand for one curve
    x = np.arange(10, dtype=float)
    y = np.array([0.0, 1, 0, 2, 1, 3, 2, 2, 4, 3])
    slope, t0 = hac_t(x, y, 0)
    xc = x - x.mean()
    resid = y - y.mean() - slope * xc
    assert slope == pytest.approx(np.polyfit(x, y, 1)[0])
    assert t0 == pytest.approx(slope / (np.sqrt(np.sum((xc * resid) ** 2)) / (xc @ xc)))
    g = xc * resid  # two lags, Bartlett weights 2/3 and 1/3
    s = g @ g + 2 * (2 / 3) * (g[1:] @ g[:-1]) + 2 * (1 / 3) * (g[2:] @ g[:-2])
    assert hac_t(x, y, 2)[1] == pytest.approx(slope / (np.sqrt(s) / (xc @ xc)))
    # on flat autocorrelated curves (AR(1) 0.8, 18 validations) v5 keeps its false alarms near its level,
    # where v4's ordinary least-squares t >= 2 fires on a quarter of them
    v5, v4 = convergence_rates.window_rates(0.0, 0.8, False)
    assert v5 < 0.13 and v4 > 0.2
    flat_iid, _ = convergence_rates.window_rates(0.0, 0.0, False)
    assert 0.01 < flat_iid < 0.04  # the rule's trend_alpha, 2.5 %
    ex = tuple(float(v) for v in range(0, 90, 5))
    assert critical_t(ex, 9, 0.025) > 3 > 1.96  # fixed-b: far above the normal quantile at 18 points


def test_a_smooth_autocorrelated_drift_is_not_read_at_the_ols_t():
    # The tail of a cosine-annealed run: the accuracy drifts up 2.6 points in a slow wave, each validation
    # close to the last. The OLS t is large (version 4 read t = 13.5 on such a tail); the HAC t is not.
    e = np.arange(1, 251, dtype=float)
    wave = 0.55 + 0.026 * (e - 163) / 88 + 0.01 * np.sin(2 * np.pi * (e - 163) / 60)
    val_loss = 1.0 - 0.0005 * e + 0.02 * (e == 250)
    d = diagnose(history(e, np.ones(250), val_loss, wave), OFFICIAL_VAL, per_step=False)
    w = d.val_acc_change
    x = np.arange(165, 251, 5, dtype=float)
    y = 0.55 + 0.026 * (x - 163) / 88 + 0.01 * np.sin(2 * np.pi * (x - 163) / 60)
    assert convergence_rates._ols_t(x, y[None, :])[0] > 2 and w > 0.02  # version 4: "still learning"
    assert 0.02 < w < 0.04 and d.val_acc_change_t < d.val_acc_change_t_critical
    assert d.status == CONVERGED and "no rise" in d.reason


def test_a_best_checkpoint_at_the_last_validation_is_still_learning():
    # E3 at 100 % data and 750 steps: 25 epochs validated every epoch, best epoch 25 of 25, the accuracy flat
    # (the latent plateau: three times the steps lift it by 20 points)
    e = np.arange(1, 26, dtype=float)
    acc = 0.75 + 0.005 * np.sin(e)  # flat, above the floor
    d = diagnose(history(e, np.ones(25), 2.0 - 0.01 * e, acc, every=1), VAL_COUNTS)
    assert d.best_epoch == 25 and d.status == STILL_LEARNING and "last validation" in d.reason
    assert d.val_acc_change < 0.02  # version 4 would have called it a plateau
    one_before = 2.0 - 0.01 * np.minimum(e, 24) + 0.001 * (e == 25)
    assert diagnose(history(e, np.ones(25), one_before, acc, every=1), VAL_COUNTS).status == CONVERGED


def test_an_accuracy_still_rising_behind_an_old_lowest_loss_checkpoint_is_still_learning():
    # E3 trained three times as long: the validation loss (which counts the padded steps, where it drifts) is
    # lowest at epoch 180 of 750, while the reported accuracy rises through the last third
    e = np.arange(1, 751, dtype=float)
    rng = np.random.default_rng(5)
    val_loss = 1.0 - 0.3 * np.minimum(e, 180) / 180 + 0.0004 * np.maximum(e - 180, 0)
    acc = 0.60 + 0.22 * np.clip((e - 180) / 570, 0, 1) + 0.02 * rng.standard_normal(750)
    d = diagnose(history(e, np.ones(750), val_loss, acc), VAL_COUNTS)
    assert d.best_epoch == 180 and d.peak_epoch >= 488  # the lowest loss is old, the peak is recent
    assert d.status == STILL_LEARNING and "highest val/true_final_accuracy" in d.reason and "rose" in d.reason
    # the same old checkpoint with a flat accuracy has converged: both stood through the window
    flat = 0.70 + 0.02 * rng.standard_normal(750)  # 10 points over the floor (60.3 %)
    flat[e == 100] = 0.8
    d = diagnose(history(e, np.ones(750), val_loss, flat), VAL_COUNTS)
    assert d.status == CONVERGED and "have stood" in d.reason and d.peak_epoch == 100


def test_learned_means_above_the_readings_step_only_floor():
    assert floor_accuracy(REPORTED, OFFICIAL_VAL) == pytest.approx(171 / 242)  # 70.7 %: counts 1-4 right
    assert floor_accuracy(REPORTED, VAL_COUNTS) == pytest.approx(FLOOR["last_real"])
    assert floor_accuracy(PADDED, VAL_COUNTS) == pytest.approx(FLOOR["padded_final"])
    assert floor_accuracy(REPORTED, VAL_COUNTS, per_step=False) == pytest.approx(FLOOR["padded_final"])
    e = np.arange(1, 181, dtype=float)
    rng = np.random.default_rng(0)
    flat = 1.9 + 0.01 * rng.standard_normal(180)
    flat[e == 100] = 1.8  # best epoch before the window
    # a plateau 15 points above the majority class but under the last real frame's floor (60.3 %): not learned
    between = FLOOR["padded_final"] + 0.15 + 0.01 * rng.standard_normal(180)
    assert between.max() < FLOOR["last_real"]
    d = diagnose(history(e, flat, flat, between), VAL_COUNTS)
    assert d.status == NOT_LEARNED and not d.converged and "step-only floor 60.3 %" in d.reason
    assert d.floor_accuracy == pytest.approx(FLOOR["last_real"]) and d.best_acc_over_floor < 0
    assert d.chance_accuracy == pytest.approx(FLOOR["padded_final"]) and d.best_acc_over_chance > 0.1
    # the same curve from a model with one prediction per sequence (no `val/count_accuracy`): it sees no step,
    # its floor is the majority class, and it has learned
    one = diagnose(history(e, flat, flat, between, per_step=False), VAL_COUNTS)
    assert one.status == CONVERGED and one.floor_accuracy == pytest.approx(FLOOR["padded_final"])
    # learned: more than the rule's margin (5 points) above the floor
    assert ConvergenceRule().min_acc_over_floor == 0.05
    barely = diagnose(history(e, flat, flat, between + 0.07), VAL_COUNTS)
    assert barely.status == NOT_LEARNED and 0 < barely.best_acc_over_floor < 0.05
    above = diagnose(history(e, flat, flat, between + 0.15), VAL_COUNTS)
    assert above.status == CONVERGED and above.best_acc_over_floor > 0.05


def test_a_model_with_one_prediction_per_sequence_is_judged_against_the_majority_class():
    # V1 logs `val/final_accuracy` only (the store may give an all-NaN column for the key it never logged): its
    # floor is the majority class (40.5 %), not the last-real-frame floor (60.3 %).
    e = np.arange(1, 181, dtype=float)
    rise = sigmoid((e - 40) / 8)
    loss = 1.9 - rise + 0.001 * (e == 180)
    h = history(e, 1.9 - rise, loss, None, padded=0.405 + 0.15 * rise, per_step=False)
    h[REPORTED] = np.nan
    d = diagnose(h, VAL_COUNTS)
    assert d.floor_accuracy == pytest.approx(FLOOR["padded_final"]) and d.status == CONVERGED
    assert d.best_acc_over_floor == pytest.approx(0.15, abs=0.01)


def test_an_overfitting_run_has_converged_at_its_early_best_epoch():
    e = np.arange(1, 181, dtype=float)
    rise = sigmoid((e - 30) / 5)
    train = 1.9 * np.exp(-e / 30)  # still falling fast on the training set
    val_loss = 1.9 - 1.2 * rise + 0.004 * np.maximum(e - 60, 0)  # rises after epoch 60
    acc = 0.65 + 0.3 * rise - 0.001 * np.maximum(e - 60, 0)  # falls slowly
    d = diagnose(history(e, train, val_loss, acc), VAL_COUNTS)
    assert d.status == CONVERGED and 55 <= d.best_epoch <= 65 and "have stood" in d.reason
    assert d.train_loss_change_rel < -0.5 and d.val_acc_change < 0  # recorded, not judged


def test_too_few_validations_in_the_window_cannot_show_a_plateau():
    three = diagnose(history(np.arange(1, 4), np.ones(3), np.ones(3), np.full(3, 0.9), every=1), VAL_COUNTS)
    assert three.status == STILL_LEARNING and "only 2 validated epochs" in three.reason
    e = np.arange(1, 301)
    sparse = history(e, np.ones(300), 1.0 + 0.001 * np.abs(e - 100), np.full(300, 0.9), every=25)
    d = diagnose(sparse, VAL_COUNTS)  # a flat curve whose best epoch stood, but 5 validations in the window
    assert d.status == STILL_LEARNING and "only 5 validated epochs" in d.reason
    assert diagnose(sparse, VAL_COUNTS, ConvergenceRule(min_window_points=5)).status == CONVERGED


def test_unknown_counts_fail_the_diagnosis_closed_and_say_so():
    e = np.arange(1, 181)
    d = diagnose(history(e, np.full(180, 1.9), 1.9 + 0.001 * e, np.full(180, 0.3)), None)
    assert d.status == DIAGNOSIS_FAILED and d.failed and not d.converged
    assert "floor is unknown" in d.reason and math.isnan(d.floor_accuracy)


def test_the_rule_thresholds_are_the_ones_used():
    h = e1_like(1, 265, 0.525)
    assert diagnose(h, VAL_COUNTS).status == STILL_LEARNING
    assert diagnose(h, VAL_COUNTS, ConvergenceRule(min_rise=0.5)).status == CONVERGED
    assert diagnose(h, VAL_COUNTS, ConvergenceRule(trend_alpha=1e-4)).val_acc_change_t_critical > (
        diagnose(h, VAL_COUNTS).val_acc_change_t_critical
    )
    short = diagnose(h, VAL_COUNTS, ConvergenceRule(patience_fraction=0.1))  # epochs 271-300: 265 stood
    assert short.best_epoch < 271
    below = diagnose(e6_like(1, 0.036), VAL_COUNTS, ConvergenceRule(min_acc_over_floor=0.5))
    assert below.status == NOT_LEARNED


def test_a_history_without_validation_metrics_is_a_clear_error():
    with pytest.raises(ValueError, match="val/loss"):
        diagnose(pd.DataFrame({"train/loss": [1.0]}, index=[1]), VAL_COUNTS)
    with pytest.raises(ValueError, match="val/true_final_accuracy"):
        diagnose(pd.DataFrame({"val/loss": [1.0]}, index=[1]), VAL_COUNTS)
    assert {"val/loss", REPORTED, PADDED, STEP} <= set(HISTORY_KEYS)


def test_confusion_counts_and_the_recorded_round_trip():
    assert confusion_counts([[3, 1], [0, 6]]).tolist() == [0] * 4 + [1] * 6
    with pytest.raises(ValueError, match="square"):
        confusion_counts([[1, 2, 3]])
    d = diagnose(e6_like(1, 0.036), VAL_COUNTS)
    back = recorded(d.tags(), d.metrics())
    assert back is not None and back.status == d.status and back.best_epoch == d.best_epoch
    assert back.val_acc_change_t == pytest.approx(d.val_acc_change_t)
    assert back.val_acc_change_t_critical == pytest.approx(d.val_acc_change_t_critical)
    assert back.floor_accuracy == pytest.approx(d.floor_accuracy) and back.peak_epoch == d.peak_epoch
    assert recorded({}, {}) is None
    assert d.tags()["convergence_rule"] == RULE_VERSION == "5"


@pytest.mark.slow
def test_the_rates_printed_in_the_docs_are_the_ones_v5_gives():
    docs = (Path(__file__).resolve().parents[1] / "docs" / "training.md").read_text()
    assert convergence_rates.render() in docs


class StoredRun:
    """A stand-in for `repro.tracking.reader.RunRecord`: tags, a history and artifacts, as the store gives
    them."""

    def __init__(self, seed: int, history: pd.DataFrame | None = None, tags: dict | None = None,
                 confusion: Path | None = None) -> None:  # fmt: skip
        self.seed, self.tags, self._history, self._confusion = seed, tags or {}, history, confusion
        self.artifacts = ["metrics/val_confusion.json"] if confusion else []
        # what the store's one selector reads of a record (repro.tracking.select)
        self.profile, self.condition, self.scheduler, self.status = (
            "cpu",
            "as_recorded",
            "constant",
            "FINISHED",
        )

    @property
    def history(self) -> pd.DataFrame:
        if self._history is None:
            raise ConnectionError("the store went away")
        return self._history

    def artifact_file(self, path: str) -> Path:
        assert path == "metrics/val_confusion.json" and self._confusion is not None
        return self._confusion


def test_a_diagnosis_recorded_under_an_earlier_version_is_made_again(tmp_path):
    # E6 as the cpu grid recorded it under version 3, with its confusion matrices: the tables re-diagnose it.
    confusion = tmp_path / "val_confusion.json"
    confusion.write_text(json.dumps({"5": [[1]], "300": np.diag(np.bincount(VAL_COUNTS)).tolist()}))
    v3 = {"convergence": STILL_LEARNING, "convergence_rule": "3",
          "convergence_reason": "over epochs 241-300: validation accuracy +3.6 points on the fifth before"}  # fmt: skip
    v4 = {**v3, "convergence": CONVERGED, "convergence_rule": "4"}
    assert recorded(v3, {}) is None and recorded(v4, {}) is None
    run = StoredRun(1, e6_like(1, 0.036), v3, confusion)
    d = run_convergence(run)
    assert d.status == CONVERGED and d.best_epoch == 155 and run_converged(run)
    assert d.floor_accuracy == pytest.approx(FLOOR["last_real"])  # counts from the last matrix's row sums
    mark, note, n = cell_convergence([run])
    assert (mark, note, n) == ("", "", 1)
    # the model kind says whether it predicts per step: a single-image run's floor is the majority class
    single = StoredRun(3, e6_like(1, 0.036).drop(columns=[STEP]), v4, confusion)
    single.model_kind = "single_image"
    assert run_convergence(single).floor_accuracy == pytest.approx(FLOOR["padded_final"])
    # One recorded under version 5 is read back as it is, without its history.
    v5 = StoredRun(2, None, d.tags())
    assert run_convergence(v5).status == CONVERGED


def _confusion_file(tmp_path: Path) -> Path:
    confusion = tmp_path / "val_confusion.json"
    confusion.write_text(json.dumps({"180": np.diag(np.bincount(VAL_COUNTS)).tolist()}))
    return confusion


def _plateau() -> pd.DataFrame:
    e = np.arange(1, 181)
    loss = np.exp(-e / 20) + 0.5 + 0.01 * (e > 150)  # lowest before the window, at epoch 150
    return history(e, np.exp(-e / 20) + 0.2, loss, 0.8 - 0.4 * np.exp(-e / 20) - 0.001 * (e > 150))


def test_a_diagnosis_that_fails_says_why_and_is_not_converged(tmp_path):
    plateau = _plateau()
    good, unreadable, empty = (
        StoredRun(1, plateau, confusion=_confusion_file(tmp_path)),
        StoredRun(2),
        StoredRun(3, pd.DataFrame()),
    )
    assert run_converged(good) and run_convergence(good).status == CONVERGED
    for run, why in (
        (unreadable, "ConnectionError: the store went away"),
        (empty, "ValueError: history lacks"),
    ):
        d = run_convergence(run)
        assert d.status == DIAGNOSIS_FAILED and d.failed and not d.converged and d.reason.startswith(why)
        assert not run_converged(run)
    mark, note, n = cell_convergence([good, unreadable])
    assert (mark, n) == (UNKNOWN_MARK, 1)
    assert "s2: convergence unknown (ConnectionError: the store went away)" in note


class UnreadableFloorRun(StoredRun):
    """A run whose validation counts (its confusion matrix artifact) cannot be read: its floor is unknown."""

    def artifact_file(self, path: str) -> Path:
        raise OSError(f"{path}: the artifact store went away")


@pytest.mark.parametrize("unreadable", [True, False], ids=["unreadable counts", "no counts"])
def test_an_unreadable_floor_is_a_failed_diagnosis_and_does_not_pass_the_floor_gate(tmp_path, unreadable):
    from repro.reporting.claims.evidence import Evidence
    from repro.reporting.claims.rules import NotTestable

    plateau = _plateau()
    runs = []
    for seed in (1, 2):
        if unreadable:
            run = UnreadableFloorRun(seed, plateau, confusion=tmp_path / "never-read.json")
        else:
            run = StoredRun(seed, plateau)
        run.row, run.fraction, run.run_id, run.model_kind = "E3", 0.1, f"r{seed}", "embodied"
        run.label = f"E3 10% s{seed}"
        runs.append(run)
    d = run_convergence(runs[0])
    assert d.status == DIAGNOSIS_FAILED and not d.converged
    assert ("went away" if unreadable else "floor is unknown") in d.reason
    assert math.isnan(run_floors(runs[0])["last_real"])
    with pytest.raises(NotTestable, match="not converged"):  # the claims' floor gate
        Evidence("c", runs).seeds("E3", 0.1, unlearned=True)
    with pytest.raises(NotTestable):
        Evidence("c", runs).floor(["E3"], "last_real", 0.1)


def test_a_recorded_diagnosis_read_back_from_a_run_carries_its_numbers(tmp_path):
    d = diagnose(_plateau(), VAL_COUNTS)
    run = StoredRun(1, None, d.tags())  # its history cannot be read: the recorded diagnosis is used as it is
    run.summary = d.metrics()
    back = run_convergence(run)
    assert back.status == d.status and back.best_epoch == d.best_epoch > 0 and back.epochs == d.epochs == 180
    assert back.peak_epoch == d.peak_epoch and back.peak_acc == pytest.approx(d.peak_acc)
    assert back.floor_accuracy == pytest.approx(d.floor_accuracy) and not math.isnan(back.floor_accuracy)
    assert back.best_acc_over_floor == pytest.approx(d.best_acc_over_floor)


def test_a_failed_diagnosis_recorded_by_the_run_reads_back_as_failed():
    d = Diagnosis.of_error(KeyError("val/loss"))
    back = recorded(d.tags(), d.metrics())
    assert back is not None and back.failed and not back.converged and back.reason == "KeyError: 'val/loss'"
    assert not run_converged(StoredRun(1, tags=d.tags()))
