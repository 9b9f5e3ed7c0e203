"""Figure 3: intact vs shuffled visuomotor correspondence (accuracy, joint MSE, learning curves).

Paper, Results "Motor signals function as structural priors rather than information sources", Figure 3 b-d
(a is a schematic and is not regenerated). Intact E3 (random init) and E9 (pretrained) against shuffled E6
and E12; shuffled bars are hatched, shuffled curves dashed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from matplotlib.figure import Figure

from repro.experiments import MSE, rows_in
from repro.experiments import READ_ACC as ACC
from repro.experiments import row as catalogue_row
from repro.figures.plots import accuracy_bars, coverage_status, learning_curves
from repro.figures.style import PanelStatus, footer, missing_panel, new_figure, pct, suptitle
from repro.reference import FRACTIONS
from repro.tracking.reader import RunRecord

ROWS = rows_in("fig3")
SHUFFLED = {r: "////" for r in ROWS if catalogue_row(r).joint_shuffle}
DASHED = {r: "--" for r in ROWS if catalogue_row(r).joint_shuffle}


def figure3(
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    paper_acc: Mapping[tuple[str, float], float],
    paper_mse: Mapping[tuple[str, float], float],
    missing: Mapping[str, str],
    footer_text: str,
    fractions: Sequence[float] = FRACTIONS,
) -> tuple[Figure, dict[str, PanelStatus]]:
    fig = new_figure(12.0, 8.0, footer_lines=3)
    suptitle(
        fig, "Figure 3 (reproduced): intact (solid) vs shuffled (hatched / dashed) joint signals", fontsize=11
    )
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.1, 1.0])
    ax_b, ax_c = top.subplots(1, 2)
    status: dict[str, PanelStatus] = {}
    for key, ax, metric, scale, paper, ylabel, ylim, title in (
        ("fig3b", ax_b, ACC, 100.0, paper_acc, "validation accuracy (%)", (0, 105), "b  counting accuracy"),
        ("fig3c", ax_c, MSE, 1.0, paper_mse, "joint MSE (×10²)", None, "c  next-step joint MSE"),
    ):
        status[key] = coverage_status(ROWS, runs_by_row, missing)
        if status[key].status == "missing":
            missing_panel(ax, status[key].message)
        else:
            accuracy_bars(
                ax, runs_by_row, ROWS, paper, missing, metric=metric, scale=scale, fractions=fractions,
                ylabel=ylabel, hatches=SHUFFLED, ylim=ylim,
            )  # fmt: skip
            if ylim is None:
                ax.set_ylim(bottom=0)
        ax.set_title(f"{title} (best checkpoint; mean ± std over seeds)", loc="left")

    axes_d = bottom.subplots(1, len(fractions), sharey=True)
    suptitle(
        bottom, "d  learning curves: intact (solid) vs shuffled (dashed), mean ± std over seeds", x=0.01, ha="left",
        fontsize=9.5,
    )  # fmt: skip
    absent, empty = [], 0
    for ax, f in zip(axes_d, fractions, strict=True):
        at = {row: [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, f)] for row in ROWS}
        drawn = learning_curves(ax, at, ROWS, linestyles=DASHED, legend=True) if any(at.values()) else []
        if not drawn:
            missing_panel(ax, f"no finished E3/E6/E9/E12 runs at {pct(f)}")
            empty += 1
        absent += [f"{row} {pct(f)}" for row in ROWS if row not in drawn]
        ax.set_title(f"{pct(f)} training data", fontsize=9)
    status["fig3d"] = PanelStatus(
        "ok" if not absent else ("missing" if empty == len(fractions) else "partial"),
        ("no finished runs: " + ", ".join(absent)) if absent else "",
    )
    footer(fig, footer_text)
    return fig, status
