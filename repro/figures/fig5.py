"""Figure 5: number-selective units, representational geometry and rotational dynamics of the LSTM.

Paper, Results "Biologically plausible representations and dynamics emerge spontaneously", Figure 5 a-k (E3,
100 % data; here the largest fraction available). Three files: units (a-c, paper "layer 1" = top LSTM layer),
geometry (d-f from paper "Layer2" = bottom LSTM layer, g across conditions from Table 2) and dynamics (h-k,
top layer, one row per data fraction).

Drawing only: the panel functions draw the fitted quantities they are given (`repro.figures.compute`:
`unit_analysis`, `geometry_analysis`; the jPCA fits of `repro.analysis.captures.fit_jpca`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from repro.analysis import JPCA, AdjacentDistances, RatioDistances
from repro.experiments import rows_in
from repro.figures.compute import GeometryAnalysis, UnitAnalysis
from repro.figures.style import PanelStatus, count_colours, footer, missing_panel, new_figure, pct, suptitle

BASELINE_GREY = "#8c8c8c"  # the near-untrained baseline in Fig. 5g and 5k


# --- panels: units ----------------------------------------------------------------------------------
def tuning_curves_panel(
    ax: Axes, counts: np.ndarray, curves: np.ndarray, units: Sequence[int], preferred: Sequence[int]
) -> None:
    """Mean activation per count of a few units (Fig. 5a); ``curves`` (n_units_shown, n_counts)."""
    colours = count_colours(preferred)
    for curve, unit, pref, colour in zip(curves, units, preferred, colours, strict=True):
        ax.plot(counts, curve, "-o", color=colour, ms=3.5, lw=1.4, mec="black", mew=0.4,
                label=f"unit {unit} (prefers {pref})")  # fmt: skip
    ax.set_xticks(counts)
    ax.set_xlabel("numerosity")
    ax.set_ylabel("mean activation (a.u.)")
    ax.legend(fontsize=6.5)


def detectors_panel(
    ax: Axes,
    counts: np.ndarray,
    population_tuning: Mapping[str, np.ndarray],
    fits: Mapping[str, Mapping[str, Any]],
    n_units: Mapping[str, int],
) -> None:
    """Normalised population tuning of positive (red) and negative (blue) detectors against ln(numerosity),
    with the log fit a + b ln n (a straight line here) and its R^2; the linear fit's R^2 in the legend (Fig. 5b)."""
    x = np.log(counts)
    grid = np.linspace(x.min(), x.max(), 50)
    for name, colour in (("positive", "#c62828"), ("negative", "#1f5fae")):
        y = population_tuning[name]
        if np.all(np.isnan(y)):
            ax.plot([], [], color=colour, label=f"{name}: no detectors")
            continue
        log_fit, lin_fit = fits[name]["log"], fits[name]["linear"]
        ax.plot(x, y, "o", color=colour, ms=4)
        ax.plot(
            grid, log_fit.intercept + log_fit.slope * grid, "-", color=colour, lw=1.3,
            label=f"{name} (n={n_units[name]}): log R²={log_fit.r2:.2f}, linear R²={lin_fit.r2:.2f}",
        )  # fmt: skip
    ax.set_xticks(x, [str(int(c)) for c in counts])
    ax.set_xlabel("numerosity (log scale)")
    ax.set_ylabel("normalised population activity")
    ax.legend(fontsize=6, loc="upper center")


def preferred_histogram_panel(ax: Axes, counts: np.ndarray, histogram: np.ndarray) -> None:
    """Units per preferred numerosity over all units (Fig. 5c, left)."""
    ax.bar(counts, histogram, color=count_colours(counts), edgecolor="black", linewidth=0.4)
    ax.set_xticks(counts)
    ax.set_xlabel("preferred numerosity")
    ax.set_ylabel("units")


