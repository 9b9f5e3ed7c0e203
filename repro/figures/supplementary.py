"""Supplementary figures: the simulated set-up, the dataset distribution, every run's learning curve and
per-number heatmap, and jPCA trajectories per run (one file per data fraction and LSTM layer).

Paper, Supplementary Material: the platform figure and Figure 1C (photographs of the real robot; here renders
of the simulated set-up), "Dataset distribution", "Learning trajectory of all training configurations" (six
panels per row), "Heatmaps of per-number accuracy ... for all experimental settings" (embodied: viridis, teal
frame; single image: magma, purple frame) and "Per-file jPCA trajectories" (6-column grids).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from repro.aggregate import seed_stats
from repro.analysis import JPCA
from repro.experiments import CURVE, READ_ACC
from repro.figures.compute import history_frame, per_number_matrix
from repro.figures.fig5 import jpca_panel
from repro.figures.plots import per_number_heatmap
from repro.figures.style import (
    footer,
    integer_ticks,
    missing_panel,
    new_figure,
    pct,
    row_colour,
    row_label,
    suptitle,
)
from repro.readings import metric_label
from repro.tracking.reader import RunRecord
from repro.training.convergence import cell_convergence

NCOLS = 6
SPLIT_STYLE = {  # split -> (label, colour)
    "total": ("all sequences (train + val)", "#525252"),
    "train": ("train (100 %)", "#2171b5"),
    "train_50": ("train_50 (50 %)", "#6baed6"),
    "train_10": ("train_10 (10 %)", "#c6dbef"),
    "val": ("val (fixed)", "#e6550d"),
}
SETUP_VIEWS = (
    ("setup_home.png", "third person: home pose"),
    ("setup_visit3.png", "third person: visiting ball 3"),
    ("episode_contact_sheet.png", "wrist camera: one 5-ball episode"),
    ("wrist_home.png", "wrist camera: home frame (label 0)"),
    ("wrist_visit1.png", "wrist camera: visit 1 (label 1)"),
    ("wrist_visit5.png", "wrist camera: visit 5 (label 5)"),
)
TITLE_CHARS = 34  # characters per title line that fit a 2.5 in panel at 7 pt
EMBODIED_FRAME, VISION_FRAME = "#138d90", "#7b2d8e"  # the paper's teal / purple panel borders


def _row_about(row: str) -> str:
    """The catalogue label of ``row`` without its name: "embodied, random init, shuffled joints"."""
    return row_label(row).split(" (", 1)[1][:-1]


def _accuracy_axes(ax: Axes) -> None:
    """An accuracy-over-epochs panel's axes: 0-102 %, integer epoch ticks, 7-pt labels."""
    ax.set_ylim(0, 102)
    integer_ticks(ax)
    ax.set_xlabel("epoch", fontsize=7)
    ax.set_ylabel("accuracy (%)", fontsize=7)


def grid_axes(fig: Figure, n: int, ncols: int = NCOLS, **kwargs: Any) -> list[Axes]:
    """``n`` axes in rows of ``ncols`` (fewer columns when n is smaller); unused slots are hidden."""
    ncols = max(1, min(ncols, n))
    nrows = max(1, math.ceil(n / ncols))
    axes = fig.subplots(nrows, ncols, squeeze=False, **kwargs).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return list(axes[:n])


def grid_height(n: int, per_row_in: float, ncols: int = NCOLS, extra_in: float = 1.3) -> float:
    return extra_in + per_row_in * max(1, math.ceil(n / ncols))


def grid_width(n: int, per_col_in: float = 2.5, ncols: int = NCOLS, min_in: float = 9.0) -> float:
    """Figure width for ``n`` panels in rows of up to ``ncols`` (wide enough for the suptitle)."""
    return max(min_in, 0.6 + per_col_in * max(1, min(ncols, n)))


def setup_figure(images: Mapping[str, np.ndarray] | None, message: str, footer_text: str) -> Figure:
    """Renders of the simulated set-up in place of the photographs of Fig. 1C and the platform figure."""
    fig = new_figure(13.0, 7.5, footer_lines=2)
    suptitle(
        fig,
        "Simulated set-up (MuJoCo, dm_control): Franka Panda with a wrist camera counting coloured balls "
        "(in place of the photographs of Fig. 1C and Supplementary platform figure)",
        fontsize=10,
    )
    axes = fig.subplots(2, 3)
    for ax, (name, title) in zip(axes.ravel(), SETUP_VIEWS, strict=True):
        if images is None or name not in images:
            missing_panel(ax, message or f"{name} not rendered", title=title)
            continue
        ax.imshow(images[name])
        ax.set_title(title)
        ax.set_xticks([])
        ax.set_yticks([])
    footer(fig, footer_text)
    return fig


