"""The one reader of the MLflow store (`repro.tracking.reader.load_runs`) on a constructed store: which runs count,
one reason per missing cell, and the grid's progress, the tables and the figures saying the same."""

from __future__ import annotations

import time
from pathlib import Path

import pandas as pd
import pytest

from repro.grid.cells import Cell
from repro.grid.progress import grid_status
from repro.reporting.table1.write import write_tables
from repro.tracking.client import Tracker
from repro.tracking.identity import KEY_SCHEME, KEY_SCHEME_TAG
from repro.tracking.lifecycle import SKIPPED, RunDescription, TrackedRun
from repro.tracking.reader import load_runs

PAPER_CSV = Path(__file__).resolve().parents[1] / "repro" / "reference" / "paper_table1.csv"
WEIGHTS_ERROR = "PretrainedWeightsMissing: ImageNet AlexNet weights not found at /x"


def _run(tracker: Tracker, cell: Cell, status: str, acc: float | None = None, error: str = "") -> str:
    tags = {
        "row": cell.row,
        "fraction": str(cell.fraction),
        "seed": str(cell.seed),
        KEY_SCHEME_TAG: KEY_SCHEME,
    }
    run_id = tracker.create_run(
        cell.key, cell.name, tags, {"trainer.max_epochs": "4", "data.image_size": "64"}
    )
    if acc is not None:
        tracker.log_metrics(run_id, {"best/val/final_accuracy": acc, "best/val/joint_mse_x100": 1.5}, step=4)
        tracker.set_tags(run_id, {"train_wall_s": "12.5"})
    if error:
        tracker.set_tags(run_id, {"error": error})
    if status != "RUNNING":
        tracker.terminate(run_id, status)
    time.sleep(0.01)  # distinct start times: "newest" is well defined
    return run_id


@pytest.fixture
def store(tmp_path: Path):
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    cells = {
        "e3a": Cell("E3", 0.1, 2048, "k-e3a"),
        "e3b": Cell("E3", 0.1, 4096, "k-e3b"),
        "e6": Cell("E6", 0.1, 2048, "k-e6"),
        "v1a": Cell("V1", 0.1, 2048, "k-v1a"),
        "v1b": Cell("V1", 0.1, 4096, "k-v1b"),
        "e9a": Cell("E9", 0.1, 2048, "k-e9a"),
        "e9b": Cell("E9", 0.1, 4096, "k-e9b"),
    }
    ids = {
        "e3a_old": _run(tracker, cells["e3a"], "FINISHED", 0.50),
        "e3a_new": _run(tracker, cells["e3a"], "FINISHED", 0.70),
        "e3b": _run(tracker, cells["e3b"], "FINISHED", 0.90),
        "e3_other": _run(tracker, Cell("E3", 0.1, 2048, "k-other-settings"), "FINISHED", 0.10),
        "e6": _run(tracker, cells["e6"], "KILLED", error="KeyboardInterrupt: SIGTERM"),
        "v1a": _run(tracker, cells["v1a"], "RUNNING"),
        "e9a": _run(tracker, cells["e9a"], "FAILED", error=WEIGHTS_ERROR),
    }  # v1b and e9b: never run
    return tracker, cells, ids


def test_only_the_cells_runs_count_newest_first_with_one_reason_per_missing_cell(store):
    tracker, cells, ids = store
    found = load_runs(tracker, cells.values())
    assert [r.run_id for r in found.runs] == [ids["e3a_new"], ids["e3b"]]  # not the other settings' run
    assert found.runs[0].best["best/val/final_accuracy"] == pytest.approx(0.70)
    missing = {(m.row, m.seed): (m.status, m.reason) for m in found.missing}
    assert missing == {
        ("E6", 2048): ("KILLED", "killed"),
        ("V1", 2048): ("RUNNING", "running"),
        ("V1", 4096): ("not run", "not run"),
        ("E9", 2048): ("FAILED", "ImageNet weights missing"),
        ("E9", 4096): ("not run", "not run"),
    }
    assert found.reason("E3", 0.1) is None
    assert found.reason("E9", 0.1) == "ImageNet weights missing"  # the telling seed, not the unrun one
    assert found.reason("V1", 0.1) == "running"
    assert found.reason("E3", 0.5) == "not run"  # outside the cells
    assert ids["e3_other"] not in {r.run_id for r in found.attempts}


def test_without_keys_every_tagged_run_counts_newest_per_cell(store):
    tracker, _, ids = store
    found = load_runs(tracker)
    e3 = [r for r in found.runs if r.row == "E3" and r.seed == 2048]
    assert [r.run_id for r in e3] == [ids["e3_other"]]  # the newest finished run of the cell
    assert {(m.row, m.status) for m in found.missing} == {
        ("E6", "KILLED"),
        ("V1", "RUNNING"),
        ("E9", "FAILED"),
    }


