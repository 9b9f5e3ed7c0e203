"""`repro figures`: every figure of the paper and Table 2, regenerated from the tracked runs alone.

    MLflow store -> repro.tracking.reader.load_runs (repro.tracking.select) -> sources -> compute (analyses, cached) -> drawing -> report

This module only orchestrates: it loads the runs, builds the shared `builders.Stage`, runs Table 2 and then
each figure's builder (`repro.figures.builders`) under the report's guard, and writes the headline numbers,
the claims and the manifest (`repro.figures.report`). Which runs feed which panel is `figure_map`; the
computations are `compute` and `analyses`; the drawing is `fig2` ... `supplementary`; what is read besides the
store's metrics and captures is `sources`. A panel whose runs are missing is drawn as a labelled empty panel
with the reason; an unexpected error in one figure is reported (status "failed") and does not stop the others.
Choices (which epoch, step, layer, jPCA variant) are `FigureOptions` (`repro.figures.options`; docs/figures.md).
The command is `repro.figures.command.main`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch  # noqa: F401 - before anything that could import repro.sim (EGL vs LLVM, repro/sim/__init__.py)
import torchvision  # noqa: F401

from repro.figures import builders
from repro.figures.figure_map import SPECS
from repro.figures.options import FigureOptions
from repro.figures.report import Report, headline_numbers, table2_status, write_claims
from repro.figures.sources import FrameSource
from repro.tracking.reader import RunRecord, StoreRuns, load_runs

__all__ = ["FigureOptions", "make_figures"]


def make_figures(
    tracker: Any,
    out_dir: Path,
    cache_dir: Path,
    frames_source: FrameSource | None,
    profile: str,
    options: FigureOptions | None = None,
    cells: Iterable[Any] | None = None,
    conditions: dict[str, Sequence[RunRecord]] | None = None,
    found: StoreRuns | None = None,
) -> dict[str, Path]:
    """Regenerate every figure and Table 2 from the finished runs of ``tracker``'s experiment.

    tracker: a `repro.tracking.client.Tracker` on the store and experiment (one per profile).
    out_dir: where the files go (`paper_figures/`, or the smoke profile's folder).
    cache_dir: where artifacts (hidden states, weights) are downloaded to.
    frames_source: image size -> validation `SequenceDataset` (frames for Grad-CAM and the split counts of the
        dataset distribution); None draws those panels as missing.
    profile: the profile name, for captions.
    cells: the grid's cells (`repro.grid.cells.grid_cells`): only their runs count; None: the plain cells the
        store's selector chooses (`repro.tracking.select.select_runs`).
    found: the runs already chosen (`repro.figures.command.main`: as `repro table` chooses them); then
        ``cells`` is not read.
    Returns file name -> path (PNG and PDF of every figure, tables, headline.csv, manifest.json, README.md);
    `manifest.json` holds every panel's status ("ok", "partial", "missing", "failed") and message.
    """
    from threadpoolctl import threadpool_limits

    # The analyses are small dense problems (e.g. an SVD of 2662 x 512): BLAS threads only add start-up and
    # contention there (measured: a 143 x 512 SVD took 3 s with 2 OpenBLAS threads on a loaded machine, 0.01 s
    # with one).
    with threadpool_limits(limits=1, user_api="blas"):
        found = found if found is not None else load_runs(tracker, cells, cache_dir=cache_dir)
        return _make_figures(
            tracker, found, out_dir, frames_source, profile, options or FigureOptions(), conditions
        )


def _make_figures(
    tracker: Any,
    found: StoreRuns,
    out_dir: Path,
    frames_source: FrameSource | None,
    profile: str,
    options: FigureOptions,
    runs_by_condition: dict[str, Sequence[RunRecord]] | None = None,
) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stage = builders.Stage.of(found, options, profile, frames_source, runs_by_condition)
    report = Report(out_dir)
    report.files.update(builders.table2_files(stage, out_dir))
    report.panels["table2"] = table2_status(stage.table)
    for name, build in builders.BUILDERS.items():
        report.guarded(name, SPECS[name].panels, lambda build=build: build(stage))
    for name, build_grid in builders.jpca_grids(stage).items():
        report.guarded(name, [name], build_grid)
    headline = report.headline(lambda: headline_numbers(
        stage.table, stage.per_run, stage.runs, stage.captures, options, stage.headline_paper, stage.e3,
        stage.paper_acc, stage.extra, stage.first,
    ))  # fmt: skip
    report.files.update(write_claims(out_dir, stage, runs_by_condition, headline))
    return report.write(
        headline, stage.runs, str(getattr(tracker, "uri", "")), str(getattr(tracker, "experiment_name", "")),
        profile, dataclasses.asdict(options),
    )  # fmt: skip
