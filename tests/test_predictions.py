"""Per-step predictions and training-set accuracy (`repro.analysis.predictions`, `python -m
repro.figures.predictions`): the profile of hand-made predictions, and, end to end on smoke runs, the validation
split re-scored through the run's own module equals what the run logged at its best validation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import torch

from repro.analysis import predictions as pa
from repro.config import compose
from repro.training.train import train
from tests.conftest import write_fake_dataset

# three sequences of 2, 3 and 1 balls (lengths 3, 4, 2), padded to 5 steps
COUNTS = np.array([2, 3, 1])
LENGTHS = COUNTS + 1
PRED = np.array(
    [
        [0, 1, 2, 2, 2],  # right everywhere
        [0, 1, 1, 2, 2],  # step 2 read as a repeat (below), then one behind; padded steps below 3
        [0, 1, 2, 1, 1],  # padded step 2 counted a repeat (above), then held
    ]
)


def test_step_profile_counts_visits_read_as_repeats_and_repeats_read_as_visits():
    profile = pa.step_profile(PRED, COUNTS, LENGTHS).set_index(["phase", "step"])
    # real step 1: all three sequences right
    assert profile.loc[("real", 1)].tolist() == [3, 1.0, 0.0, 0.0]
    # real step 2: sequences 0 and 1 have it (count >= 2); sequence 1 says 1 < 2
    assert profile.loc[("real", 2), "n"] == 2 and profile.loc[("real", 2), "below"] == 0.5
    # real step 3: only sequence 1, which says 2
    assert profile.loc[("real", 3)].tolist() == [1, 0.0, 1.0, 0.0]
    # padded step 2: sequence 2 (count 1) says 2: above
    assert profile.loc[("padded", 2)].tolist() == [1, 0.0, 0.0, 1.0]
    # padded step 4: sequences 0 and 2 hold their count, sequence 1 says 2 for 3
    assert profile.loc[("padded", 4)].tolist() == pytest.approx([3, 2 / 3, 1 / 3, 0.0])
    assert ("real", 4) not in profile.index


def test_first_miss_and_the_per_count_summary():
    assert pa.first_miss(PRED, COUNTS, LENGTHS).tolist() == [0, 2, 0]
    summary = pa.by_count(PRED, COUNTS, LENGTHS).set_index("ball_count")
    assert summary.loc[3, "last_real"] == 0.0 and summary.loc[3, "first_miss_median"] == 2.0
    assert summary.loc[2, "never_wrong"] == 1.0 and np.isnan(summary.loc[2, "first_miss_median"])
    assert summary.loc[3, "all_real"] == pytest.approx(1 / 3)


def test_lengths_that_are_not_count_plus_one_are_refused():
    with pytest.raises(ValueError, match="sequence_length must be ball_count"):
        pa.step_profile(PRED, COUNTS, COUNTS)


@pytest.mark.slow
def test_the_validation_split_rescored_through_the_module_equals_the_logged_best(tmp_path, monkeypatch):
    from repro.figures import predictions

    dataset = write_fake_dataset(tmp_path / "data" / "fake", total=40)
    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    base = [
        "profile=smoke",
        f"dataset.out_dir={dataset}",
        "tracking.system_metrics=false",
        "trainer.max_epochs=3",
    ]
    for row, extra in (("E3", ["model.motor_input=zscore"]), ("V1", [])):
        train(compose("train", [*base, f"experiment={row}", *extra]))
    out = tmp_path / "out"
    code = predictions.main(
        [
            "--experiment",
            "repro-smoke",
            "--rows",
            "E3,V1",
            "--fraction",
            "1",
            "--out",
            str(out),
            "--any-run",
            "--dataset",
            "tiny",
        ]
    )
    assert code == 0
    acc = pd.read_csv(out / "predictions_train_val.csv")
    for row in ("E3", "V1"):
        at = acc[acc.row == row].set_index("split")
        assert set(at.index) == {"train", "val", "val (logged)"}
        for reading in ("last_real", "padded_final", "all_steps"):
            assert at.loc["val", reading] == pytest.approx(at.loc["val (logged)", reading], abs=1e-6)
        assert at.loc["train", "sequences"] > 0
    # the last network, against the last epoch's logged validation
    args = [
        "--experiment",
        "repro-smoke",
        "--rows",
        "E3",
        "--fraction",
        "1",
        "--out",
        str(out),
        "--checkpoint",
        "last",
        "--any-run",
        "--dataset",
        "tiny",
    ]
    assert predictions.main(args) == 0
    last = pd.read_csv(out / "predictions_last_train_val.csv").set_index("split")
    for reading in ("last_real", "padded_final", "all_steps"):
        assert last.loc["val", reading] == pytest.approx(last.loc["val (logged)", reading], abs=1e-6)
    steps = pd.read_csv(out / "predictions_steps.csv")
    assert set(steps.row) == {"E3"}  # V1 has no per-step predictions
    assert (out / "predictions.png").stat().st_size > 0 and "| E3 | train |" in (
        out / "predictions.md"
    ).read_text()
    # the z-scored run's statistics travel with its exported weights
    best = next(runs.glob("mlartifacts/**/checkpoints/best.pt"))
    payloads = [torch.load(p, weights_only=True) for p in runs.glob("mlartifacts/**/checkpoints/best.pt")]
    assert best and any("motor_shift" in p and p["kind"] == "embodied" for p in payloads)


def test_no_finished_run_is_one_line_naming_the_experiment(tmp_path, monkeypatch, capsys):
    from repro.figures import predictions

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path))
    assert predictions.main(["--experiment", "repro-nothing", "--out", str(tmp_path / "o")]) == 1
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert (
        len(errors) == 1 and errors[0].startswith("error: no finished run") and "repro-nothing" in errors[0]
    )
    assert not (tmp_path / "o").exists()
