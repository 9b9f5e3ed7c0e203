"""`repro table`: Table 1 and the comparisons the paper draws, from the MLflow store alone.

For every Table 1 row and data fraction: mean (std over seeds, ddof = 1; `repro.aggregate`) of the validation
accuracy (%) and the joint MSE (x10^2) at the best checkpoint (lowest validation loss; `best/*` metrics), beside
the paper's value and the difference. The paper's rows always have a line; a row of the catalogue that the
paper does not have (a variant, a row beyond the paper) has one once the store holds a run of it or the grid
asks for it, with paper value "-". A cell that has no finished run says why (not in this profile's grid, or the
reason its run failed). A cell with a seed that has not converged (`repro.training.convergence`) is never a
plain number: it carries a dagger and a footnote naming the seed and why (`?`: convergence cannot be told).
Writes `paper_figures/table1.{md,csv,tex}` and `table1_comparisons.{md,csv}`; with runs of more than one
dataset condition (`dataset.conditions`), `table1_conditions.{md,csv}` puts them side by side.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.aggregate import seed_stats
from repro.experiments import (
    ACC,
    COMPARISONS,
    CURRICULUM_TABLE_NAMES,
    MSE,
    ROW_ORDER,
    is_embodied,
    row_index,
    row_order,
    rows_in,
)
from repro.experiments import row as catalogue_row
from repro.reference import FRACTIONS, by_fraction
from repro.stats import bootstrap_ci, hedges_g, welch
from repro.store import CellLike, StoreRuns, failure_reason, load_runs, select
from repro.training.convergence import (
    NOT_CONVERGED_MARK,
    UNKNOWN_MARK,
    cell_convergence,
    run_convergence,
    run_floors,
)
from repro.training.tracking import CONDITION_TAG, DEFAULT_CONDITION, Tracker

__all__ = [
    "ACC",
    "COMPARISONS",
    "MSE",
    "ROW_ORDER",
    "bootstrap_ci",
    "failure_reason",
    "paper_table",
    "write_tables",
]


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


def collect_runs(tracker: Tracker, keys: Iterable[CellLike] | None = None) -> StoreRuns:
    """The runs that count (`repro.store.load_runs`: only the cells ``keys`` when given)."""
    return load_runs(tracker, keys)


def cell_runs(
    runs: Sequence[Any], row: str, fraction: float, prefer: str | None = None
) -> tuple[str, list[Any]]:
    """The profile a Table 1 cell is read from and its finished runs under that profile: ``prefer`` (the
    table's own profile) where it has a run of the cell, else the profile with the most runs of it (ties: the
    first by name). A cell's seeds never mix profiles. ("", []) for a cell without a run."""
    at = select(runs, row, fraction)
    by_profile: dict[str, list[Any]] = {}
    for r in at:
        by_profile.setdefault(str(getattr(r, "profile", "") or ""), []).append(r)
    if not by_profile:
        return "", []
    if prefer is not None and prefer in by_profile:
        return prefer, by_profile[prefer]
    name = min(by_profile, key=lambda p: (-len(by_profile[p]), p))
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
        acc, mse = seed_stats(mine["acc"]), seed_stats(mine["mse"])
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


def every_profile(tracker: Tracker, found: StoreRuns, artifact_root: str | Path, dataset: str) -> StoreRuns:
    """``found`` (the runs of the table's own profile, from ``tracker``'s experiment) with the finished runs of
    every experiment in the same store (one per profile, conf/train.yaml `experiment_name`) on ``dataset``
    (the runs' `dataset` tag; a run without the tag counts): `with_other_profiles`."""
    others = []
    for exp in tracker.client.search_experiments():
        if exp.name == "Default":
            continue
        other = load_runs(Tracker(tracker.uri, artifact_root, exp.name))
        runs = [r for r in other.runs if r.tags.get("dataset", dataset) == dataset]
        others.append(StoreRuns(runs, [], []))
    return with_other_profiles(found, others)


def with_other_profiles(found: StoreRuns, others: Iterable[StoreRuns]) -> StoreRuns:
    """``found`` (the table's own profile's runs) and every finished run of ``others`` (the other profiles'
    runs, e.g. `load_runs` of every experiment of the store) under the same dataset condition, each run once:
    Table 1 shows every cell with a finished run, whatever profile produced it (`cell_runs` picks one profile
    per cell)."""
    seen = {r.run_id for r in found.runs}
    conditions = {r.condition for r in found.runs} or {DEFAULT_CONDITION}
    extra = []
    for other in others:
        for r in other.runs:
            if r.run_id not in seen and r.condition in conditions:
                seen.add(r.run_id)
                extra.append(r)
    runs = sorted([*found.runs, *extra], key=lambda r: (row_index(r.row), r.fraction, r.seed, r.profile))
    return StoreRuns(runs, found.missing, [*found.attempts, *extra])


