"""One builder per figure file: select its runs (`figure_map`), take its fits (`analyses.AnalysisCache`) and
what `sources` read, call the drawing function, and return the figure with its panels' statuses.

    stage = Stage.of(found, options, profile, frames_source)
    fig, statuses = BUILDERS["fig3"](stage)

`Stage` holds what every builder shares (the runs, why rows are missing, the captures, the paper's values,
Table 2); a builder is a plain function of it, so `make.py` only loops over them. The status rules of the
supplementary panels (`any_status`, `conditions_status`, `jpca_grid_status`) are here too.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import pandas as pd

from repro.figures import fig2, fig3, fig4, fig5, sources, supplementary, untrained
from repro.figures.analyses import AnalysisCache, Captures
from repro.figures.figure_map import (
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
from repro.figures.options import FigureOptions
from repro.figures.style import PanelStatus, pct
from repro.reference import FRACTIONS, REFERENCE_DIR
from repro.reporting import table2
from repro.tracking.reader import RunRecord, StoreRuns

Built = tuple[Any, Mapping[str, PanelStatus]]


@dataclasses.dataclass
class Stage:
    """What the builders share: the runs in Table 1's order, per row, why rows and cells have none, the
    analysis cache and its captures, the paper's values and (once `table2` ran) Table 2."""

    runs: list[RunRecord]
    by_row: dict[str, list[RunRecord]]
    missing: dict[str, str]
    cells: dict[tuple[str, float], str]
    cache: AnalysisCache
    options: FigureOptions
    profile: str
    frames_source: sources.FrameSource | None
    paper_acc: dict[tuple[str, float], float]
    paper_mse: dict[tuple[str, float], float]
    headline_paper: dict[str, Any]
    by_condition: dict[str, Sequence[RunRecord]] = dataclasses.field(default_factory=dict)
    entries: list[tuple[RunRecord, Any]] = dataclasses.field(default_factory=list)
    per_run: pd.DataFrame | None = None
    extra: dict[str, pd.DataFrame] = dataclasses.field(default_factory=dict)
    table: pd.DataFrame | None = None

    @classmethod
    def of(
        cls,
        found: StoreRuns,
        options: FigureOptions,
        profile: str,
        frames_source: sources.FrameSource | None,
        runs_by_condition: Mapping[str, Sequence[RunRecord]] | None = None,
    ) -> Stage:
        runs = sorted(found.runs, key=sort_key)  # every run, in Table 1's order
        by_row: dict[str, list[RunRecord]] = {}
        for r in runs:
            by_row.setdefault(r.row, []).append(r)
        missing, cells = missing_reasons(found)
        paper_acc, paper_mse = sources.paper_table1()
        stage = cls(runs, by_row, missing, cells, AnalysisCache(options.capture), options, profile, frames_source,
                    paper_acc, paper_mse, sources.paper_headline())  # fmt: skip
        # This condition first (its runs as loaded here), then the grid's runs under the other dataset
        # conditions (condition -> runs; None: this condition alone): the conditions figure and the claims.
        here = next(iter(runs_by_condition or {}), None) or next((r.condition for r in runs), "as_recorded")
        stage.by_condition = {here: runs, **{c: v for c, v in (runs_by_condition or {}).items() if c != here}}
        return stage

    @property
    def captures(self) -> Captures:
        return self.cache.captures()

    @property
    def first(self) -> Captures:
        return self.cache.captures("first")

    @property
    def condition(self) -> str:
        """The configured dataset condition (the first of `by_condition`)."""
        return next(iter(self.by_condition))

    @property
    def e3(self) -> list[RunRecord]:
        """E3's runs with a capture: Fig. 5 and the headline numbers."""
        return [r for r in self.by_row.get("E3", []) if self.captures.get(r) is not None]

    @property
    def state(self) -> str:
        return "true final step" if self.options.state_step == "true_final" else "padded last step"


def table2_files(stage: Stage, out_dir: Any) -> dict[str, Any]:
    """Table 2 (first: Fig. 5g draws its numbers), with each run's earliest capture and the padded step beside
    every number (docs/analysis.md, "Baselines"); kept on the stage. Returns the files written."""
    step = stage.options.state_step
    entries = [(r, stage.captures.get(r)) for r in runs_for("fig5_geometry", stage.runs)]
    stage.entries = [(r, c) for r, c in entries if c is not None]
    stage.per_run = table2.per_run_table(stage.entries, step)
    stage.extra = table2.baseline_tables(
        stage.entries, [(r, stage.first.get(r)) for r, _ in stage.entries], step
    )
    stage.table, paths = table2.write_table2(
        stage.per_run, REFERENCE_DIR / "paper_table2.csv", out_dir, stage.profile, stage.options.capture, step,
        stage.cells, baselines=stage.extra,
    )  # fmt: skip
    return paths


