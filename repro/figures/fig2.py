"""Figure 2: embodied vs vision-only learning (accuracy, learning curves, Grad-CAM, visual PCA, per-number curves).

Paper, Results "Embodied learning enhances counting performance and data efficiency", Figure 2 a-e.
The bar chart and the mean +- std learning curves drawn here are reused by Figures 3 and 4.

Data preparation (`visual_pca`, `compute_gradcam`) calls the package's analyses and Grad-CAM; the panel
functions (`accuracy_bars`, `learning_curves`, `gradcam_grid`, `visual_pca_panel`, `per_number_curves`) only draw
what they are given, with means and stds over seeds as their only arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure, SubFigure

from repro.analysis import VisualFeaturePCA
from repro.experiments import ACC, MSE  # noqa: F401 - Table 1's metric keys, one definition
from repro.figures.runs import RunRecord
from repro.figures.style import (
    COUNT_CMAP,
    PAPER_MARKER,
    PanelStatus,
    count_colours,
    footer,
    integer_ticks,
    missing_panel,
    new_figure,
    pct,
    row_colour,
    row_label,
    shades,
    suptitle,
)
from repro.reference import FRACTIONS
from repro.training.convergence import cell_convergence

CURVE = "val/final_accuracy"
GRADCAM_COUNTS = (1, 2, 4, 8)
GRADCAM_LAYERS = ("conv1", "conv3", "conv5")


# --- data -------------------------------------------------------------------------------------------
def seed_values(runs: Sequence[RunRecord], metric: str, scale: float = 1.0) -> np.ndarray:
    """One value per run (seed) of a `best/*` metric, scaled; runs without it are left out."""
    return np.array([scale * r.best[metric] for r in runs if metric in r.best], dtype=float)


def percent(share: float) -> str:
    """A variance share as a label: whole percent, one decimal (or "<0.1%") below 1 %."""
    if share >= 0.01:
        return f"{100 * share:.0f}%"
    return f"{100 * share:.1f}%" if share >= 0.001 else "<0.1%"


def history_frame(runs: Sequence[RunRecord], metric: str, scale: float = 1.0) -> pd.DataFrame:
    """Epoch x seed table of one logged metric (columns = run labels).

    Only the epochs where the metric was logged: validation metrics exist every `check_val_every_n_epoch`
    epochs while training metrics fill every epoch of the run's history, and a curve through NaN gaps would
    draw nothing.
    """
    cols = {r.label: scale * r.history[metric].dropna() for r in runs if metric in r.history.columns}
    return pd.DataFrame(cols).sort_index().dropna(how="all")


def final_frame_mask(capture: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows of ``visual_features`` that are the final real frame of their sequence."""
    last = capture["sequence_length"][capture["visual_sequence"]] - 1
    return capture["visual_step"] == last


def visual_pca(
    capture: Mapping[str, np.ndarray], frames: str = "final"
) -> tuple[VisualFeaturePCA, np.ndarray]:
    """PCA of the encoder features of a capture (Fig. 2d); ``frames`` "final" (the final real frame of each
    sequence: the same images for every model kind) or "all" (every captured distinct frame; the single-image
    baseline captures only final frames). Returns the fitted analysis and each frame's numerosity."""
    feats = np.asarray(capture["visual_features"], dtype=float)
    if not len(feats):
        raise ValueError("the capture holds no visual features: its model has model.visual_stream=false")
    counts = np.asarray(capture["visual_ball_count"])
    if frames == "final":
        keep = final_frame_mask(capture)
        feats, counts = feats[keep], counts[keep]
    elif frames != "all":
        raise ValueError(f"frames must be 'final' or 'all'; got {frames!r}")
    return VisualFeaturePCA(n_components=2).fit(feats, counts), counts


@dataclasses.dataclass
class GradCAMModel:
    """Grad-CAM overlays of one model for the chosen validation sequences (or why there are none)."""

    label: str  # e.g. "E3 embodied, random init (s2048, epoch 3)"
    row: str
    overlays: dict[tuple[int, str], np.ndarray] = dataclasses.field(default_factory=dict)  # (count, layer)
    predictions: dict[int, int] = dataclasses.field(default_factory=dict)
    message: str = ""  # non-empty: the model's row is drawn as missing with this text


@dataclasses.dataclass
class GradCAMData:
    counts: tuple[int, ...]
    layers: tuple[str, ...]
    frames: dict[int, np.ndarray]  # count -> RGB uint8 [S, S, 3] (the final real frame)
    sample_ids: dict[int, str]
    models: list[GradCAMModel]
    frame_message: str = ""


