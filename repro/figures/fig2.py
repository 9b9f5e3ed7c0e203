"""Figure 2: embodied vs vision-only learning (accuracy, learning curves, Grad-CAM, visual PCA, per-number curves).

Paper, Results "Embodied learning enhances counting performance and data efficiency", Figure 2 a-e.
Drawing only: the visual PCA and the Grad-CAM maps come computed (`repro.figures.compute`: `visual_pca`,
`compute_gradcam`); the bars and learning curves are the shared panels of `repro.figures.plots`. The panel
functions (`gradcam_grid`, `visual_pca_panel`, `per_number_curves`) draw what they are given, with means over
seeds as their only arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from repro.analysis import VisualFeaturePCA
from repro.experiments import READ_ACC as ACC  # noqa: F401 - Table 1's metric keys, one definition
from repro.experiments import is_embodied, rows_in
from repro.figures.compute import GradCAMData, per_number_long
from repro.figures.figure_map import SPECS
from repro.figures.plots import accuracy_bars, coverage_status, learning_curves
from repro.figures.style import (
    COUNT_CMAP,
    PanelStatus,
    count_colours,
    footer,
    integer_ticks,
    missing_panel,
    new_figure,
    pct,
    row_label,
    shades,
    suptitle,
)
from repro.tracking.reader import RunRecord


def percent(share: float) -> str:
    """A variance share as a label: whole percent, one decimal (or "<0.1%") below 1 %."""
    if share >= 0.01:
        return f"{100 * share:.0f}%"
    return f"{100 * share:.1f}%" if share >= 0.001 else "<0.1%"


# --- panels -----------------------------------------------------------------------------------------


def gradcam_grid(fig: Figure | SubFigure, data: GradCAMData) -> None:
    """Rows: the frame, then one row per model; columns: per count, conv1 / conv3 / conv5 overlays (Fig. 2c)."""
    ncol = len(data.counts) * len(data.layers)
    nrow = 1 + len(data.models)
    gs = fig.add_gridspec(nrow, ncol, hspace=0.08, wspace=0.04)
    nl = len(data.layers)
    for c, n in enumerate(data.counts):
        ax = fig.add_subplot(gs[0, c * nl : (c + 1) * nl])
        frame = data.frames.get(n)
        if frame is None:
            missing_panel(ax, data.frame_message or f"no validation sequence with {n} balls")
        else:
            ax.imshow(frame)
            ax.set_xticks([])
            ax.set_yticks([])
            for s in ax.spines.values():
                s.set_visible(False)
        ax.set_title(
            f"{n} ball{'s' if n > 1 else ''}: final frame\n{data.sample_ids.get(n, '')}", fontsize=7.5
        )
    for r, model in enumerate(data.models, start=1):
        if model.message:
            ax = fig.add_subplot(gs[r, :])
            missing_panel(ax, f"{model.label}: {model.message}")
            continue
        for c, n in enumerate(data.counts):
            for k, layer in enumerate(data.layers):
                ax = fig.add_subplot(gs[r, c * nl + k])
                img = model.overlays.get((n, layer))
                if img is None:
                    missing_panel(ax, "no sequence")
                else:
                    ax.imshow(img)
                    ax.set_xticks([])
                    ax.set_yticks([])
                    for s in ax.spines.values():
                        s.set_visible(False)
                if r == 1 or data.models[r - 2].message:
                    ax.set_title(layer, fontsize=7.5)
                if k == 0 and n in model.predictions:
                    ax.text(
                        0.03, 0.97, f"pred {model.predictions[n]}", transform=ax.transAxes, fontsize=6,
                        color="white", va="top", bbox={"facecolor": "black", "alpha": 0.5, "pad": 1, "lw": 0},
                    )  # fmt: skip
                if c == 0 and k == 0:
                    ax.set_ylabel(model.label, fontsize=7, rotation=0, ha="right", va="center", labelpad=4)


def visual_pca_panel(
    ax: Axes, pca: VisualFeaturePCA, labels: np.ndarray, title: str, counts_range: tuple[int, int] = (1, 10)
) -> Any:
    """Scatter of the first two PCs (``pca.embedding_``) coloured by each frame's numerosity ``labels``
    (purple -> yellow), the class means joined in count order; returns the scatter (for a colour bar)."""
    emb = pca.embedding_
    sc = ax.scatter(
        emb[:, 0], emb[:, 1], c=labels, cmap=COUNT_CMAP, vmin=counts_range[0], vmax=counts_range[1], s=9,
        alpha=0.7, linewidths=0,
    )  # fmt: skip
    ax.plot(pca.class_means_[:, 0], pca.class_means_[:, 1], "-", color="#333333", lw=0.8, zorder=3)
    ax.scatter(
        pca.class_means_[:, 0], pca.class_means_[:, 1], c=count_colours(pca.counts_), s=40,
        edgecolors="black", linewidths=0.8, zorder=4,
    )  # fmt: skip
    for n, (x, y) in zip(pca.counts_, pca.class_means_, strict=True):
        ax.annotate(str(n), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6.5, zorder=5)
    evr = pca.explained_variance_ratio_
    ax.set_xlabel(f"PC1 ({percent(evr[0])} var.)")
    ax.set_ylabel(f"PC2 ({percent(evr[1])} var.)")
    ax.set_title(title, fontsize=8)
    return sc


def per_number_curves(
    ax: Axes, runs: Sequence[RunRecord], family: str, title: str, counts: Sequence[int] = range(1, 11)
) -> int:
    """Per-number validation accuracy over epochs, mean over seeds (`seaborn.lineplot`, no band), one line per
    numerosity in blue (embodied) or red (vision-only) shades, light = 1 to dark = 10 (Fig. 2e). Returns the
    lines drawn."""
    import seaborn as sns

    colours = shades(family, 10)
    long = per_number_long(runs, counts, 100.0)
    drawn = int(long["count"].nunique()) if not long.empty else 0
    if drawn:
        sns.lineplot(
            data=long, x="epoch", y="accuracy", hue="count", palette={n: colours[n - 1] for n in counts},
            estimator="mean", errorbar=None, lw=1.3, ax=ax, legend="full",
        )  # fmt: skip
        sns.move_legend(ax, "center right", title="count", ncol=2, fontsize=6, title_fontsize=6.5)
    ax.set_xlabel("epoch")
    ax.set_ylabel("accuracy per numerosity (%)")
    ax.yaxis.label.set_visible(True)  # seaborn hides it where a shared axis hides the tick labels
    ax.set_ylim(-2, 102)
    ax.set_title(title, fontsize=8.5)
    integer_ticks(ax)
    return drawn


# --- status and composition --------------------------------------------------------------------------


def figure2(
    runs_by_row: Mapping[str, Sequence[RunRecord]],
    paper_acc: Mapping[tuple[str, float], float],
    missing: Mapping[str, str],
    pca: Mapping[str, tuple[VisualFeaturePCA, np.ndarray] | str],
    footer_text: str,
    fraction: float = 0.1,
    pca_frames: str = "final",
) -> tuple[Figure, dict[str, PanelStatus]]:
    """Fig. 2 a, b, d, e (c, Grad-CAM, is its own file: `gradcam_figure`)."""
    rows_ev = SPECS["fig2"].rows  # embodied first, then vision-only
    at = {row: [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, fraction)] for row in rows_ev}
    status: dict[str, PanelStatus] = {}
    fig = new_figure(13.5, 11.0, footer_lines=3)
    suptitle(
        fig,
        "Figure 2 (reproduced): embodied (blue) vs vision-only single-image (red) models, with and without "
        "ImageNet pretraining",
        fontsize=11,
    )
    top, mid, bottom = fig.subfigures(3, 1, height_ratios=[1.0, 0.95, 0.95])
    ax_a, ax_b = top.subplots(1, 2, width_ratios=[1.0, 1.15])
    status["fig2a"] = coverage_status(rows_ev, runs_by_row, missing)
    if status["fig2a"].status == "missing":
        missing_panel(ax_a, status["fig2a"].message)
    else:
        accuracy_bars(ax_a, runs_by_row, rows_ev, paper_acc, missing)
    ax_a.set_title("a  accuracy at the best checkpoint by training data (mean ± std over seeds)", loc="left")

    status["fig2b"] = coverage_status(rows_ev, at, missing, [fraction])
    if status["fig2b"].status == "missing":
        missing_panel(ax_b, status["fig2b"].message)
    else:
        learning_curves(ax_b, at, rows_ev, missing=missing)
    ax_b.set_title(f"b  learning curves at {pct(fraction)} data (mean ± std over seeds)", loc="left")

    axes_d = mid.subplots(1, 4)
    frames_text = (
        "final real frame of each validation sequence" if pca_frames == "final" else "every captured frame"
    )
    suptitle(
        mid, f"d  PCA of visual-encoder features ({frames_text}, {pct(fraction)} data), coloured by numerosity; large "
        "dots = class means\n    ρ = ordinality |Spearman(count, PC1 of the class means)|, lin = end-to-end "
        "distance / path length of the class-mean curve (1 = a straight number line)",
        fontsize=8.5, x=0.01, ha="left",
    )  # fmt: skip
    scatter = None
    absent = []
    for ax, row in zip(axes_d, rows_ev, strict=True):
        item = pca.get(row, f"no finished {row} runs at {pct(fraction)}")
        if isinstance(item, str):
            missing_panel(ax, item, title=row_label(row))
            absent.append(f"{row}: {item}")
            continue
        result, labels = item
        scatter = visual_pca_panel(
            ax, result, labels,
            f"{row_label(row)}\nρ = {result.ordinality_rho_:.2f}, lin = {result.linearity_index_:.2f}, "
            f"n = {labels.size} frames",
        )  # fmt: skip
    if scatter is not None:
        mid.colorbar(scatter, ax=list(axes_d), label="numerosity", shrink=0.9, ticks=range(1, 11))
    status["fig2d"] = PanelStatus(
        "ok" if not absent else ("missing" if len(absent) == len(rows_ev) else "partial"), "; ".join(absent)
    )

    axes_e = bottom.subplots(1, 4, sharey=True)
    suptitle(
        bottom, f"e  per-number validation accuracy over epochs at {pct(fraction)} data (mean over seeds; "
        "light = 1, dark = 10)",
        fontsize=8.5, x=0.01, ha="left",
    )  # fmt: skip
    absent = []
    for ax, row in zip(axes_e, rows_in("fig2"), strict=True):
        family = "embodied" if is_embodied(row) else "vision"
        if not at[row]:
            why = missing.get(row, f"no finished {row} runs at {pct(fraction)}")
            missing_panel(ax, why, title=row_label(row))
            absent.append(f"{row}: {why}")
            continue
        per_number_curves(ax, at[row], family, f"{row_label(row)}, n={len(at[row])}")
    status["fig2e"] = PanelStatus(
        "ok" if not absent else ("missing" if len(absent) == 4 else "partial"), "; ".join(absent)
    )
    footer(fig, footer_text)
    return fig, status


def gradcam_figure(data: GradCAMData | None, message: str, footer_text: str) -> tuple[Figure, PanelStatus]:
    """Fig. 2c as its own file: frames and Grad-CAM overlays per model, count and conv layer."""
    n_models = len(data.models) if data else 1
    fig = new_figure(15.0, 2.0 + 1.35 * (1 + n_models), footer_lines=2)
    suptitle(
        fig,
        "Figure 2c (reproduced): Grad-CAM at the final real frame of one validation sequence per count "
        "(conv1, conv3, conv5; red = high attention), target = the model's predicted count",
        fontsize=10,
    )
    if data is None:
        missing_panel(fig.add_subplot(1, 1, 1), message)
        footer(fig, footer_text)
        return fig, PanelStatus("missing", message)
    gradcam_grid(fig, data)
    if any(m.overlays for m in data.models):
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        fig.colorbar(
            ScalarMappable(Normalize(0, 1), "jet"), ax=fig.axes, shrink=0.5, pad=0.01,
            label="Grad-CAM (min-max normalised per map)",
        )  # fmt: skip
    absent = [f"{m.row}: {m.message}" for m in data.models if m.message]
    footer(fig, footer_text)
    state = "ok" if not absent else ("missing" if len(absent) == len(data.models) else "partial")
    return fig, PanelStatus(state, "; ".join(absent))