def shares_panel(
    ax: Axes, shares: Mapping[str, float], n_units: Mapping[str, int], paper: Mapping[str, float] | None
) -> None:
    """Pie of positive / negative / non-selective units, the paper's shares in the labels (Fig. 5c, right)."""
    names = ("positive", "negative", "non_selective")
    colours = ("#c62828", "#1f5fae", "#bdbdbd")
    labels = []
    for name in names:
        text = f"{name.replace('_', '-')}\n{n_units[name]} ({100 * shares[name]:.1f}%)"
        if paper:
            text += f"\npaper {100 * paper[name]:.1f}%"
        labels.append(text)
    values = [max(shares[n], 1e-9) for n in names]
    ax.pie(values, labels=labels, colors=colours, startangle=90, counterclock=False,
           wedgeprops={"edgecolor": "white"}, textprops={"fontsize": 6.5})  # fmt: skip
    ax.set_aspect("equal")


# --- panels: geometry -------------------------------------------------------------------------------
def adjacent_panel(ax: Axes, adjacent: AdjacentDistances) -> None:
    """d(n, n+1) against n with the log and linear fits and their R^2 (Fig. 5d)."""
    ax.plot(adjacent.magnitude, adjacent.distance, "o", color="#333333", ms=4)
    grid = np.linspace(adjacent.magnitude.min(), adjacent.magnitude.max(), 60)
    lf, nf = adjacent.log_fit, adjacent.linear_fit
    ax.plot(
        grid, lf.intercept + lf.slope * np.log(grid), "-", color="#6a1b9a", label=f"log fit R²={lf.r2:.2f}"
    )
    ax.plot(grid, nf.intercept + nf.slope * grid, "--", color="#ef6c00", label=f"linear fit R²={nf.r2:.2f}")
    ax.set_xticks(adjacent.magnitude, [f"{m}-{m + 1}" for m in adjacent.magnitude], rotation=45)
    ax.set_xlabel("adjacent pair (n, n+1)")
    ax.set_ylabel("neural distance (Euclidean)")
    ax.legend(fontsize=6.5)


def rdm_panel(ax: Axes, rdm: np.ndarray, counts: np.ndarray) -> Any:
    """The RDM of count means (Fig. 5e); returns the image for a colour bar."""
    im = ax.imshow(rdm, cmap="magma", origin="upper")
    ticks = np.arange(len(counts))
    ax.set_xticks(ticks, [str(c) for c in counts])
    ax.set_yticks(ticks, [str(c) for c in counts])
    ax.set_xlabel("numerosity")
    ax.set_ylabel("numerosity")
    return im


def ratio_panel(ax: Axes, ratio: RatioDistances) -> None:
    """Distance against the ratio min/max of every pair, linear fit and Weber-law fit d = a + b ln(max/min)
    (a curve against the ratio) with their R^2 (Fig. 5f)."""
    ax.plot(ratio.ratio, ratio.distance, "o", color="#333333", ms=3, alpha=0.7)
    grid = np.linspace(ratio.ratio.min(), ratio.ratio.max(), 80)
    lf, wf = ratio.linear_fit, ratio.weber_fit
    ax.plot(grid, lf.intercept + lf.slope * grid, "--", color="#ef6c00", label=f"linear R²={lf.r2:.2f}")
    ax.plot(grid, wf.intercept + wf.slope * np.log(1.0 / grid), "-", color="#6a1b9a",
            label=f"Weber (log ratio) R²={wf.r2:.2f}")  # fmt: skip
    ax.set_xlabel("numerical ratio (min/max)")
    ax.set_ylabel("neural distance (Euclidean)")
    ax.legend(fontsize=6.5)