def gradcam_sequences(val_set: Any, counts: Sequence[int]) -> dict[int, int]:
    """Index in ``val_set`` of the first validation sequence of each count (counts absent are left out)."""
    ball_count = np.asarray(val_set.ball_count)
    return {int(n): int(np.flatnonzero(ball_count == n)[0]) for n in counts if np.any(ball_count == n)}


def compute_gradcam(
    model: Any, kind: str, val_set: Any, picks: Mapping[int, int], layers: Sequence[str] = GRADCAM_LAYERS
) -> tuple[dict[tuple[int, str], np.ndarray], dict[int, int], dict[int, np.ndarray], dict[int, str]]:
    """Grad-CAM at the final real step of one validation sequence per count (Fig. 2c).

    Embodied: the count logit at step ``ball_count`` (the last real frame), gradient w.r.t. that step's own
    conv activation, target = the model's prediction at the final step (``embodied_gradcam``). Single image /
    sequence pooling: the final real frame. Returns overlays (count, layer), predictions, frames, sample ids.
    """
    from repro.data.datamodule import collate_sequences
    from repro.models.gradcam import (
        embodied_gradcam,
        overlay_heatmap,
        sequence_pooling_gradcam,
        single_image_gradcam,
    )
    from repro.models.reference import padded_images

    overlays: dict[tuple[int, str], np.ndarray] = {}
    preds: dict[int, int] = {}
    frames: dict[int, np.ndarray] = {}
    ids: dict[int, str] = {}
    for n, index in picks.items():
        batch = collate_sequences([val_set[index]], val_set.max_len)
        images = padded_images(batch)[0]  # [L, 3, S, S] uint8
        step = int(batch["sequence_length"][0]) - 1  # the final real frame
        if kind == "embodied":
            res = embodied_gradcam(model, images, batch["joints"][0], step=step, layers=layers)
        elif kind == "sequence_pooling":
            res = sequence_pooling_gradcam(
                model, images, int(batch["sequence_length"][0]), step=step, layers=layers
            )
        else:
            res = single_image_gradcam(model, images[step], layers=layers)
        frame = images[step].permute(1, 2, 0).numpy()
        frames[n], ids[n], preds[n] = frame, batch["sample_id"][0], res.target_class
        for layer in layers:
            overlays[(n, layer)] = overlay_heatmap(frame, res.heatmaps[layer])
    return overlays, preds, frames, ids


# --- panels -----------------------------------------------------------------------------------------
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
                sd = float(np.std(vals, ddof=1)) if vals.size > 1 else 0.0
                ax.bar(
                    x, vals.mean(), width * 0.92, yerr=sd if vals.size > 1 else None, capsize=2,
                    color=row_colour(row), edgecolor="white" if row not in hatches else "black",
                    hatch=hatches.get(row), linewidth=0.6, label=None if row in labelled else row_label(row),
                )  # fmt: skip
                labelled.add(row)
                mark, _, _ = cell_convergence(
                    [r for r in runs_by_row.get(row, []) if math.isclose(r.fraction, f)]
                )
                if mark:  # a seed has not converged: the bar is not a result (the footer names it)
                    ax.text(x, vals.mean() + sd, mark, ha="center", va="bottom", fontsize=8, color="#b00000")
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
    """Per-number validation accuracy over epochs, mean over seeds, one line per numerosity in blue
    (embodied) or red (vision-only) shades, light = 1 to dark = 10 (Fig. 2e). Returns the lines drawn."""
    colours = shades(family, 10)
    drawn = 0
    for n in counts:
        table = history_frame(runs, f"val/acc_number_{n}", 100.0)
        if table.empty:
            continue
        mean = table.mean(axis=1)
        ax.plot(mean.index, mean.values, color=colours[n - 1], lw=1.3, label=str(n))
        drawn += 1
    ax.set_xlabel("epoch")
    ax.set_ylabel("accuracy per numerosity (%)")
    ax.set_ylim(-2, 102)
    ax.set_title(title, fontsize=8.5)
    integer_ticks(ax)
    if drawn:
        ax.legend(title="count", ncol=2, fontsize=6, title_fontsize=6.5, loc="center right")
    return drawn


# --- status and composition --------------------------------------------------------------------------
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
    rows_ev = ("E3", "E9", "V1", "V3")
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
    for ax, row in zip(axes_e, ("E3", "V1", "E9", "V3"), strict=True):
        family = "embodied" if row.startswith("E") else "vision"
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
