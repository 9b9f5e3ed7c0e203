"""Panels shared by several figures: accuracy bars, mean +- std learning curves and per-number heatmaps
(Fig. 2-4 and the supplementary figures), and the coverage status of a panel's rows.

Drawing only: they take runs and computed arrays (`repro.figures.compute`) and an Axes; their only arithmetic
is means and stds over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes

from repro.aggregate import seed_stats, seed_values
from repro.experiments import CURVE
from repro.experiments import READ_ACC as ACC
from repro.figures.compute import COUNTS, history_frame
from repro.figures.style import (
    PAPER_MARKER,
    PanelStatus,
    integer_ticks,
    pct,
    row_colour,
    row_label,
)
from repro.reference import FRACTIONS
from repro.tracking.reader import RunRecord
from repro.training.convergence import cell_convergence

ABSENT_GREY = "#d9d9d9"  # a count absent from the validation set


def accuracy_bars(
    ax: Axes,
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    rows: Sequence[str],
    paper: Mapping[tuple[str, float], float] | None = None,
    missing: Mapping[str, str] | None = None,
    metric: str = ACC,
    scale: float = 100.0,
    fractions: Sequence[float] = FRACTIONS,
    ylabel: str = "validation accuracy (%)",
    hatches: Mapping[str, str] | None = None,
    ylim: tuple[float, float] | None = (0, 105),
    legend: bool = True,
) -> None:
    """Grouped bars: one group per data fraction, one bar per row; height = mean over seeds, error bar = std
    over seeds (ddof 1, none for a single seed); the paper's value as a black tick; absent cells say so."""
    n = len(rows)
    width = 0.8 / max(n, 1)
    paper = paper or {}
    missing = missing or {}
    hatches = hatches or {}
    shown_paper = False
    labelled: set[str] = set()
    for i, row in enumerate(rows):
        for j, f in enumerate(fractions):
            x = j + (i - (n - 1) / 2) * width
            vals = seed_values(
                [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, f)], metric, scale
            )
            if vals.size:
                stats = seed_stats(vals)
                ax.bar(
                    x, stats.mean, width * 0.92, yerr=None if math.isnan(stats.std) else stats.std, capsize=2,
                    color=row_colour(row), edgecolor="white" if row not in hatches else "black",
                    hatch=hatches.get(row), linewidth=0.6, label=None if row in labelled else row_label(row),
                )  # fmt: skip
                labelled.add(row)
                mark, _, _ = cell_convergence(
                    [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, f)]
                )
                if mark:  # a seed has not converged: the bar is not a result (the footer names it)
                    ax.text(
                        x, stats.mean + np.nan_to_num(stats.std), mark, ha="center", va="bottom", fontsize=8,
                        color="#b00000",
                    )  # fmt: skip
            else:
                ax.text(x, 1, "not run", rotation=90, ha="center", va="bottom", fontsize=6, color="#888888")
            p = paper.get((row, float(f)))
            if p is not None and not math.isnan(p):
                ax.plot(x, p, **PAPER_MARKER, label="paper" if not shown_paper else None)
                shown_paper = True
    ax.set_xticks(range(len(fractions)), [pct(f) for f in fractions])
    ax.set_xlabel("training data")
    ax.set_ylabel(ylabel)
    if ylim:
        ax.set_ylim(*ylim)
    if legend:
        from matplotlib.patches import Patch

        handles, labels = ax.get_legend_handles_labels()
        for row in rows:
            if row in missing and row not in labelled:  # rows without runs say why, in the legend
                handles.append(Patch(facecolor="none", edgecolor="#aaaaaa", linestyle="--"))
                labels.append(missing[row])
        ax.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, fontsize=6.5)


def learning_curves(
    ax: Axes,
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    rows: Sequence[str],
    metric: str = CURVE,
    scale: float = 100.0,
    linestyles: Mapping[str, str] | None = None,
    ylabel: str = "validation accuracy (%)",
    legend: bool = True,
    missing: Mapping[str, str] | None = None,
) -> list[str]:
    """Mean over seeds of a per-epoch metric with a +- std band (Fig. 2b, 3d); rows in ``missing`` without runs
    get a legend line saying why. Returns the rows drawn."""
    drawn = []
    linestyles = linestyles or {}
    for row in rows:
        table = history_frame(runs_by_row.get(row, []), metric, scale)
        if table.empty:
            continue
        mean, sd = table.mean(axis=1), table.std(axis=1, ddof=1)
        colour = row_colour(row)
        ax.plot(
            mean.index, mean.values, color=colour, ls=linestyles.get(row, "-"), lw=1.6,
            label=f"{row_label(row)}, n={table.shape[1]}",
        )  # fmt: skip
        if table.shape[1] > 1:
            ax.fill_between(mean.index, mean - sd, mean + sd, color=colour, alpha=0.18, lw=0)
        drawn.append(row)
    ax.set_xlabel("epoch")
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 102)
    integer_ticks(ax)
    for row in rows:
        if missing and row in missing and row not in drawn:
            ax.plot([], [], color="#aaaaaa", ls=":", label=missing[row])
    if legend and ax.get_legend_handles_labels()[1]:
        ax.legend(loc="upper left", fontsize=6.5)
    return drawn


def coverage_status(
    rows: Sequence[str],
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    missing: Mapping[str, str],
    fractions: Sequence[float] | None = None,
) -> PanelStatus:
    """Status "ok" when every row has runs (at ``fractions`` if given), "partial" / "missing" otherwise, with
    the reasons of the rows that have none."""

    def has(row: str) -> bool:
        runs = runs_by_row.get(row, [])
        if fractions is None:
            return bool(runs)
        return any(math.isclose(r.fraction, f) for r in runs for f in fractions)

    absent = [row for row in rows if not has(row)]
    if not absent:
        return PanelStatus("ok")
    where = f" at {', '.join(pct(f) for f in fractions)}" if fractions else ""
    message = "; ".join(f"{row}: {missing.get(row, f'no finished {row} runs{where}')}" for row in absent)
    return PanelStatus("missing" if len(absent) == len(rows) else "partial", message)


def per_number_heatmap(
    ax: Axes,
    epochs: np.ndarray,
    accuracy: np.ndarray,
    title: str,
    cmap: str = "viridis",
    counts: Sequence[int] = COUNTS,
    colorbar: bool = False,
) -> Any:
    """Heatmap of per-number accuracy (rows = numerosity, 1 at the top; columns = the validated epochs; 0..1),
    drawn with `seaborn.heatmap`; counts with no validation sequence (NaN) in grey. Returns the mesh (for a
    shared colour bar), None when there is no validated epoch."""
    import seaborn as sns

    ax.set_title(title, fontsize=8)
    ax.set_ylabel("numerosity")
    ax.set_xlabel("epoch")
    if not epochs.size:
        ax.text(0.5, 0.5, "no validated epoch", ha="center", va="center", transform=ax.transAxes, fontsize=7)
        return None
    frame = pd.DataFrame(accuracy, index=[str(c) for c in counts], columns=[int(e) for e in epochs])
    ax.set_facecolor(ABSENT_GREY)  # seaborn leaves NaN cells empty: the axes show through in grey
    sns.heatmap(frame, ax=ax, cmap=cmap, vmin=0, vmax=1, cbar=colorbar, cbar_kws={"label": "accuracy"},
                xticklabels="auto", yticklabels=True)  # fmt: skip
    ax.set_ylabel("numerosity")
    ax.set_xlabel("epoch")
    ax.tick_params(axis="y", rotation=0)
    ax.tick_params(axis="x", rotation=0)
    return ax.collections[0]