# --- Figures 2-4 -------------------------------------------------------------------------------------
def build_fig2(stage: Stage) -> Built:
    f, options, runs, cache, missing = (
        stage.options.fraction,
        stage.options,
        stage.runs,
        stage.cache,
        stage.missing,
    )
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
        stage.by_row, stage.paper_acc, missing, pca,
        describe_runs(runs_for("fig2", runs), stage.captures, f"Fig. 2b, d, e at {pct(f)}; 2d from the first seed"),
        fraction=f, pca_frames=options.pca_frames,
    )  # fmt: skip


def build_gradcam(stage: Stage) -> Built:
    rows = SPECS["fig2c_gradcam"].rows
    data, used, note = sources.gradcam_data(
        rows, stage.by_row, stage.missing, stage.frames_source, stage.options
    )
    fig, st = fig2.gradcam_figure(data, "", describe_runs(used, None, note))
    return fig, {"fig2c": st}


def build_fig3(stage: Stage) -> Built:
    footer = describe_runs(runs_for("fig3", stage.runs), None)
    return fig3.figure3(stage.by_row, stage.paper_acc, stage.paper_mse, stage.missing, footer)


def build_fig4(stage: Stage) -> Built:
    f = stage.options.fraction
    footer = describe_runs(runs_for("fig4", stage.runs), None, f"Fig. 4c at {pct(f)}")
    return fig4.figure4(stage.by_row, stage.paper_acc, stage.missing, footer, fraction=f)


# --- Figure 5: E3 at the largest fraction with a capture, its first seed --------------------------------
def _example(stage: Stage) -> tuple[RunRecord | None, str]:
    example = example_run(stage.e3)
    note = (
        f"E3 at the largest fraction available ({pct(example.fraction)}; the paper: 100 %), seed {example.seed}"
        if example else ""
    )  # fmt: skip
    return example, note


def _example_fit(stage: Stage, method: str, layer: str) -> tuple[Any, str]:
    example, _ = _example(stage)
    e3_why = stage.missing.get("E3", "no E3 run with a hidden-state capture")
    if example is None:
        return None, e3_why
    try:
        return stage.cache.fit(example, method, layer, stage.options.state_step), e3_why
    except ValueError as err:
        return None, f"{example.label}: {err}"


def build_units(stage: Stage) -> Built:
    example, note = _example(stage)
    source = f'{example.label}, top LSTM layer (paper "layer 1"), {stage.state}' if example else ""
    unit, message = _example_fit(stage, "units", "hidden_layer2")
    return fig5.units_figure(
        unit, message, source, stage.headline_paper["number_selective_units"],
        describe_runs([example] if example else [], stage.captures, note),
    )  # fmt: skip


def build_geometry(stage: Stage) -> Built:
    example, note = _example(stage)
    source = f'{example.label}, bottom LSTM layer (paper "Layer2"), {stage.state}' if example else ""
    geom, message = _example_fit(stage, "geometry", "hidden_layer1")
    paper = {
        "adjacent": stage.headline_paper["adjacent_distance_fit_r2"],
        "ratio": stage.headline_paper["ratio_distance_fit_r2"],
    }
    return fig5.geometry_figure(
        geom, message, source, stage.table, paper,
        describe_runs([r for r, _ in stage.entries], stage.captures, f"d-f: {note}; g: every E3/E6/E9/E12 run (official jPCA)"),
    )  # fmt: skip


def build_dynamics(stage: Stage) -> Built:
    options, step = stage.options, stage.options.state_step
    fits: dict[float, Any] = {}
    base_fits: dict[float, Any] = {}
    labels: dict[float, str] = {}
    used = []
    for frac in FRACTIONS:
        at = at_fraction(stage.e3, "E3", frac)
        if not at:
            fits[frac] = f"no finished E3 runs at {pct(frac)} ({stage.cells.get(('E3', frac), 'not run')})"
            continue
        used.append(at[0])
        labels[frac] = f"{at[0].label}, {stage.state}"
        try:
            fits[frac] = stage.cache.fit(at[0], options.jpca_method, "hidden_layer2", step)
        except ValueError as err:
            fits[frac] = f"{at[0].label}: {err}"
        base_fits[frac] = untrained.jpca_or_reason(
            stage.first.get(at[0]), "hidden_layer2", options.jpca_method, step
        )
    return fig5.dynamics_figure(
        fits, labels, stage.headline_paper["phase_vs_count"], options.jpca_method,
        describe_runs(used, stage.captures, "first seed of E3 at each fraction; grey in k: its earliest capture"),
        baselines=base_fits,
    )  # fmt: skip


# --- Supplementary ------------------------------------------------------------------------------------
def any_status(runs: Sequence[RunRecord], message: str) -> PanelStatus:
    return PanelStatus("ok") if runs else PanelStatus("missing", message)


