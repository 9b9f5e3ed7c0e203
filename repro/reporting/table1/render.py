"""Table 1 rendered: `table1_rows` builds every row once (the cells of each data fraction: profile, ours, paper,
difference, the step-only floor, ours - floor), and `render_markdown` and `render_latex` lay the same rows out,
each in its format (markdown: one column per cell; LaTeX: "ours [paper] {floor; vs floor}"). Also the readings,
comparisons and dataset-condition tables, the captions and the footnotes.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from repro import readings
from repro.experiments import CURRICULUM_TABLE_NAMES, is_embodied, row_order
from repro.experiments import row as catalogue_row
from repro.reference import FRACTIONS
from repro.tracking.reader import StoreRuns
from repro.training.convergence import NOT_CONVERGED_MARK, UNKNOWN_MARK


# --- cells -------------------------------------------------------------------------------------------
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


# --- Table 1's rows, one builder for both formats ----------------------------------------------------
@dataclasses.dataclass(frozen=True)
class MetricCells:
    """One metric of one cell: ours (mean (std), a convergence mark, or the reason in parentheses), the paper's
    value and the difference ("-" where there is none)."""

    ours: str
    paper: str
    diff: str


@dataclasses.dataclass(frozen=True)
class FractionCells:
    """One data fraction of a Table 1 row: the profile its runs come from, the accuracy, the step-only floor
    and the accuracy's distance from it, the joint MSE."""

    fraction: float
    profile: str
    acc: MetricCells
    floor: str
    over: str
    mse: MetricCells


@dataclasses.dataclass(frozen=True)
class Row:
    """One line of Table 1: the model and its design, then its cells at every data fraction."""

    model: str
    pretrain: bool
    shuffle: bool
    curriculum: str  # as the paper's table names it ("Easy->Hard")
    baseline: str  # "" for a row that is no baseline
    fractions: tuple[FractionCells, ...]


