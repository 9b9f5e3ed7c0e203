"""Values out of range, each refused in one line naming the file and the value, by `repro check-data` and by
`repro train` where it reads the data: ball counts outside 1..dataset.max_count (0 and 11 with max_count 10), a
recording longer than the format allows (12 frames), joint angles outside the Menagerie Panda's limits (a
recording in degrees)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.cli import main
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME, SPLITS_DIR_NAME, max_sequence_length
from repro.data.reader import JOINT_LIMIT_SLACK_RAD, Ranges, read_dataset
from repro.menagerie import panda_joint_limits


def _json(out: Path, ball_count: int) -> Path:
    return sorted((out / DATA_DIR_NAME / f"{ball_count}_balls" / "metadata").glob("*.json"))[0]


def _edit(path: Path, edit) -> dict:
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    return doc


def _set_csv_rows(out: Path, sample_id: str, **values) -> None:
    """Every split CSV's row of ``sample_id`` says ``values`` (so that the CSV and the JSON agree)."""
    for csv_path in (out / SPLITS_DIR_NAME).glob("*.csv"):
        frame = pd.read_csv(csv_path, dtype={"sample_id": str})
        rows = frame["sample_id"] == sample_id
        for column, value in values.items():
            frame.loc[rows, column] = value
        frame.to_csv(csv_path, index=False)


def _check_data(out: Path, capsys, *overrides: str) -> tuple[int, str]:
    code = main(["check-data", f"dataset.out_dir={out}", *overrides])
    return code, capsys.readouterr().err.strip()


def _one_line(err: str) -> str:
    assert len(err.splitlines()) == 1, err
    return err


def _add_frame(doc: dict, label: int) -> None:
    doc["frames"].append({**doc["frames"][-1], "label": label})
    doc["sequence_length"] = len(doc["frames"])


def test_the_panda_limits_are_the_menagerie_models(fake_dataset: Path):
    limits = panda_joint_limits()
    assert limits.shape == (7, 2) and np.all(limits[:, 0] < limits[:, 1])
    np.testing.assert_allclose(limits[3], [-3.0718, -0.0698])  # joint4 is never straight: 0 is out of range
    np.testing.assert_allclose(limits[5], [-0.0175, 3.7525])
    # the sim's own limits (the compiled composer model) are the same numbers
    from dm_control import mjcf

    from repro.sim.robot import Panda

    robot = Panda()
    physics = mjcf.Physics.from_mjcf_model(robot.mjcf_model)
    np.testing.assert_allclose(robot.joint_limits(physics), limits)
    assert max_sequence_length(10) == 11


def test_an_untouched_dataset_passes(fake_dataset: Path, capsys):
    assert main(["check-data", f"dataset.out_dir={fake_dataset}"]) == 0
    assert "all checked (counts 1..10, joints within the Panda's limits)" in capsys.readouterr().out


def test_eleven_balls_are_refused_with_max_count_ten(fake_dataset: Path, capsys):
    path = _json(fake_dataset, 10)
    doc = _edit(path, lambda d: (_add_frame(d, 11), d.update(ball_count=11)))
    _set_csv_rows(fake_dataset, doc["sample_id"], ball_count=11, sequence_length=12)
    code, err = _check_data(fake_dataset, capsys)
    assert code == 1
    assert _one_line(err) == f"error: {path}: ball_count 11 is outside 1..10 (dataset.max_count=10)"
    # a larger max_count takes it
    assert _check_data(fake_dataset, capsys, "dataset.max_count=11")[0] == 0


def test_zero_balls_are_refused(fake_dataset: Path, capsys):
    path = _json(fake_dataset, 1)

    def to_zero(d: dict) -> None:
        d["frames"] = d["frames"][:1]
        d.update(ball_count=0, sequence_length=1)

    doc = _edit(path, to_zero)
    _set_csv_rows(fake_dataset, doc["sample_id"], ball_count=0, sequence_length=1)
    code, err = _check_data(fake_dataset, capsys)
    assert code == 1
    assert _one_line(err) == f"error: {path}: ball_count 0 is outside 1..10 (dataset.max_count=10)"


