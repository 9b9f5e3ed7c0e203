"""The convergence rule on constructed metric histories: flat at chance, still rising, plateaued, overfitting."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from repro.training.convergence import (
    CONVERGED,
    DIAGNOSIS_FAILED,
    NOT_LEARNED,
    STILL_LEARNING,
    UNKNOWN_MARK,
    ConvergenceRule,
    Diagnosis,
    cell_convergence,
    diagnose,
    majority_rate,
    recorded,
    run_converged,
    run_convergence,
)


def history(train_loss, val_loss, val_acc, every: int = 5) -> pd.DataFrame:
    """Per-epoch training loss; validation every ``every`` epochs (NaN between), as the store gives it."""
    epochs = np.arange(1, len(train_loss) + 1)
    validated = (epochs % every == 0) | (epochs == epochs[-1])
    frame = pd.DataFrame(
        {
            "train/loss": train_loss,
            "val/loss": np.where(validated, val_loss, np.nan),
            "val/final_accuracy": np.where(validated, val_acc, np.nan),
        },
        index=pd.Index(epochs, name="epoch"),
    )
    return frame


E = np.arange(1, 181, dtype=float)
CHANCE = 0.34


def sigmoid(x):
    return 1 / (1 + np.exp(-x))


def test_a_run_that_rose_and_plateaued_has_converged():
    rise = sigmoid((E - 60) / 8)  # latent period, rise around epoch 60, flat after 100
    d = diagnose(history(1.9 - 1.5 * rise, 1.9 - 1.4 * rise, CHANCE + 0.6 * rise), CHANCE)
    assert d.status == CONVERGED and d.converged
    assert abs(d.train_loss_change_rel) < 0.01 and abs(d.val_acc_change) < 0.005
    assert d.best_acc_over_chance == pytest.approx(0.6, abs=0.01)


def test_a_run_stopped_in_the_middle_of_its_rise_is_still_learning():
    rise = sigmoid((E - 160) / 10)  # rising through the last fifth
    d = diagnose(history(1.9 - 1.5 * rise, 1.9 - 1.4 * rise, CHANCE + 0.6 * rise), CHANCE)
    assert d.status == STILL_LEARNING and not d.converged
    assert d.train_loss_change_rel < -0.05 and d.val_acc_change > 0.02
    assert "training loss" in d.reason and "validation accuracy" in d.reason
    assert d.best_epoch == 180


def test_a_flat_run_at_chance_has_not_learned():
    rng = np.random.default_rng(0)
    flat = 1.9 + 0.01 * rng.standard_normal(len(E))
    d = diagnose(history(flat, flat, CHANCE + 0.005 * rng.standard_normal(len(E))), CHANCE)
    assert d.status == NOT_LEARNED and not d.converged
    assert "majority class" in d.reason


def test_a_run_below_the_majority_class_has_not_learned():
    d = diagnose(history(np.full(180, 1.5), np.full(180, 1.8), np.full(180, CHANCE - 0.1)), CHANCE)
    assert d.status == NOT_LEARNED and d.best_acc_over_chance == pytest.approx(-0.1)


def test_an_overfitting_run_has_converged_at_its_early_best_epoch():
    rise = sigmoid((E - 30) / 5)
    train = 1.9 - 1.8 * rise * (1 - 0.0005 * E)  # training loss keeps creeping down, by far less than 5 %
    val_loss = 1.9 - 1.2 * rise + 0.004 * np.maximum(E - 60, 0)  # rises after epoch 60
    val_acc = CHANCE + 0.5 * rise - 0.001 * np.maximum(E - 60, 0)  # falls slowly
    d = diagnose(history(train, val_loss, val_acc), CHANCE)
    assert d.status == CONVERGED and d.val_acc_change < 0
    assert 55 <= d.best_epoch <= 70


def test_training_loss_still_falling_alone_is_still_learning_while_the_validation_loss_improves():
    train = 1.0 * np.exp(-E / 60)  # falls by far more than 5 % over the last fifth
    val_loss = 0.95 - 0.0002 * E  # still improving (slowly) at the end
    d = diagnose(history(train, val_loss, np.full(180, 0.9)), CHANCE)
    assert d.status == STILL_LEARNING and "training loss" in d.reason and "validation" not in d.reason
    assert d.best_epoch == 180


def test_a_falling_training_loss_after_the_best_validation_epoch_is_overfitting_not_learning():
    # The cpu grid's E3: validation flat around 0.5 from epoch ~180 of 300, its loss lowest at epoch 140, while
    # the training loss keeps falling (-46 % over the last fifth) on the 94 training sequences.
    e = np.arange(1, 301, dtype=float)
    rise = sigmoid((e - 90) / 20)
    train = 1.9 * np.exp(-e / 80)
    val_loss = 1.9 - 0.6 * rise + 0.003 * np.maximum(e - 140, 0)
    val_acc = CHANCE + 0.18 * rise
    d = diagnose(history(train, val_loss, val_acc), CHANCE)
    assert d.train_loss_change_rel < -0.05 and 135 <= d.best_epoch <= 145
    assert d.status == CONVERGED and "overfitting" in d.reason


def _noisy_plateau(e: np.ndarray, rise_per_fifth: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cpu grid's shuffled E3 at 10 % data: validation accuracy around 0.55 from epoch ~150 of 300, jumping
    by +-7 points between validations, with a transient collapse to 0.30 just after the tail begins (epoch 245),
    its validation loss lowest at epoch ~160 and rising after; ``rise_per_fifth`` adds a real linear rise."""
    rng = np.random.default_rng(7)
    rise = sigmoid((e - 90) / 15)
    acc = CHANCE + 0.21 * rise + 0.07 * rng.standard_normal(len(e))
    acc[e == 245] = 0.30
    acc = acc + rise_per_fifth * np.maximum(e - 180, 0) / 60
    val_loss = 1.9 - 1.1 * rise + 0.004 * np.maximum(e - 160, 0)
    return 1.9 * np.exp(-e / 80), val_loss, acc


