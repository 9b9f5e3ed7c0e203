"""`repro figures`: every figure of the paper and Table 2, regenerated from the tracked runs alone.

    MLflow store -> repro.figures.runs.load_runs -> repro.analysis -> plots -> paper_figures/

`make_figures` decides which runs feed which panel, computes the analyses through `repro.analysis` (and Grad-CAM
through `repro.models.gradcam`), hands plain arrays to the panel functions of `fig2` ... `supplementary`, and
writes PNG + PDF files, `table2.{md,csv,tex}`, `headline.csv`, `manifest.json` (panel -> status) and a README that
maps every file to the paper's panels. A panel whose runs are missing is drawn as a labelled empty panel with the
reason; an unexpected error in one figure is reported (status "failed") and does not stop the others.
Choices (which epoch, step, layer, jPCA variant) are `FigureOptions`, documented in docs/figures.md.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch  # noqa: F401 - before anything that could import repro.sim (EGL vs LLVM, repro/sim/__init__.py)
import torchvision  # noqa: F401

from repro.config import repo_root
from repro.figures import baselines, fig2, fig3, fig4, fig5, supplementary, table2
from repro.figures.style import (
    ROW_ORDER,
    PanelStatus,
    missing_panel,
    new_figure,
    pct,
    save_figure,
)
from repro.reference import FRACTIONS, REFERENCE_DIR
from repro.store import RunRecord, StoreRuns, load_runs

FrameSource = Callable[[int], Any]  # image size (px) -> validation `SequenceDataset` over the frame cache
CAPTURES = ("last", "best", "first")  # which hidden-state capture of each run the figures analyse


@dataclasses.dataclass(frozen=True)
class FigureOptions:
    """The figure stage's choices (docs/figures.md).

    capture: "last" (the last epoch's hidden states and `last.pt` weights, like the paper's "epoch 250"),
        "best" (the lowest-validation-loss epoch: `best.npz`, `best.pt`) or "first" (the earliest captured
        epoch: a near-untrained baseline for the representational measures; Grad-CAM is left out, since runs
        keep only the best and last weights).
    state_step: the state of a sequence for tuning curves, RSA and the terminal jPCA phase: "true_final" (the
        last real frame, step = ball_count) or "padded_last" (step 10, the official analysis's step-10 state).
    jpca_method: the variant drawn in Fig. 5h-k and the supplementary jPCA grids: "official" (what produced the
        paper's Table 2), "churchland" (Churchland et al. 2012's method) or "midpoint" (docs/analysis.md);
        Table 2 and headline.csv report all three.
    pca_frames: Fig. 2d features: "final" (the final real frame of each sequence, every model kind) or "all".
    fraction: the data fraction of Fig. 2 and Fig. 4c (the paper: 10 %).
    gradcam / render_setup: compute Grad-CAM (needs `frames_source`) / render the simulated set-up (a
        subprocess running `repro.sim.gallery`).
    """

    capture: str = "last"
    state_step: str = "true_final"
    jpca_method: str = "official"
    pca_frames: str = "final"
    fraction: float = 0.1
    gradcam: bool = True
    render_setup: bool = True

    def __post_init__(self) -> None:
        checks = {
            "capture": CAPTURES,
            "state_step": table2.STATE_STEPS,
            "jpca_method": table2.JPCA_VARIANTS,
            "pca_frames": ("final", "all"),
        }
        for name, allowed in checks.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}; got {getattr(self, name)!r}")


# --- reading the store -------------------------------------------------------------------------------
class Captures:
    """Hidden-state captures of the runs, loaded once (``capture`` "last", "best" or "first")."""

    def __init__(self, capture: str) -> None:
        self.capture = capture
        self._cache: dict[str, dict[str, np.ndarray] | None] = {}

    def name(self, run: RunRecord) -> str | None:
        if self.capture == "best":
            return "best" if "best" in run.hidden_state_names() else None
        if self.capture == "first":
            epochs = [n for n in run.hidden_state_names() if n.startswith("epoch_")]
            return min(epochs) if epochs else None
        return run.last_capture()

    def get(self, run: RunRecord) -> dict[str, np.ndarray] | None:
        """The capture's arrays, or None when the run has none or it cannot be read (said on stderr)."""
        if run.run_id not in self._cache:
            name = self.name(run)
            arrays = None
            if name is not None:
                try:
                    arrays = run.hidden_states(name)
                except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
                    print(
                        f"[figures] {run.label}: cannot read hidden_states/{name}.npz: {err}", file=sys.stderr
                    )
            self._cache[run.run_id] = arrays
        return self._cache[run.run_id]


def missing_reasons(found: StoreRuns) -> tuple[dict[str, str], dict[tuple[str, float], str]]:
    """Why a row (no finished run at any fraction) or a (row, fraction) cell has nothing to show, in the store
    reader's words (`repro.store.Missing`), as the tables say it."""
    rows: dict[str, str] = {}
    cells: dict[tuple[str, float], str] = {}
    for row in ROW_ORDER:
        at = {f: found.missing_at(row, f) for f in FRACTIONS if found.reason(row, f) is not None}
        for f, m in at.items():
            cells[(row, f)] = m.text if m else "not run"
        if len(at) < len(FRACTIONS):
            continue
        failed = sorted({m.reason for m in at.values() if m and m.status == "FAILED"})
        other = [m.reason for m in at.values() if m and m.status in ("RUNNING", "KILLED")]
        if failed:
            rows[row] = f"no finished {row} runs (failed: {'; '.join(failed)})"
        else:
            rows[row] = f"no finished {row} runs ({other[0] if other else 'not run'})"
    return rows, cells


def _sort_key(run: RunRecord) -> tuple[int, float, int]:
    return (ROW_ORDER.index(run.row) if run.row in ROW_ORDER else 99, run.fraction, run.seed)


def describe_runs(runs: Iterable[RunRecord], captures: Captures | None, extra: str = "") -> str:
    """Footer text: which runs (row, fraction, seeds), profile, dataset, epochs, image size, capture."""
    runs = sorted(runs, key=_sort_key)
    if not runs:
        return "No finished runs in the store for this figure." + (f" {extra}" if extra else "")
    groups: dict[tuple[str, float], list[int]] = {}
    for r in runs:
        groups.setdefault((r.row, r.fraction), []).append(r.seed)
    parts = [f"{row} {pct(f)} ×{len(s)}" for (row, f), s in groups.items()]
    seeds = sorted({r.seed for r in runs})

    def values(key: str) -> str:
        return "/".join(sorted({r.params.get(key, "?") for r in runs}, key=lambda v: (len(v), v)))

    text = (
        f"Runs: {', '.join(parts)} (seeds {', '.join(map(str, seeds))}) | profile {values('profile_name')} | "
        f"dataset {values('dataset.name')} | {values('trainer.max_epochs')} epochs | {values('data.image_size')} px"
    )
    if captures is not None:
        names = sorted({captures.name(r) or "none" for r in runs})
        text += f" | hidden states: {captures.capture} capture ({', '.join(names)})"
    return text + (f" | {extra}" if extra else "")


# --- the stage ---------------------------------------------------------------------------------------
class _Writer:
    """Collects the files written and the status of every panel."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.files: dict[str, Path] = {}
        self.panels: dict[str, PanelStatus] = {}
        self.figure_of: dict[str, str] = {}

    def save(self, fig: Any, name: str, panels: Mapping[str, PanelStatus]) -> None:
        for kind, path in save_figure(fig, self.out_dir, name).items():
            self.files[f"{name}.{kind}"] = path
        for key, st in panels.items():
            st.file = f"{name}.png"
            self.panels[key] = st

    def guarded(
        self, name: str, panel_keys: Sequence[str], build: Callable[[], tuple[Any, Mapping[str, PanelStatus]]]
    ) -> None:
        """Build and save one figure; on an error, save a figure that says so and mark its panels failed."""
        try:
            fig, panels = build()
        except Exception as err:  # noqa: BLE001 - one figure's error must not stop the others
            print(f"[figures] {name}: {type(err).__name__}: {err}", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
            fig = new_figure(8, 3)
            message = f"{name} could not be drawn: {type(err).__name__}: {err}"
            missing_panel(fig.add_subplot(1, 1, 1), message)
            panels = {k: PanelStatus("failed", message) for k in panel_keys}
        self.save(fig, name, panels)


def _paper_table1() -> tuple[dict[tuple[str, float], float], dict[tuple[str, float], float]]:
    from repro.grid.table import paper_table

    paper = paper_table(REFERENCE_DIR / "paper_table1.csv")
    acc = {(r.row, float(r.fraction)): float(r.paper_acc) for r in paper.itertuples()}
    mse = {(r.row, float(r.fraction)): float(r.paper_mse) for r in paper.itertuples()}
    return acc, mse


def make_figures(
    tracker: Any,
    out_dir: Path,
    cache_dir: Path,
    frames_source: FrameSource | None,
    profile: str,
    options: FigureOptions | None = None,
    cells: Iterable[Any] | None = None,
) -> dict[str, Path]:
    """Regenerate every figure and Table 2 from the finished runs of ``tracker``'s experiment.

    tracker: a `repro.training.tracking.Tracker` on the store and experiment (one per profile).
    out_dir: where the files go (`paper_figures/`, or the smoke profile's folder).
    cache_dir: where artifacts (hidden states, weights) are downloaded to.
    frames_source: image size -> validation `SequenceDataset` (frames for Grad-CAM and the split counts of the
        dataset distribution); None draws those panels as missing.
    profile: the profile name, for captions.
    cells: the grid's cells (`repro.grid.sweep.grid_cells`): only their runs count, as in the tables; None:
        every finished run, the newest per (row, fraction, seed).
    Returns file name -> path (PNG and PDF of every figure, tables, headline.csv, manifest.json, README.md);
    `manifest.json` holds every panel's status ("ok", "partial", "missing", "failed") and message.
    """
    from threadpoolctl import threadpool_limits

    # The analyses are small dense problems (e.g. an SVD of 2662 x 512): BLAS threads only add start-up and
    # contention there (measured: a 143 x 512 SVD took 3 s with 2 OpenBLAS threads on a loaded machine, 0.01 s
    # with one).
    with threadpool_limits(limits=1, user_api="blas"):
        found = load_runs(tracker, cells, cache_dir=cache_dir)
        return _make_figures(tracker, found, out_dir, frames_source, profile, options or FigureOptions())


def _make_figures(
    tracker: Any,
    found: StoreRuns,
    out_dir: Path,
    frames_source: FrameSource | None,
    profile: str,
    options: FigureOptions,
) -> dict[str, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = sorted(found.runs, key=_sort_key)
    by_row: dict[str, list[RunRecord]] = {}
    for r in runs:
        by_row.setdefault(r.row, []).append(r)
    missing, cells = missing_reasons(found)
    captures = Captures(options.capture)
    paper_acc, paper_mse = _paper_table1()
    headline_paper = json.loads((REFERENCE_DIR / "headline.json").read_text())
    w = _Writer(out_dir)
    f = options.fraction
    state = "true final step" if options.state_step == "true_final" else "padded last step"

    def rows(*names: str) -> list[RunRecord]:
        return [r for r in runs if r.row in names]

    # Table 2 first: Fig. 5g draws its numbers.
    entries = [(r, captures.get(r)) for r in rows(*table2.TABLE2_ROWS)]
    per_run = table2.per_run_table([(r, c) for r, c in entries if c is not None], options.state_step)
    # Beside every number: each run's earliest capture and the padded step (docs/analysis.md, "Baselines").
    first = Captures("first")
    extra = table2.baseline_tables(
        [(r, c) for r, c in entries if c is not None],
        [(r, first.get(r)) for r, c in entries if c is not None],
        options.state_step,
    )
    table, table_paths = table2.write_table2(
        per_run,
        REFERENCE_DIR / "paper_table2.csv",
        out_dir,
        profile,
        options.capture,
        options.state_step,
        cells,
        baselines=extra,
    )
    w.files.update(table_paths)
    w.panels["table2"] = _table2_status(table)

    # Figure 2 (a, b, d, e) and 2c (Grad-CAM).
    def build_fig2():
        pca: dict[str, Any] = {}
        for row in ("E3", "E9", "V1", "V3"):
            at = [r for r in by_row.get(row, []) if math.isclose(r.fraction, f)]
            if not at:
                pca[row] = missing.get(row, f"no finished {row} runs at {pct(f)}")
                continue
            cap = captures.get(at[0])
            if cap is None:
                pca[row] = f"{at[0].label}: no hidden-state capture"
                continue
            try:
                pca[row] = fig2.visual_pca(cap, options.pca_frames)
            except ValueError as err:
                pca[row] = f"{at[0].label}: {err}"
        used = [r for r in rows("E3", "E9", "V1", "V3")]
        return fig2.figure2(
            by_row, paper_acc, missing, pca,
            describe_runs(used, captures, f"Fig. 2b, d, e at {pct(f)}; 2d from the first seed"),
            fraction=f, pca_frames=options.pca_frames,
        )  # fmt: skip

    w.guarded("fig2", ["fig2a", "fig2b", "fig2d", "fig2e"], build_fig2)
    w.guarded(
        "fig2c_gradcam",
        ["fig2c"],
        lambda: _gradcam(by_row, missing, frames_source, options, captures),
    )

    # Figures 3 and 4.
    w.guarded(
        "fig3", ["fig3b", "fig3c", "fig3d"],
        lambda: fig3.figure3(by_row, paper_acc, paper_mse, missing, describe_runs(rows(*fig3.ROWS), None)),
    )  # fmt: skip
    w.guarded(
        "fig4", ["fig4b", "fig4c"],
        lambda: fig4.figure4(
            by_row, paper_acc, missing,
            describe_runs(rows(*fig4.PRETRAINED, *fig4.RANDOM_INIT), None, f"Fig. 4c at {pct(f)}"), fraction=f,
        ),
    )  # fmt: skip

    # Figure 5: E3 at the largest fraction with a capture, its first seed.
    e3 = [r for r in by_row.get("E3", []) if captures.get(r) is not None]
    e3_fracs = sorted({r.fraction for r in e3})
    example = min([r for r in e3 if r.fraction == e3_fracs[-1]], key=lambda r: r.seed) if e3 else None
    e3_why = missing.get("E3", "no E3 run with a hidden-state capture")
    unit_paper = headline_paper["number_selective_units"]
    source_l1 = f'{example.label}, top LSTM layer (paper "layer 1"), {state}' if example else ""
    source_l2 = f'{example.label}, bottom LSTM layer (paper "Layer2"), {state}' if example else ""
    largest_note = (
        f"E3 at the largest fraction available ({pct(e3_fracs[-1])}; the paper: 100 %), seed {example.seed}"
        if example else ""
    )  # fmt: skip

    def build_units():
        unit, message = None, e3_why
        if example is not None:
            try:
                unit = fig5.unit_analysis(captures.get(example), "hidden_layer2", options.state_step)
            except ValueError as err:
                message = f"{example.label}: {err}"
        return fig5.units_figure(
            unit,
            message,
            source_l1,
            unit_paper,
            describe_runs([example] if example else [], captures, largest_note),
        )

    def build_geometry():
        geom, message = None, e3_why
        if example is not None:
            try:
                geom = fig5.geometry_analysis(captures.get(example), "hidden_layer1", options.state_step)
            except ValueError as err:
                message = f"{example.label}: {err}"
        paper = {
            "adjacent": headline_paper["adjacent_distance_fit_r2"],
            "ratio": headline_paper["ratio_distance_fit_r2"],
        }
        used = [r for r, c in entries if c is not None]
        return fig5.geometry_figure(
            geom, message, source_l2, table, paper,
            describe_runs(used, captures, f"d-f: {largest_note}; g: every E3/E6/E9/E12 run (official jPCA)"),
        )  # fmt: skip

    def build_dynamics():
        fits: dict[float, Any] = {}
        base_fits: dict[float, Any] = {}
        sources: dict[float, str] = {}
        used = []
        for frac in FRACTIONS:
            at = sorted([r for r in e3 if math.isclose(r.fraction, frac)], key=lambda r: r.seed)
            if not at:
                fits[frac] = cells.get(("E3", frac), "not run")
                fits[frac] = f"no finished E3 runs at {pct(frac)} ({fits[frac]})"
                continue
            used.append(at[0])
            sources[frac] = f"{at[0].label}, {state}"
            try:
                fits[frac] = table2.fit_jpca(
                    captures.get(at[0]), "hidden_layer2", options.jpca_method, options.state_step
                )
            except ValueError as err:
                fits[frac] = f"{at[0].label}: {err}"
            base_fits[frac] = baselines.jpca_or_reason(
                first.get(at[0]), "hidden_layer2", options.jpca_method, options.state_step
            )
        return fig5.dynamics_figure(
            fits, sources, headline_paper["phase_vs_count"], options.jpca_method,
            describe_runs(used, captures, "first seed of E3 at each fraction; grey in k: its earliest capture"),
            baselines=base_fits,
        )  # fmt: skip

    w.guarded("fig5_units", ["fig5a", "fig5b", "fig5c"], build_units)
    w.guarded("fig5_geometry", ["fig5d", "fig5e", "fig5f", "fig5g"], build_geometry)
    w.guarded("fig5_dynamics", ["fig5h", "fig5i", "fig5j", "fig5k"], build_dynamics)

    # Supplementary.
    w.guarded("supp_setup", ["supp_setup"], lambda: _setup(options, profile))
    w.guarded("supp_dataset", ["supp_dataset"], lambda: _dataset(runs, frames_source))
    conditions = []
    for (row, frac), group in _groups(runs).items():
        conditions.append((row, f"{row} {pct(frac)}", group))
    w.guarded(
        "supp_learning_curves", ["supp_learning_curves"],
        lambda: (supplementary.learning_curves_figure(conditions, describe_runs(runs, None)),
                 {"supp_learning_curves": _any_status(runs, "no finished runs")}),
    )  # fmt: skip
    w.guarded(
        "supp_per_number_heatmaps", ["supp_per_number_heatmaps"],
        lambda: (supplementary.heatmaps_figure(runs, describe_runs(runs, None)),
                 {"supp_per_number_heatmaps": _any_status(runs, "no finished runs")}),
    )  # fmt: skip
    embodied = [r for r in runs if r.model_kind == "embodied"]
    for frac in sorted({r.fraction for r in embodied}) or [f]:
        for key, array in table2.PAPER_LAYERS.items():
            name = f"supp_jpca_{round(100 * frac)}pct_{key}"
            w.guarded(
                name,
                [name],
                lambda frac=frac, key=key, array=array, name=name: _jpca_grid(
                    [r for r in embodied if math.isclose(r.fraction, frac)],
                    frac,
                    key,
                    array,
                    options,
                    captures,
                    name,
                ),
            )

    try:
        headline = headline_numbers(
            table, per_run, runs, captures, options, headline_paper, e3, paper_acc, extra, first
        )
    except Exception as err:  # noqa: BLE001 - the figures are written; say what is missing
        print(f"[figures] headline numbers: {type(err).__name__}: {err}", file=sys.stderr)
        traceback.print_exc(file=sys.stderr)
        headline = pd.DataFrame(
            [{"quantity": f"headline numbers failed: {type(err).__name__}: {err}", "paper": "-", "ours": math.nan,
              "ours_std": math.nan, "n_seeds": 0, "where": "-", "digits": 2}]
        )  # fmt: skip
        w.panels["headline"] = PanelStatus("failed", f"{type(err).__name__}: {err}", "headline.csv")
    headline.to_csv(out_dir / "headline.csv", index=False)
    w.files["headline.csv"] = out_dir / "headline.csv"
    manifest = {
        "generated": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "store": str(getattr(tracker, "uri", "")),
        "experiment": str(getattr(tracker, "experiment_name", "")),
        "profile": profile,
        "options": dataclasses.asdict(options),
        "runs": [{"row": r.row, "fraction": r.fraction, "seed": r.seed, "run_id": r.run_id} for r in runs],
        "panels": {k: v.to_dict() for k, v in w.panels.items()},
    }
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
    w.files["manifest.json"] = out_dir / "manifest.json"
    w.files["README.md"] = out_dir / "README.md"
    (out_dir / "README.md").write_text(render_readme(w, headline, manifest, runs))
    return dict(w.files)


def _groups(runs: Sequence[RunRecord]) -> dict[tuple[str, float], list[RunRecord]]:
    out: dict[tuple[str, float], list[RunRecord]] = {}
    for r in sorted(runs, key=_sort_key):
        out.setdefault((r.row, r.fraction), []).append(r)
    return out


def _any_status(runs: Sequence[RunRecord], message: str) -> PanelStatus:
    return PanelStatus("ok") if runs else PanelStatus("missing", message)


def _table2_status(table: pd.DataFrame) -> PanelStatus:
    absent = sorted({f"{r} {pct(f)}" for r, f, n in zip(table["row"], table["fraction"], table["n_seeds"], strict=True) if n == 0},
                    key=lambda s: (table2.TABLE2_ROWS.index(s.split()[0]), s))  # fmt: skip
    if not absent:
        return PanelStatus("ok")
    state = "missing" if len(absent) == len(table) // 2 else "partial"
    return PanelStatus(state, "not run: " + ", ".join(absent), "table2.md")


def _gradcam(
    by_row: Mapping[str, Sequence[RunRecord]],
    missing: Mapping[str, str],
    frames_source: FrameSource | None,
    options: FigureOptions,
    captures: Captures,
) -> tuple[Any, dict[str, PanelStatus]]:
    from repro.training.weights import load_network

    f = options.fraction
    weights = "best" if options.capture == "best" else "last"
    models: list[fig2.GradCAMModel] = []
    frames: dict[int, np.ndarray] = {}
    ids: dict[int, str] = {}
    used: list[RunRecord] = []
    frame_message = ""
    val_sets: dict[int, Any] = {}
    for row in ("E3", "V1", "E9", "V3"):
        at = sorted([r for r in by_row.get(row, []) if math.isclose(r.fraction, f)], key=lambda r: r.seed)
        if not at:
            models.append(
                fig2.GradCAMModel(row, row, message=missing.get(row, f"no finished {row} runs at {pct(f)}"))
            )
            continue
        run = at[0]
        label = (
            f"{run.row} s{run.seed}\n{'embodied' if run.model_kind == 'embodied' else 'single image'}, "
            + ("pretrained" if run.pretrained else "random init")
        )
        model = fig2.GradCAMModel(label, row)
        models.append(model)
        if options.capture == "first":
            model.message = (
                "capture=first: runs keep only best.pt and last.pt, not the first capture's weights"
            )
            continue
        if not options.gradcam or frames_source is None:
            model.message = "no validation frames given to the figure stage (frames_source)"
            continue
        size = int(run.params.get("data.image_size", "0"))
        try:
            if size not in val_sets:
                val_sets[size] = frames_source(size)
            val_set = val_sets[size]
            fingerprint = run.tags.get("dataset_fingerprint")
            cached = val_set.cache.meta.get("fingerprint")
            if fingerprint and cached and fingerprint != cached:
                model.message = (
                    f"the frame cache ({cached[:20]}) is not the run's dataset ({fingerprint[:20]})"
                )
                continue
            net, _ = load_network(run.artifact_file(f"checkpoints/{weights}.pt"))
            picks = fig2.gradcam_sequences(val_set, fig2.GRADCAM_COUNTS)
            overlays, preds, fr, sid = fig2.compute_gradcam(net, run.model_kind, val_set, picks)
        except Exception as err:  # noqa: BLE001 - one model's failure is shown in its row
            model.message = f"{type(err).__name__}: {err}"
            continue
        model.label = f"{label}\n({weights}.pt, epoch {run.params.get('trainer.max_epochs', '?') if weights == 'last' else run.best.get('best/epoch', '?')})"
        model.overlays, model.predictions = overlays, preds
        frames.update({k: v for k, v in fr.items() if k not in frames})
        ids.update({k: v for k, v in sid.items() if k not in ids})
        used.append(run)
    if not frames:
        frame_message = "no frames (see the model rows)"
    data = fig2.GradCAMData(fig2.GRADCAM_COUNTS, fig2.GRADCAM_LAYERS, frames, ids, models, frame_message)
    absent = [n for n in fig2.GRADCAM_COUNTS if n not in frames and any(not m.message for m in models)]
    note = f"counts without a validation sequence: {absent}" if absent else ""
    fig, st = fig2.gradcam_figure(
        data, "", describe_runs(used, None, f"weights: {weights}.pt; first seed per row at {pct(f)}. {note}")
    )
    return fig, {"fig2c": st}


def _setup(options: FigureOptions, profile: str) -> tuple[Any, dict[str, PanelStatus]]:
    """Render the simulated set-up with `repro.sim.gallery` in a subprocess (keeps EGL out of this process)."""
    import matplotlib.image as mpimg

    images, message = None, ""
    if not options.render_setup:
        message = "rendering switched off (FigureOptions.render_setup=False)"
    else:
        tmp = Path(tempfile.mkdtemp(prefix="repro-gallery-"))
        try:
            env = dict(os.environ)
            env.setdefault("MUJOCO_GL", "egl")
            shared = repo_root().parent / "shared" / "menagerie"
            if "MENAGERIE_ROOT" not in env and (shared / "franka_emika_panda").is_dir():
                env["MENAGERIE_ROOT"] = str(shared)
            proc = subprocess.run(
                [sys.executable, "-m", "repro.sim.gallery", str(tmp), "0"],
                env=env, capture_output=True, text=True, timeout=600, cwd=repo_root(),
            )  # fmt: skip
            if proc.returncode != 0:
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                message = f"rendering failed (exit {proc.returncode}): {tail[0][:200]}"
            else:
                images = {p.name: mpimg.imread(p) for p in tmp.glob("*.png")}
        except (OSError, subprocess.SubprocessError) as err:
            message = f"rendering failed: {err}"
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    fig = supplementary.setup_figure(
        images, message, f"Rendered by repro.sim.gallery (seed 0, a 5-ball episode) for profile {profile}; the "
        "blue rectangle marks the workspace (an annotation, not simulated)."
    )  # fmt: skip
    return fig, {"supp_setup": PanelStatus("ok") if images else PanelStatus("missing", message)}


def _dataset(
    runs: Sequence[RunRecord], frames_source: FrameSource | None
) -> tuple[Any, dict[str, PanelStatus]]:
    """Sequences per count in each split: from the frame cache's index (frames_source), else the manifest of
    the runs' dataset (`<dataset.out_dir>/manifest.json`)."""
    from repro.data.splits import PAPER_COUNTS

    counts: dict[str, dict[int, int]] | None = None
    source = "no frame cache and no dataset manifest found"
    if frames_source is not None:
        size = int(runs[0].params.get("data.image_size", "64")) if runs else 64
        try:
            cache = frames_source(size).cache
            counts = {
                split: dict(zip(*np.unique(cache.ball_count[rows], return_counts=True), strict=True))
                for split, rows in cache.splits.items()
            }
            everything = np.unique(
                np.concatenate([cache.splits[s] for s in ("train", "val") if s in cache.splits])
            )
            counts["total"] = dict(
                zip(*np.unique(cache.ball_count[everything], return_counts=True), strict=True)
            )
            source = f"frame cache index {cache.path} (dataset {cache.meta.get('data_root', '?')})"
        except Exception as err:  # noqa: BLE001 - fall back to the manifest
            source = f"frame cache unavailable ({type(err).__name__}: {err})"
    if counts is None:
        for r in runs:
            manifest = Path(r.params.get("dataset.out_dir", "")) / "manifest.json"
            if manifest.is_file():
                data = json.loads(manifest.read_text())
                counts = {s: {int(k): v for k, v in c.items()} for s, c in data["split_counts"].items()}
                counts["total"] = {int(k): v for k, v in data["sequences_per_count"].items()}
                source = f"dataset manifest {manifest}"
                break
    counts = {s: {int(k): int(v) for k, v in c.items()} for s, c in counts.items()} if counts else None
    fig = supplementary.dataset_figure(
        counts,
        PAPER_COUNTS,
        source,
        "Paper: 405, 206, 134, 102, 81, 66, 58, 51, 45, 40 sequences for 1-10 balls; validation 242, training 946 / 472 / 94.",
    )
    return fig, {"supp_dataset": PanelStatus("ok", source) if counts else PanelStatus("missing", source)}


def _jpca_grid(
    runs: Sequence[RunRecord], frac: float, key: str, array: str, options: FigureOptions, captures: Captures,
    name: str,
) -> tuple[Any, dict[str, PanelStatus]]:  # fmt: skip
    entries: list[tuple[str, Any]] = []
    for run in runs:
        cap = captures.get(run)
        if cap is None:
            entries.append((run.label, "no hidden-state capture"))
            continue
        try:
            entries.append((run.label, table2.fit_jpca(cap, array, options.jpca_method, options.state_step)))
        except ValueError as err:
            entries.append((run.label, str(err)))
    fig = supplementary.jpca_grid_figure(
        entries, frac, table2.LAYER_LABELS[key], options.jpca_method, describe_runs(runs, captures)
    )
    ok = [e for e in entries if not isinstance(e[1], str)]
    st = PanelStatus("ok") if ok and len(ok) == len(entries) else (
        PanelStatus("partial" if ok else "missing", "; ".join(f"{t}: {m}" for t, m in entries if isinstance(m, str))
                    or f"no finished embodied runs at {pct(frac)}"))  # fmt: skip
    return fig, {name: st}


# --- headline numbers and README ---------------------------------------------------------------------
def _mean_over(values: Iterable[float]) -> tuple[float, float, int]:
    v = np.array([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return math.nan, math.nan, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan, int(v.size)


def headline_numbers(
    table: pd.DataFrame,
    per_run: pd.DataFrame,
    runs: Sequence[RunRecord],
    captures: Captures,
    options: FigureOptions,
    paper: Mapping[str, Any],
    e3: Sequence[RunRecord],
    paper_acc: Mapping[tuple[str, float], float],
    baseline_runs: Mapping[str, pd.DataFrame] | None = None,
    first: Captures | None = None,
) -> pd.DataFrame:
    """The numbers the paper states in its text, ours beside them (mean, std over seeds, n seeds), each with the
    near-untrained baseline and the step-matched value (`repro.figures.baselines`, docs/analysis.md)."""
    first = first or Captures("first")
    capture_of = {"trained": captures.get, "baseline": first.get}
    rows = baselines.HeadlineRows()
    baselines.representational_rows(
        rows, table, {"trained": per_run, **(baseline_runs or {})}, e3, capture_of, options.state_step, paper,
        table2.JPCA_VARIANTS,
    )  # fmt: skip
    baselines.accuracy_rows(rows, runs, capture_of, paper_acc, fig2.ACC, fig2.CURVE)
    return rows.frame()


FIGURE_DOCS: dict[str, str] = {
    "fig2": "Figure 2 a (accuracy by data fraction: E3, E9, V1, V3), b (learning curves at 10 %), d (visual-encoder PCA), e (per-number accuracy over epochs)",
    "fig2c_gradcam": "Figure 2 c (Grad-CAM, conv1/3/5, counts 1, 2, 4, 8; E3, V1, E9, V3)",
    "fig3": "Figure 3 b (accuracy intact vs shuffled), c (joint MSE x10^2), d (learning curves per fraction); a is a schematic",
    "fig4": "Figure 4 b (accuracy by curriculum), c (per-number heatmaps at 10 %); a is a schematic",
    "fig5_units": "Figure 5 a (tuning curves), b (positive/negative detectors vs log n), c (preferred counts, detector shares)",
    "fig5_geometry": "Figure 5 d (adjacent distances), e (RDM), f (distance vs ratio), g (RSA rho and rotation quality across conditions)",
    "fig5_dynamics": "Figure 5 h (3-D PCA trajectories), i (jPCA projections), j (terminal positions), k (terminal phase vs count), one row per fraction",
    "supp_setup": "Supplementary platform figure and Fig. 1C: renders of the simulated set-up (third person, wrist camera)",
    "supp_dataset": "Supplementary 'Dataset distribution': sequences per count in each split",
    "supp_learning_curves": "Supplementary 'Learning trajectory of all training configurations' (6 panels per row)",
    "supp_per_number_heatmaps": "Supplementary 'Heatmaps of per-number accuracy ... for all experimental settings'",
    "supp_jpca": "Supplementary 'Per-file jPCA trajectories' per data fraction and layer (L1 = top, L2 = bottom LSTM layer)",
}


def _fmt(x: Any, digits: int) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return "-" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


def render_readme(
    w: _Writer, headline: pd.DataFrame, manifest: Mapping[str, Any], runs: Sequence[RunRecord]
) -> str:
    opts = manifest["options"]
    lines = [
        "# paper_figures: the paper's figures and Table 2, regenerated from the tracked runs",
        "",
        f"Generated {manifest['generated']} by `repro figures` from `{manifest['store']}`, experiment "
        f"`{manifest['experiment']}` (profile `{manifest['profile']}`), {len(runs)} finished runs. Options: "
        + ", ".join(f"`{k}={v}`" for k, v in opts.items())
        + ". Definitions and choices: `docs/figures.md`; analyses: `docs/analysis.md`.",
        "",
        'Layer names follow the paper and the official code: **L1 / "Layer1" = the top LSTM layer** '
        "(`hidden_layer2` in the captures), **L2 = the bottom layer** (`hidden_layer1`).",
        "",
        "## Files",
        "",
        "| file | paper | panels |",
        "|---|---|---|",
    ]

    def family(stem: str) -> str:
        return "supp_jpca" if stem.startswith("supp_jpca") else stem

    order = list(FIGURE_DOCS)
    stems = sorted({Path(p).stem for p in w.files if p.endswith(".png")},
                   key=lambda s: (order.index(family(s)) if family(s) in order else 99, s))  # fmt: skip
    for stem in stems:
        panels = [f"{k} {v.status}" for k, v in w.panels.items() if v.file == f"{stem}.png"]
        lines.append(
            f"| `{stem}.png`, `{stem}.pdf` | {FIGURE_DOCS.get(family(stem), '')} | {', '.join(panels)} |"
        )
    t2 = w.panels.get("table2")
    lines.append(
        "| `table2.md`, `table2.csv`, `table2.tex`, `table2_runs.csv` | Table 2 (RSA ρ, R², rotation quality; "
        f"official and Churchland jPCA) beside the paper; csv: every variant, runs.csv: per run | table2 {t2.status if t2 else '-'} |"
    )
    lines.append("| `headline.csv` | the numbers stated in the paper's text, ours beside them (below) | |")
    lines.append("| `manifest.json` | every panel's status and message, the runs used, the options | |")
    notes = [(k, v) for k, v in w.panels.items() if v.status != "ok"]
    if notes:
        lines += ["", "## Panels not fully drawn", "", "| panel | status | why |", "|---|---|---|"]
        lines += [f"| {k} | {v.status} | {v.message} |" for k, v in notes]
    lines += [
        "",
        "## Headline numbers (paper vs ours)",
        "",
        "Ours: mean (std over seeds) and the number of seeds; `-` where the runs are missing. Baseline: the same "
        "runs' earliest hidden-state capture (a near-untrained network: what a network that learned nothing "
        "gets); step-matched: ours at the padded step 10, where every count has had the same number of steps "
        '(docs/analysis.md, "Baselines").',
        "",
        "| quantity | paper | ours | n | baseline | step-matched | where |",
        "|---|---|---|---|---|---|---|",
    ]
    for h in headline.itertuples():
        d = int(h.digits)
        ours = _fmt(h.ours, d) + (f" ({h.ours_std:.{d}f})" if not math.isnan(h.ours_std) else "")
        base, step = _fmt(getattr(h, "baseline", None), d), _fmt(getattr(h, "step_matched", None), d)
        lines.append(
            f"| {h.quantity} | {_fmt(h.paper, d)} | {ours} | {h.n_seeds} | {base} | {step} | {h.where} |"
        )
    lines += [
        "",
        "Smoke or short CPU runs are far from trained: their numbers are near chance and only show that the "
        "pipeline runs end to end.",
        "",
    ]
    return "\n".join(lines)


# --- CLI ---------------------------------------------------------------------------------------------
def options_from_config(cfg: Any) -> FigureOptions:
    """`FigureOptions` from an optional `figures:` section of the config (keys as the dataclass fields)."""
    section = cfg.get("figures") if hasattr(cfg, "get") else None
    if not section:
        return FigureOptions()
    names = {f.name for f in dataclasses.fields(FigureOptions)}
    return FigureOptions(**{k: v for k, v in dict(section).items() if k in names})


def main(cfg: Any, overrides: Sequence[str] = ()) -> int:
    """`repro figures [profile=...] [figures.capture=best ...]`: the figure stage from a composed train config.

    Uses `cfg.tracking.uri`, `cfg.tracking.artifact_root`, `cfg.experiment_name` (the store and experiment),
    `cfg.profile_name`, `cfg.table.out_dir` (the output folder) and, for Grad-CAM frames and the dataset
    distribution, `build_datamodule(cfg)` with `data.image_size` set to each run's size. Exit status 1 when a
    figure failed with an error (its file still says so), 0 otherwise (missing runs are not errors).
    """
    from omegaconf import OmegaConf, open_dict

    from repro.grid.sweep import grid_cells
    from repro.training.tracking import Tracker
    from repro.training.train import build_datamodule

    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))

    def frames_source(image_size: int) -> Any:
        local = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        with open_dict(local):
            local.data.image_size = int(image_size)
        dm = build_datamodule(local)
        dm.setup("fit")
        return dm.val_set

    out_dir = Path(str(cfg.table.out_dir))
    cache_dir = Path(str(cfg.tracking.artifact_root)).parent / "figure_cache" / str(cfg.experiment_name)
    # The runs of the profile's grid as configured now, as `repro table` counts them.
    cells = grid_cells(cfg, overrides)
    files = make_figures(
        tracker, out_dir, cache_dir, frames_source, str(cfg.profile_name), options_from_config(cfg), cells
    )
    manifest = json.loads(files["manifest.json"].read_text())
    failed = {k: v for k, v in manifest["panels"].items() if v["status"] == "failed"}
    for key, panel in manifest["panels"].items():
        if panel["status"] != "ok":
            print(f"[figures] {key}: {panel['status']}: {panel['message']}")
    print(f"[figures] wrote {len(files)} files to {out_dir}")
    if failed:
        print(f"[figures] {len(failed)} panel(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