def conditions_panel(
    ax: Axes,
    table: pd.DataFrame,
    metric: str,
    paper_col: str,
    ylabel: str,
    rows: Sequence[str] = rows_in("table2"),
    layers: Sequence[str] = ("L1", "L2"),
    fractions: Sequence[float] = (0.1, 0.5, 1.0),
) -> None:
    """Fig. 5g: one group per condition x layer, one bar per data fraction (mean over seeds, std error bar),
    the paper's Table 2 value as a black tick, the near-untrained baseline (``<metric>_baseline``: the same
    runs' earliest capture, seed mean) as a grey diamond; "not run" where a condition has no runs."""
    shades = {0.1: "#9ecae1", 0.5: "#4292c6", 1.0: "#08306b"}
    width = 0.8 / len(fractions)
    groups = [(r, lay) for r in rows for lay in layers]
    shown_paper = shown_baseline = False
    for g, (row, layer) in enumerate(groups):
        for j, f in enumerate(fractions):
            x = g + (j - (len(fractions) - 1) / 2) * width
            line = table[(table["row"] == row) & (table["layer"] == layer) & np.isclose(table["fraction"], f)]
            if line.empty:
                continue
            t = line.iloc[0]
            value, sd = t[metric], t.get(f"{metric}_std", math.nan)
            if not math.isnan(value):
                ax.bar(x, value, width * 0.92, color=shades[f], yerr=None if math.isnan(sd) else sd,
                       capsize=1.5, label=pct(f) if g == 0 else None)  # fmt: skip
            else:
                ax.text(
                    x, 0.02, "not run", rotation=90, fontsize=5.5, color="#888888", ha="center", va="bottom"
                )
            p = t[paper_col]
            if not math.isnan(p):
                ax.plot(
                    x, p, marker="_", color="black", ms=7, mew=1.6, label=None if shown_paper else "paper"
                )
                shown_paper = True
            b = t.get(f"{metric}_baseline", math.nan)
            if b is not None and not math.isnan(b):
                ax.plot(x, b, marker="D", color=BASELINE_GREY, ms=5, mec="black", mew=0.5, ls="none", zorder=4,
                        label=None if shown_baseline else "baseline (first capture)")  # fmt: skip
                shown_baseline = True
    ax.set_xticks(range(len(groups)), [f"{r}\n{lay}" for r, lay in groups], fontsize=7)
    ax.set_ylabel(ylabel)
    ax.set_ylim(min(0.0, float(np.nanmin(table[metric])) if table[metric].notna().any() else 0.0), 1.05)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax.legend(uniq.values(), uniq.keys(), fontsize=6.5, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.14),
              title="training data", title_fontsize=6.5)  # fmt: skip


# --- panels: dynamics -------------------------------------------------------------------------------
def pca3d_panel(ax: Any, trajectories: np.ndarray, counts: np.ndarray, explained: np.ndarray) -> None:
    """Class-mean trajectories over the 11 steps in the first three PCs (Fig. 5h); a 3-D axes."""
    for traj, colour, n in zip(trajectories, count_colours(counts), counts, strict=True):
        ax.plot(traj[:, 0], traj[:, 1], traj[:, 2], "-", color=colour, lw=1.2)
        ax.scatter(*traj[int(n)], color=colour, s=14, edgecolors="black", linewidths=0.3)
    ax.scatter(*trajectories[0, 0], color="black", marker="x", s=18)
    ax.set_xlabel(f"PC1 ({100 * explained[0]:.0f}%)", fontsize=7, labelpad=-8)
    ax.set_ylabel(f"PC2 ({100 * explained[1]:.0f}%)", fontsize=7, labelpad=-8)
    ax.set_zlabel(f"PC3 ({100 * explained[2]:.0f}%)", fontsize=7, labelpad=-8)
    ax.tick_params(labelsize=5, pad=-3)


