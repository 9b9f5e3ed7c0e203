"""Table 1's cells: the paper's values in long form (`paper_table`), and per (row, fraction) our mean (std over
seeds), n seeds, the differences, the step-only floor, the convergence mark and, for a cell without a finished
run, the store's reason (`table1`); the cells run under more than one dataset condition side by side
(`conditions_table`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.aggregate import seed_stats
from repro.experiments import row as catalogue_row
from repro.experiments import rows_in
from repro.reference import FRACTIONS, by_fraction
from repro.tracking.reader import StoreRuns, select
from repro.tracking.select import pick_profile
from repro.training.convergence import cell_convergence, run_floors


def _design(name: str, fraction: float) -> dict[str, Any]:
    """A Table 1 line's first columns, from the catalogue."""
    r = catalogue_row(name)
    return {
        "row": name,
        "fraction": fraction,
        "pretrain": int(r.pretrained),
        "joint_shuffle": int(r.joint_shuffle),
        "curriculum": r.curriculum,
        "baseline": r.baseline,
    }


def paper_table(path: str | Path) -> pd.DataFrame:
    """`paper_table1.csv` in long form: one row per (model, fraction), the design from the catalogue."""
    return pd.DataFrame(
        {
            **_design(r["model"], f),
            "paper_acc": r[f"acc{tag}_mean"],
            "paper_acc_std": r[f"acc{tag}_std"],
            "paper_mse": r[f"mse{tag}_mean"],
            "paper_mse_std": r[f"mse{tag}_std"],
        }
        for r, f, tag in by_fraction(path)
    )


def _with_other_rows(paper: pd.DataFrame, found: StoreRuns) -> pd.DataFrame:
    """``paper`` and, after it, a line per fraction (paper value NaN, printed "-") for every Table 1 row the
    paper does not have and that the store has a run of or the grid asks for."""
    present = {r.row for r in found.attempts} | {m.row for m in found.missing}
    other = [n for n in rows_in("table1") if n in present and n not in set(paper["row"])]
    lines = [
        {**_design(n, f), "paper_acc": math.nan, "paper_acc_std": math.nan, "paper_mse": math.nan,
         "paper_mse_std": math.nan}
        for n in other
        for f in FRACTIONS
    ]  # fmt: skip
    return pd.concat([paper, pd.DataFrame(lines)], ignore_index=True) if lines else paper


def cell_runs(
    runs: Sequence[Any], row: str, fraction: float, prefer: str | None = None
) -> tuple[str, list[Any]]:
    """The profile a Table 1 cell is read from and its finished runs under that profile, as the store's selector
    picks it (`repro.tracking.select.pick_profile`): ``prefer`` (the table's own profile) where it has a run of
    the cell, else the profile with the most runs of it (ties: the first by name). A cell's seeds never mix
    profiles; the comparisons read the same runs. ("", []) for a cell without a run."""
    at = select(runs, row, fraction)
    by_profile: dict[str, list[Any]] = {}
    for r in at:
        by_profile.setdefault(str(getattr(r, "profile", "") or ""), []).append(r)
    if not by_profile:
        return "", []
    name = pick_profile(by_profile, prefer)
    return name, by_profile[name]


def cell_floors(runs: Sequence[Any]) -> dict[str, float]:
    """The step-only floor (%) of every reading for a cell: the mean over its runs of each run's floor on its
    own validation counts (`repro.training.convergence.run_floors`); NaN where no run's counts are known."""
    out = {}
    per_run = [run_floors(r) for r in runs]
    for name in readings.READINGS:
        values = [f[name] for f in per_run if not math.isnan(f[name])]
        out[name] = 100 * float(np.mean(values)) if values else math.nan
    return out


def _predicts_joints(name: str) -> bool:
    """A catalogue row's joint MSE means something (`Row.predicts_joints`); a row outside the catalogue: yes."""
    try:
        return catalogue_row(name).predicts_joints
    except KeyError:
        return True


def table1(
    found: StoreRuns,
    paper: pd.DataFrame,
    reading: str = readings.DEFAULT_READING,
    selection: str = readings.DEFAULT_SELECTION,
    profile: str | None = None,
) -> pd.DataFrame:
    """Long table: every (row, fraction) of the paper, and of the other rows with runs (`_with_other_rows`),
    with our mean/std, n seeds, paper values, differences, and for a cell without a finished run the store's
    reason (`StoreRuns.reason`). ``acc`` is the accuracy under ``reading`` at ``selection`` (`repro.readings`);
    every other reading and selection is beside it as ``acc_<reading>_<selection>`` (and ``_std``). Each cell is
    read from one profile (`cell_runs`, ``profile`` preferred; column ``profile``); ``floor`` is the step-only
    floor (%) of ``reading`` on the cell's validation counts and ``acc_over_floor`` the accuracy minus it
    (points), ``floor_<reading>`` the floor of every reading (`cell_floors`)."""
    readings.check(reading, selection)
    out = []
    finished = found.frame(finished=True, reading=reading, selection=selection, every=True)
    for _, p in _with_other_rows(paper, found).iterrows():
        used, cell = cell_runs(found.runs, p["row"], float(p["fraction"]), profile)
        mine = finished[finished["run_id"].isin([r.run_id for r in cell])]
        line = dict(p)
        line["reading"], line["selection"], line["profile"] = reading, selection, used
        line["n_seeds"] = len(mine)
        line["seeds"] = ",".join(str(s) for s in sorted(mine["seed"]))
        joints = _predicts_joints(str(p["row"]))
        acc, mse = seed_stats(mine["acc"]), seed_stats(mine["mse"] if joints else [])
        line["acc"], line["acc_std"] = acc.mean, acc.std
        for sel in readings.SELECTIONS:
            for name in readings.READINGS:
                col = f"acc_{name}_{sel}"
                stat = seed_stats(mine[col]) if col in mine else seed_stats([])
                line[col], line[f"{col}_std"] = stat.mean, stat.std
        floors = cell_floors(cell)
        line["floor"] = floors[reading]
        line["acc_over_floor"] = line["acc"] - line["floor"]
        for name, value in floors.items():
            line[f"floor_{name}"] = value
        line["mse"], line["mse_std"] = mse.mean, mse.std
        line["acc_diff"] = line["acc"] - p["paper_acc"]
        line["mse_diff"] = line["mse"] - p["paper_mse"] if not math.isnan(line["mse"]) else math.nan
        line["note"] = found.reason(p["row"], p["fraction"]) or ""
        line["mark"], line["convergence"], line["n_converged"] = cell_convergence(cell)
        out.append(line)
    return pd.DataFrame(out)


def conditions_table(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The Table 1 cells run under more than one dataset condition, side by side: per condition the accuracy
    and joint MSE (mean, std, n seeds, convergence mark), and the difference to the first condition."""
    names = list(tables)
    keys = ["row", "fraction", "paper_acc", "paper_mse"]
    merged = None
    for c in names:
        t = tables[c][[*keys, "acc", "acc_std", "mse", "mse_std", "n_seeds", "mark", "convergence"]]
        t = t.rename(columns={k: f"{k}_{c}" for k in t.columns if k not in keys})
        merged = t if merged is None else merged.merge(t, on=keys, how="outer")
    assert merged is not None
    run = sum(merged[f"n_seeds_{c}"].fillna(0) > 0 for c in names)
    merged = merged[run > 0].reset_index(drop=True)
    for c in names[1:]:
        merged[f"acc_diff_{c}"] = merged[f"acc_{c}"] - merged[f"acc_{names[0]}"]
    return merged
