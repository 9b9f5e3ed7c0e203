"""The paper's pairwise comparisons of Table 1's rows (`repro.experiments.COMPARISONS`): per fraction and metric the
difference of seed means, Welch's t, Hedges' g and a bootstrap 95 % interval (`repro.stats`), over validation
sequences and seeds where the runs' best captures allow (`sequence_interval`), else over seeds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from repro import readings, stats
from repro.experiments import COMPARISONS, is_embodied
from repro.reference import FRACTIONS
from repro.tracking.reader import StoreRuns


def sequence_interval(
    runs: Sequence[Any], a: str, b: str, fraction: float, reading: str
) -> tuple[float, float] | None:
    """The 95 % interval of mean(a) - mean(b) from a bootstrap over validation sequences and seeds
    (`repro.stats.paired_difference`: the sequences drawn once for both rows, the seeds of each row apart), from
    the best-checkpoint captures of the finished runs; None when a run has no such capture or the rows were
    scored on different validation sets."""
    sides = []
    for row in (a, b):
        side = [r for r in runs if r.row == row and math.isclose(r.fraction, fraction)]
        try:
            sides.append([r.sequence_scores(reading) for r in side])
        except LookupError:
            return None
    ids = [i for side in sides for i, _ in side]
    if not sides[0] or not sides[1] or any(not np.array_equal(i, ids[0]) for i in ids):
        return None
    iv = stats.paired_difference([s for _, s in sides[0]], [s for _, s in sides[1]])
    return iv.low, iv.high


def comparison_runs(found: StoreRuns, row: str, fraction: float, profile: str | None = None) -> list[Any]:
    """The runs a comparison reads for (row, fraction): exactly those of Table 1's cell
    (`repro.reporting.table1.compute.cell_runs`, one profile, ``profile`` preferred)."""
    from repro.reporting.table1.compute import cell_runs

    return cell_runs(found.runs, row, fraction, profile)[1]


def comparisons(
    found: StoreRuns,
    paper: pd.DataFrame,
    reading: str = readings.DEFAULT_READING,
    selection: str = readings.DEFAULT_SELECTION,
    profile: str | None = None,
) -> pd.DataFrame:
    """The paper's pairwise comparisons per fraction and metric: difference of means over seeds, Welch's t
    test, Hedges' g and a bootstrap 95% interval of the difference: for the accuracy at the best checkpoint
    over validation sequences and seeds (`sequence_interval`), otherwise over seeds within each arm
    (`repro.stats.bootstrap_ci`; ``ci_over`` says which); the accuracy under ``reading`` at ``selection``. Each
    side is the runs of Table 1's cell (`comparison_runs`, ``profile`` the table's own): the numbers printed
    beside a cell are that cell's; ``run_ids_a``/``run_ids_b`` name them."""
    finished = found.frame(finished=True, reading=reading, selection=selection)
    out = []
    for label, a, b in COMPARISONS:
        for f in FRACTIONS:
            side_a, side_b = comparison_runs(found, a, f, profile), comparison_runs(found, b, f, profile)
            ids_a, ids_b = [r.run_id for r in side_a], [r.run_id for r in side_b]
            for metric in ("acc", "mse"):
                xa = finished[finished["run_id"].isin(ids_a)][metric].dropna().to_numpy()
                xb = finished[finished["run_id"].isin(ids_b)][metric].dropna().to_numpy()
                if metric == "mse" and not (is_embodied(a) and is_embodied(b)):
                    continue
                pa = paper[(paper["row"] == a) & np.isclose(paper["fraction"], f)][f"paper_{metric}"]
                pb = paper[(paper["row"] == b) & np.isclose(paper["fraction"], f)][f"paper_{metric}"]
                line: dict[str, Any] = {
                    "comparison": label,
                    "a": a,
                    "b": b,
                    "fraction": f,
                    "metric": "accuracy %" if metric == "acc" else "joint MSE x10^2",
                    "n_a": len(xa),
                    "n_b": len(xb),
                    "mean_a": float(xa.mean()) if len(xa) else math.nan,
                    "mean_b": float(xb.mean()) if len(xb) else math.nan,
                    "paper_diff": float(pa.iloc[0] - pb.iloc[0]) if len(pa) and len(pb) else math.nan,
                    "run_ids_a": ",".join(ids_a),
                    "run_ids_b": ",".join(ids_b),
                }
                line["diff"] = line["mean_a"] - line["mean_b"]
                line["welch_t"], line["p_value"], line["welch_df"], _ = stats.welch(xa, xb)
                line["hedges_g"] = stats.hedges_g(xa, xb)
                per_sequence = None
                if metric == "acc" and selection == "best":
                    per_sequence = sequence_interval([*side_a, *side_b], a, b, f, reading)
                line["ci_over"] = "sequences x seeds" if per_sequence else "seeds"
                line["ci_low"], line["ci_high"] = per_sequence or stats.bootstrap_ci(xa, xb)
                if len(xa) or len(xb):
                    out.append(line)
    return pd.DataFrame(out)