def jpca_panel(
    ax: Axes, projections: np.ndarray, counts: np.ndarray, terminal_steps: np.ndarray, legend: bool = False
) -> None:
    """Class-mean trajectories in the top jPC plane (Fig. 5i): solid up to the count's final real step (dot),
    faint over the padded repeats that follow; the start (step 0) as a cross."""
    for traj, colour, n, end in zip(projections, count_colours(counts), counts, terminal_steps, strict=True):
        ax.plot(traj[: end + 1, 0], traj[: end + 1, 1], "-", color=colour, lw=1.3, label=str(int(n)))
        ax.plot(traj[end:, 0], traj[end:, 1], "-", color=colour, lw=0.7, alpha=0.35)
        ax.plot(traj[end, 0], traj[end, 1], "o", color=colour, ms=3.5, mec="black", mew=0.3)
        ax.plot(traj[0, 0], traj[0, 1], "x", color="black", ms=3.5, mew=0.8)
    ax.set_xlabel("jPC1")
    ax.set_ylabel("jPC2")
    ax.set_aspect("equal", adjustable="datalim")
    if legend:
        ax.legend(title="count", fontsize=5.5, title_fontsize=6, ncol=2, loc="best")


def terminal_panel(ax: Axes, positions: np.ndarray, counts: np.ndarray) -> None:
    """Terminal positions (state at the final real step) in the jPC plane, coloured and labelled by count
    (Fig. 5j); the plane's origin (the PCA centre) as a cross."""
    ax.scatter(
        positions[:, 0], positions[:, 1], c=count_colours(counts), s=36, edgecolors="black", linewidths=0.5
    )
    for (x, y), n in zip(positions, counts, strict=True):
        ax.annotate(str(int(n)), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=6.5)
    ax.plot(0, 0, "+", color="#555555", ms=8)
    ax.set_xlabel("jPC1")
    ax.set_ylabel("jPC2")
    ax.set_aspect("equal", adjustable="datalim")


@dataclasses.dataclass(frozen=True)
class PhaseFit:
    """A terminal-phase regression to draw: phases (deg, unwrapped) per count and the fitted line."""

    counts: np.ndarray
    phase_deg: np.ndarray
    slope: float
    intercept: float
    r: float

    @classmethod
    def of(cls, jpca: JPCA) -> PhaseFit:
        return cls(jpca.ball_count_, jpca.terminal_phase_deg_, jpca.phase_slope_deg_per_count_,
                   jpca.phase_intercept_deg_, jpca.phase_r_)  # fmt: skip


def phase_panel(
    ax: Axes,
    counts: np.ndarray,
    phase_deg: np.ndarray,
    slope: float,
    intercept: float,
    r: float,
    paper: Mapping[str, float] | None = None,
    baseline: PhaseFit | None = None,
) -> None:
    """Terminal jPC phase (unwrapped, deg) against count with the regression line phase = intercept + slope x
    count, its r and slope (Fig. 5k); the paper's r and slope in the title when given. ``baseline`` (the same
    run's earliest capture) is drawn in grey, shifted by a constant so that its line starts where the trained
    one does (a phase's zero is the arbitrary orientation of each fit's plane)."""
    counts = np.asarray(counts, dtype=float)
    grid = np.array([counts.min(), counts.max()])
    if baseline is not None:
        # the two lines meet at the lowest count
        shift = (intercept + slope * grid[0]) - (baseline.intercept + baseline.slope * grid[0])
        bc = np.asarray(baseline.counts, dtype=float)
        ax.scatter(bc, np.asarray(baseline.phase_deg) + shift, color=BASELINE_GREY, s=14, zorder=2)
        ax.plot(grid, baseline.intercept + shift + baseline.slope * grid, "--", color=BASELINE_GREY, lw=1.0,
                label=f"baseline (first capture): r = {baseline.r:.3f}, slope = {baseline.slope:.1f}°/count")  # fmt: skip
    ax.scatter(counts, phase_deg, c=count_colours(counts), s=30, edgecolors="black", linewidths=0.5, zorder=3)
    ax.plot(grid, intercept + slope * grid, "-", color="#333333", lw=1.2,
            label=f"r = {r:.3f}, slope = {slope:.1f}°/count")  # fmt: skip
    ax.set_xticks(counts)
    ax.set_xlabel("count")
    ax.set_ylabel("terminal phase (deg, unwrapped)")
    ax.legend(fontsize=6.5, loc="upper left")
    if paper:
        ax.set_title(f"paper: r = {paper['r']:.3f}, {paper['slope_deg_per_count']:.1f}°/count", fontsize=7.5)