def dataset_figure(
    split_counts: Mapping[str, Mapping[int, int]] | None,
    paper_counts: Mapping[int, int],
    source: str,
    footer_text: str,
) -> Figure:
    """Sequences per numerosity in each split (grouped bars), the paper's totals as black ticks."""
    fig = new_figure(9.5, 5.0, footer_lines=2)
    ax = fig.add_subplot(1, 1, 1)
    suptitle(fig, "Dataset distribution: sequences per numerosity in each split", fontsize=10)
    if not split_counts:
        missing_panel(ax, source)
        footer(fig, footer_text)
        return fig
    counts = sorted({int(n) for c in split_counts.values() for n in c})
    splits = [s for s in SPLIT_STYLE if s in split_counts]
    width = 0.82 / len(splits)
    for i, split in enumerate(splits):
        label, colour = SPLIT_STYLE[split]
        xs = np.array(counts) + (i - (len(splits) - 1) / 2) * width
        ys = [split_counts[split].get(n, 0) for n in counts]
        ax.bar(xs, ys, width * 0.95, color=colour, label=f"{label}: {sum(ys)}")
    px = [n for n in counts if n in paper_counts]
    ours_total = sum(split_counts.get("total", {}).values())
    paper_total = sum(paper_counts.values())
    scale = 1.0
    label = f"paper, all sequences: {paper_total}"
    if ours_total and abs(ours_total - paper_total) > 0.1 * paper_total:  # another size: compare the shapes
        scale = ours_total / paper_total
        label = f"paper's distribution ({paper_total} sequences) scaled to {ours_total}"
    ax.plot(px, [scale * paper_counts[n] for n in px], "_", color="black", ms=20, mew=2, label=label)
    ax.set_xticks(counts)
    ax.set_xlabel("numerosity (balls per sequence)")
    ax.set_ylabel("sequences")
    ax.legend()
    ax.set_title(f"source: {source}", fontsize=7.5)
    footer(fig, footer_text)
    return fig


def learning_curves_figure(
    conditions: Sequence[tuple[str, str, Sequence[RunRecord]]],
    footer_text: str,
    metric: str = CURVE,
) -> Figure:
    """One small panel per condition (row, fraction), six per row: every seed (thin) and their mean (thick)."""
    n = max(1, len(conditions))
    fig = new_figure(grid_width(n, 2.5), grid_height(n, 2.1), footer_lines=2)
    suptitle(
        fig,
        f"Learning trajectories of all trained configurations: validation accuracy ({metric_label(metric)}) per "
        "epoch (blue = embodied, red = vision-only; thin = seeds, thick = mean)",
        fontsize=10,
    )
    axes = grid_axes(fig, n, sharey=True)
    if not conditions:
        missing_panel(axes[0], "no finished runs")
    for ax, (row, title, runs) in zip(axes, conditions, strict=False):
        table = history_frame(runs, metric, 100.0)
        colour = row_colour(row)
        for col in table.columns:
            ax.plot(table.index, table[col], color=colour, lw=0.7, alpha=0.5)
        if not table.empty:
            ax.plot(table.index, table.mean(axis=1), color=colour, lw=1.8)
        mark, _, n_ok = cell_convergence(runs)  # a seed not converged: marked (the footer names it)
        converged = f", {n_ok}/{len(runs)} converged{mark}" if mark else ""
        # the row's description wrapped to the panel's width (E4/E5's one-line titles ran into their neighbours')
        about = textwrap.fill(f"{_row_about(row)}, n={len(runs)}{converged}", TITLE_CHARS)
        ax.set_title(f"{title}{mark}\n{about}", fontsize=7)
        _accuracy_axes(ax)
    footer(fig, footer_text)
    return fig


def heatmaps_figure(runs: Sequence[RunRecord], footer_text: str) -> Figure:
    """Per-number accuracy over epochs of every run (six per row): embodied in viridis with a teal frame,
    vision-only in magma with a purple frame, as the paper's supplementary heatmaps."""
    n = max(1, len(runs))
    fig = new_figure(grid_width(n, 2.5) + 1.2, grid_height(n, 2.2), footer_lines=2)
    suptitle(
        fig,
        "Per-number validation accuracy over epochs for every run (rows = numerosity 1-10; embodied: viridis, "
        "teal frame; vision-only: magma, purple frame; grey = count absent from validation)",
        fontsize=10,
    )
    axes = grid_axes(fig, n)
    if not runs:
        missing_panel(axes[0], "no finished runs")
    images: dict[str, Any] = {}
    for ax, run in zip(axes, runs, strict=False):
        embodied = run.model_kind == "embodied"
        epochs, acc = per_number_matrix([run])
        image = per_number_heatmap(
            ax, epochs, acc, f"{run.label}\n{_row_about(run.row)}",
            cmap="viridis" if embodied else "magma",
        )  # fmt: skip
        if image is not None:
            images["embodied" if embodied else "vision"] = image
        for spine in ax.spines.values():
            spine.set_visible(True)
            spine.set_color(EMBODIED_FRAME if embodied else VISION_FRAME)
            spine.set_linewidth(2)
        ax.tick_params(labelsize=6)
        ax.set_ylabel("numerosity", fontsize=7)
        ax.set_xlabel("epoch", fontsize=7)
    for name, im in images.items():
        fig.colorbar(im, ax=axes, label=f"accuracy ({name})", shrink=0.6, pad=0.01)
    footer(fig, footer_text)
    return fig