def sequence_interval(
    runs: Sequence[Any], a: str, b: str, fraction: float, reading: str
) -> tuple[float, float] | None:
    """The 95 % interval of mean(a) - mean(b) from a bootstrap over validation sequences and seeds
    (`repro.stats.paired_difference`: the sequences drawn once for both rows, the seeds of each row apart), from
    the best-checkpoint captures of the finished runs; None when a run has no such capture or the rows were
    scored on different validation sets."""
    from repro import stats as repro_stats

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
    iv = repro_stats.paired_difference([s for _, s in sides[0]], [s for _, s in sides[1]])
    return iv.low, iv.high


def comparisons(
    found: StoreRuns,
    paper: pd.DataFrame,
    reading: str = readings.DEFAULT_READING,
    selection: str = readings.DEFAULT_SELECTION,
) -> pd.DataFrame:
    """The paper's pairwise comparisons per fraction and metric: difference of means over seeds, Welch's t
    test, Hedges' g and a bootstrap 95% interval of the difference: for the accuracy at the best checkpoint
    over validation sequences and seeds (`sequence_interval`), otherwise over seeds within each arm
    (`bootstrap_ci`; ``ci_over`` says which); the accuracy under ``reading`` at ``selection``."""
    finished = found.frame(finished=True, reading=reading, selection=selection)
    out = []
    for label, a, b in COMPARISONS:
        for f in FRACTIONS:
            for metric in ("acc", "mse"):
                xa = (
                    finished[(finished["row"] == a) & np.isclose(finished["fraction"], f)][metric]
                    .dropna()
                    .to_numpy()
                )
                xb = (
                    finished[(finished["row"] == b) & np.isclose(finished["fraction"], f)][metric]
                    .dropna()
                    .to_numpy()
                )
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
                }
                line["diff"] = line["mean_a"] - line["mean_b"]
                line["welch_t"], line["p_value"], line["welch_df"], _ = welch(xa, xb)
                line["hedges_g"] = hedges_g(xa, xb)
                per_sequence = None
                if metric == "acc" and selection == "best":
                    per_sequence = sequence_interval(found.runs, a, b, f, reading)
                line["ci_over"] = "sequences x seeds" if per_sequence else "seeds"
                line["ci_low"], line["ci_high"] = per_sequence or bootstrap_ci(xa, xb)
                if len(xa) or len(xb):
                    out.append(line)
    return pd.DataFrame(out)


# --- rendering ---------------------------------------------------------------------------------------
def _num(x: float, digits: int = 1) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _mean_std(m: float, s: float, digits: int = 1) -> str:
    if math.isnan(m):
        return "-"
    return f"{m:.{digits}f} ({_num(s, digits)})" if not math.isnan(s) else f"{m:.{digits}f}"


def _cell(line: pd.Series, metric: str) -> tuple[str, str, str]:
    digits = 1 if metric == "acc" else 2
    paper = _mean_std(line[f"paper_{metric}"], line[f"paper_{metric}_std"], digits)
    embodied = is_embodied(str(line["row"]))
    if metric == "acc" and not embodied and not math.isnan(line["paper_acc"]):
        paper = f"{line['paper_acc']:.1f} ({line['paper_acc_std']:.2f})"  # the paper prints these stds as fractions
    if line["note"]:
        ours = f"({line['note']})" if metric == "acc" or embodied else "-"
        return ours, paper, "-"
    ours = _mean_std(line[metric], line[f"{metric}_std"], digits)
    if ours != "-" and isinstance(line.get("mark"), str):
        ours += line["mark"]  # a seed not converged: never a plain number (footnote below the table)
    diff = line[f"{metric}_diff"]
    return ours, paper, "-" if math.isnan(diff) else f"{diff:+.{digits}f}"


def _profile_cell(line: pd.Series) -> str:
    """The profile a cell's runs come from ("-": no run)."""
    value = line.get("profile", "")
    return str(value) if isinstance(value, str) and value and int(line["n_seeds"]) else "-"