def test_the_grid_the_table_and_the_figures_agree(store, tmp_path):
    from repro.figures.figure_map import missing_reasons

    tracker, cells, _ = store
    status = grid_status(tracker, list(cells.values()))
    assert {k: status[k] for k in ("done", "running", "failed", "killed", "left")} == {
        "done": 2,
        "running": 1,
        "failed": 1,  # E9
        "killed": 1,  # E6, counted apart from the failed
        "left": 2,
    }
    assert status["wall_s"] == [12.5, 12.5]
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper", keys=cells.values())
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    note = {
        r: table[(table["row"] == r) & (table["fraction"] == 0.1)].iloc[0]["note"] for r in ("E3", "E6", "E9")
    }
    assert note == {"E3": "", "E6": "killed", "E9": "ImageNet weights missing"}
    e3 = table[(table["row"] == "E3") & (table["fraction"] == 0.1)].iloc[0]
    assert float(e3["acc"]) == pytest.approx(80.0) and int(e3["n_seeds"]) == 2
    rows, by_cell = missing_reasons(load_runs(tracker, cells.values()))
    assert by_cell[("E9", 0.1)] == "run failed: ImageNet weights missing"
    assert by_cell[("E6", 0.1)] == "killed" and rows["E6"] == "no finished E6 runs (killed)"
    assert rows["V3"] == "no finished V3 runs (not run)" and "E3" not in rows
    runs_csv = pd.read_csv(paths["runs_csv"])
    assert len(runs_csv) == 6 and set(runs_csv["status"]) == {"FINISHED", "KILLED", "RUNNING", "FAILED"}


def test_the_comparisons_bootstrap_interval_on_two_seeds_per_arm():
    """Arms [1, 3] and [0, 0]: resampled mean differences 1, 2, 3 with chances 1/4, 1/2, 1/4, so the 95%
    percentile interval is [1, 3]; one seed per arm gives no interval."""
    import numpy as np

    from repro.stats import bootstrap_ci

    assert bootstrap_ci(np.array([1.0, 3.0]), np.array([0.0, 0.0])) == (1.0, 3.0)
    assert all(map(np.isnan, bootstrap_ci(np.array([1.0]), np.array([0.0, 1.0]))))


def test_without_keys_the_two_dataset_conditions_stay_apart(tmp_path):
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    cell = Cell("E3", 0.1, 2048, "k-a")
    recorded = _run(tracker, cell, "FINISHED", 0.55)
    control = _run(tracker, Cell("E3", 0.1, 2048, "k-b"), "FINISHED", 0.35)
    tracker.set_tags(recorded, {"condition": "as_recorded"})
    tracker.set_tags(control, {"condition": "shuffled"})
    found = load_runs(tracker)
    assert sorted(r.run_id for r in found.runs) == sorted([recorded, control])


def test_a_run_loaded_without_a_cache_folder_still_reads_its_small_artifacts(tmp_path):
    # `repro table` loads runs without a cache folder; the convergence diagnosis of a run recorded under an older
    # rule needs its validation confusion matrices.
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    run_id = _run(tracker, Cell("E3", 0.1, 2048, "k-a"), "RUNNING", 0.5)
    tracker.log_dict(run_id, {"300": [[3, 1], [0, 4]]}, "metrics/val_confusion.json")
    tracker.terminate(run_id, "FINISHED")
    (run,) = load_runs(tracker).runs
    assert run.cache_dir is None
    import json

    assert json.loads(run.artifact_file("metrics/val_confusion.json").read_text()) == {
        "300": [[3, 1], [0, 4]]
    }


def test_repro_train_skips_the_run_that_the_tables_count(store, tmp_path):
    """One rule (`repro.tracking.identity.counted_run`): the newest FINISHED run of a cell is the one the tables
    use and the one `repro train` finds finished."""
    tracker, cells, ids = store
    counted = [r.run_id for r in load_runs(tracker, keys=[cells["e3a"]]).runs]
    describe = lambda: RunDescription({}, {})  # noqa: E731 - never called: the cell has a finished run
    with TrackedRun(tracker, "k-e3a", "E3", tmp_path / "ckpt" / "k-e3a", tmp_path / "log", describe) as run:
        assert run.state == SKIPPED
    assert counted == [run.run_id] == [ids["e3a_new"]]


def test_artifacts_and_histories_are_read_through_the_retry(store, monkeypatch):
    """A store locked by a writer (the grid's jobs) delays the readers; it does not fail them."""
    tracker, cells, ids = store
    tracker.log_artifact(ids["e3b"], __file__, "code")
    tracker.log_metrics(ids["e3b"], {"val/loss": 1.0}, step=1)
    tracker.log_metrics(ids["e3b"], {"val/loss": 0.5}, step=2)
    for name in ("list_artifacts", "get_metric_history"):
        real, calls = getattr(tracker.client, name), []

        def locked_once(*args, _real=real, _calls=calls, **kwargs):
            _calls.append(args)
            if len(_calls) == 1:
                raise RuntimeError("(sqlite3.OperationalError) database is locked")
            return _real(*args, **kwargs)

        monkeypatch.setattr(tracker.client, name, locked_once)
    (run,) = load_runs(tracker, keys=[cells["e3b"]]).runs
    assert run.artifacts == ["code/test_store.py"]
    assert run.history["val/loss"].to_dict() == {1: 1.0, 2: 0.5} and run.history.index.name == "epoch"
