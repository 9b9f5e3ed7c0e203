"""Table 2: RSA rho, linear-dynamics R^2 and rotation quality per condition, fraction and LSTM layer.

Paper, Results "Biologically plausible representations and dynamics emerge spontaneously", Table 2 (E3, E6,
E9, E12 x 10/50/100 % x Layer 1/2, random curriculum, epoch 250). Computed from the hidden-state captures of the
tracked runs with `repro.analysis`, beside the paper's values (`repro/reference/paper_table2.csv`).

Layers: the paper follows the official analysis, whose "Layer1" is the TOP LSTM layer (the one feeding the heads)
and "Layer2" the bottom one (docs/discrepancies.md). Captures store bottom -> top (`hidden_layer1` = bottom), so
paper L1 = `hidden_layer2`, paper L2 = `hidden_layer1`.

jPCA: all three methods of `repro.analysis.JPCA` are computed. "official" is what produced the paper's numbers
(`JPCA(method="official")` on the 11-step condition means with the PCA fitted on all N*T states): Table 2's
R^2 = its `r2_full_`, Quality = its `rotation_quality_`. "churchland" is Churchland et al. 2012's method (preState
regressor, cross-condition mean subtracted, soft normalisation), "midpoint" the package's earlier default.
RSA: Spearman rho of the count-mean RDM against |i - j| (tie-corrected, as the paper).

Baselines (docs/analysis.md, "Baselines"): beside each trained value, the same run's earliest capture
("baseline", a near-untrained network) and the trained capture at the padded last step ("step_matched", where
every count has had the same number of steps): `per_run_table` on each, merged by `table2(...)` into
`<column>_baseline` and `<column>_step_matched`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro.aggregate import seed_stats
from repro.analysis import JPCA_VARIANTS, RepresentationalSimilarity, fit_jpca, sequence_states
from repro.experiments import rows_in
from repro.reference import FRACTIONS, by_fraction

TABLE2_ROWS = rows_in("table2")
# paper layer name -> capture array (official naming: "Layer1" = top LSTM layer)
PAPER_LAYERS: dict[str, str] = {"L1": "hidden_layer2", "L2": "hidden_layer1"}
LAYER_LABELS = {"L1": "L1 (top LSTM layer)", "L2": "L2 (bottom LSTM layer)"}
PAPER_METRICS = {"rsa": "rsa_rho", "r2": "r2_official", "quality": "quality_official"}
BASELINES = ("baseline", "step_matched")  # column suffixes beside the trained value


_JPCA_VALUES = {
    "r2": "r2_full_",
    "r2_skew": "r2_skew_",
    "rotational_share": "rotational_share_",
    "quality": "rotation_quality_",
    "quality_mad": "rotation_quality_mad_",
    "rotation_variance_fraction": "rotation_variance_fraction_",
    "omega": "rotation_frequency_rad_per_step_",
    "phase_r": "phase_r_",
    "phase_slope": "phase_slope_deg_per_count_",
}


def layer_dynamics(
    capture: Mapping[str, np.ndarray], layer: str, step: str = "true_final", n_permutations: int = 10000
) -> dict[str, Any]:
    """Every Table 2 number (and the variants) for one capture and one layer: RSA at ``step`` (with a
    permutation p from ``n_permutations`` relabellings, 0 skips it), at the padded step, the official code's
    RSA, and per jPCA method ``<value>_<method>`` for the values of ``_JPCA_VALUES``."""
    n = capture["ball_count"]
    rsa = RepresentationalSimilarity(n_permutations=n_permutations).fit(
        sequence_states(capture, layer, step), n
    )
    padded = sequence_states(capture, layer, "padded_last")
    rsa_padded = RepresentationalSimilarity(n_permutations=0).fit(padded, n)
    # The official analysis: step-10 state, empty count-0 class, RDM / max (reference notes section 6, RSA).
    rsa_code = RepresentationalSimilarity(n_permutations=0, empty_zero_count=True, normalize_rdm=True).fit(
        padded, n
    )
    out: dict[str, Any] = {
        "n_counts": int(rsa.counts_.size),
        "rsa_rho": rsa.rho_,
        "rsa_p": rsa.p_value_,
        "rsa_permutation_p": rsa.permutation_p_value_ if n_permutations else math.nan,
        "rsa_rho_a": rsa.rho_a_,
        "rsa_rho_padded_last": rsa_padded.rho_,
        "rsa_rho_official_code": rsa_code.rho_,
    }
    for method in JPCA_VARIANTS:
        fit = fit_jpca(capture, layer, method, step)
        out.update({f"{name}_{method}": float(getattr(fit, attr)) for name, attr in _JPCA_VALUES.items()})
    return out


VALUE_COLUMNS = [
    "n_counts",
    "rsa_rho",
    "rsa_p",
    "rsa_permutation_p",
    "rsa_rho_a",
    "rsa_rho_padded_last",
    "rsa_rho_official_code",
    *[f"{name}_{method}" for method in JPCA_VARIANTS for name in _JPCA_VALUES],
]
# Values that depend on the state step; the others (jPCA fits over all 11 steps, the padded-step RSA) are the
# same at every step, so they get no step-matched column.
STEP_DEPENDENT = [
    "rsa_rho",
    "rsa_rho_a",
    *[f"{v}_{m}" for m in JPCA_VARIANTS for v in ("phase_r", "phase_slope")],
]


def per_run_table(
    entries: Iterable[tuple[Any, Mapping[str, np.ndarray]]],
    step: str = "true_final",
    n_permutations: int = 10000,
) -> pd.DataFrame:
    """One line per (run, paper layer) from ``(RunRecord, capture)`` pairs; an analysis that cannot run (e.g.
    fewer than 3 counts in a smoke validation set) gives NaNs and the reason in ``note``."""
    lines = []
    for run, capture in entries:
        for paper_layer, array in PAPER_LAYERS.items():
            line: dict[str, Any] = {
                "row": run.row,
                "fraction": run.fraction,
                "seed": run.seed,
                "run_id": run.run_id,
                "layer": paper_layer,
                "array": array,
                "epoch": int(capture["epoch"]) if "epoch" in capture else -1,
                "note": "",
            }
            try:
                line.update(layer_dynamics(capture, array, step, n_permutations))
            except ValueError as err:
                line.update(dict.fromkeys(VALUE_COLUMNS, math.nan))
                line["note"] = f"analysis failed: {err}"
            lines.append(line)
    cols = ["row", "fraction", "seed", "run_id", "layer", "array", "epoch", *VALUE_COLUMNS, "note"]
    return pd.DataFrame(lines, columns=cols)


def baseline_tables(
    trained: Sequence[tuple[Any, Mapping[str, np.ndarray]]],
    first: Sequence[tuple[Any, Mapping[str, np.ndarray] | None]],
    step: str = "true_final",
) -> dict[str, pd.DataFrame]:
    """The per-run tables beside the trained one: "baseline" = each run's earliest capture (``first``, pairs
    of RunRecord and capture, None where a run has none) at ``step``; "step_matched" = the trained captures at
    the padded last step. No permutation p-values (only the trained table has them)."""
    return {
        "baseline": per_run_table([(r, c) for r, c in first if c is not None], step, n_permutations=0),
        "step_matched": per_run_table(trained, "padded_last", n_permutations=0),
    }


def paper_table2(path: str | Path) -> pd.DataFrame:
    """`paper_table2.csv` in long form: one line per (model, layer, fraction) with paper_rsa/r2/quality."""
    return pd.DataFrame(
        {
            "row": r["model"],
            "layer": r["layer"],
            "pretrain": int(r["pretrain"]),
            "shuffle": int(r["shuffle"]),
            "fraction": f,
            "paper_rsa": float(r[f"rsa{tag}"]),
            "paper_r2": float(r[f"r2_{tag}"]),
            "paper_quality": float(r[f"quality{tag}"]),
        }
        for r, f, tag in by_fraction(path)
    )


def _cell(per_run: pd.DataFrame, row: str, layer: str, fraction: float) -> pd.DataFrame:
    return per_run[
        (per_run["row"] == row) & (per_run["layer"] == layer) & np.isclose(per_run["fraction"], fraction)
    ]


def table2(
    per_run: pd.DataFrame,
    paper: pd.DataFrame,
    reasons: Mapping[tuple[str, float], str] | None = None,
    baselines: Mapping[str, pd.DataFrame] | None = None,
) -> pd.DataFrame:
    """Mean (std over seeds, ddof 1) of every value per (row, layer, fraction) of the paper's Table 2, the
    paper's value and the difference (ours - paper) for RSA rho, R^2 and quality (official jPCA).

    ``baselines`` ("baseline", "step_matched": per-run tables of the same runs, `baseline_tables`) add the seed
    mean of every value as ``<column>_baseline`` and of the step-dependent ones as ``<column>_step_matched``,
    and ``baseline_n_seeds``, ``baseline_epochs`` (the seeds and epochs of the baseline captures)."""
    reasons = reasons or {}
    baselines = baselines or {}
    out = []
    for _, p in paper.iterrows():
        mine = _cell(per_run, p["row"], p["layer"], p["fraction"])
        line: dict[str, Any] = dict(p)
        ok = mine[mine["note"] == ""]
        line["n_seeds"] = len(ok)
        line["seeds"] = ",".join(str(s) for s in sorted(ok["seed"]))
        line["epochs"] = ",".join(str(e) for e in sorted(set(ok["epoch"])))
        for col in VALUE_COLUMNS:
            stats = seed_stats(ok[col].astype(float))
            line[col], line[f"{col}_std"] = stats.mean, stats.std
        for kind, other in baselines.items():
            theirs = _cell(other, p["row"], p["layer"], p["fraction"])
            theirs = theirs[theirs["note"] == ""]
            for col in VALUE_COLUMNS if kind == "baseline" else STEP_DEPENDENT:
                line[f"{col}_{kind}"] = seed_stats(theirs[col].astype(float)).mean
            if kind == "baseline":
                line["baseline_n_seeds"] = len(theirs)
                line["baseline_epochs"] = ",".join(str(e) for e in sorted(set(theirs["epoch"])))
        for short, col in PAPER_METRICS.items():
            line[f"{short}_diff"] = line[col] - line[f"paper_{short}"]
        if len(ok):
            line["note"] = ""
        elif len(mine):
            line["note"] = mine["note"].iloc[0]
        else:
            line["note"] = reasons.get((str(p["row"]), float(p["fraction"])), "not run")
        out.append(line)
    return pd.DataFrame(out)


# --- rendering ---------------------------------------------------------------------------------------
def _v(x: float, digits: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _ms(line: Mapping[str, Any], col: str, digits: int = 2) -> str:
    m, s = line[col], line.get(f"{col}_std", math.nan)
    if isinstance(m, float) and math.isnan(m):
        return "-"
    return f"{m:.{digits}f} ({s:.{digits}f})" if not math.isnan(s) else f"{m:.{digits}f}"


def _d(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:+.2f}"


def _get(line: Mapping[str, Any], col: str) -> float:
    value = line.get(col, math.nan)
    return math.nan if value is None else float(value)


def _trio(line: Mapping[str, Any], col: str, step_matched: bool = False) -> str:
    """ "trained / baseline" or "trained / baseline / step-matched" of one value (2 decimals)."""
    parts = [_get(line, col), _get(line, f"{col}_baseline")]
    if step_matched:
        parts.append(_get(line, f"{col}_step_matched"))
    return " / ".join(_v(x) for x in parts)


MAIN_HEAD = [
    "Model", "Layer (paper naming)", "Pretrain", "Shuffle", "Data", "n",
    "RSA ρ", "baseline", "step-matched", "paper", "diff",
    "R² (official)", "baseline", "paper", "diff",
    "Quality (official)", "baseline", "paper", "diff",
]  # fmt: skip
VARIANT_VALUES = (("r2", "R²", False), ("r2_skew", "R²skew", False), ("quality", "Quality", False),
                  ("phase_r", "phase r", True))  # fmt: skip


def render_markdown(table: pd.DataFrame, caption: str) -> str:
    """Table 2 beside the paper with the baseline and step-matched columns, then every jPCA method."""
    head = MAIN_HEAD
    lines = [caption, "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, t in table.iterrows():
        cells = [
            t["row"],
            LAYER_LABELS[t["layer"]],
            "yes" if t["pretrain"] else "no",
            "yes" if t["shuffle"] else "no",
            f"{round(100 * t['fraction'])}%",
            str(t["n_seeds"]),
        ]
        if t["note"]:
            cells += [f"({t['note']})", "-", "-", _v(t["paper_rsa"]), "-", "-", "-", _v(t["paper_r2"]), "-"]
            cells += ["-", "-", _v(t["paper_quality"]), "-"]
        else:
            cells += [
                _ms(t, "rsa_rho"),
                _v(_get(t, "rsa_rho_baseline")),
                _v(_get(t, "rsa_rho_step_matched")),
                _v(t["paper_rsa"]),
                _d(t["rsa_diff"]),
                _ms(t, "r2_official"),
                _v(_get(t, "r2_official_baseline")),
                _v(t["paper_r2"]),
                _d(t["r2_diff"]),
                _ms(t, "quality_official"),
                _v(_get(t, "quality_official_baseline")),
                _v(t["paper_quality"]),
                _d(t["quality_diff"]),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += [
        "",
        "jPCA, all three methods (`official`: the paper's code; `churchland`: Churchland et al. 2012; `midpoint`: "
        "the package's earlier default). Each cell: trained / baseline; phase r (terminal phase vs count): "
        "trained / baseline / step-matched (phase read at the padded step). R² = `r2_full_`, R²skew = `r2_skew_`, "
        "Quality = `rotation_quality_`; the fits use all 11 steps, so only the phase depends on the state step.",
        "",
    ]
    head2 = ["Condition (model, layer, data)", "n"] + [
        f"{label} ({method})" for method in JPCA_VARIANTS for _, label, _ in VARIANT_VALUES
    ]
    lines += ["| " + " | ".join(head2) + " |", "|" + "---|" * len(head2)]
    for _, t in table.iterrows():
        cells = [f"{t['row']}, {t['layer']}, {round(100 * t['fraction'])}%", str(t["n_seeds"])]
        if t["note"]:
            cells += ["-"] * (len(head2) - 2)
        else:
            cells += [_trio(t, f"{v}_{m}", sm) for m in JPCA_VARIANTS for v, _, sm in VARIANT_VALUES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_latex(table: pd.DataFrame, caption: str) -> str:
    """The paper's wide layout; each cell "ours [paper]" (official jPCA), "not run" where absent."""
    lines = [
        r"\begin{table*}[ht]",
        r"\centering",
        r"\caption{" + caption.replace("%", r"\%").replace("_", r"\_").replace("ρ", r"$\rho$") + "}",
        r"\resizebox{\textwidth}{!}{%",
        r"\begin{tabular}{ll cc " + "ccc " * len(FRACTIONS) + "}",
        r"\toprule",
        r"Model & Layer & Pretrain & Shuffle & "
        + " & ".join(rf"\multicolumn{{3}}{{c}}{{{round(100 * f)}\% Data}}" for f in FRACTIONS)
        + r" \\",
        r" & & & & " + " & ".join([r"RSA $\rho$ & $R^2$ & Quality"] * len(FRACTIONS)) + r" \\",
        r"\midrule",
    ]
    for (row, layer), sub in table.groupby(["row", "layer"], sort=False):
        first = sub.iloc[0]
        cells = [
            str(row),
            str(layer),
            r"\checkmark" if first["pretrain"] else r"\texttimes",
            r"\checkmark" if first["shuffle"] else r"\texttimes",
        ]
        for f in FRACTIONS:
            t = sub[np.isclose(sub["fraction"], f)].iloc[0]
            for short, col in PAPER_METRICS.items():
                ours = f"({t['note']})" if t["note"] else _v(t[col])
                cells.append(f"{ours} [{_v(t[f'paper_{short}'])}]")
        lines.append(" & ".join(cells) + r" \\")
    lines += [r"\bottomrule", r"\end{tabular}", "}", r"\end{table*}"]
    return "\n".join(lines) + "\n"