def jpca_grid_figure(
    entries: Sequence[tuple[str, JPCA | str]],
    fraction: float,
    layer_label: str,
    method: str,
    footer_text: str,
) -> Figure:
    """jPCA trajectories of every run at one data fraction and layer, six per row (``entries``: title and the
    fitted JPCA or why there is none)."""
    n = max(1, len(entries))
    fig = new_figure(grid_width(n, 2.6), grid_height(n, 2.6), footer_lines=2)
    suptitle(
        fig,
        f"jPCA trajectories per run, {pct(fraction)} data, {layer_label} ({method} jPCA; class-mean trajectories "
        "per count, solid to the final real step, faint over padded repeats)",
        fontsize=10,
    )
    axes = grid_axes(fig, n)
    if not entries:
        missing_panel(axes[0], f"no finished embodied runs at {pct(fraction)}")
    for i, (ax, (title, fit)) in enumerate(zip(axes, entries, strict=False)):
        if isinstance(fit, str):
            missing_panel(ax, fit, title=title)
            continue
        jpca_panel(ax, fit.projections_, fit.ball_count_.astype(int), fit.terminal_step_, legend=i == 0)
        ax.set_title(
            f"{title}\nR²={fit.r2_full_:.2f}, quality={fit.rotation_quality_:.2f}, "
            f"ω={fit.rotation_frequency_rad_per_step_:.2f}",
            fontsize=7,
        )
        ax.tick_params(labelsize=6)
    footer(fig, footer_text)
    return fig


CONDITION_STYLES = ("-", "--", ":", "-.")  # the configured condition first (solid), then the others


def conditions_figure(
    by_condition: Mapping[str, Sequence[RunRecord]],
    footer_text: str,
    metric: str = CURVE,
    best_metric: str = READ_ACC,
) -> Figure:
    """The dataset conditions side by side: one panel per (row, fraction) that has runs under any condition,
    each condition's mean validation accuracy over epochs (solid = the first condition given, the configured
    one), the seeds' range shaded, and in the legend its best-checkpoint accuracy, mean (std) over seeds, n and
    the convergence mark."""
    from repro.experiments import row_index

    conditions = list(by_condition)
    cells = sorted(
        {(r.row, float(r.fraction)) for runs in by_condition.values() for r in runs},
        key=lambda c: (row_index(c[0]), c[1]),
    )
    n = max(1, len(cells))
    fig = new_figure(grid_width(n, 3.0, ncols=4), grid_height(n, 2.6, ncols=4), footer_lines=2)
    suptitle(
        fig,
        f"The dataset conditions side by side: validation accuracy ({metric_label(metric)}) per epoch, mean over seeds "
        "(range shaded); " + ", ".join(f"{c} {s}" for c, s in zip(conditions, ("solid", "dashed", "dotted", "dash-dot"), strict=False)),
        fontsize=10,
    )  # fmt: skip
    axes = grid_axes(fig, n, ncols=4, sharey=True)
    if not cells:
        missing_panel(axes[0], "no finished runs")
    for ax, (row, frac) in zip(axes, cells, strict=False):
        colour = row_colour(row)
        for condition, style in zip(conditions, CONDITION_STYLES, strict=False):
            runs = [r for r in by_condition[condition] if r.row == row and math.isclose(r.fraction, frac)]
            table = history_frame(runs, metric, 100.0)
            if table.empty:
                continue
            best = np.array([100 * r.best[best_metric] for r in runs if best_metric in r.best], dtype=float)
            mark, _, _ = cell_convergence(runs)
            label = f"{condition}: {seed_stats(best).text(1)}{mark}" if best.size else condition
            ax.plot(table.index, table.mean(axis=1), color=colour, ls=style, lw=1.6, label=label)
            if table.shape[1] > 1:
                ax.fill_between(
                    table.index, table.min(axis=1), table.max(axis=1), color=colour, alpha=0.12, lw=0
                )
        ax.set_title(f"{row} {pct(frac)}\n{textwrap.fill(_row_about(row), 42)}", fontsize=7)
        ax.legend(fontsize=6, loc="lower right", frameon=False, title="best checkpoint (%)", title_fontsize=6)
        _accuracy_axes(ax)
    footer(fig, footer_text)
    return fig
