"""A full disk, during the cache build and during training, in one line naming the path being written: the run
marked FAILED where the store can still be written (else left RUNNING, resumable, and said so), a non-zero
exit, and nothing half-written left behind (no partial checkpoint, no `.tmp-*` cache folder, also after a build
that died of it earlier). The full disk is an `OSError` ENOSPC raised where the file is written (monkeypatched);
the memory-mapped frames are reserved on disk before they are written (a hole in a sparse file on a full disk
is a SIGBUS)."""

from __future__ import annotations

import errno
import fcntl
import logging
import os
import re
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from repro.cli import main
from repro.data import cache as cache_module
from repro.data.cache import build_cache, remove_stale_builds, reserve
from repro.data.format import DATA_DIR_NAME
from repro.data.reader import read_dataset
from repro.diskfull import DiskFull, disk_full, remove_partial_copy, writing
from repro.tracking.identity import RUN_KEY_TAG
from tests.conftest import write_fake_dataset


def _enospc(*_args, **_kwargs):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as a plain write says it: no file name


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# --- the cache ------------------------------------------------------------------------------------------------
def _cache_argv(data: Path, root: Path) -> list[str]:
    return ["cache", "profile=smoke", f"dataset.out_dir={data}", f"data.cache_dir={root}"]


def test_a_full_disk_during_the_cache_build_is_one_line_and_leaves_no_partial_cache(
    fake_dataset: Path, tmp_path: Path, capsys, monkeypatch
):
    root = tmp_path / "cache"
    stale = root / ".tmp-0123456789abcdef_64px-4242"  # a build that died (SIGBUS, kill) before cleaning up
    stale.mkdir(parents=True)
    (stale / "frames.npy").write_bytes(b"\x93NUMPY partial")
    with monkeypatch.context() as m:
        m.setattr(cache_module, "reserve", _enospc)
        assert main(_cache_argv(fake_dataset, root)) == 1
    line = _one_line(capsys.readouterr().err)
    tmp = rf"\.tmp-[0-9a-f]{{16}}_64px-{os.getpid()}"
    mb = read_dataset(fake_dataset / DATA_DIR_NAME).n_frames * 64 * 64 * 3 / 1e6
    assert re.fullmatch(
        rf"error: no space left on device writing {re.escape(str(root))}/{tmp}/frames\.npy; the cache needs "
        rf"{mb:.1f} MB of frames at 64px; its partial folder {tmp} is removed",
        line,
    ), line
    assert list(root.iterdir()) == []  # neither its own folder nor the stale one, nor a lock file
    # with space, the next build builds and leaves only the cache
    assert main(_cache_argv(fake_dataset, root)) == 0
    assert [p.name for p in root.iterdir()] == [Path(capsys.readouterr().out.split()[1].rstrip(":")).name]


@pytest.mark.parametrize("write", ["index", "meta"])
def test_a_full_disk_on_a_later_file_of_the_cache_names_that_file(
    fake_dataset: Path, tmp_path: Path, monkeypatch, write
):
    if write == "index":
        monkeypatch.setattr(cache_module.np, "savez", _enospc)
    else:
        monkeypatch.setattr(Path, "write_text", _enospc)
    with pytest.raises(DiskFull) as info:
        build_cache(read_dataset(fake_dataset / DATA_DIR_NAME), 64, tmp_path / "cache", progress=False)
    assert info.value.path.name == {"index": "index.npz", "meta": "meta.json"}[write]
    assert info.value.path.parent.name.startswith(".tmp-") and list((tmp_path / "cache").iterdir()) == []


def test_the_frames_are_reserved_on_disk_before_they_are_mapped(tmp_path: Path):
    path = tmp_path / "frames.npy"
    frames = np.lib.format.open_memmap(path, mode="w+", dtype=np.uint8, shape=(64, 128, 128, 3))
    assert path.stat().st_blocks * 512 < frames.nbytes // 4  # open_memmap makes a sparse file
    reserve(path, frames.offset, frames.offset + frames.nbytes)
    assert path.stat().st_blocks * 512 >= frames.nbytes  # every page of the map has its block
    frames[:] = 7
    frames.flush()
    assert np.load(path, mmap_mode="r")[-1, -1, -1, -1] == 7  # the header was left alone