def _floor_cells(line: pd.Series) -> tuple[str, str]:
    """A cell's step-only floor (%) of its reading and the accuracy's distance from it (points)."""
    floor = line.get("floor", math.nan)
    if not isinstance(floor, float) or math.isnan(floor) or line["note"] or math.isnan(line["acc"]):
        return "-", "-"
    return f"{floor:.1f}", f"{line['acc'] - floor:+.1f}"


def _model_cell(name: str) -> str:
    """Table 1's "Model" cell: the row's name, and for a row the paper does not have, what it is."""
    r = catalogue_row(name)
    if r.in_paper:
        return name
    return f"{name} (variant of {r.variant_of})" if r.variant_of else f"{name} (not in the paper)"


def render_markdown(table: pd.DataFrame, caption: str) -> str:
    head = ["Model", "Pretrain", "Shuffle", "Curriculum"]
    for f in FRACTIONS:
        pct = f"{round(100 * f)}%"
        head += [
            f"profile {pct}",
            f"Acc {pct}",
            "paper",
            "diff",
            "floor",
            "vs floor",
            f"MSE {pct}",
            "paper",
            "diff",
        ]
    lines = [caption, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in row_order():
        sub = table[table["row"] == row]
        if sub.empty:
            continue
        first = sub.iloc[0]
        cells = [
            _model_cell(row),
            "yes" if first["pretrain"] else "no",
            "yes" if first["joint_shuffle"] else "no",
            CURRICULUM_TABLE_NAMES.get(first["curriculum"], first["curriculum"])
            + (f" ({first['baseline'].replace('_', ' ')})" if first["baseline"] else ""),
        ]
        for f in FRACTIONS:
            line = sub[np.isclose(sub["fraction"], f)].iloc[0]
            cells += [_profile_cell(line), *_cell(line, "acc"), *_floor_cells(line), *_cell(line, "mse")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + convergence_footnotes(table)


def convergence_footnotes(table: pd.DataFrame) -> str:
    """The footnotes of the marked cells: which seeds have not converged and why (docs/training.md)."""
    marked = table[table["mark"].fillna("").astype(str) != ""] if "mark" in table else table.iloc[:0]
    if marked.empty:
        return ""
    lines = [
        "",
        f"{NOT_CONVERGED_MARK} a seed of this cell has not converged (still learning or not learned; "
        f'docs/training.md, "Convergence"): its number is not a result. {UNKNOWN_MARK} convergence unknown '
        "(no history in the store).",
        "",
    ]
    for _, m in marked.iterrows():
        lines.append(f"- {m['mark']} {m['row']} {round(100 * m['fraction'])}%: {m['convergence']}")
    return "\n".join(lines) + "\n"


def wall_time_note(runs: pd.DataFrame) -> str:
    """A paragraph under Table 1: the finished runs' training time (their `train_wall_s` tags, measured on the
    machine that trained each) in all and per data fraction, and the precisions they trained in; empty when no
    finished run has the tag."""
    done = runs[(runs["status"] == "FINISHED") & runs["train_wall_s"].notna()] if len(runs) else runs
    if not len(done):
        return ""
    parts = [
        f"{round(100 * f)} %: {len(g)} runs, {g['train_wall_s'].sum() / 3600:.1f} h"
        for f, g in done.groupby("fraction", sort=True)
    ]
    precisions = ", ".join(f"{p} ({n})" for p, n in done["precision"].fillna("").value_counts().items())
    return (
        f"\nTraining time of these runs (`train_wall_s`, each measured where it trained; `table1_runs.csv` per "
        f"run): {done['train_wall_s'].sum() / 3600:.1f} h summed over runs ({'; '.join(parts)}); a grid "
        f"running `grid.parallel` of them at a time takes about this sum over that number. Precision: "
        f"{precisions}.\n"
    )


def render_latex(table: pd.DataFrame, caption: str) -> str:
    cols = "llll" + "lrr" * len(FRACTIONS)
    lines = [
        r"\begin{table*}[ht]",
        r"\centering",
        r"\caption{" + caption.replace("%", r"\%").replace("_", r"\_") + "}",
        r"\resizebox{\textwidth}{!}{%",
        r"\begin{tabular}{" + cols + "}",
        r"\toprule",
        "Model & Pretrain & Shuffle & Curriculum & "
        + " & ".join(
            rf"Profile {round(100 * f)}\% & Acc {round(100 * f)}\% & MSE {round(100 * f)}\%"
            for f in FRACTIONS
        )
        + r" \\",
        r"\midrule",
    ]
    for row in row_order():
        sub = table[table["row"] == row]
        if sub.empty:
            continue
        first = sub.iloc[0]
        cells = [
            _model_cell(row),
            r"\checkmark" if first["pretrain"] else r"$\times$",
            r"\checkmark" if first["joint_shuffle"] else r"$\times$",
        ]
        cells.append(
            CURRICULUM_TABLE_NAMES.get(first["curriculum"], first["curriculum"]).replace(
                "->", r"$\rightarrow$"
            )
        )
        for f in FRACTIONS:
            line = sub[np.isclose(sub["fraction"], f)].iloc[0]
            cells.append(_profile_cell(line).replace("_", r"\_"))
            for metric in ("acc", "mse"):
                ours, paper, _ = _cell(line, metric)
                ours = ours.replace(NOT_CONVERGED_MARK, r"$^\dagger$").replace(UNKNOWN_MARK, r"$^?$")
                text = f"{ours} [{paper}]"
                floor, over = _floor_cells(line)
                if metric == "acc" and floor != "-":
                    text += rf" \{{{floor}; {over}\}}"
                cells.append(text.replace("%", r"\%"))
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", "}"]
    lines.append(
        r"\\[2pt]\footnotesize{Accuracy: ours [paper] \{the step-only floor of the reading; ours $-$ floor\}.}"
    )
    if "mark" in table and (table["mark"].fillna("").astype(str) != "").any():
        lines.append(
            r"\\[2pt]\footnotesize{$^\dagger$ a seed has not converged (not a result); $^?$ convergence unknown.}"
        )
    lines.append(r"\end{table*}")
    return "\n".join(lines) + "\n"


def render_comparisons(comp: pd.DataFrame, caption: str) -> str:
    head = [
        "Comparison (a vs b)",
        "Data",
        "Metric",
        "a",
        "b",
        "diff a-b",
        "paper diff",
        "95% CI (bootstrap over)",
        "Welch t",
        "p",
        "Hedges g",
        "n",
    ]
    lines = [caption, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, c in comp.iterrows():
        digits = 1 if c["metric"].startswith("accuracy") else 2
        lines.append(
            "| "
            + " | ".join(
                [
                    f"{c['comparison']} ({c['a']} vs {c['b']})",
                    f"{round(100 * c['fraction'])}%",
                    c["metric"],
                    _num(c["mean_a"], digits),
                    _num(c["mean_b"], digits),
                    _num(c["diff"], digits),
                    _num(c["paper_diff"], digits),
                    "-"
                    if math.isnan(c["ci_low"])
                    else f"[{c['ci_low']:.{digits}f}, {c['ci_high']:.{digits}f}] ({c.get('ci_over', 'seeds')})",
                    _num(c["welch_t"], 2),
                    "-" if math.isnan(c["p_value"]) else f"{c['p_value']:.3g}",
                    _num(c["hedges_g"], 2),
                    f"{c['n_a']}/{c['n_b']}",
                ]
            )
            + " |"
        )
    return "\n".join(lines) + "\n"


def render_readings(table: pd.DataFrame, caption: str) -> str:
    """Every reading at every selection side by side, one line per (row, fraction) with runs: the table that says
    which of our numbers depends on how the accuracy is read (`repro.readings`)."""
    cols = [(n, s) for n in readings.READINGS for s in readings.SELECTIONS]
    head = [
        "Model",
        "Data",
        "n",
        *(f"{readings.READINGS[n].label}, {readings.SELECTIONS[s]}" for n, s in cols),
    ]
    head.append("paper")
    lines = [caption, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in row_order():
        for _, line in table[(table["row"] == row) & (table["n_seeds"] > 0)].iterrows():
            cells = [_model_cell(row), f"{round(100 * line['fraction'])}%", str(int(line["n_seeds"]))]
            for n, s in cols:
                cell = _mean_std(line[f"acc_{n}_{s}"], line[f"acc_{n}_{s}_std"])
                if (n, s) == (line["reading"], line["selection"]):
                    cell = f"**{cell}**"
                cells.append(cell)
            cells.append(_num(line["paper_acc"]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def readings_caption(reading: str, selection: str) -> str:
    return (
        "Every reading of our validation accuracy (%), mean (std over seeds): the prediction at the sequence's "
        "last real frame, at padded step 10, or over all padded steps against the running count; at the "
        "lowest-loss validation (the kept checkpoint), the last epoch, or the best over all validations (an "
        "optimistic diagnostic: it selects on the reported set). Bold: the reading Table 1 shows "
        f'(`table.reading={reading}`, `table.selection={selection}`; docs/discrepancies.md "The read-out" says '
        "why it is the default). A model with one prediction per sequence reads the same on all three."
    )


def caption_for(
    found: StoreRuns,
    profile: str,
    dataset: str,
    reading: str = readings.DEFAULT_READING,
    selection: str = readings.DEFAULT_SELECTION,
) -> str:
    done = found.frame(finished=True)
    seeds = sorted(set(done["seed"]))
    epochs = sorted(set(done["epochs"]))
    sizes = sorted(set(done["image_size"]))
    profiles = sorted({r.profile for r in found.runs if r.profile and r.profile != profile})
    others = (
        f"; a cell it has no finished run of is read from another profile's runs ({', '.join(profiles)})"
        if profiles
        else ""
    )
    return (
        f"Table 1 reproduced (profile `{profile}`{others}; the `profile` column names each cell's; dataset "
        f"`{dataset}`): validation accuracy (%), read at the "
        f"{readings.READINGS[reading].label} at the {readings.SELECTIONS[selection]} (`table.reading={reading}`, "
        f"`table.selection={selection}`; every reading side by side in `table1_readings.md`) and joint MSE "
        f"(x10^2) at the best checkpoint, mean (std over seeds, ddof = 1). Seeds {', '.join(map(str, seeds)) or '-'}; "
        f"{', '.join(map(str, epochs)) or '-'} epochs; {', '.join(map(str, sizes)) or '-'} px frames; "
        f"{len(done)} finished runs. `paper` is the paper's Table 1 value (its V-row stds are printed as fractions "
        f"there), `diff` = ours - paper. `floor` is the step-only floor of the reading on the cell's validation "
        f"counts (`repro.data.ceilings.floors`: what a predictor that knows only the step number scores; for a "
        f"model with one prediction per sequence, the majority class), `vs floor` = ours - floor."
    )


def write_tables(
    tracker: Tracker,
    paper_csv: str | Path,
    out_dir: str | Path,
    profile: str,
    dataset: str,
    keys: Iterable[CellLike] | None = None,
    found: StoreRuns | None = None,
    conditions: Mapping[str, StoreRuns] | None = None,
    reading: str = readings.DEFAULT_READING,
    selection: str = readings.DEFAULT_SELECTION,
) -> dict[str, Path]:
    """Table 1 and the comparisons into ``out_dir``, from the runs of the cells ``keys`` (every run when None),
    or from ``found`` when the caller has read the store already. ``conditions``: dataset condition -> its runs
    (the configured one included); where more than one has runs, `table1_conditions.{md,csv}` as well.
    ``reading``/``selection``: how Table 1 reads the accuracy (`repro.readings`); `table1_readings.md` has every
    reading."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    found = found if found is not None else collect_runs(tracker, keys)
    runs = found.frame(reading=reading, selection=selection, every=True)
    paper = paper_table(paper_csv)
    table = table1(found, paper, reading, selection, profile)
    comp = comparisons(found, paper, reading, selection)
    caption = caption_for(found, profile, dataset, reading, selection)
    paths = {
        "md": out_dir / "table1.md",
        "csv": out_dir / "table1.csv",
        "tex": out_dir / "table1.tex",
        "comparisons_md": out_dir / "table1_comparisons.md",
        "comparisons_csv": out_dir / "table1_comparisons.csv",
        "runs_csv": out_dir / "table1_runs.csv",
        "readings_md": out_dir / "table1_readings.md",
    }
    paths["md"].write_text(render_markdown(table, caption) + wall_time_note(runs))
    paths["readings_md"].write_text(render_readings(table, readings_caption(reading, selection)))
    table.to_csv(paths["csv"], index=False)
    paths["tex"].write_text(render_latex(table, caption))
    n_seeds = int(runs["seed"].nunique()) if "seed" in runs.columns and len(runs) else 0
    comp_caption = (
        f"The paper's comparisons on the runs of profile `{profile}`: difference of seed means (a - b), the "
        "paper's difference, a bootstrap 95% interval, Welch's t test over seeds and Hedges' g. The interval "
        "says what it resamples: for the accuracy at the best checkpoint, the validation sequences (drawn once "
        "for both rows, from each run's best capture) and the seeds of each row (`sequences x seeds`, "
        "`repro.stats.paired_difference`); otherwise the seeds within each arm only (`seeds`), which with "
        f"{n_seeds} seed(s) per arm takes few distinct values: read those as rough."
    )
    paths["comparisons_md"].write_text(render_comparisons(comp, comp_caption))
    comp.to_csv(paths["comparisons_csv"], index=False)
    status = {}
    for r in found.runs:
        d = run_convergence(r)
        status[r.run_id] = d.status if d is not None else "unknown"
    runs["convergence"] = [status.get(i, "") for i in runs["run_id"]] if len(runs) else []
    by_id = {r.run_id: r for r in found.attempts}
    floors = [run_floors(by_id[i]) if i in by_id else {} for i in runs["run_id"]]
    for name in readings.READINGS:
        runs[f"floor_{name}"] = [100 * f[name] if name in f else math.nan for f in floors]
    runs["acc_over_floor"] = runs["acc"] - runs[f"floor_{reading}"] if len(runs) else []
    runs.to_csv(paths["runs_csv"], index=False)
    if conditions and len([c for c, f in conditions.items() if f.runs]) > 1:
        side = conditions_table({c: table1(f, paper, reading, selection) for c, f in conditions.items()})
        paths["conditions_md"] = out_dir / "table1_conditions.md"
        paths["conditions_csv"] = out_dir / "table1_conditions.csv"
        paths["conditions_md"].write_text(render_conditions(side, profile))
        side.to_csv(paths["conditions_csv"], index=False)
    return paths


def condition_runs(
    tracker: Tracker,
    cfg: Any,
    overrides: Sequence[str],
    keys: Iterable[CellLike],
    cache_dir: str | Path | None = None,
) -> dict[str, StoreRuns]:
    """The grid's runs under each dataset condition that has runs in the store: the configured condition's
    (its cells ``keys``), and every other condition's cells composed with ``dataset.conditions=<c>`` and the
    same overrides (each condition's run keys hold its own dataset's content hash)."""
    from repro.config import compose
    from repro.data.format import CONDITIONS
    from repro.grid.cells import grid_cells

    configured = str(cfg.dataset.get("conditions") or DEFAULT_CONDITION)
    out = {configured: load_runs(tracker, keys, cache_dir=cache_dir)}
    tagged = {r.data.tags.get(CONDITION_TAG, DEFAULT_CONDITION) for r in tracker.runs()}
    base = [o for o in overrides if o.lstrip("+").split("=", 1)[0] != "dataset.conditions"]
    for c in CONDITIONS:
        if c == configured or c not in tagged:
            continue
        extra = [*base, f"dataset.conditions={c}"]
        try:
            cells = grid_cells(compose("train", [f"profile={cfg.profile_name}", *extra]), extra)
        except Exception as err:  # noqa: BLE001 - that condition's dataset is gone: say so, table the rest
            print(f"[table] dataset condition {c}: its runs cannot be matched ({type(err).__name__}: {err})")
            continue
        out[c] = load_runs(tracker, cells, cache_dir=cache_dir)
    return out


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


def _condition_cell(r: pd.Series, metric: str, c: str, digits: int) -> str:
    n = int(r[f"n_seeds_{c}"]) if not pd.isna(r[f"n_seeds_{c}"]) else 0
    if n == 0 or pd.isna(r[f"{metric}_{c}"]):
        return "-"
    mark = r[f"mark_{c}"] if isinstance(r[f"mark_{c}"], str) else ""
    return f"{_mean_std(r[f'{metric}_{c}'], r[f'{metric}_std_{c}'], digits)}{mark} n={n}"


def render_conditions(side: pd.DataFrame, profile: str) -> str:
    names = [c.removeprefix("n_seeds_") for c in side.columns if c.startswith("n_seeds_")]
    head = (
        ["Model", "Data", "paper acc"]
        + [f"acc {c}" for c in names]
        + [f"{c} - {names[0]}" for c in names[1:]]
    )
    head += [f"MSE {c}" for c in names]
    lines = [
        f"Table 1 under each dataset condition (profile `{profile}`; docs/simulation.md): validation accuracy (%) "
        "and joint MSE (x10^2) at the best checkpoint, mean (std over seeds) and n seeds; "
        f"{NOT_CONVERGED_MARK}: a seed has not converged (table1.md's footnotes).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for _, r in side.iterrows():
        cells = [str(r["row"]), f"{round(100 * r['fraction'])}%", _num(r["paper_acc"])]
        cells += [_condition_cell(r, "acc", c, 1) for c in names]
        cells += [_num(r[f"acc_diff_{c}"]) if not pd.isna(r[f"acc_diff_{c}"]) else "-" for c in names[1:]]
        cells += [_condition_cell(r, "mse", c, 2) for c in names]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