def dynamics_row(
    axes: Sequence[Any],
    jpca: JPCA | None,
    message: str,
    paper: Mapping[str, float] | None = None,
    baseline: JPCA | None = None,
) -> None:
    """One fraction's h-k panels (3-D PCA, jPC trajectories, terminal positions, phase) or missing panels;
    ``baseline`` (the same run's earliest capture, same settings) is drawn in grey in k."""
    ax_h, ax_i, ax_j, ax_k = axes
    if jpca is None:
        for ax in axes:
            missing_panel(ax, message)
        return
    counts = jpca.ball_count_.astype(int)
    term = jpca.terminal_step_
    pca3d_panel(ax_h, jpca.trajectories_pca_[:, :, :3], counts, jpca.explained_variance_ratio_)
    jpca_panel(ax_i, jpca.projections_, counts, term, legend=True)
    ax_i.set_title(
        f"ω = {jpca.rotation_frequency_rad_per_step_:.2f} rad/step, R² = {jpca.r2_full_:.2f}, "
        f"quality = {jpca.rotation_quality_:.2f}",
        fontsize=7.5,
    )
    terminal_panel(ax_j, jpca.projections_[np.arange(counts.size), term], counts)
    phase_panel(
        ax_k, counts, jpca.terminal_phase_deg_, jpca.phase_slope_deg_per_count_, jpca.phase_intercept_deg_,
        jpca.phase_r_, paper, PhaseFit.of(baseline) if baseline is not None else None,
    )  # fmt: skip


# --- composition ------------------------------------------------------------------------------------
def _legend_note(ax: Axes, text: str) -> None:
    """Append a text-only line (e.g. the paper's values) to the axes' legend, keeping its place and size."""
    old = ax.get_legend()
    ax.plot([], [], " ", label=text)
    kwargs = {"fontsize": 6.5}
    if old is not None:
        kwargs["loc"] = old._loc  # noqa: SLF001 - keep the position chosen by the panel
    ax.legend(**kwargs)


def units_figure(
    unit: UnitAnalysis | None, message: str, source: str, paper: Mapping[str, Any], footer_text: str
) -> tuple[Figure, dict[str, PanelStatus]]:
    """Fig. 5 a-c: example tuning curves, detector population tuning, preferred counts and detector shares."""
    fig = new_figure(14.0, 4.6, footer_lines=3)
    suptitle(fig, f"Figure 5a-c (reproduced): number-selective units, {source}", fontsize=10.5)
    ax_a, ax_b, ax_c1, ax_c2 = fig.subplots(1, 4, width_ratios=[1.1, 1.2, 1.0, 1.0])
    titles = (
        "a  tuning curves of number-selective units",
        "b  positive / negative detectors vs log(numerosity)",
        "c  preferred numerosity (all units)",
        "c  detector shares",
    )
    if unit is None:
        for ax, title in zip((ax_a, ax_b, ax_c1, ax_c2), titles, strict=True):
            missing_panel(ax, message, title=title)
        footer(fig, footer_text)
        return fig, {k: PanelStatus("missing", message) for k in ("fig5a", "fig5b", "fig5c")}
    sel, det = unit.selectivity, unit.detectors
    units = unit.examples
    tuning_curves_panel(ax_a, sel.counts_, sel.tuning_curves_[units], units, sel.preferred_count_[units])
    detectors_panel(ax_b, det.counts_, det.population_tuning_, det.fits_, det.n_units_)
    preferred_histogram_panel(ax_c1, sel.counts_, sel.preferred_count_histogram_)
    paper_shares = {
        "positive": paper.get("positive_share"),
        "negative": paper.get("negative_share"),
        "non_selective": paper.get("non_selective_share"),
    }
    shares_panel(
        ax_c2, det.shares_, det.n_units_, paper_shares if None not in paper_shares.values() else None
    )
    for ax, title in zip((ax_a, ax_b, ax_c1, ax_c2), titles, strict=True):
        ax.set_title(title, loc="left")
    _legend_note(
        ax_b, f"paper: log R² = {paper.get('log_fit_r2_positive', float('nan')):.2f} (positive), "
        f"{paper.get('log_fit_r2_negative', float('nan')):.2f} (negative)",
    )  # fmt: skip
    footer(fig, footer_text)
    return fig, {k: PanelStatus("ok") for k in ("fig5a", "fig5b", "fig5c")}


