"""The three readings at the three selections, from a run's validation history and from its captures."""

import numpy as np
import pandas as pd
import pytest

from repro import readings


def _history() -> pd.DataFrame:
    # epochs 1..6; validations at 2, 4, 6 (the others are training-only rows, as the store's history has them)
    frame = pd.DataFrame(
        {
            "val/loss": [np.nan, 1.0, np.nan, 0.5, np.nan, 0.7],
            "val/final_accuracy": [np.nan, 0.30, np.nan, 0.40, np.nan, 0.35],
            "val/true_final_accuracy": [np.nan, 0.50, np.nan, 0.60, np.nan, 0.90],
            "val/count_accuracy": [np.nan, 0.55, np.nan, 0.80, np.nan, 0.70],
            "train/loss": [2.0, 1.5, 1.2, 1.0, 0.9, 0.8],
        },
        index=pd.Index(range(1, 7), name="epoch"),
    )
    return frame


def test_history_readings_pick_each_selection_epoch():
    out = readings.history_readings(_history())
    # best: epoch 4 (lowest val loss); last: epoch 6 (last validation, not the last history row); max per reading
    assert out["best/epoch"] == 4 and out["last/epoch"] == 6
    assert out[readings.metric_name("padded_final", "best")] == 0.40
    assert out[readings.metric_name("last_real", "best")] == 0.60
    assert out[readings.metric_name("all_steps", "best")] == 0.80
    assert out[readings.metric_name("last_real", "last")] == 0.90
    assert out[readings.metric_name("padded_final", "last")] == 0.35
    assert out[readings.metric_name("last_real", "max")] == 0.90
    assert out[readings.metric_name("all_steps", "max")] == 0.80
    assert out[readings.metric_name("padded_final", "max")] == 0.40


def test_best_on_a_tie_is_the_first_epoch_as_the_checkpoint_is_kept():
    history = _history()
    history.loc[6, "val/loss"] = 0.5
    assert readings.selected_epoch(history, "best") == 4


def test_one_prediction_models_read_the_same_on_every_reading():
    history = _history().drop(columns=["val/true_final_accuracy", "val/count_accuracy"])
    out = readings.history_readings(history)
    for selection in readings.SELECTIONS:
        values = {out[readings.metric_name(r, selection)] for r in readings.READINGS}
        assert len(values) == 1


def test_frame_accuracy_is_the_all_steps_reading_of_the_single_image_baseline():
    history = _history().drop(columns=["val/true_final_accuracy", "val/count_accuracy"])
    history["val/frame_accuracy"] = [np.nan, 0.7, np.nan, 0.75, np.nan, 0.72]
    out = readings.history_readings(history)
    assert out[readings.metric_name("all_steps", "best")] == 0.75
    assert out[readings.metric_name("last_real", "best")] == 0.40  # its final frame


def test_unknown_reading_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown reading 'final'"):
        readings.metric_name("final", "best")
    with pytest.raises(ValueError, match="unknown selection 'top'"):
        readings.metric_name("last_real", "top")


def _capture() -> dict[str, np.ndarray]:
    # two sequences: N=2 (length 3) and N=1 (length 2), 4 padded steps
    return {
        "ball_count": np.array([2, 1]),
        "sequence_length": np.array([3, 2]),
        # seq 0: right at every step up to its last real frame (2), then drifts to 3 during the hold
        # seq 1: says 0, 0 (wrong at its last real frame), then 1, 1 (right at the padded end)
        "step_pred": np.array([[0, 1, 2, 3], [0, 0, 1, 1]]),
        "final_pred": np.array([3, 1]),
    }


def test_sequence_scores_read_the_per_step_predictions():
    cap = _capture()
    np.testing.assert_array_equal(readings.sequence_scores(cap, "padded_final"), [0.0, 1.0])
    np.testing.assert_array_equal(readings.sequence_scores(cap, "last_real"), [1.0, 0.0])
    # labels min(t, N): [0,1,2,2] and [0,1,1,1]
    np.testing.assert_allclose(readings.sequence_scores(cap, "all_steps"), [0.75, 0.75])


def test_sequence_scores_agree_with_the_logged_metric_definitions():
    rng = np.random.default_rng(0)
    n, steps = 50, 11
    counts = rng.integers(1, 11, size=n)
    pred = rng.integers(0, 11, size=(n, steps))
    cap = {"ball_count": counts, "sequence_length": counts + 1, "step_pred": pred, "final_pred": pred[:, -1]}
    labels = np.minimum(np.arange(steps)[None], counts[:, None])
    assert readings.sequence_scores(cap, "all_steps").mean() == pytest.approx((pred == labels).mean())
    assert readings.sequence_scores(cap, "last_real").mean() == pytest.approx(
        (pred[np.arange(n), counts] == counts).mean()
    )


def test_single_image_frames_score_every_frame_against_the_count():
    cap = {
        "ball_count": np.array([3, 2]),
        "sequence_length": np.array([4, 3]),
        "frame_pred": np.array([[3, 1, 3, 3], [2, 2, 2, 0]]),
        "final_pred": np.array([3, 0]),
    }
    np.testing.assert_allclose(readings.sequence_scores(cap, "all_steps"), [0.75, 0.75])
    np.testing.assert_array_equal(readings.sequence_scores(cap, "last_real"), [1.0, 0.0])


