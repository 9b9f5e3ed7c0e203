"""The dataset format round trip, the official-path variants, and every bad-input case."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from repro.cli import main
from repro.data.errors import DatasetError
from repro.data.format import CSV_COLUMNS, DATA_DIR_NAME, SPLITS_DIR_NAME, resolve_image_path
from repro.data.generate.config import SimulateConfig
from repro.data.generate.plan import plan_jobs
from repro.data.reader import read_dataset
from repro.data.splits import SPLITS
from tests.conftest import fake_record


def _root(out: Path) -> Path:
    return out / DATA_DIR_NAME


def _first_json(out: Path, ball_count: int = 3) -> Path:
    return sorted((_root(out) / f"{ball_count}_balls" / "metadata").glob("*.json"))[0]


def _edit_json(path: Path, edit) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))


def test_round_trip_gives_back_what_was_written(fake_dataset: Path):
    ds = read_dataset(_root(fake_dataset))
    jobs = plan_jobs(SimulateConfig(out_dir=fake_dataset, total=24, width=64, height=48))
    assert len(ds.sequences) == len(jobs)
    for job in jobs:
        seq = ds.sequences[job.sample_id]
        rec = fake_record(job.ball_count, job.seed)
        assert seq.ball_count == job.ball_count
        np.testing.assert_array_equal(seq.labels, np.arange(job.ball_count + 1))
        np.testing.assert_array_equal(seq.joints, rec.joints)  # JSON floats round-trip exactly
        image = cv2.cvtColor(cv2.imread(str(seq.image_paths[-1])), cv2.COLOR_BGR2RGB)
        assert np.abs(image.astype(int) - rec.frames[-1].astype(int)).mean() < 3  # JPEG q95
        for split in set(job.splits) & set(SPLITS):  # the splits training reads (train_5 is written too)
            assert job.sample_id in ds.splits[split]
    csv = pd.read_csv(
        fake_dataset / SPLITS_DIR_NAME / "ball_counting_dataset_val.csv", dtype={"sample_id": str}
    )
    assert tuple(csv.columns) == CSV_COLUMNS
    assert list(csv["ball_count"]) == sorted(csv["ball_count"])  # grouped by count, as the official CSVs
    assert (csv["sequence_length"] == csv["ball_count"] + 1).all()
    doc = json.loads(_first_json(fake_dataset).read_text())
    assert list(doc) == ["sample_id", "ball_count", "sequence_length", "collection_time", "frames"]
    assert list(doc["frames"][0]) == ["image_path", "joints", "label", "timestamp"]


def test_official_style_paths_are_joined_with_the_data_root(fake_dataset: Path, tmp_path: Path):
    """The official CSV's json_path is cluster-relative and its JSON image paths are absolute paths of the
    recording machine; both must resolve under the data root (docs/official_code.md §1.3-§1.4)."""
    csv_path = fake_dataset / SPLITS_DIR_NAME / "ball_counting_dataset_val.csv"
    csv = pd.read_csv(csv_path, dtype={"sample_id": str})
    csv["json_path"] = "scratch/Ball_counting_CNN/" + csv["json_path"]
    csv.to_csv(csv_path, index=False, lineterminator="\r\n")  # train_10 is CRLF in the official repo
    for path in (_root(fake_dataset)).glob("*_balls/metadata/*.json"):
        _edit_json(
            path,
            lambda d: [
                f.update(image_path="/home/franka/recordings/" + f["image_path"]) for f in d["frames"]
            ],
        )
    ds = read_dataset(_root(fake_dataset), splits=["val"])
    seq = next(iter(ds.sequences.values()))
    assert all(p.is_file() and p.is_relative_to(_root(fake_dataset)) for p in seq.image_paths)
    # relative_path missing: fall back to the part of json_path after ball_data_collection
    csv.drop(columns=["relative_path"]).to_csv(csv_path, index=False)
    assert set(read_dataset(_root(fake_dataset), splits=["val"]).sequences) == set(ds.sequences)


def test_legacy_one_ball_folder_fix_only_renames_a_whole_component(tmp_path: Path):
    root = tmp_path / DATA_DIR_NAME
    (root / "1_balls" / "images").mkdir(parents=True)
    image = root / "1_balls" / "images" / "a.jpg"
    image.write_bytes(b"x")
    assert resolve_image_path(root, "/rec/ball_data_collection/1_balls/images/a.jpg") == image
    assert resolve_image_path(root, "/rec/ball_data_collection/1_ball/images/a.jpg") == image
    # the official substring rule would turn 1_balls into 1_ballss; a 10_ball... name is left alone
    assert resolve_image_path(root, "ball_data_collection/10_balls/x.jpg") == root / "10_balls" / "x.jpg"


BAD_JSON_CASES = {
    "wrong joint count": (lambda d: d["frames"][1].update(joints=[0.1] * 6), "6 joint values, expected 7"),
    "labels not 0..N": (lambda d: d["frames"][2].update(label=1), r"labels \[0, 1, 1, 3\] are not 0..3"),
    "sequence_length disagrees": (
        lambda d: d.update(sequence_length=5),
        "sequence_length 5 disagrees with the 4 frames",
    ),
    "ball_count disagrees": (lambda d: d.update(ball_count=4), "ball_count 4 disagrees"),
    "missing key": (lambda d: d.pop("frames"), "missing key"),
    "joint not a number": (lambda d: d["frames"][0]["joints"].__setitem__(3, None), "non-numeric"),
    "collection_time not a time": (
        lambda d: d.update(collection_time="yesterday"),
        "collection_time 'yesterday' is not an ISO 8601 date and time",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_JSON_CASES))
def test_bad_sequence_json_names_the_file(fake_dataset: Path, case: str):
    edit, message = BAD_JSON_CASES[case]
    path = _first_json(fake_dataset)
    _edit_json(path, edit)
    with pytest.raises(DatasetError, match=message) as info:
        read_dataset(_root(fake_dataset))
    assert info.value.path == path


@pytest.mark.parametrize("split", ["val", "train"])
@pytest.mark.parametrize("column", ["ball_count", "sample_id"])
def test_a_row_that_disagrees_with_its_json_names_the_csv_and_the_json(fake_dataset: Path, split, column):
    splits_dir = fake_dataset / SPLITS_DIR_NAME
    csv_path = splits_dir / f"ball_counting_dataset_{split}.csv"
    row = pd.read_csv(csv_path, dtype={"sample_id": str}).iloc[0]
    path = _root(fake_dataset) / row["relative_path"]
    _edit_json(path, lambda d: d.update({column: 99 if column == "ball_count" else "20990101_000000_000001"}))
    with pytest.raises(DatasetError, match=f"{column} .* disagrees with the row in {csv_path}") as info:
        read_dataset(_root(fake_dataset), splits=[split])
    assert info.value.path == path  # the JSON, and the CSV in the message


def test_a_count_that_disagrees_between_two_splits_names_both_csvs(fake_dataset: Path):
    splits_dir = fake_dataset / SPLITS_DIR_NAME
    train, train_50 = (splits_dir / f"ball_counting_dataset_{s}.csv" for s in ("train", "train_50"))
    rows = pd.read_csv(train_50, dtype=str)
    sid, count = rows.loc[0, "sample_id"], int(rows.loc[0, "ball_count"])
    rows.loc[0, ["ball_count", "sequence_length"]] = [str(count + 1), str(count + 2)]
    rows.to_csv(train_50, index=False)
    with pytest.raises(
        DatasetError, match=f"sample {sid}: ball_count {count + 1} disagrees with {count} in {train}"
    ) as info:
        read_dataset(_root(fake_dataset))
    assert info.value.path == train_50


def test_unreadable_or_missing_json(fake_dataset: Path):
    path = _first_json(fake_dataset)
    path.write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable JSON") as info:
        read_dataset(_root(fake_dataset))
    assert info.value.path == path
    path.unlink()
    with pytest.raises(DatasetError, match="not found"):
        read_dataset(_root(fake_dataset))


def test_missing_image_names_the_image(fake_dataset: Path):
    seq = next(iter(read_dataset(_root(fake_dataset)).sequences.values()))
    seq.image_paths[1].unlink()
    with pytest.raises(DatasetError, match="image of frame 1") as info:
        read_dataset(_root(fake_dataset))
    assert info.value.path == seq.image_paths[1]


def test_csv_without_needed_columns_and_unknown_split(fake_dataset: Path):
    csv_path = fake_dataset / SPLITS_DIR_NAME / "ball_counting_dataset_train.csv"
    pd.read_csv(csv_path).drop(columns=["ball_count"]).to_csv(csv_path, index=False)
    with pytest.raises(DatasetError, match="missing column.*ball_count") as info:
        read_dataset(_root(fake_dataset))
    assert info.value.path == csv_path
    with pytest.raises(ValueError, match="unknown split 'train_20'"):
        read_dataset(_root(fake_dataset), splits=["train_20"])
    csv_path.unlink()
    with pytest.raises(DatasetError, match="split CSV not found"):
        read_dataset(_root(fake_dataset))


def test_validation_leaking_into_training_is_an_error_naming_the_csvs(fake_dataset: Path, capsys):
    splits_dir = fake_dataset / SPLITS_DIR_NAME
    val, train, train_50 = (
        splits_dir / f"ball_counting_dataset_{s}.csv" for s in ("val", "train", "train_50")
    )
    leaked = pd.read_csv(val, dtype=str).head(1)
    for csv_path in (train, train_50):
        pd.concat([pd.read_csv(csv_path, dtype=str), leaked]).to_csv(csv_path, index=False)
    sid = leaked.loc[0, "sample_id"]
    with pytest.raises(DatasetError, match="both validation and training") as info:
        read_dataset(_root(fake_dataset))
    assert f"{sid} in {val.name} and {train.name}, {train_50.name}" in str(info.value)
    assert main(["check-data", f"dataset.out_dir={fake_dataset}"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(splits_dir) in err and train_50.name in err


def test_check_data_command_exits_non_zero_naming_the_file(fake_dataset: Path, capsys):
    overrides = [f"dataset.out_dir={fake_dataset}"]
    assert main(["check-data", *overrides]) == 0
    assert "all checked" in capsys.readouterr().out
    path = _first_json(fake_dataset, 2)
    _edit_json(path, lambda d: d["frames"][0].update(joints=[0.0] * 8))
    assert main(["check-data", *overrides]) == 1
    err = capsys.readouterr().err
    assert str(path) in err and "8 joint values" in err


@pytest.mark.parametrize("value", ["yesterday", "2025-06-21T25:00:00", 20250621, None])
def test_check_data_refuses_a_collection_time_the_audit_cannot_read_in_one_line_naming_the_file(
    fake_dataset: Path, capsys, value
):
    from repro.data.audit import load_audit_data

    path = _first_json(fake_dataset, 2)
    _edit_json(path, lambda d: d.update(collection_time=value))
    assert main(["check-data", f"dataset.out_dir={fake_dataset}"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and f"collection_time {value!r} is not" in err
    with pytest.raises(DatasetError, match="collection_time"):
        load_audit_data(_root(fake_dataset))


def test_a_collection_time_that_check_data_accepts_is_one_the_audit_reads(fake_dataset: Path):
    from repro.data.audit import load_audit_data

    path = _first_json(fake_dataset, 2)
    sample_id = json.loads(path.read_text())["sample_id"]
    _edit_json(path, lambda d: d.update(collection_time="2025-06-21 17:28:27"))  # space-separated ISO
    assert main(["check-data", f"dataset.out_dir={_root(fake_dataset).parent}"]) == 0
    data = load_audit_data(_root(fake_dataset))
    assert np.isfinite(data.duration_s[data.sample_ids.index(sample_id)])


def test_reading_does_not_modify_the_dataset(fake_dataset: Path, tmp_path: Path):
    copy = tmp_path / "copy"
    shutil.copytree(fake_dataset, copy)
    read_dataset(_root(fake_dataset))
    for a in sorted(copy.rglob("*")):
        b = fake_dataset / a.relative_to(copy)
        assert b.exists() and (a.is_dir() or a.read_bytes() == b.read_bytes())