def test_stale_build_folders_are_removed_and_a_build_in_progress_is_not(tmp_path: Path):
    gone, running = tmp_path / ".tmp-a_64px-1", tmp_path / ".tmp-b_64px-2"
    for folder in (gone, running):
        folder.mkdir()
        (folder / "frames.npy").write_bytes(b"x")
    other_file = tmp_path / ".tmp-not-a-folder"
    other_file.write_text("")
    with open(tmp_path / f"{running.name}.lock", "w") as held:  # another build holds its lock
        fcntl.flock(held, fcntl.LOCK_EX)
        assert remove_stale_builds(tmp_path) == [gone]
        assert not gone.exists() and not (tmp_path / f"{gone.name}.lock").exists() and running.is_dir()
    assert remove_stale_builds(tmp_path) == [running]  # its build gone
    assert sorted(p.name for p in tmp_path.iterdir()) == [other_file.name]


# --- the pieces ----------------------------------------------------------------------------------------------
def test_writing_names_the_path_and_removes_the_partial_file(tmp_path: Path):
    target, partial = tmp_path / "best.ckpt", tmp_path / "best.ckpt.tmp"
    with pytest.raises(DiskFull, match=f"^no space left on device writing {re.escape(str(target))}$"):
        with writing(target, partial):
            partial.write_bytes(b"half")
            _enospc()
    assert not partial.exists()
    with pytest.raises(PermissionError), writing(target, partial):  # another error goes on as it is
        raise PermissionError(errno.EACCES, "denied")


def test_disk_full_finds_the_path_in_a_copy_error_and_the_store_in_an_sqlite_error():
    copy = OSError(errno.ENOSPC, "No space left on device", "/tmp/src", None, "/runs/a/best.pt")
    assert disk_full(copy).path == Path("/runs/a/best.pt")
    try:
        try:
            raise sqlite3.OperationalError("database or disk is full")
        except sqlite3.OperationalError as err:
            raise RuntimeError("MLflow could not write") from err
    except RuntimeError as err:
        assert disk_full(err, store="sqlite:////runs/mlflow.db").path == Path("/runs/mlflow.db")
    assert disk_full(ValueError("no")) is None and disk_full(OSError(errno.EACCES, "denied", "/x")) is None


def test_a_copy_stopped_by_a_full_disk_leaves_no_partial_destination(tmp_path: Path):
    source, dest = tmp_path / "best.pt", tmp_path / "store" / "best.pt"
    dest.parent.mkdir()
    source.write_bytes(b"weights")
    dest.write_bytes(b"wei")  # what the copy got to write
    err = OSError(errno.ENOSPC, "No space left on device", str(source), None, str(dest))
    assert remove_partial_copy(err) == dest and not dest.exists() and source.is_file()
    assert remove_partial_copy(OSError(errno.EACCES, "denied", str(source), None, str(dest))) is None


def test_a_run_whose_description_finds_the_disk_full_is_marked_failed(tmp_path: Path):
    from repro.tracking.client import Tracker
    from repro.tracking.lifecycle import RunDescription, TrackedRun

    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-test")

    def full(*_args) -> None:
        raise DiskFull(tmp_path / "art" / "config.json")

    tracker.log_dict = full  # the run is created, its config.json cannot be written
    run = TrackedRun(
        tracker, "k1", "E3", tmp_path / "ckpt" / "k1", tmp_path / "logs" / "train.log",
        lambda: RunDescription({}, {}, {"config.json": {"seed": 1}}),
    )  # fmt: skip
    with pytest.raises(DiskFull), run:
        pass
    assert run.end_status == "FAILED" and tracker.run(run.run_id).info.status == "FAILED"
    assert not (tmp_path / "ckpt" / "k1.lock").exists()


def test_a_log_file_on_a_full_disk_prints_no_logging_tracebacks(tmp_path: Path, capfd):
    from repro.training.runlog import route_to_file

    class FullDisk:
        def write(self, _text: str) -> None:
            _enospc()

        def flush(self) -> None:
            pass

    with route_to_file(tmp_path / "train.log"):
        log = logging.getLogger("mlflow")
        log.handlers[0].stream = FullDisk()
        log.warning("a warning, to the file")
        log.error("SQLAlchemy database error.\n(sqlite3.OperationalError) database or disk is full")
        log.error("another error, shown")
    err = capfd.readouterr().err
    assert "Logging error" not in err and "Traceback" not in err and "database or disk is full" not in err
    assert err.strip() == "ERROR mlflow: another error, shown"