def test_a_noisy_plateau_with_a_dip_early_in_the_tail_has_converged():
    e = np.arange(1, 301, dtype=float)
    train, val_loss, acc = _noisy_plateau(e)
    h = history(train, val_loss, acc)
    tail = h.loc[241:, "val/final_accuracy"].dropna()
    slope_change = np.polyfit(tail.index, tail.to_numpy(), 1)[0] * (tail.index[-1] - tail.index[0])
    assert slope_change > 0.02  # what version 2's least-squares slope read as "still rising"
    d = diagnose(h, CHANCE)
    assert d.status == CONVERGED and d.val_acc_change < 0.02
    prev = h.loc[181:240, "val/final_accuracy"].dropna()
    assert d.val_acc_change == pytest.approx(tail.mean() - prev.mean())


def test_a_real_rise_through_noise_is_still_learning():
    e = np.arange(1, 301, dtype=float)
    train, val_loss, acc = _noisy_plateau(e, rise_per_fifth=0.08)  # +8 points per fifth over the last two
    d = diagnose(history(train, val_loss, acc), CHANCE)
    assert d.status == STILL_LEARNING and "validation accuracy" in d.reason
    flat = diagnose(history(*_noisy_plateau(e)), CHANCE)
    assert d.val_acc_change == pytest.approx(flat.val_acc_change + 0.08)  # a rise of r per fifth reads as r


def test_too_few_validations_in_the_tail_cannot_show_a_plateau():
    d = diagnose(history(np.full(3, 1.0), np.full(3, 1.0), np.full(3, 0.9), every=1), CHANCE)
    assert d.status == STILL_LEARNING and "validated epochs" in d.reason


def test_unknown_chance_level_skips_the_learned_test_and_says_so():
    d = diagnose(history(np.full(180, 1.9), np.full(180, 1.9), np.full(180, CHANCE)), math.nan)
    assert d.status == CONVERGED and "chance level unknown" in d.reason


def test_the_rule_thresholds_are_the_ones_used():
    rise = sigmoid((E - 160) / 30)  # a slow rise: a loose rule calls it a plateau, the default does not
    h = history(1.9 - 0.3 * rise, 1.9 - 0.3 * rise, CHANCE + 0.3 * rise)
    assert diagnose(h, CHANCE).status == STILL_LEARNING
    loose = ConvergenceRule(max_train_loss_drop_rel=0.5, max_val_acc_rise=0.5)
    assert diagnose(h, CHANCE, loose).status == CONVERGED


def test_a_history_without_validation_metrics_is_a_clear_error():
    with pytest.raises(ValueError, match="val/loss"):
        diagnose(pd.DataFrame({"train/loss": [1.0]}, index=[1]), CHANCE)


def test_majority_rate_of_a_confusion_matrix_and_the_recorded_round_trip():
    assert majority_rate([[3, 1], [0, 6]]) == pytest.approx(0.6)
    rise = sigmoid((E - 60) / 8)
    d = diagnose(history(1.9 - 1.5 * rise, 1.9 - 1.4 * rise, CHANCE + 0.6 * rise), CHANCE)
    back = recorded(d.tags(), d.metrics())
    assert back is not None and back.status == d.status and back.best_epoch == d.best_epoch
    assert recorded({}, {}) is None


def test_a_diagnosis_recorded_under_another_rule_version_is_not_reused():
    d = diagnose(history(np.full(180, 1.9), np.full(180, 1.9), np.full(180, CHANCE)), CHANCE)
    tags = d.tags()
    assert recorded(tags, d.metrics()) is not None
    assert recorded({**tags, "convergence_rule": "1"}, d.metrics()) is None
    assert recorded({k: v for k, v in tags.items() if k != "convergence_rule"}, d.metrics()) is None


class StoredRun:
    """A stand-in for `repro.store.RunRecord`: tags, a history and artifacts, as the store gives them."""

    def __init__(self, seed: int, history: pd.DataFrame | None = None, tags: dict | None = None) -> None:
        self.seed, self.tags, self.artifacts, self._history = seed, tags or {}, [], history

    @property
    def history(self) -> pd.DataFrame:
        if self._history is None:
            raise ConnectionError("the store went away")
        return self._history


def test_a_diagnosis_that_fails_says_why_and_is_not_converged():
    plateau = history(np.exp(-E / 20) + 0.2, np.exp(-E / 20) + 0.5, 0.8 - 0.4 * np.exp(-E / 20))
    good, unreadable, empty = StoredRun(1, plateau), StoredRun(2), StoredRun(3, pd.DataFrame())
    assert run_converged(good) and run_convergence(good).status == CONVERGED
    for run, why in (
        (unreadable, "ConnectionError: the store went away"),
        (empty, "ValueError: history lacks"),
    ):
        d = run_convergence(run)
        assert d.status == DIAGNOSIS_FAILED and d.failed and not d.converged and d.reason.startswith(why)
        assert not run_converged(run)
    mark, note, n = cell_convergence([good, unreadable])
    assert (mark, n) == (
        UNKNOWN_MARK,
        1,
    ) and "s2: convergence unknown (ConnectionError: the store went away)" in note


def test_a_failed_diagnosis_recorded_by_the_run_reads_back_as_failed():
    d = Diagnosis.of_error(KeyError("val/loss"))
    back = recorded(d.tags(), d.metrics())
    assert back is not None and back.failed and not back.converged and back.reason == "KeyError: 'val/loss'"
    assert not run_converged(StoredRun(1, tags=d.tags()))