def geometry_figure(
    geom: GeometryAnalysis | None,
    message: str,
    source: str,
    table: pd.DataFrame,
    paper: Mapping[str, Any],
    footer_text: str,
) -> tuple[Figure, dict[str, PanelStatus]]:
    """Fig. 5 d-g: adjacent distances, RDM, ratio effect (one run), RSA rho and rotation quality across
    conditions (Table 2's numbers)."""
    fig = new_figure(14.0, 8.2, footer_lines=3)
    suptitle(fig, f"Figure 5d-g (reproduced): representational geometry; d-f: {source}", fontsize=10.5)
    top, bottom = fig.subfigures(2, 1, height_ratios=[1.0, 1.0])
    ax_d, ax_e, ax_f = top.subplots(1, 3)
    status: dict[str, PanelStatus] = {}
    titles = ("d  adjacent-number distance vs magnitude", "e  RDM (Euclidean, count means)",
              "f  distance vs numerical ratio")  # fmt: skip
    if geom is None:
        for ax, title in zip((ax_d, ax_e, ax_f), titles, strict=True):
            missing_panel(ax, message, title=title)
        status.update({k: PanelStatus("missing", message) for k in ("fig5d", "fig5e", "fig5f")})
    else:
        if geom.adjacent is None:
            missing_panel(ax_d, f"adjacent-distance fit impossible: {geom.adjacent_message}")
            status["fig5d"] = PanelStatus("missing", geom.adjacent_message)
        else:
            adjacent_panel(ax_d, geom.adjacent)
            status["fig5d"] = PanelStatus("ok")
        im = rdm_panel(ax_e, geom.rsa.rdm_, geom.rsa.counts_)
        top.colorbar(im, ax=ax_e, label="Euclidean distance", shrink=0.85)
        ratio_panel(ax_f, geom.ratio)
        status["fig5e"] = PanelStatus("ok")
        status["fig5f"] = PanelStatus("ok")
        for ax, title in zip((ax_d, ax_e, ax_f), titles, strict=True):
            ax.set_title(title, loc="left")
        ax_e.set_title(
            f"{titles[1]}\nRSA vs |i - j|: ρ = {geom.rsa.rho_:.2f} (permutation p = "
            f"{geom.rsa.permutation_p_value_:.2g})",
            loc="left",
        )
        adj, rat = paper.get("adjacent", {}), paper.get("ratio", {})
        if geom.adjacent is not None:
            _legend_note(ax_d, f"paper: log R² = {adj.get('log')}, linear {adj.get('linear')}")
        _legend_note(ax_f, f"paper: linear R² = {rat.get('linear')}, Weber {rat.get('weber')}")

    ax_g1, ax_g2 = bottom.subplots(1, 2)
    have = table["n_seeds"] > 0 if "n_seeds" in table else []
    if len(table) == 0 or not np.any(have):
        for ax in (ax_g1, ax_g2):
            missing_panel(ax, "no finished E3/E6/E9/E12 runs with hidden states")
        status["fig5g"] = PanelStatus("missing", "no finished E3/E6/E9/E12 runs")
    else:
        conditions_panel(ax_g1, table, "rsa_rho", "paper_rsa", "RSA ρ (neural vs numerical distance)")
        conditions_panel(
            ax_g2, table, "quality_official", "paper_quality", "rotation quality (official jPCA)"
        )
        absent = sorted({f"{r} {pct(f)}" for r, f, n in zip(table["row"], table["fraction"], table["n_seeds"],
                                                          strict=True) if n == 0})  # fmt: skip
        status["fig5g"] = PanelStatus(
            "partial" if absent else "ok", ("not run: " + ", ".join(absent)) if absent else ""
        )
    ax_g1.set_title("g  RSA ρ across conditions and fractions (L1 = top, L2 = bottom LSTM layer)", loc="left")
    ax_g2.set_title("g  rotation quality across conditions and fractions", loc="left")
    footer(fig, footer_text)
    return fig, status


