"""`repro figures`: every figure of the paper and Table 2, regenerated from the tracked runs alone.

    MLflow store -> repro.store.load_runs -> analyses (cached) -> panel functions -> report -> paper_figures/

The stage is three parts: which runs feed which panel (`repro.figures.panels`, a declarative map), an analysis
cache keyed by (run, capture, layer, step, method) so that each fit is computed once
(`repro.figures.analyses`), and a report writer for the README, `manifest.json` and `headline.csv`
(`repro.figures.report`). What it reads beside the store (networks and frames for Grad-CAM, the set-up render,
the dataset's counts) is `repro.figures.sources`. This module only orchestrates: it hands each figure's runs
and fits to the panel functions of `fig2` ... `supplementary`. A panel whose runs are missing is drawn as a
labelled empty panel with the reason; an unexpected error in one figure is reported (status "failed") and does
not stop the others. Choices (which epoch, step, layer, jPCA variant) are `FigureOptions` (docs/figures.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import torch  # noqa: F401 - before anything that could import repro.sim (EGL vs LLVM, repro/sim/__init__.py)
import torchvision  # noqa: F401

from repro.figures import baselines, claims, fig2, fig3, fig4, fig5, supplementary, table2
from repro.figures.analyses import CAPTURES, AnalysisCache, Captures
from repro.figures.panels import (
    SPECS,
    at_fraction,
    describe_runs,
    example_run,
    first_seed,
    groups,
    missing_reasons,
    runs_for,
    sort_key,
)
from repro.figures.report import Report, headline_numbers, render_readme, table2_status
from repro.figures.sources import FrameSource, dataset_figure, gradcam_figure, setup_figure
from repro.figures.style import PanelStatus, pct
from repro.reference import FRACTIONS, REFERENCE_DIR
from repro.store import RunRecord, StoreRuns, load_runs

# Re-exported: the stage's parts, under the names they had here.
__all__ = ["Captures", "FigureOptions", "describe_runs", "headline_numbers", "main", "make_figures",
           "missing_reasons", "render_readme"]  # fmt: skip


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
    conditions: dict[str, Sequence[RunRecord]] | None = None,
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
    runs = sorted(found.runs, key=sort_key)  # every run, in Table 1's order
    by_row: dict[str, list[RunRecord]] = {}
    for r in runs:
        by_row.setdefault(r.row, []).append(r)
    missing, cells = missing_reasons(found)
    cache = AnalysisCache(options.capture)
    captures, first = cache.captures(), cache.captures("first")
    paper_acc, paper_mse = _paper_table1()
    headline_paper = json.loads((REFERENCE_DIR / "headline.json").read_text())
    report = Report(out_dir)
    f, step = options.fraction, options.state_step
    state = "true final step" if step == "true_final" else "padded last step"

    def build(name: str, make: Any) -> None:
        report.guarded(name, SPECS[name].panels, make)

    # Table 2 first: Fig. 5g draws its numbers. Beside every number: each run's earliest capture and the padded
    # step (docs/analysis.md, "Baselines").
    entries = [(r, captures.get(r)) for r in runs_for("fig5_geometry", runs)]
    entries = [(r, c) for r, c in entries if c is not None]
    per_run = table2.per_run_table(entries, step)
    extra = table2.baseline_tables(entries, [(r, first.get(r)) for r, _ in entries], step)
    table, table_paths = table2.write_table2(
        per_run, REFERENCE_DIR / "paper_table2.csv", out_dir, profile, options.capture, step, cells,
        baselines=extra,
    )  # fmt: skip
    report.files.update(table_paths)
    report.panels["table2"] = table2_status(table)

    # Figure 2 (a, b, d, e) and 2c (Grad-CAM).
    def build_fig2():
        pca: dict[str, Any] = {}
        for row in SPECS["fig2"].rows:
            run = first_seed(runs, row, f)
            if run is None:
                pca[row] = missing.get(row, f"no finished {row} runs at {pct(f)}")
                continue
            try:
                pca[row] = cache.fit(run, "visual_pca", step=options.pca_frames)
            except ValueError as err:
                pca[row] = f"{run.label}: {err}"
            if pca[row] is None:
                pca[row] = f"{run.label}: no hidden-state capture"
        return fig2.figure2(
            by_row, paper_acc, missing, pca,
            describe_runs(runs_for("fig2", runs), captures, f"Fig. 2b, d, e at {pct(f)}; 2d from the first seed"),
            fraction=f, pca_frames=options.pca_frames,
        )  # fmt: skip

    build("fig2", build_fig2)
    build("fig2c_gradcam", lambda: gradcam_figure(by_row, missing, frames_source, options, captures))

    # Figures 3 and 4.
    build(
        "fig3",
        lambda: fig3.figure3(
            by_row, paper_acc, paper_mse, missing, describe_runs(runs_for("fig3", runs), None)
        ),
    )
    build("fig4", lambda: fig4.figure4(
        by_row, paper_acc, missing, describe_runs(runs_for("fig4", runs), None, f"Fig. 4c at {pct(f)}"), fraction=f,
    ))  # fmt: skip

    # Figure 5: E3 at the largest fraction with a capture, its first seed.
    e3 = [r for r in by_row.get("E3", []) if captures.get(r) is not None]
    example = example_run(e3)
    e3_why = missing.get("E3", "no E3 run with a hidden-state capture")
    source_l1 = f'{example.label}, top LSTM layer (paper "layer 1"), {state}' if example else ""
    source_l2 = f'{example.label}, bottom LSTM layer (paper "Layer2"), {state}' if example else ""
    largest_note = (
        f"E3 at the largest fraction available ({pct(example.fraction)}; the paper: 100 %), seed {example.seed}"
        if example else ""
    )  # fmt: skip

    def example_fit(method: str, layer: str) -> tuple[Any, str]:
        if example is None:
            return None, e3_why
        try:
            return cache.fit(example, method, layer, step), e3_why
        except ValueError as err:
            return None, f"{example.label}: {err}"

    def build_units():
        unit, message = example_fit("units", "hidden_layer2")
        return fig5.units_figure(
            unit, message, source_l1, headline_paper["number_selective_units"],
            describe_runs([example] if example else [], captures, largest_note),
        )  # fmt: skip

    def build_geometry():
        geom, message = example_fit("geometry", "hidden_layer1")
        paper = {
            "adjacent": headline_paper["adjacent_distance_fit_r2"],
            "ratio": headline_paper["ratio_distance_fit_r2"],
        }
        return fig5.geometry_figure(
            geom, message, source_l2, table, paper,
            describe_runs([r for r, _ in entries], captures, f"d-f: {largest_note}; g: every E3/E6/E9/E12 run (official jPCA)"),
        )  # fmt: skip

    def build_dynamics():
        fits: dict[float, Any] = {}
        base_fits: dict[float, Any] = {}
        sources: dict[float, str] = {}
        used = []
        for frac in FRACTIONS:
            at = at_fraction(e3, "E3", frac)
            if not at:
                fits[frac] = f"no finished E3 runs at {pct(frac)} ({cells.get(('E3', frac), 'not run')})"
                continue
            used.append(at[0])
            sources[frac] = f"{at[0].label}, {state}"
            try:
                fits[frac] = cache.fit(at[0], options.jpca_method, "hidden_layer2", step)
            except ValueError as err:
                fits[frac] = f"{at[0].label}: {err}"
            base_fits[frac] = baselines.jpca_or_reason(
                first.get(at[0]), "hidden_layer2", options.jpca_method, step
            )
        return fig5.dynamics_figure(
            fits, sources, headline_paper["phase_vs_count"], options.jpca_method,
            describe_runs(used, captures, "first seed of E3 at each fraction; grey in k: its earliest capture"),
            baselines=base_fits,
        )  # fmt: skip

    build("fig5_units", build_units)
    build("fig5_geometry", build_geometry)
    build("fig5_dynamics", build_dynamics)

    # Supplementary.
    build("supp_setup", lambda: setup_figure(options, profile))
    build("supp_dataset", lambda: dataset_figure(runs, frames_source))
    conditions = [(row, f"{row} {pct(frac)}", group) for (row, frac), group in groups(runs).items()]
    build("supp_learning_curves", lambda: (
        supplementary.learning_curves_figure(conditions, describe_runs(runs, None)),
        {"supp_learning_curves": _any_status(runs, "no finished runs")},
    ))  # fmt: skip
    # This condition first (its runs as loaded here), then the grid's runs under the other dataset conditions
    # (condition -> runs; None: this condition alone): the conditions figure and the claims.
    here = next(iter(runs_by_condition or {}), None) or next((r.condition for r in runs), "as_recorded")
    by_condition = {here: runs, **{c: v for c, v in (runs_by_condition or {}).items() if c != here}}
    every = [r for v in by_condition.values() for r in v]
    build("supp_conditions", lambda: (
        supplementary.conditions_figure(by_condition, describe_runs(every, None, "conditions: " + ", ".join(by_condition))),
        {"supp_conditions": _any_status(every, "no finished runs") if len(by_condition) > 1 or not every else PanelStatus(
            "partial", f"one dataset condition in the store ({here}); `make reproduce-table1 CONDITIONS=shuffled` adds the control")},
    ))  # fmt: skip
    build("supp_per_number_heatmaps", lambda: (
        supplementary.heatmaps_figure(runs, describe_runs(runs, None)),
        {"supp_per_number_heatmaps": _any_status(runs, "no finished runs")},
    ))  # fmt: skip
    embodied = [r for r in runs if r.model_kind == "embodied"]
    for frac in sorted({r.fraction for r in embodied}) or [f]:
        for key, array in table2.PAPER_LAYERS.items():
            name = f"supp_jpca_{round(100 * frac)}pct_{key}"
            report.guarded(name, [name], lambda frac=frac, key=key, array=array, name=name: _jpca_grid(
                [r for r in embodied if math.isclose(r.fraction, frac)], frac, key, array, options, cache, name,
            ))  # fmt: skip

    headline = report.headline(
        lambda: headline_numbers(table, per_run, runs, captures, options, headline_paper, e3, paper_acc, extra, first)
    )  # fmt: skip
    # The claims as verdicts (repro.figures.claims), with this condition's headline.
    report.files.update(
        claims.write_claims(out_dir, runs_by_condition or {here: runs}, headline, here, paper_acc)
    )
    return report.write(
        headline, runs, str(getattr(tracker, "uri", "")), str(getattr(tracker, "experiment_name", "")), profile,
        dataclasses.asdict(options),
    )  # fmt: skip


def _any_status(runs: Sequence[RunRecord], message: str) -> PanelStatus:
    return PanelStatus("ok") if runs else PanelStatus("missing", message)


def _jpca_grid(
    runs: Sequence[RunRecord], frac: float, key: str, array: str, options: FigureOptions, cache: AnalysisCache,
    name: str,
) -> tuple[Any, dict[str, PanelStatus]]:  # fmt: skip
    entries: list[tuple[str, Any]] = []
    for run in runs:
        try:
            fit = cache.fit(run, options.jpca_method, array, options.state_step)
        except ValueError as err:
            fit = str(err)
        entries.append((run.label, "no hidden-state capture" if fit is None else fit))
    fig = supplementary.jpca_grid_figure(
        entries, frac, table2.LAYER_LABELS[key], options.jpca_method, describe_runs(runs, cache.captures())
    )
    ok = [e for e in entries if not isinstance(e[1], str)]
    st = PanelStatus("ok") if ok and len(ok) == len(entries) else (
        PanelStatus("partial" if ok else "missing", "; ".join(f"{t}: {m}" for t, m in entries if isinstance(m, str))
                    or f"no finished embodied runs at {pct(frac)}"))  # fmt: skip
    return fig, {name: st}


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
    distribution, `datamodule_from_config(cfg)` with `data.image_size` set to each run's size. Exit status 1 when a
    figure failed with an error (its file still says so), 0 otherwise (missing runs are not errors).
    """
    from omegaconf import OmegaConf, open_dict

    from repro.data.datamodule import datamodule_from_config
    from repro.grid.sweep import grid_cells
    from repro.grid.table import condition_runs
    from repro.training.tracking import Tracker

    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))

    def frames_source(image_size: int) -> Any:
        local = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        with open_dict(local):
            local.data.image_size = int(image_size)
        dm = datamodule_from_config(local)
        dm.setup("fit")
        return dm.val_set

    out_dir = Path(str(cfg.table.out_dir))
    cache_dir = Path(str(cfg.tracking.artifact_root)).parent / "figure_cache" / str(cfg.experiment_name)
    # The runs of the profile's grid as configured now, as `repro table` counts them.
    cells = grid_cells(cfg, overrides)
    files = make_figures(
        tracker, out_dir, cache_dir, frames_source, str(cfg.profile_name), options_from_config(cfg), cells,
        {c: f.runs for c, f in condition_runs(tracker, cfg, overrides, cells, cache_dir).items()},
    )  # fmt: skip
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
