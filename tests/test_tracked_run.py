"""The MLflow run's lifecycle (`repro.tracking.lifecycle.TrackedRun`) on a real store without training: the
decision (new, skip a FINISHED run, resume from last.ckpt, restart a run that died before its first checkpoint,
busy), the end status (FINISHED, KILLED, FAILED with the error), and a write interrupted by a signal that no
longer keeps the store locked for the KILLED mark."""

from __future__ import annotations

import shutil
import sqlite3
import time
from pathlib import Path

import pytest

from repro.tracking.client import Tracker
from repro.tracking.lifecycle import BUSY, NEW, RESUMED, SKIPPED, RunDescription, TrackedRun
from repro.tracking.retry import retry


@pytest.fixture
def tracker(tmp_path: Path) -> Tracker:
    return Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-test")


def tracked(tracker: Tracker, tmp_path: Path, key: str = "k1", **kw) -> TrackedRun:
    described = {"row": "E3", "fraction": "0.1", "seed": "2048"}
    return TrackedRun(
        tracker, key, "E3-10pct-s2048", tmp_path / "ckpt" / key, tmp_path / "logs" / key / "train.log",
        lambda: RunDescription(described, {"optim.lr": "0.0001"}, {"config.json": {"seed": 2048}}), **kw,
    )  # fmt: skip


def status(tracker: Tracker, run_id: str) -> str:
    return tracker.run(run_id).info.status


def test_a_new_run_is_created_finished_and_then_skipped(tracker, tmp_path):
    with tracked(tracker, tmp_path) as run:
        assert run.state == NEW and status(tracker, run.run_id) == "RUNNING"
        assert tracker.run(run.run_id).data.tags["row"] == "E3"
        tracker.log_metrics(run.run_id, {"best/val/final_accuracy": 0.5}, step=1)
        run.checkpoint_dir.mkdir(parents=True)
        run.log_path.parent.mkdir(parents=True)
        run.log_path.write_text("library lines\n")
    assert status(tracker, run.run_id) == "FINISHED"
    assert not run.checkpoint_dir.exists()  # everything needed is in the store
    assert tracker.list_artifacts(run.run_id) == ["config.json", "logs/train.log"]
    with tracked(tracker, tmp_path) as again:
        assert again.state == SKIPPED and again.run_id == run.run_id
        assert again.best == {"best/val/final_accuracy": 0.5}
    assert len(tracker.find_runs("k1")) == 1


def test_an_interrupted_run_resumes_from_its_last_checkpoint_into_the_same_run(tracker, tmp_path):
    with pytest.raises(KeyboardInterrupt), tracked(tracker, tmp_path, keep_checkpoints=True) as run:
        run.checkpoint_dir.mkdir(parents=True)
        (run.checkpoint_dir / "last.ckpt").write_bytes(b"checkpoint")
        raise KeyboardInterrupt("SIGTERM")
    assert status(tracker, run.run_id) == "KILLED"
    assert tracker.run(run.run_id).data.tags["error"] == "KeyboardInterrupt: SIGTERM"
    with tracked(tracker, tmp_path) as again:
        assert again.state == RESUMED and again.run_id == run.run_id
        assert again.resume_from == run.checkpoint_dir / "last.ckpt"
        assert status(tracker, run.run_id) == "RUNNING"


def test_a_run_that_died_before_its_first_checkpoint_starts_again(tracker, tmp_path):
    with pytest.raises(ValueError), tracked(tracker, tmp_path) as run:
        raise ValueError("bad batch")
    assert status(tracker, run.run_id) == "FAILED"
    assert tracker.run(run.run_id).data.tags["error"] == "ValueError: bad batch"
    with tracked(tracker, tmp_path) as again:
        assert again.state == NEW and again.run_id != run.run_id
    assert [r.info.run_id for r in tracker.find_runs("k1")] == [again.run_id]  # the empty run is gone