def dynamics_figure(
    fits: Mapping[float, JPCA | str],
    sources: Mapping[float, str],
    paper_phase: Mapping[str, Mapping[str, float]],
    method: str,
    footer_text: str,
    fractions: Sequence[float] = (1.0, 0.5, 0.1),
    baselines: Mapping[float, JPCA | str] | None = None,
) -> tuple[Figure, dict[str, PanelStatus]]:
    """Fig. 5 h-k, one row per data fraction (100 %, 50 %, 10 % as the paper): 3-D PCA trajectories, jPC
    plane trajectories, terminal positions, terminal phase vs count; ``baselines`` (per fraction, the same
    run's earliest capture fitted alike, or why there is none) drawn in grey in k."""
    import matplotlib.pyplot as plt  # noqa: F401 - registers the 3-D projection

    present = [not isinstance(fits.get(f, ""), str) for f in fractions]
    heights = [1.0 if p else 0.28 for p in present]
    fig = new_figure(15.0, 3.4 * sum(heights) + 1.0, footer_lines=3)
    suptitle(
        fig,
        f'Figure 5h-k (reproduced): rotational dynamics of the top LSTM layer (paper "Layer1"), {method} jPCA; '
        "class means per count, colour = count (purple 1 → yellow 10)",
        fontsize=10.5,
    )
    rows = np.atleast_1d(fig.subfigures(len(fractions), 1, height_ratios=heights))
    status: dict[str, list[str]] = {k: [] for k in ("fig5h", "fig5i", "fig5j", "fig5k")}
    names = ("PCA trajectories (PC1-3)", "jPCA projections", "terminal positions", "terminal phase vs count")
    for sub, f in zip(rows, fractions, strict=True):
        fit = fits.get(f, f"no finished E3 runs at {pct(f)}")
        if isinstance(fit, str):
            missing_panel(sub.add_subplot(1, 1, 1), f"{pct(f)} training data, panels h-k: {fit}")
            for key in status:
                status[key].append(f"{pct(f)}: {fit}")
            continue
        axes = [sub.add_subplot(1, 4, 1, projection="3d")] + [sub.add_subplot(1, 4, k) for k in (2, 3, 4)]
        base = (baselines or {}).get(f)
        dynamics_row(axes, fit, "", paper_phase.get(str(f)), base if isinstance(base, JPCA) else None)
        suptitle(sub, f"{pct(f)} training data: {sources.get(f, '')}", x=0.01, ha="left", fontsize=8.5)
        for ax, letter, title in zip(axes, "hijk", names, strict=True):
            current = ax.get_title()
            ax.set_title("")
            ax.set_title(f"{letter}  {title}" + (f"\n{current}" if current else ""), loc="left", fontsize=8)
    out = {}
    for key, absent in status.items():
        if not absent:
            out[key] = PanelStatus("ok")
        else:
            out[key] = PanelStatus(
                "missing" if len(absent) == len(fractions) else "partial", "; ".join(absent)
            )
    footer(fig, footer_text)
    return fig, out