def build_setup(stage: Stage) -> Built:
    images, message = sources.setup_images(stage.options)
    fig = supplementary.setup_figure(
        images, message, f"Rendered by repro.sim.gallery (seed 0, a 5-ball episode) for profile {stage.profile}; "
        "the blue rectangle marks the workspace (an annotation, not simulated)."
    )  # fmt: skip
    return fig, {"supp_setup": PanelStatus("ok") if images else PanelStatus("missing", message)}


def build_dataset(stage: Stage) -> Built:
    from repro.data.splits import PAPER_COUNTS

    counts, source = sources.dataset_counts(stage.runs, stage.frames_source)
    fig = supplementary.dataset_figure(counts, PAPER_COUNTS, source, sources.paper_counts_note())
    return fig, {"supp_dataset": PanelStatus("ok", source) if counts else PanelStatus("missing", source)}


def build_learning_curves(stage: Stage) -> Built:
    conditions = [(row, f"{row} {pct(frac)}", group) for (row, frac), group in groups(stage.runs).items()]
    fig = supplementary.learning_curves_figure(conditions, describe_runs(stage.runs, None))
    return fig, {"supp_learning_curves": any_status(stage.runs, "no finished runs")}


def conditions_status(by_condition: Mapping[str, Sequence[RunRecord]]) -> PanelStatus:
    """ok with runs under more than one dataset condition; partial with one (the control is not run yet)."""
    every = [r for v in by_condition.values() for r in v]
    if len(by_condition) > 1 or not every:
        return any_status(every, "no finished runs")
    here = next(iter(by_condition))
    return PanelStatus(
        "partial",
        f"one dataset condition in the store ({here}); `make reproduce-table1 CONDITIONS=shuffled` adds the control",
    )


def build_conditions(stage: Stage) -> Built:
    every = [r for v in stage.by_condition.values() for r in v]
    footer = describe_runs(every, None, "conditions: " + ", ".join(stage.by_condition))
    fig = supplementary.conditions_figure(stage.by_condition, footer)
    return fig, {"supp_conditions": conditions_status(stage.by_condition)}


def build_heatmaps(stage: Stage) -> Built:
    fig = supplementary.heatmaps_figure(stage.runs, describe_runs(stage.runs, None))
    return fig, {"supp_per_number_heatmaps": any_status(stage.runs, "no finished runs")}


def jpca_grid_status(entries: Sequence[tuple[str, Any]], frac: float) -> PanelStatus:
    """ok when every run has a fit; partial / missing with each run's reason otherwise."""
    ok = [e for e in entries if not isinstance(e[1], str)]
    if ok and len(ok) == len(entries):
        return PanelStatus("ok")
    reasons = "; ".join(f"{t}: {m}" for t, m in entries if isinstance(m, str))
    return PanelStatus("partial" if ok else "missing", reasons or f"no finished embodied runs at {pct(frac)}")


def jpca_grids(stage: Stage) -> dict[str, Callable[[], Built]]:
    """File name -> builder of the supplementary jPCA grids: one per fraction with embodied runs and layer."""
    embodied = [r for r in stage.runs if r.model_kind == "embodied"]
    out: dict[str, Callable[[], Built]] = {}
    for frac in sorted({r.fraction for r in embodied}) or [stage.options.fraction]:
        for key, array in table2.PAPER_LAYERS.items():
            name = f"supp_jpca_{round(100 * frac)}pct_{key}"
            at = [r for r in embodied if math.isclose(r.fraction, frac)]
            out[name] = lambda at=at, frac=frac, key=key, array=array, name=name: _jpca_grid(
                stage, at, frac, key, array, name
            )
    return out


def _jpca_grid(
    stage: Stage, runs: Sequence[RunRecord], frac: float, key: str, array: str, name: str
) -> Built:
    options = stage.options
    entries: list[tuple[str, Any]] = []
    for run in runs:
        try:
            fit = stage.cache.fit(run, options.jpca_method, array, options.state_step)
        except ValueError as err:
            fit = str(err)
        entries.append((run.label, "no hidden-state capture" if fit is None else fit))
    fig = supplementary.jpca_grid_figure(
        entries, frac, table2.LAYER_LABELS[key], options.jpca_method, describe_runs(runs, stage.captures)
    )
    return fig, {name: jpca_grid_status(entries, frac)}


# File -> builder, in the order they are drawn (the supplementary jPCA grids follow: `jpca_grids`).
BUILDERS: dict[str, Callable[[Stage], Built]] = {
    "fig2": build_fig2,
    "fig2c_gradcam": build_gradcam,
    "fig3": build_fig3,
    "fig4": build_fig4,
    "fig5_units": build_units,
    "fig5_geometry": build_geometry,
    "fig5_dynamics": build_dynamics,
    "supp_setup": build_setup,
    "supp_dataset": build_dataset,
    "supp_learning_curves": build_learning_curves,
    "supp_conditions": build_conditions,
    "supp_per_number_heatmaps": build_heatmaps,
}