def caption_for(
    per_run: pd.DataFrame, profile: str, capture: str, step: str, baseline: pd.DataFrame | None = None
) -> str:
    ok = per_run[per_run["note"] == ""]
    seeds = sorted(set(ok["seed"]))
    epochs = sorted(set(ok["epoch"]))
    where = (
        "the true final step (step n for count n)" if step == "true_final" else "the padded last step (10)"
    )
    if baseline is not None and len(baseline):
        base_epochs = ", ".join(map(str, sorted(set(baseline[baseline["note"] == ""]["epoch"])))) or "-"
        base = (
            f"`baseline` = the same runs' earliest hidden-state capture (epoch {base_epochs}: a near-untrained "
            "network, what a network that learned nothing gets), same state step; `step-matched` = the trained "
            "capture at the padded step 10, where every count has had the same number of steps (step and count "
            "cannot be told apart at the true final step). "
        )
    else:
        base = "No baseline captures were given (`baseline`, `step-matched`: -). "
    return (
        f"Table 2 reproduced (profile `{profile}`; hidden states of the {capture} capture, epoch "
        f"{', '.join(map(str, epochs)) or '-'}; seeds {', '.join(map(str, seeds)) or '-'}). Mean (std over seeds, "
        f"ddof = 1). Layer names follow the paper / official code: L1 = top LSTM layer (`hidden_layer2`), L2 = "
        f"bottom (`hidden_layer1`). RSA ρ: Spearman ρ between the RDM of count means at {where} and |i - j|. "
        'R² and Quality (official): `JPCA(method="official")`, the variant that produced the paper\'s numbers '
        "(R² = `r2_full_`, Quality = `rotation_quality_`). "
        + base
        + "`paper` = the paper's Table 2, `diff` = "
        "ours - paper. table2.csv has every variant (RSA at the padded step and the official code's RSA with an "
        "empty count-0 class, rotation frequency, terminal phase r and slope, `_baseline` and `_step_matched` "
        "columns)."
    )


