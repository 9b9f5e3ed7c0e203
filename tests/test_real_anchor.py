"""The real anchor: the reader of the authors' real-data training logs, the reference curves, and the twin-versus-real
comparison (repro.reference.real_logs, repro.figures.anchor)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.figures import anchor
from repro.reference import real_logs

HEADER = """=== 作业信息 ===
数据配置:
  train_csv: scratch/Ball_counting_CNN/Tools_script/ball_counting_dataset_train_10.csv
  val_csv: scratch/Ball_counting_CNN/Tools_script/ball_counting_dataset_val.csv
Model initialized with 3,004,946 parameters
Training data: 94 samples
Validation data: 242 samples
"""


def embodied_epoch(
    epoch: int, val_loss: float, true_final: float, final: float = 0.5, count: float = 0.6
) -> str:
    return f"""Epoch [{epoch}] Batch [0/6] Loss: 2.6688 Count Loss: 2.4337 Motion Loss: 0.7836 Count Acc: 0.0000

Epoch [{epoch}] - Time: 17.47s
Train Loss: 2.7149 | Val Loss: {val_loss}
Train Count Acc: 0.0290 | Val Count Acc: {count}
Final Count Acc: {final}
True Final Count Acc: {true_final}
Joint MSE: 0.930045
学习率: 0.000100
Checkpoint saved: ./x/best_model.pth
"""


SINGLE = """  train_csv: scratch/Ball_counting_CNN/Tools_script/ball_counting_dataset_train_50.csv
  Training samples: 2,076