# --- training ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """A fake dataset with its 64 px cache built (`<dataset>/cache`), so that training prints no cache progress."""
    data = write_fake_dataset(tmp_path_factory.mktemp("data") / "fake", total=24)
    build_cache(read_dataset(data / DATA_DIR_NAME), 64, data / "cache", progress=False)
    return data


def _train_argv(data: Path) -> list[str]:
    return ["train", "profile=smoke", "experiment=E3", f"dataset.out_dir={data}", f"data.cache_dir={data / 'cache'}",
            "tracking.system_metrics=false"]  # fmt: skip


def _full_on_write(n: int):
    """Lightning's checkpoint write, that finds the disk full at its ``n``-th call, half-way through the file."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    save, calls = ModelCheckpoint._save_checkpoint, []

    def write(self, trainer, filepath: str) -> None:
        calls.append(filepath)
        if len(calls) < n:
            return save(self, trainer, filepath)
        Path(filepath).write_bytes(b"PK half a checkpoint")
        _enospc()

    return write


def _runs(runs: Path) -> list:
    client = MlflowClient(f"sqlite:///{runs / 'mlflow.db'}")
    return client.search_runs([e.experiment_id for e in client.search_experiments()])


def _no_partial_files(runs: Path) -> None:
    assert [p for p in runs.rglob("*") if ".tmp" in p.name] == []


def _only_progress_lines(out: str) -> None:
    assert all(line.startswith("[train]") for line in out.strip().splitlines()), out


@pytest.mark.slow
def test_a_full_disk_during_training_is_one_line_naming_the_checkpoint_and_the_run_is_failed(
    dataset: Path, tmp_path: Path, capfd, monkeypatch
):
    from lightning.pytorch.callbacks import ModelCheckpoint

    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    monkeypatch.setattr(ModelCheckpoint, "_save_checkpoint", _full_on_write(1))
    assert main(_train_argv(dataset)) == 1
    out, err = capfd.readouterr()
    line = _one_line(err)
    (run,) = _runs(runs)
    folder = re.escape(str(runs / "checkpoints" / run.data.tags[RUN_KEY_TAG]))
    assert re.fullmatch(
        rf"error: no space left on device writing {folder}/(best|last)\.ckpt; run {run.info.run_id} is marked "
        "FAILED; free space and run the same command again to train it from the start",
        line,
    ), line
    assert run.info.status == "FAILED" and run.data.tags["error"].startswith("DiskFull: no space left")
    _no_partial_files(runs)
    _only_progress_lines(out)


@pytest.mark.slow
def test_a_full_disk_that_holds_the_store_too_leaves_the_run_running_and_resumable(
    dataset: Path, tmp_path: Path, capfd, monkeypatch
):
    from lightning.pytorch.callbacks import ModelCheckpoint

    from repro.tracking.client import Tracker

    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    with monkeypatch.context() as m:
        m.setattr(
            ModelCheckpoint, "_save_checkpoint", _full_on_write(3)
        )  # epoch 1's best and last are written

        def store_full(self, run_id: str, status: str) -> None:
            raise sqlite3.OperationalError("database or disk is full")

        m.setattr(Tracker, "terminate", store_full)
        assert main(_train_argv(dataset)) == 1
    out, err = capfd.readouterr()
    line = _one_line(err)
    (run,) = _runs(runs)
    folder = runs / "checkpoints" / run.data.tags[RUN_KEY_TAG]
    assert re.fullmatch(
        rf"error: no space left on device writing {re.escape(str(folder))}/(best|last)\.ckpt; run "
        rf"{run.info.run_id} could not be marked FAILED \(its store {re.escape(str(runs / 'mlflow.db'))} could not "
        rf"be written either\) and is left RUNNING; free space and run the same command again to resume it from "
        rf"{re.escape(str(folder / 'last.ckpt'))}",
        line,
    ), line
    assert run.info.status == "RUNNING"
    _no_partial_files(runs)
    _only_progress_lines(out)
    # with space again, the same command resumes it and finishes it
    assert main(_train_argv(dataset)) == 0
    out = capfd.readouterr().out
    assert f"resuming E3-100pct-s2048 (run {run.info.run_id})" in out
    (finished,) = _runs(runs)
    assert finished.info.run_id == run.info.run_id and finished.info.status == "FINISHED"
