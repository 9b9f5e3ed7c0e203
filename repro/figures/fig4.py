"""Figure 4: curriculum (easy-to-hard, hard-to-easy, random) accuracy and per-number acquisition heatmaps.

Paper, Results "Learning trajectory mirrors human numerical development", Figure 4 b-c (a is a schematic).
b: accuracy by curriculum and data fraction, pretrained (E7, E8, E9; left) and randomly initialised (E1, E2,
E3; right). c: per-number validation accuracy over epochs (y = numerosity 1..10, small numbers at the top, x =
epoch, viridis) for each curriculum and pretraining condition at 10 % data, mean over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from matplotlib.figure import Figure

from repro.experiments import row as catalogue_row
from repro.experiments import rows_in
from repro.figures.compute import per_number_matrix
from repro.figures.plots import accuracy_bars, coverage_status, per_number_heatmap
from repro.figures.style import (
    PanelStatus,
    footer,
    missing_panel,
    new_figure,
    pct,
    row_label,
    suptitle,
)
from repro.tracking.reader import RunRecord

# Each in the catalogue's order: easy->hard, hard->easy, random
PRETRAINED = tuple(r for r in rows_in("fig4") if catalogue_row(r).pretrained)
RANDOM_INIT = tuple(r for r in rows_in("fig4") if not catalogue_row(r).pretrained)


def figure4(
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    paper_acc: Mapping[tuple[str, float], float],
    missing: Mapping[str, str],
    footer_text: str,
    fraction: float = 0.1,
) -> tuple[Figure, dict[str, PanelStatus]]:
    fig = new_figure(12.5, 9.0, footer_lines=3)
    suptitle(fig, "Figure 4 (reproduced): curriculum order (embodied models)", fontsize=11)
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.25])
    axes_b = top.subplots(1, 2)
    status: dict[str, PanelStatus] = {}
    parts = []
    for ax, rows, name in zip(axes_b, (PRETRAINED, RANDOM_INIT), ("pretrained", "random init"), strict=True):
        st = coverage_status(rows, runs_by_row, missing)
        parts.append(st)
        if st.status == "missing":
            missing_panel(ax, st.message)
        else:
            accuracy_bars(ax, runs_by_row, rows, paper_acc, missing)
        ax.set_title(f"b  {name}: accuracy by curriculum (mean ± std over seeds)", loc="left")
    status["fig4b"] = _merge(parts)

    axes_c = bottom.subplots(2, 3)
    suptitle(
        bottom, f"c  per-number accuracy over epochs at {pct(fraction)} data (mean over seeds; grey = count absent "
        "from validation)",
        x=0.01, ha="left", fontsize=9.5,
    )  # fmt: skip
    image, absent = None, []
    for i, rows in enumerate((RANDOM_INIT, PRETRAINED)):
        for j, row in enumerate(rows):
            ax = axes_c[i, j]
            runs = [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, fraction)]
            if not runs:
                why = missing.get(row, f"no finished {row} runs at {pct(fraction)}")
                missing_panel(ax, why, title=row_label(row))
                absent.append(f"{row}: {why}")
                continue
            epochs, acc = per_number_matrix(runs)
            image = per_number_heatmap(ax, epochs, acc, f"{row_label(row)}, n={len(runs)}") or image
    if image is not None:
        bottom.colorbar(image, ax=axes_c, label="accuracy", shrink=0.8)
    status["fig4c"] = PanelStatus(
        "ok" if not absent else ("missing" if len(absent) == 6 else "partial"), "; ".join(absent)
    )
    footer(fig, footer_text)
    return fig, status


def _merge(parts: Sequence[PanelStatus]) -> PanelStatus:
    states = {p.status for p in parts}
    if states == {"ok"}:
        return PanelStatus("ok")
    if states == {"missing"}:
        return PanelStatus("missing", "; ".join(p.message for p in parts))
    return PanelStatus("partial", "; ".join(p.message for p in parts if p.message))
