"""Committed outputs read the same on every clone (paths relative to the repository), and the supplementary
learning-curve panels' titles do not run into each other."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from repro.config import repo_relative, repo_relative_uri, repo_root


def test_paths_inside_the_clone_are_written_relative_to_it(tmp_path: Path):
    assert repo_relative_uri(f"sqlite:///{repo_root()}/runs/mlflow.db") == "sqlite:///runs/mlflow.db"
    assert repo_relative(repo_root() / "runs" / "cache" / "abc_64px") == "runs/cache/abc_64px"
    outside = tmp_path / "store.db"
    assert repo_relative_uri(f"sqlite:///{outside}") == f"sqlite:///{outside}"  # elsewhere: as it is
    assert repo_relative_uri("http://tracking:5000") == "http://tracking:5000"


def test_figure_manifest_and_readme_name_the_store_relative_to_the_clone(tmp_path: Path):
    from repro.figures.report import Report

    report = Report(tmp_path)
    headline = pd.DataFrame([{"quantity": "q", "paper": "-", "ours": 1.0, "ours_std": 0.0, "n_seeds": 1,
                              "where": "-", "digits": 2}])  # fmt: skip
    report.write(headline, [], f"sqlite:///{repo_root()}/runs/mlflow.db", "repro-cpu", "cpu", {})
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["store"] == "sqlite:///runs/mlflow.db"
    readme = (tmp_path / "README.md").read_text()
    assert "`sqlite:///runs/mlflow.db`" in readme and str(repo_root()) not in readme


def test_provenance_never_holds_an_absolute_path(tmp_path: Path, monkeypatch):
    """A store outside the clone is named relative to REPRO_RUNS_DIR, or not by a path at all."""
    from repro.figures.report import Report

    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    headline = pd.DataFrame([{"quantity": "q", "paper": "-", "ours": 1.0, "ours_std": 0.0, "n_seeds": 1,
                              "where": "-", "digits": 2}])  # fmt: skip
    for uri, expected in (
        (f"sqlite:///{runs}/mlflow.db", "sqlite:///$REPRO_RUNS_DIR/mlflow.db"),
        (f"sqlite:///{tmp_path}/elsewhere/mlflow.db", "a local store outside the clone and REPRO_RUNS_DIR"),
        (f"file://{runs}/mlruns", "file://$REPRO_RUNS_DIR/mlruns"),
        ("http://tracking:5000", "http://tracking:5000"),
    ):
        out = tmp_path / "out"
        Report(out if out.mkdir(exist_ok=True) is None else out).write(
            headline, [], uri, "repro-cpu", "cpu", {}
        )
        manifest = json.loads((out / "manifest.json").read_text())
        assert manifest["store"].startswith(expected), uri
        for name in ("manifest.json", "README.md"):
            text = (out / name).read_text()
            assert str(tmp_path) not in text and "sqlite:////" not in text, (uri, name)


def test_committed_outputs_hold_no_absolute_path():
    """paper_figures/ (committed) reads the same on every clone: no `sqlite:////...` or `/work/...` path."""
    import re

    folder = repo_root() / "paper_figures"
    for path in sorted(folder.glob("*.md")) + sorted(folder.glob("*.json")):
        text = path.read_text()
        assert "sqlite:////" not in text and "file:///" not in text, path.name
        assert not re.search(r"(?<![\w.])/(work|home|root|tmp|Users)/", text), path.name


def test_learning_curve_titles_do_not_overlap_at_saved_size():
    from repro.figures import supplementary
    from repro.tracking.reader import RunRecord

    epochs = np.arange(5, 185, 5)
    conditions = []
    for row in ("E1", "E2", "E3", "E4", "E5", "E6", "V1", "V2"):
        runs = [
            RunRecord(run_id=f"{row}{s}", row=row, fraction=0.1, seed=s, artifacts=[], tags={},
                      history=pd.DataFrame({"val/true_final_accuracy": np.full(len(epochs), 0.33)}, index=epochs))
            for s in (2048, 4096)
        ]  # fmt: skip
        conditions.append((row, f"{row} 10%", runs))
    fig = supplementary.learning_curves_figure(conditions, "footer")
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = [ax.title.get_window_extent(renderer) for ax in fig.axes if ax.get_visible() and ax.get_title()]
    assert len(boxes) == 8
    for i, a in enumerate(boxes):
        for b in boxes[i + 1 :]:
            assert not a.overlaps(b), (a, b)