def test_a_run_being_trained_elsewhere_is_busy_and_left_alone(tracker, tmp_path):
    with tracked(tracker, tmp_path) as first:
        with tracked(tracker, tmp_path) as second:
            assert second.state == BUSY and second.run_id is None
        assert status(tracker, first.run_id) == "RUNNING"
    assert status(tracker, first.run_id) == "FINISHED"
    assert not (tmp_path / "ckpt" / "k1.lock").exists()


def test_a_write_interrupted_by_a_signal_does_not_keep_the_store_locked(tracker, tmp_path):
    """A KeyboardInterrupt in the middle of a write used to leave its SQLite connection, and so the write lock,
    alive in the traceback's frames: the run could then not be marked KILLED ("database is locked")."""
    run_id = tracker.create_run("k1", "E3", {}, {})

    def interrupted_write() -> None:
        con = sqlite3.connect(tmp_path / "mlflow.db", timeout=0.1)
        con.execute("BEGIN IMMEDIATE")  # the write lock, as a write in progress holds it
        con.execute("UPDATE runs SET name = name")
        raise KeyboardInterrupt("SIGTERM")  # the signal handler, between two statements

    with pytest.raises(KeyboardInterrupt) as caught:
        retry(interrupted_write)
    assert caught.value.__traceback__ is not None  # the traceback is alive, its frames' locals are not
    t0 = time.perf_counter()
    retry(tracker.client.set_terminated, run_id, "KILLED", attempts=3)
    assert status(tracker, run_id) == "KILLED" and time.perf_counter() - t0 < 30


def test_a_copied_store_keeps_the_files_of_its_runs_inside_the_copy(tmp_path):
    a, b = tmp_path / "a" / "runs", tmp_path / "b" / "runs"
    original = Tracker(f"sqlite:///{a / 'mlflow.db'}", a / "mlartifacts", "repro-test")
    old_run = original.create_run("k1", "old", {}, {})
    original.log_dict(old_run, {"seed": 1}, "config.json")
    original.terminate(old_run, "FINISHED")
    shutil.copytree(a, b)
    in_a = sorted(a.rglob("*"))
    copy = Tracker(f"sqlite:///{b / 'mlflow.db'}", b / "mlartifacts", "repro-test")
    new_run = copy.create_run("k2", "new", {}, {})
    (tmp_path / "best.pt").write_bytes(b"weights")
    copy.log_artifact(new_run, tmp_path / "best.pt", "checkpoints")
    copy.log_dict(old_run, {"epoch": 2}, "later.json")  # a recorded run, its files copied too
    run_dir = b / "mlartifacts" / "repro-test" / new_run / "artifacts"
    assert (run_dir / "checkpoints" / "best.pt").read_bytes() == b"weights"
    assert (b / "mlartifacts" / "repro-test" / old_run / "artifacts" / "later.json").is_file()
    assert copy.list_artifacts(old_run) == ["config.json", "later.json"]
    assert sorted(a.rglob("*")) == in_a  # nothing new in the original
    reopened = Tracker(f"sqlite:///{a / 'mlflow.db'}", a / "mlartifacts", "repro-test")
    assert reopened.list_artifacts(old_run) == ["config.json"] and not reopened.find_runs("k2")


def test_a_run_whose_files_are_only_at_the_recorded_location_keeps_it(tmp_path):
    a, b = tmp_path / "a" / "runs", tmp_path / "b" / "runs"
    original = Tracker(f"sqlite:///{a / 'mlflow.db'}", a / "mlartifacts", "repro-test")
    run_id = original.create_run("k1", "old", {}, {})
    original.log_dict(run_id, {"seed": 1}, "config.json")
    b.mkdir(parents=True)
    shutil.copy(a / "mlflow.db", b / "mlflow.db")  # the store without its artifacts
    moved = Tracker(f"sqlite:///{b / 'mlflow.db'}", b / "mlartifacts", "repro-test")
    assert moved.list_artifacts(run_id) == ["config.json"]  # read where they are
    new_run = moved.create_run("k2", "new", {}, {})
    moved.log_dict(new_run, {"seed": 2}, "config.json")
    assert (b / "mlartifacts" / "repro-test" / new_run / "artifacts" / "config.json").is_file()
