"""Which runs feed which panel: the figure stage's declarative map, and the selections it names.

Every figure file is a `FigureSpec`: its manifest panels, the Table 1 rows whose runs it draws, which of those
runs (in words, as docs/figures.md's table) and what it is in the paper (the README's "paper" column). The
selections (`runs_for`, `first_seed`, `example_run`) and the texts that say which runs a figure used
(`describe_runs`) or why a row has none (`missing_reasons`) are here too, so `make.py` only orchestrates.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

from repro.experiments import ROW_ORDER, is_embodied, row_index, rows_in
from repro.experiments import row as catalogue_row
from repro.figures.style import pct
from repro.reference import FRACTIONS
from repro.tracking.reader import RunRecord, StoreRuns

ALL_ROWS = ROW_ORDER
EMBODIED_ROWS = tuple(r for r in ROW_ORDER if is_embodied(r))
TABLE2_ROWS = rows_in("table2")  # Table 2's conditions
# Fig. 2 a, b, d: embodied rows first, then vision-only (random init before pretrained within each)
FIG2_ROWS = tuple(sorted(rows_in("fig2"), key=lambda n: not catalogue_row(n).embodied))
# Fig. 4 b: the pretrained panel first
FIG4_ROWS = tuple(sorted(rows_in("fig4"), key=lambda n: not catalogue_row(n).pretrained))


@dataclasses.dataclass(frozen=True)
class FigureSpec:
    name: str  # file stem (`<name>.png`, `.pdf`); "supp_jpca" stands for one file per fraction and layer
    panels: tuple[str, ...]  # manifest keys
    rows: tuple[str, ...]  # Table 1 rows whose runs it draws
    runs: str  # which of those runs
    paper: str  # what it is in the paper


FIGURES: tuple[FigureSpec, ...] = (
    FigureSpec("fig2", ("fig2a", "fig2b", "fig2d", "fig2e"), FIG2_ROWS,
               "a: every fraction; b, d, e: `fraction` (10 %); d: the first seed",
               "Figure 2 a (accuracy by data fraction: E3, E9, V1, V3), b (learning curves at 10 %), d (visual-encoder PCA), e (per-number accuracy over epochs)"),
    FigureSpec("fig2c_gradcam", ("fig2c",), rows_in("fig2"),
               "the first seed of each row at `fraction`; the first validation sequence of each count",
               "Figure 2 c (Grad-CAM, conv1/3/5, counts 1, 2, 4, 8; E3, V1, E9, V3)"),
    FigureSpec("fig3", ("fig3b", "fig3c", "fig3d"), rows_in("fig3"), "every run of the rows",
               "Figure 3 b (accuracy intact vs shuffled), c (joint MSE x10^2), d (learning curves per fraction); a is a schematic"),
    FigureSpec("fig4", ("fig4b", "fig4c"), FIG4_ROWS, "b: every run; c: `fraction`",
               "Figure 4 b (accuracy by curriculum), c (per-number heatmaps at 10 %); a is a schematic"),
    FigureSpec("fig5_units", ("fig5a", "fig5b", "fig5c"), rows_in("fig5"),
               "E3 at the largest fraction with a capture (paper: 100 %), first seed, top LSTM layer",
               "Figure 5 a (tuning curves), b (positive/negative detectors vs log n), c (preferred counts, detector shares)"),
    FigureSpec("fig5_geometry", ("fig5d", "fig5e", "fig5f", "fig5g"), TABLE2_ROWS,
               'd-f: as fig5_units, bottom layer (paper "Layer2"); g: Table 2 (every E3/E6/E9/E12 run)',
               "Figure 5 d (adjacent distances), e (RDM), f (distance vs ratio), g (RSA rho and rotation quality across conditions)"),
    FigureSpec("fig5_dynamics", ("fig5h", "fig5i", "fig5j", "fig5k"), rows_in("fig5"),
               "the first seed of E3 at 100 / 50 / 10 % (one row each), top layer",
               "Figure 5 h (3-D PCA trajectories), i (jPCA projections), j (terminal positions), k (terminal phase vs count), one row per fraction"),
    FigureSpec("supp_setup", ("supp_setup",), (), "none: a render of the simulated set-up",
               "Supplementary platform figure and Fig. 1C: renders of the simulated set-up (third person, wrist camera)"),
    FigureSpec("supp_dataset", ("supp_dataset",), (), "none: the frame cache's index (else the dataset manifest)",
               "Supplementary 'Dataset distribution': sequences per count in each split"),
    FigureSpec("supp_learning_curves", ("supp_learning_curves",), ALL_ROWS, "every run, by row and fraction",
               "Supplementary 'Learning trajectory of all training configurations' (6 panels per row)"),
    FigureSpec("supp_conditions", ("supp_conditions",), ALL_ROWS,
               "every run of the grid under each dataset condition with runs in the store",
               "none: the simulated lab's conditions side by side (as recorded vs shuffled), learning curves and best accuracy"),
    FigureSpec("supp_per_number_heatmaps", ("supp_per_number_heatmaps",), ALL_ROWS, "every run",
               "Supplementary 'Heatmaps of per-number accuracy ... for all experimental settings'"),
    FigureSpec("supp_jpca", (), EMBODIED_ROWS, "every embodied run, one file per fraction and layer",
               "Supplementary 'Per-file jPCA trajectories' per data fraction and layer (L1 = top, L2 = bottom LSTM layer)"),
)  # fmt: skip
SPECS: dict[str, FigureSpec] = {s.name: s for s in FIGURES}


def family(stem: str) -> str:
    """The spec a file belongs to (`supp_jpca_10pct_L1` -> `supp_jpca`)."""
    return "supp_jpca" if stem.startswith("supp_jpca") else stem


def sort_key(run: RunRecord) -> tuple[int, float, int]:
    return (row_index(run.row), run.fraction, run.seed)


def runs_for(spec: FigureSpec | str, runs: Iterable[RunRecord]) -> list[RunRecord]:
    """The runs of the spec's rows, in Table 1's order."""
    rows = set((SPECS[spec] if isinstance(spec, str) else spec).rows)
    return sorted((r for r in runs if r.row in rows), key=sort_key)


def at_fraction(runs: Iterable[RunRecord], row: str, fraction: float) -> list[RunRecord]:
    """The runs of ``row`` at ``fraction``, by seed."""
    return sorted(
        (r for r in runs if r.row == row and math.isclose(r.fraction, fraction)), key=lambda r: r.seed
    )


def first_seed(runs: Iterable[RunRecord], row: str, fraction: float) -> RunRecord | None:
    at = at_fraction(runs, row, fraction)
    return at[0] if at else None


def example_run(with_capture: Sequence[RunRecord]) -> RunRecord | None:
    """Fig. 5a-f's example: the first seed at the largest fraction among runs that have a capture."""
    if not with_capture:
        return None
    largest = max(r.fraction for r in with_capture)
    return min((r for r in with_capture if r.fraction == largest), key=lambda r: r.seed)