def write_table2(
    per_run: pd.DataFrame,
    paper_csv: str | Path,
    out_dir: str | Path,
    profile: str,
    capture: str = "last",
    step: str = "true_final",
    reasons: Mapping[tuple[str, float], str] | None = None,
    baselines: Mapping[str, pd.DataFrame] | None = None,
) -> tuple[pd.DataFrame, dict[str, Path]]:
    """Writes `table2.md`, `table2.csv` (aggregated, all columns), `table2.tex`, `table2_runs.csv` and, with
    ``baselines``, `table2_runs_baseline.csv` and `table2_runs_step_matched.csv`."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    baselines = baselines or {}
    table = table2(per_run, paper_table2(paper_csv), reasons, baselines)
    caption = caption_for(per_run, profile, capture, step, baselines.get("baseline"))
    paths = {
        "table2.md": out_dir / "table2.md",
        "table2.csv": out_dir / "table2.csv",
        "table2.tex": out_dir / "table2.tex",
        "table2_runs.csv": out_dir / "table2_runs.csv",
    }
    paths["table2.md"].write_text(render_markdown(table, caption))
    table.to_csv(paths["table2.csv"], index=False)
    paths["table2.tex"].write_text(render_latex(table, caption))
    per_run.to_csv(paths["table2_runs.csv"], index=False)
    for kind, frame in baselines.items():
        paths[f"table2_runs_{kind}.csv"] = out_dir / f"table2_runs_{kind}.csv"
        frame.to_csv(paths[f"table2_runs_{kind}.csv"], index=False)
    return table, paths


def select_entries(
    entries: Sequence[tuple[Any, Mapping[str, np.ndarray]]], rows: Sequence[str] = TABLE2_ROWS
) -> list[tuple[Any, Mapping[str, np.ndarray]]]:
    return [(r, c) for r, c in entries if r.row in rows]