Epoch [1/350] - Time: 4.55s
Train Loss: 2.2628 | Val Loss: 2.2586
Train Acc: 0.1838 | Val Acc: 0.1229
Learning Rate: 0.000100
Epoch [2/350] - Time: 4.13s
Train Loss: 2.0 | Val Loss: 2.1
Train Acc: 0.3 | Val Acc: 0.25
Learning Rate: 0.000100
"""


def test_an_embodied_log_gives_one_row_per_epoch_in_percent_with_its_fraction_and_steps() -> None:
    text = HEADER + embodied_epoch(0, 2.69, 0.0469) + embodied_epoch(1, 2.5, 0.3164, final=0.25, count=0.35)
    rows = real_logs.parse_log(text, "x.out")
    assert list(rows.epoch) == [1, 2]  # completed epochs: the trainer prints from 0
    assert rows.fraction.tolist() == [0.1, 0.1]
    assert rows.steps_per_epoch.tolist() == [6, 6] and rows.step.tolist() == [6, 12]  # ceil(94 / 16)
    second = rows.iloc[1]
    assert second.val_loss == 2.5
    assert second.last_real == pytest.approx(31.64)
    assert second.padded_final == pytest.approx(25.0)
    assert second.all_steps == pytest.approx(35.0)
    assert second.joint_mse == pytest.approx(0.930045)


def test_an_epoch_printed_twice_keeps_its_last_block() -> None:
    text = HEADER + embodied_epoch(0, 2.69, 0.1) + embodied_epoch(0, 2.0, 0.2)
    rows = real_logs.parse_log(text, "x.out")
    assert len(rows) == 1 and rows.val_loss.iloc[0] == 2.0 and rows.last_real.iloc[0] == pytest.approx(20.0)


def test_a_single_image_log_gives_its_per_frame_accuracy_as_the_all_steps_reading() -> None:
    rows = real_logs.parse_log(SINGLE, "y.out")
    assert list(rows.epoch) == [1, 2]  # this trainer prints from 1
    assert rows.fraction.iloc[0] == 0.5
    assert rows.steps_per_epoch.iloc[0] == 130  # ceil(2076 frames / 16)
    assert rows.all_steps.tolist() == pytest.approx([12.29, 25.0])
    assert rows.last_real.isna().all() and rows.padded_final.isna().all()


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("no config here", "x.out: no `train_csv"),
        (
            HEADER.replace("Training data: 94 samples\n", "") + embodied_epoch(0, 2.6, 0.1),
            "x.out: no line giving",
        ),
        (
            HEADER + embodied_epoch(0, 2.6, 0.1).replace("Joint MSE: 0.930045\n", ""),
            "x.out: epoch 1 has no joint_mse",
        ),
        (HEADER, "x.out: no epoch lines"),
    ],
)
def test_a_log_that_is_not_a_training_log_is_refused_in_one_line_naming_it(text: str, match: str) -> None:
    with pytest.raises(real_logs.LogFormatError, match=match):
        real_logs.parse_log(text, "x.out")


def test_a_checkout_reads_into_the_reference_columns_and_round_trips(tmp_path: Path) -> None:
    for model, text in (
        ("Embodiment_full", HEADER + embodied_epoch(0, 2.6, 0.1) + embodied_epoch(1, 2.4, 0.2)),
        ("Visual_CNN_only", SINGLE),
        ("Embodiment_Count_only", HEADER + embodied_epoch(0, 9.9, 0.9)),  # an ablation: never read
    ):
        (tmp_path / "Runing_Script" / model).mkdir(parents=True)
        (tmp_path / "Runing_Script" / model / "slurm-1.out").write_text(text)
    frame = real_logs.read_logs(tmp_path)
    assert tuple(frame.columns) == real_logs.COLUMNS
    assert set(frame.model) == {"Embodiment_full", "Visual_CNN_only"}
    assert frame[frame.family == "embodied"].joint_loss_weight.unique().tolist() == [0.3]
    assert frame.source.iloc[0].startswith("mrsgzg/Ball_counting_CNN@088cdd7:Runing_Script/")
    out = tmp_path / "curves.csv"
    assert real_logs.main([str(tmp_path), "-o", str(out)]) == 0
    pd.testing.assert_frame_equal(real_logs.load_real_curves(out), frame, check_dtype=False)
    with pytest.raises(ValueError, match="unknown log folder 'Embodiment_Count_only'"):
        real_logs.read_logs(tmp_path, ["Embodiment_Count_only"])


def test_the_committed_real_curves_are_the_ten_logs_of_the_full_model_and_the_single_image_cnn() -> None:
    curves = real_logs.load_real_curves()
    per_log = curves.groupby(["model", "fraction"]).epoch.agg(["size", "max"])
    assert len(per_log) == 10 and (per_log["size"] == 350).all() and (per_log["max"] == 350).all()
    assert sorted(curves.fraction.unique()) == [0.05, 0.1, 0.2, 0.5, 1.0]
    # the same 242-sequence validation split as the package's, with the official train split sizes
    embodied = curves[curves.family == "embodied"].groupby("fraction").train_samples.first()
    assert embodied.loc[[0.1, 0.5, 1.0]].tolist() == [94, 472, 946]
    at10 = curves[(curves.family == "embodied") & (curves.fraction == 0.1)]
    summary = anchor.summarise(at10.reset_index(drop=True), "last_real", 6)
    assert (summary["best"], summary["best_epoch"]) == (pytest.approx(59.77, abs=0.01), 126)
    assert summary["last"] == pytest.approx(69.92, abs=0.01) and summary["max"] == pytest.approx(
        87.5, abs=0.01
    )


def curve(values: list[float], losses: list[float], every: int = 1) -> pd.DataFrame:
    return pd.DataFrame(
        {"epoch": np.arange(1, len(values) + 1) * every, "val_loss": losses, "last_real": values,
         "padded_final": values, "all_steps": values}
    )  # fmt: skip


def test_summarise_reads_each_selection_the_thresholds_and_the_value_at_750_steps() -> None:
    c = curve([10, 40, 55, 70, 85, 60], [3.0, 2.0, 1.0, 1.5, 2.5, 2.8], every=50)  # epochs 50..300
    s = anchor.summarise(c, "last_real", steps_per_epoch=3)  # 750 steps = epoch 250
    assert (s["best"], s["best_epoch"]) == (55, 150)
    assert (s["last"], s["last_epoch"], s["max"]) == (60, 300, 85)
    assert (s["first_50"], s["first_80"]) == (150, 250)
    assert s["at_750"] == 85
    assert math.isnan(anchor.summarise(curve([10, 20], [1, 1]), "last_real", 6)["first_50"])


def test_the_single_image_floor_is_the_majority_counts_share_of_the_frames() -> None:
    train = np.array(
        [1, 1, 2, 3]
    )  # count 1 has the most frames (2 sequences x 2 frames = 4, count 3: 4, tie -> 1)
    val = np.array([1, 2, 3])  # 2 + 3 + 4 = 9 frames, 2 of them count 1
    assert anchor.step_floor(train, val, "single_image", "all_steps") == pytest.approx(100 * 2 / 9)
    # the step-only predictor: f(1) = 1, f(2) = 1 (running counts 1, 1, 2, 2: a tie goes to the smaller), f(3) = 1
    assert anchor.step_floor(train, val, "embodied", "last_real") == pytest.approx(100 / 3)


def test_the_comparison_names_real_and_twin_and_renders_beside_the_floor(tmp_path: Path) -> None:
    real = ({"row": "E0", "fraction": 0.1, "source": "real", "seed": "", "family": "embodied", "steps_per_epoch": 6},
            curve([20, 60, 90], [2, 1, 1.5]))  # fmt: skip
    twin = ({"row": "E0", "fraction": 0.1, "source": "twin", "seed": 2048, "family": "embodied", "steps_per_epoch": 6},
            curve([20, 30, 40], [2, 1.8, 1.7]))  # fmt: skip
    table = anchor.comparison([real, twin])
    assert len(table) == 6 and set(table.source) == {"real", "twin"}
    text = anchor.comparison_markdown(table, {("E0", "last_real", 0.1): 70.7})
    lines = [x for x in text.splitlines() if x.startswith("| E0")]
    assert lines[0].startswith("| E0 | 10 % | real | 70.7 | 60.0 (2)")
    assert lines[1].startswith("| E0 | 10 % | twin s2048 | 70.7 | 40.0 (3)")
    path = anchor.plot_twin_vs_real([("E0", 0.1, [real, twin])], {("E0", "last_real", 0.1): 70.7},
                                    tmp_path / "f.png", "footer")  # fmt: skip
    assert path.stat().st_size > 10_000


def test_the_real_curve_cut_at_the_twins_horizon_selects_over_the_same_epochs() -> None:
    real = ({"row": "E0", "fraction": 0.1, "source": "real", "seed": "", "family": "embodied", "steps_per_epoch": 6},
            curve([20, 60, 90, 95], [2, 1.5, 1.6, 1.0]))  # fmt: skip
    cut = anchor.real_within(real, 3)
    assert cut[0]["source"] == "real, epochs ≤ 3" and list(cut[1].epoch) == [1, 2, 3]
    whole, within = anchor.comparison([real]), anchor.comparison([cut])
    pick = lambda t: t[t.reading == "last_real"].iloc[0]  # noqa: E731
    assert (pick(whole).best, pick(whole)["max"]) == (95, 95)  # lowest loss at epoch 4
    assert (pick(within).best, pick(within).best_epoch, pick(within)["max"]) == (60, 2, 90)
    text = anchor.comparison_markdown(pd.concat([whole, within]), {})
    rows = [x.split(" | ")[2] for x in text.splitlines() if x.startswith("| E0")][:2]
    assert rows == ["real", "real, epochs ≤ 3"]


def test_the_schedule_table_keeps_the_schedules_apart_and_shows_the_floor_distance() -> None:
    frame = pd.DataFrame(
        {"row": ["E3"] * 4, "scheduler": ["constant", "constant", "cosine", "cosine"], "run_id": list("abcd"),
         **{f"acc_{r}_{s}": [60.0, 70.0, 50.0, 52.0] for r in ("last_real", "padded_final", "all_steps")
            for s in ("best", "last", "max")}}
    )  # fmt: skip
    table = anchor.schedule_table(frame)
    constant = table[table.scheduler == "constant"].iloc[0]
    assert constant.seeds == 2 and constant.acc_last_real_best_mean == 65.0
    text = anchor.schedule_markdown(table, {"last_real": 70.7, "padded_final": 33.5, "all_steps": 50.4})
    assert "| E3 | constant | 2 | 65.0 (7.1) [-5.7]" in text
    assert "| E3 | cosine | 2 | 51.0 (1.4) [-19.7]" in text
    assert "max over validations (selects on the reported set)" in text
    assert anchor.scheduler_name("torch.optim.lr_scheduler.CosineAnnealingLR") == "cosine"


def test_each_schedule_keeps_its_own_run_of_a_seed() -> None:
    from repro.tracking.reader import RunRecord

    def run(
        key: str, target: str, seed: int = 2048, status: str = "FINISHED", row: str = "E3", fraction=0.1
    ) -> RunRecord:
        tags = {"row": row, "fraction": str(fraction), "seed": str(seed), "dataset": "paper"}
        return RunRecord(
            key, row, fraction, seed, params={"scheduler._target_": target}, status=status, tags=tags
        )

    constant, cosine = "torch.optim.lr_scheduler.ConstantLR", "torch.optim.lr_scheduler.CosineAnnealingLR"
    runs = [  # newest first
        run("k-const-new", constant),
        run("k-cos", cosine),
        run("k-const-old", constant),
        run("k-killed", cosine, seed=4096, status="KILLED"),
        run("k-50", cosine, fraction=0.5),
        run("k-v0", cosine, row="V0"),
    ]
    chosen = anchor.schedule_runs(runs, ["E3", "V1"], 0.1)
    assert {s: [r.run_id for r in v] for s, v in chosen.items()} == {
        "constant": ["k-const-new"],
        "cosine": ["k-cos"],
    }
    assert (chosen["cosine"][0].row, chosen["cosine"][0].seed) == ("E3", 2048)


def test_a_studys_arm_of_a_seed_and_another_datasets_run_are_not_the_profiles_run() -> None:
    """A newer arm of the same seed (another joint form: its `arm_overrides` tag, written when it trained) does
    not hide the profile's run, and a run on another dataset (the close-up control) is not read."""
    import json

    from repro.tracking.identity import ARM_TAG
    from repro.tracking.reader import RunRecord

    def run(key: str, dataset: str = "paper", arm: dict | None = None) -> RunRecord:
        tags = {
            "row": "E3",
            "fraction": "0.1",
            "seed": "2048",
            "dataset": dataset,
            ARM_TAG: json.dumps(arm or {}),
        }
        params = {"scheduler._target_": "torch.optim.lr_scheduler.ConstantLR"}
        return RunRecord(key, "E3", 0.1, 2048, params=params, tags=tags)

    runs = [run("k-arm", arm={"model.motor_input": "change"}), run("k-closeup", "closeup"), run("k-paper")]
    assert [r.run_id for r in anchor.schedule_runs(runs, ["E3"], 0.1)["constant"]] == ["k-paper"]
    assert [r.run_id for r in anchor.schedule_runs(runs, ["E3"], 0.1, plain=None)["constant"]] == ["k-arm"]
    closeup = anchor.schedule_runs(runs, ["E3"], 0.1, dataset="closeup")
    assert [r.run_id for r in closeup["constant"]] == ["k-closeup"]