def groups(runs: Iterable[RunRecord]) -> dict[tuple[str, float], list[RunRecord]]:
    """(row, fraction) -> its runs, in Table 1's order."""
    out: dict[tuple[str, float], list[RunRecord]] = {}
    for r in sorted(runs, key=sort_key):
        out.setdefault((r.row, r.fraction), []).append(r)
    return out


def missing_reasons(found: StoreRuns) -> tuple[dict[str, str], dict[tuple[str, float], str]]:
    """Why a row (no finished run at any fraction) or a (row, fraction) cell has nothing to show, in the store
    reader's words (`repro.tracking.reader.Missing`), as the tables say it."""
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


def describe_runs(runs: Iterable[RunRecord], captures: Any | None, extra: str = "") -> str:
    """Footer text: which runs (row, fraction, seeds), profile, dataset and its lab condition, epochs, image
    size, capture."""
    runs = sorted(runs, key=sort_key)
    if not runs:
        return "No finished runs in the store for this figure." + (f" {extra}" if extra else "")
    by_cell: dict[tuple[str, float], list[int]] = {}
    for r in runs:
        by_cell.setdefault((r.row, r.fraction), []).append(r.seed)
    parts = [f"{row} {pct(f)} ×{len(s)}" for (row, f), s in by_cell.items()]
    seeds = sorted({r.seed for r in runs})

    def values(key: str) -> str:
        return "/".join(sorted({r.params.get(key, "?") for r in runs}, key=lambda v: (len(v), v)))

    text = (
        f"Runs: {', '.join(parts)} (seeds {', '.join(map(str, seeds))}) | profile {values('profile_name')} | "
        f"dataset {values('dataset.name')} ({'/'.join(sorted({r.condition for r in runs}))}) | "
        f"{values('trainer.max_epochs')} epochs | {values('data.image_size')} px"
    )
    if captures is not None:
        names = sorted({captures.name(r) or "none" for r in runs})
        text += f" | hidden states: {captures.capture} capture ({', '.join(names)})"
    return text + (f" | {extra}" if extra else "") + not_converged_note(runs)


def not_converged_note(runs: Iterable[RunRecord]) -> str:
    """Footer text naming the runs that have not converged (or cannot be told), "" when all have
    (`repro.training.convergence`; a figure never shows such a run as a plain result)."""
    from repro.training.convergence import NOT_CONVERGED_MARK, UNKNOWN_MARK, run_convergence

    bad, unknown = [], []
    for r in runs:
        d = run_convergence(r)
        if d is None:
            unknown.append(r.label)
        elif not d.converged:
            bad.append(f"{r.label} ({d.status})")
    text = f" | {NOT_CONVERGED_MARK} not converged, not a result: {', '.join(bad)}" if bad else ""
    return text + (f" | {UNKNOWN_MARK} convergence unknown: {', '.join(unknown)}" if unknown else "")