def test_a_recording_longer_than_the_format_allows_is_named_by_its_length(fake_dataset: Path, capsys):
    path = _json(fake_dataset, 10)
    _edit(
        path, lambda d: _add_frame(d, 10)
    )  # 12 frames, ball_count 10 (the CSV's count and length unchanged)
    code, err = _check_data(fake_dataset, capsys)
    assert code == 1
    assert _one_line(err) == (
        f"error: {path}: 12 frames: longer than the format allows (11 frames, ball_count + 1 with "
        "dataset.max_count=10)"
    )


def test_joint_angles_in_degrees_are_refused(fake_dataset: Path, capsys):
    paths = sorted((fake_dataset / DATA_DIR_NAME).glob("*_balls/metadata/*.json"))
    for path in paths:  # every recording in degrees
        _edit(path, lambda d: [f.update(joints=np.degrees(f["joints"]).tolist()) for f in d["frames"]])
    code, err = _check_data(fake_dataset, capsys)
    assert code == 1
    match = re.fullmatch(
        r"error: (.+_metadata\.json): frame (\d+) joint(\d) = (\S+) rad is outside (.+)", _one_line(err)
    )
    assert match is not None, err
    named, k, j, value, rest = Path(match[1]), int(match[2]), int(match[3]), float(match[4]), match[5]
    assert named in paths and "the Panda's limits" in rest and "the angles look like degrees" in rest
    assert json.loads(named.read_text())["frames"][k]["joints"][j - 1] == pytest.approx(value, rel=1e-5)


def test_one_angle_just_outside_a_limit_is_refused_and_one_at_the_limit_is_not(fake_dataset: Path):
    lo, hi = panda_joint_limits()[3]  # joint4
    path = _json(fake_dataset, 3)
    ranges = Ranges.panda(10)
    _edit(path, lambda d: d["frames"][2]["joints"].__setitem__(3, float(hi)))
    read_dataset(fake_dataset / DATA_DIR_NAME, ranges=ranges)
    _edit(path, lambda d: d["frames"][2]["joints"].__setitem__(3, float(hi + 2 * JOINT_LIMIT_SLACK_RAD)))
    with pytest.raises(DatasetError, match=r"frame 2 joint4 = -0\.0498 rad is outside the Panda's limits"):
        read_dataset(fake_dataset / DATA_DIR_NAME, ranges=ranges)
    read_dataset(fake_dataset / DATA_DIR_NAME)  # without ranges (the audit's reading), not checked


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["eleven balls", "degrees"])
def test_train_on_data_out_of_range_fails_in_one_line_before_training(
    fake_dataset: Path, tmp_path: Path, capfd, monkeypatch, fault
):
    path = _json(fake_dataset, 10)
    if fault == "eleven balls":
        doc = _edit(path, lambda d: (_add_frame(d, 11), d.update(ball_count=11)))
        _set_csv_rows(fake_dataset, doc["sample_id"], ball_count=11, sequence_length=12)
        expected = f"error: {path}: ball_count 11 is outside 1..10"
    else:
        _edit(path, lambda d: [f.update(joints=np.degrees(f["joints"]).tolist()) for f in d["frames"]])
        expected = f"error: {path}: frame "
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    argv = ["train", "profile=smoke", f"dataset.out_dir={fake_dataset}", "tracking.system_metrics=false"]
    assert main(argv) == 1
    out, err = capfd.readouterr()
    assert _one_line(err.strip()).startswith(expected) and "Traceback" not in out + err
    assert not (tmp_path / "runs" / "mlflow.db").exists()  # refused before a run or a cache was made
    assert not (tmp_path / "runs" / "cache").exists()