def table1_rows(table: pd.DataFrame) -> list[Row]:
    """Table 1's lines in the catalogue's order (`repro.experiments.row_order`), each row of ``table`` (`table1`'s
    long frame) with its cells at every fraction; what both `render_markdown` and `render_latex` print."""
    out = []
    for row in row_order():
        sub = table[table["row"] == row]
        if sub.empty:
            continue
        first = sub.iloc[0]
        fractions = []
        for f in FRACTIONS:
            line = sub[np.isclose(sub["fraction"], f)].iloc[0]
            floor, over = _floor_cells(line)
            fractions.append(
                FractionCells(
                    f, _profile_cell(line), MetricCells(*_cell(line, "acc")), floor, over,
                    MetricCells(*_cell(line, "mse")),
                )
            )  # fmt: skip
        out.append(
            Row(
                _model_cell(row),
                bool(first["pretrain"]),
                bool(first["joint_shuffle"]),
                CURRICULUM_TABLE_NAMES.get(first["curriculum"], first["curriculum"]),
                str(first["baseline"]) if first["baseline"] else "",
                tuple(fractions),
            )
        )
    return out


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
    for r in table1_rows(table):
        baseline = f" ({r.baseline.replace('_', ' ')})" if r.baseline else ""
        cells = [r.model, _yes(r.pretrain), _yes(r.shuffle), r.curriculum + baseline]
        for c in r.fractions:
            cells += [
                c.profile,
                c.acc.ours,
                c.acc.paper,
                c.acc.diff,
                c.floor,
                c.over,
                c.mse.ours,
                c.mse.paper,
                c.mse.diff,
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + convergence_footnotes(table)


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
    for r in table1_rows(table):
        cells = [r.model, _tick(r.pretrain), _tick(r.shuffle), r.curriculum.replace("->", r"$\rightarrow$")]
        for c in r.fractions:
            acc = f"{_tex_marks(c.acc.ours)} [{c.acc.paper}]"
            if c.floor != "-":
                acc += rf" \{{{c.floor}; {c.over}\}}"
            mse = f"{_tex_marks(c.mse.ours)} [{c.mse.paper}]"
            cells += [c.profile.replace("_", r"\_"), acc.replace("%", r"\%"), mse.replace("%", r"\%")]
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


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def _tick(flag: bool) -> str:
    return r"\checkmark" if flag else r"$\times$"


def _tex_marks(text: str) -> str:
    """The convergence marks as LaTeX superscripts."""
    return text.replace(NOT_CONVERGED_MARK, r"$^\dagger$").replace(UNKNOWN_MARK, r"$^?$")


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


def selection_label(selection: str) -> str:
    """A selection as a column names it; an optimistic one (`readings.OPTIMISTIC`) says so."""
    label = readings.SELECTIONS[selection]
    return f"{label} (optimistic)" if selection in readings.OPTIMISTIC else label


FAMILIES = ("embodied", "vision-only")


def row_family(name: str) -> str | None:
    """The family a row's max excess is pooled in: "embodied" for an embodied model that sees both its joints
    and its frames, "vision-only" for a vision-only model; None for a stream ablation (joints zeroed, no visual
    stream, a clock) or a row outside the catalogue, which belong to neither."""
    try:
        r = catalogue_row(name)
    except KeyError:
        return None
    if not r.embodied:
        return "vision-only"
    ablated = (
        str(r.overrides.get("model.zero_inputs", "none")) != "none"
        or r.overrides.get("model.visual_stream", True) is False
    )
    return None if ablated else "embodied"


def max_excess(table: pd.DataFrame, reading: str, optimistic: str = "max") -> pd.DataFrame:
    """The optimistic selection's measured excess over the lowest-loss one, per data fraction and row family
    (`row_family`): the mean over the family's rows with runs of (``optimistic`` - ``best``) seed means of
    ``reading``, in points, with the rows it pools; one line per fraction, the embodied minus the vision-only
    excess beside (how much a gap between the families selected at ``optimistic`` is inflated)."""
    out = []
    col, base = f"acc_{reading}_{optimistic}", f"acc_{reading}_{readings.DEFAULT_SELECTION}"
    have = table[(table["n_seeds"] > 0)] if len(table) else table
    for f in FRACTIONS:
        line: dict[str, object] = {"fraction": f, "reading": reading, "selection": optimistic}
        at = have[np.isclose(have["fraction"], f)] if len(have) else have
        for fam in FAMILIES:
            sub = at[[row_family(str(r)) == fam for r in at["row"]]] if len(at) else at
            diffs = (sub[col] - sub[base]).dropna() if len(sub) else pd.Series(dtype=float)
            line[fam] = float(diffs.mean()) if len(diffs) else math.nan
            line[f"{fam}_rows"] = ", ".join(str(r) for r in sub.loc[diffs.index, "row"]) if len(diffs) else ""
        line["gap_inflation"] = line["embodied"] - line["vision-only"]  # type: ignore[operator]
        out.append(line)
    return pd.DataFrame(out)


def render_max_excess(table: pd.DataFrame, names: Sequence[str]) -> str:
    """`max_excess` of each reading of ``names`` as a paragraph and one small table, for the markdown files."""
    ex = pd.concat([max_excess(table, n) for n in names], ignore_index=True)
    ex = ex[ex[["embodied", "vision-only"]].notna().any(axis=1)]
    which = f"the {readings.READINGS[names[0]].label}" if len(names) == 1 else "each reading"
    lines = [
        "",
        "The max over validations is optimistic: it selects on the reported set, and flatters a volatile curve "
        f"more than a steady one. Its measured excess over the lowest-loss validation under {which} (points, "
        "mean over the family's rows with runs of max - lowest loss; embodied: the embodied rows that see joints "
        "and frames; vision-only: the single-image and pooling rows; the stream ablations belong to neither), "
        "and by how much it inflates a max-selected embodied - vision-only gap:",
        "",
    ]
    if ex.empty:
        return "\n".join([*lines, "(no cell has runs of both selections)", ""])
    lines += [
        "| Data | reading | embodied: max - lowest loss | vision-only: max - lowest loss | embodied - vision-only |",
        "|---|---|---|---|---|",
    ]
    for _, e in ex.iterrows():
        cells = [f"{round(100 * e['fraction'])}%", readings.READINGS[e["reading"]].label]
        for fam in FAMILIES:
            cells.append("-" if math.isnan(e[fam]) else f"{e[fam]:+.1f} ({e[f'{fam}_rows']})")
        gap = e["gap_inflation"]
        cells.append("-" if math.isnan(gap) else f"{gap:+.1f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_selections(table: pd.DataFrame, reading: str) -> str:
    """Table 1's accuracy under each selection (its reading), one line per (row, fraction) with runs, and the
    max's excess per family (`render_max_excess`): printed under Table 1."""
    label = readings.READINGS[reading].label
    head = ["Model", "Data", "n", *(selection_label(s) for s in readings.SELECTIONS), "paper"]
    lines = [
        "",
        f"Every cell under each selection (the {label}, mean (std over seeds); `table.selection=` picks the one "
        f"shown above; every reading in `table1_readings.md`). The paper's column: {readings.PAPER_SELECTION_WHY}, "
        "so compare it with that column, and read the gap between rows under every column:",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in row_order():
        for _, line in table[(table["row"] == row) & (table["n_seeds"] > 0)].iterrows():
            cells = [_model_cell(row), f"{round(100 * line['fraction'])}%", str(int(line["n_seeds"]))]
            for s in readings.SELECTIONS:
                cell = _mean_std(line[f"acc_{reading}_{s}"], line[f"acc_{reading}_{s}_std"])
                cells.append(f"**{cell}**" if s == line["selection"] else cell)
            cells.append(_num(line["paper_acc"]))
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n" + render_max_excess(table, [reading])


def render_readings(table: pd.DataFrame, caption: str) -> str:
    """Every reading at every selection side by side, one line per (row, fraction) with runs: the table that says
    which of our numbers depends on how the accuracy is read (`repro.readings`); under it, the max's excess over
    the lowest loss per family at every reading (`render_max_excess`)."""
    cols = [(n, s) for n in readings.READINGS for s in readings.SELECTIONS]
    head = [
        "Model",
        "Data",
        "n",
        *(f"{readings.READINGS[n].label}, {selection_label(s)}" for n, s in cols),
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
    return "\n".join(lines) + "\n" + render_max_excess(table, list(readings.READINGS))


def readings_caption(reading: str, selection: str) -> str:
    return (
        "Every reading of our validation accuracy (%), mean (std over seeds): the prediction at the sequence's "
        "last real frame, at padded step 10, or over all padded steps against the running count; at the "
        "lowest-loss validation (the kept checkpoint), the last epoch, the mean of the last 20 % of the "
        "validations (robust: no single epoch), or the best over all validations (optimistic: it selects on the "
        "reported set; its excess per family is under the table). Bold: the reading Table 1 shows "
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
        f"{readings.READINGS[reading].label} at the {selection_label(selection)} (`table.reading={reading}`, "
        f"`table.selection={selection}`; every reading side by side in `table1_readings.md`) and joint MSE "
        f"(x10^2) at the best checkpoint, mean (std over seeds, ddof = 1). Seeds {', '.join(map(str, seeds)) or '-'}; "
        f"{', '.join(map(str, epochs)) or '-'} epochs; {', '.join(map(str, sizes)) or '-'} px frames; "
        f"{len(done)} finished runs. `paper` is the paper's Table 1 value (its V-row stds are printed as fractions "
        f"there), `diff` = ours - paper. `floor` is the step-only floor of the reading on the cell's validation "
        f"counts (`repro.data.ceilings.floors`: what a predictor that knows only the step number scores; for a "
        f"model with one prediction per sequence, the majority class), `vs floor` = ours - floor."
    )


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