def _validate(kind: str, **model: object) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """One validation pass of a freshly built module on a synthetic batch: its logged metrics and its capture."""
    from pathlib import Path

    import torch
    from omegaconf import OmegaConf

    from repro.models.reference import synthetic_batch
    from repro.training.callbacks import capture_arrays
    from repro.training.modules import build_module

    cfg = OmegaConf.to_container(
        OmegaConf.load(Path(__file__).parents[1] / "conf" / "model" / f"{kind}.yaml")
    )
    torch.manual_seed(0)
    module = build_module(
        kind,
        model={**cfg, **model},
        optim={"_target_": "torch.optim.Adam", "lr": 1e-3},
        scheduler=None,
        max_count=10,
        joint_dim=2,
    ).eval()
    batch = synthetic_batch([1, 4, 10, 2, 7], image_size=64, seed=3)
    batch["sample_id"] = [f"s{i}" for i in range(5)]
    module.on_validation_epoch_start()
    with torch.no_grad():
        module.forward_batch(batch, "val")
    return module.metrics["val"].compute(), capture_arrays(module.capture)


def test_sequence_scores_of_a_capture_average_to_the_logged_metrics():
    metrics, cap = _validate("embodied")
    assert readings.sequence_scores(cap, "padded_final").mean() == pytest.approx(metrics["final_accuracy"])
    assert readings.sequence_scores(cap, "last_real").mean() == pytest.approx(metrics["true_final_accuracy"])
    assert readings.sequence_scores(cap, "all_steps").mean() == pytest.approx(metrics["count_accuracy"])


def test_the_single_image_baseline_on_every_frame_keeps_its_frame_predictions():
    metrics, cap = _validate("single_image", frames_mode="all_padded")
    assert cap["frame_pred"].shape == (5, 11)
    assert readings.sequence_scores(cap, "all_steps").mean() == pytest.approx(metrics["frame_accuracy"])
    assert readings.sequence_scores(cap, "last_real").mean() == pytest.approx(metrics["final_accuracy"])


def test_a_finished_run_logs_every_reading_from_its_history():
    from types import SimpleNamespace

    from repro.training.callbacks import EpochMetricsLogger

    logged: list[tuple[dict[str, float], int]] = []

    class Store:
        def history(self, run_id, keys):
            assert set(readings.HISTORY_KEYS) <= set(keys)
            frame = _history().reindex(columns=list(keys))  # keys the run never logged come back all NaN
            return frame

        def log_metrics(self, run_id, metrics, step):
            logged.append((dict(metrics), step))

    logger = EpochMetricsLogger(SimpleNamespace(tracker=Store(), run_id="r", checkpoint_dir="/nonexistent"))
    out = logger.log_readings()
    assert logged == [(out, 6)]
    assert out[readings.metric_name("last_real", "last")] == 0.90
    assert (
        out[readings.metric_name("all_steps", "best")] == 0.80
    )  # val/count_accuracy, not the NaN frame column
    assert out[readings.metric_name("padded_final", "max")] == 0.40


def test_a_figure_names_the_metric_by_the_reading_it_holds():
    from repro.experiments import CURVE
    from repro.readings import metric_label

    assert metric_label(CURVE) == "last real frame"
    assert metric_label("val/final_accuracy") == "padded step 10"
    assert metric_label("val/loss") == "val/loss"


# --- the four selections on one known curve --------------------------------------------------------------
def _known_curve() -> pd.DataFrame:
    """Ten validations (epochs 5, 10, ..., 50) with training-only rows between them: the loss is lowest at
    epoch 15 (before the rise), the last-real accuracy peaks at epoch 40 and the last two validations
    (the last 20 %) read 0.70 and 0.80."""
    epochs = list(range(5, 55, 5))
    loss = [1.0, 0.8, 0.5, 0.6, 0.7, 0.75, 0.8, 0.9, 0.85, 0.95]
    acc = [0.30, 0.40, 0.45, 0.50, 0.60, 0.70, 0.85, 0.95, 0.70, 0.80]
    frame = pd.DataFrame(
        {"val/loss": loss, "val/true_final_accuracy": acc, "val/final_accuracy": [a / 2 for a in acc]},
        index=pd.Index(epochs, name="epoch"),
    )
    between = pd.DataFrame({"train/loss": 1.0}, index=pd.Index([e + 1 for e in epochs], name="epoch"))
    return pd.concat([frame, between]).sort_index()


@pytest.mark.parametrize(
    ("selection", "epoch", "value"),
    [("best", 15, 0.45), ("last", 50, 0.80), ("late", 45, 0.75), ("max", 40, 0.95)],
)
def test_each_selection_picks_the_expected_checkpoint_and_value_of_a_known_curve(selection, epoch, value):
    history = _known_curve()
    assert readings.selected_epoch(history, selection) == epoch
    assert readings.selected_value(history, selection) == pytest.approx(value)
    out = readings.history_readings(history)
    assert out[readings.metric_name("last_real", selection)] == pytest.approx(value)
    assert out[readings.metric_name("padded_final", selection)] == pytest.approx(
        value / 2 if selection != "max" else 0.95 / 2
    )


def test_late_averages_the_last_fifth_of_the_validations_at_least_one():
    history = _known_curve()
    assert readings.late_epochs(history) == [45, 50]
    assert readings.late_epochs(history[history.index <= 25]) == [25]  # 5 validations: the last one
    twelve = pd.DataFrame(
        {"val/loss": np.ones(12), "val/true_final_accuracy": np.arange(12) / 12},
        index=pd.Index(range(1, 13), name="epoch"),
    )
    assert readings.late_epochs(twelve) == [10, 11, 12]  # ceil(2.4) = 3
    assert readings.selected_value(twelve, "late") == pytest.approx(np.mean([9, 10, 11]) / 12)


def test_the_four_selections_are_named_and_the_max_is_the_optimistic_one():
    assert list(readings.SELECTIONS) == ["best", "last", "late", "max"]
    assert readings.OPTIMISTIC == ("max",)
    readings.check("last_real", "late")
    with pytest.raises(ValueError, match="unknown selection 'bogus'; choose one of best, last, late, max"):
        readings.check("last_real", "bogus")
