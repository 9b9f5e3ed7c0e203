"""The figure stage's report: the files written and every panel's status, `headline.csv` (the numbers the
paper states in its text, ours beside them), `manifest.json` and the README that maps every file to the
paper's panels (`repro.figures.figure_map.FIGURES`)."""

from __future__ import annotations

import datetime as dt
import json
import math
import sys
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from repro.analysis import JPCA_VARIANTS
from repro.experiments import CURVE
from repro.experiments import READ_ACC as ACC
from repro.figures import untrained
from repro.figures.analyses import Captures
from repro.figures.figure_map import FIGURES, SPECS, family
from repro.figures.sources import store_provenance
from repro.figures.style import PanelStatus, missing_panel, new_figure, pct, save_figure
from repro.reporting import table2
from repro.tracking.reader import RunRecord


class Report:
    """Collects the files written and the status of every panel; writes headline.csv, manifest.json, README."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = out_dir
        self.files: dict[str, Path] = {}
        self.panels: dict[str, PanelStatus] = {}
        self.figure_of: dict[str, str] = {}

    def save(self, fig: Any, name: str, panels: Mapping[str, PanelStatus]) -> None:
        for kind, path in save_figure(fig, self.out_dir, name).items():
            self.files[f"{name}.{kind}"] = path
        for key, st in panels.items():
            st.file = f"{name}.png"
            self.panels[key] = st

    def guarded(
        self, name: str, panel_keys: Sequence[str], build: Callable[[], tuple[Any, Mapping[str, PanelStatus]]]
    ) -> None:
        """Build and save one figure; on an error, save a figure that says so and mark its panels failed."""
        try:
            fig, panels = build()
        except Exception as err:  # noqa: BLE001 - one figure's error must not stop the others
            print(f"[figures] {name}: {type(err).__name__}: {err}", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
            fig = new_figure(8, 3)
            message = f"{name} could not be drawn: {type(err).__name__}: {err}"
            missing_panel(fig.add_subplot(1, 1, 1), message)
            panels = {k: PanelStatus("failed", message) for k in panel_keys}
        self.save(fig, name, panels)

    def headline(self, compute: Callable[[], pd.DataFrame]) -> pd.DataFrame:
        """The headline numbers; on an error, one line that says so (the figures are written already)."""
        try:
            return compute()
        except Exception as err:  # noqa: BLE001 - the figures are written; say what is missing
            print(f"[figures] headline numbers: {type(err).__name__}: {err}", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
            self.panels["headline"] = PanelStatus("failed", f"{type(err).__name__}: {err}", "headline.csv")
            return pd.DataFrame(
                [{"quantity": f"headline numbers failed: {type(err).__name__}: {err}", "paper": "-",
                  "ours": math.nan, "ours_std": math.nan, "n_seeds": 0, "where": "-", "digits": 2}]
            )  # fmt: skip

    def write(
        self,
        headline: pd.DataFrame,
        runs: Sequence[RunRecord],
        store: str,
        experiment: str,
        profile: str,
        options: Mapping[str, Any],
    ) -> dict[str, Path]:
        """headline.csv, manifest.json (every panel's status, the runs used, the options) and README.md."""
        headline.to_csv(self.out_dir / "headline.csv", index=False)
        self.files["headline.csv"] = self.out_dir / "headline.csv"
        manifest = {
            "generated": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
            "store": store_provenance(store),  # never a path of the machine that made the files
            "experiment": experiment,
            "profile": profile,
            "options": dict(options),
            "runs": [
                {"row": r.row, "fraction": r.fraction, "seed": r.seed, "run_id": r.run_id} for r in runs
            ],
            "panels": {k: v.to_dict() for k, v in self.panels.items()},
        }
        (self.out_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
        self.files["manifest.json"] = self.out_dir / "manifest.json"
        readme = self.out_dir / "README.md"
        self.files["README.md"] = readme
        kept = hand_written(readme.read_text()) if readme.exists() else ""
        readme.write_text(render_readme(self, headline, manifest, runs) + kept)
        return dict(self.files)


def write_claims(
    out_dir: Path,
    stage: Any,  # repro.figures.builders.Stage
    runs_by_condition: Mapping[str, Sequence[RunRecord]] | None,
    headline: pd.DataFrame,
) -> dict[str, Path]:
    """claims.md / claims.csv (`repro.reporting.claims.report`) with this condition's headline numbers; every dataset
    condition with runs of the grid, else this one alone."""
    from repro.figures import ball_attention
    from repro.reporting.claims.report import write_claims as write

    by_condition = runs_by_condition or {stage.condition: stage.runs}
    attention = (ball_attention.attention_table(stage.runs, stage.frames_source) if stage.options.gradcam
                 else "Grad-CAM switched off (FigureOptions.gradcam=False)")  # fmt: skip
    return write(out_dir, by_condition, headline, stage.condition, stage.paper_acc, attention)


def table2_status(table: pd.DataFrame) -> PanelStatus:
    absent = sorted({f"{r} {pct(f)}" for r, f, n in zip(table["row"], table["fraction"], table["n_seeds"], strict=True) if n == 0},
                    key=lambda s: (table2.TABLE2_ROWS.index(s.split()[0]), s))  # fmt: skip
    if not absent:
        return PanelStatus("ok")
    state = "missing" if len(absent) == len(table) // 2 else "partial"
    return PanelStatus(state, "not run: " + ", ".join(absent), "table2.md")


def headline_numbers(
    table: pd.DataFrame,
    per_run: pd.DataFrame,
    runs: Sequence[RunRecord],
    captures: Any,
    options: Any,  # FigureOptions
    paper: Mapping[str, Any],
    e3: Sequence[RunRecord],
    paper_acc: Mapping[tuple[str, float], float],
    baseline_runs: Mapping[str, pd.DataFrame] | None = None,
    first: Any = None,
) -> pd.DataFrame:
    """The numbers the paper states in its text, ours beside them (mean, std over seeds, n seeds), each with the
    near-untrained baseline and the step-matched value (`repro.figures.untrained`, docs/analysis.md)."""
    first = first or Captures("first")
    capture_of = {"trained": captures.get, "baseline": first.get}
    rows = untrained.HeadlineRows()
    untrained.representational_rows(
        rows, table, {"trained": per_run, **(baseline_runs or {})}, e3, capture_of, options.state_step, paper,
        JPCA_VARIANTS,
    )  # fmt: skip
    untrained.accuracy_rows(rows, runs, capture_of, paper_acc, ACC, CURVE)
    return rows.frame()


def _fmt(x: Any, digits: int) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return "-" if math.isnan(x) else f"{x:.{digits}f}"
    return str(x)


HAND_WRITTEN = "<!-- hand-written below: repro figures keeps it -->"


def hand_written(text: str) -> str:
    """The part of a README from the `HAND_WRITTEN` marker on (the run report written beside the outputs), which
    `repro figures` keeps when it rewrites the generated part above it; "" without the marker."""
    at = text.find(HAND_WRITTEN)
    return "\n" + text[at:].rstrip("\n") + "\n" if at >= 0 else ""


def render_readme(
    w: Report, headline: pd.DataFrame, manifest: Mapping[str, Any], runs: Sequence[RunRecord]
) -> str:
    opts = manifest["options"]
    lines = [
        "# paper_figures: the paper's figures and Table 2, regenerated from the tracked runs",
        "",
        f"Generated {manifest['generated']} by `repro figures` from `{manifest['store']}`, experiment "
        f"`{manifest['experiment']}` (profile `{manifest['profile']}`), {len(runs)} finished runs. Options: "
        + ", ".join(f"`{k}={v}`" for k, v in opts.items())
        + ". Definitions and choices: `docs/figures.md`; analyses: `docs/analysis.md`.",
        "",
        'Layer names follow the paper and the official code: **L1 / "Layer1" = the top LSTM layer** '
        "(`hidden_layer2` in the captures), **L2 = the bottom layer** (`hidden_layer1`).",
        "",
        "## Files",
        "",
        "| file | paper | panels |",
        "|---|---|---|",
    ]

    order = [spec.name for spec in FIGURES]
    stems = sorted({Path(p).stem for p in w.files if p.endswith(".png")},
                   key=lambda s: (order.index(family(s)) if family(s) in order else 99, s))  # fmt: skip
    for stem in stems:
        panels = [f"{k} {v.status}" for k, v in w.panels.items() if v.file == f"{stem}.png"]
        lines.append(
            f"| `{stem}.png`, `{stem}.pdf` | {SPECS[family(stem)].paper if family(stem) in SPECS else ''} | {', '.join(panels)} |"
        )
    t2 = w.panels.get("table2")
    lines.append(
        "| `table2.md`, `table2.csv`, `table2.tex`, `table2_runs.csv` | Table 2 (RSA ρ, R², rotation quality; "
        f"official and Churchland jPCA) beside the paper; csv: every variant, runs.csv: per run | table2 {t2.status if t2 else '-'} |"
    )
    lines.append("| `headline.csv` | the numbers stated in the paper's text, ours beside them (below) | |")
    lines.append(
        "| `claims.md`, `claims.csv` | the paper's claims as verdicts, per dataset condition, from stated rules "
        '(docs/figures.md, "Claims") | |'
    )
    lines.append("| `manifest.json` | every panel's status and message, the runs used, the options | |")
    notes = [(k, v) for k, v in w.panels.items() if v.status != "ok"]
    if notes:
        lines += ["", "## Panels not fully drawn", "", "| panel | status | why |", "|---|---|---|"]
        lines += [f"| {k} | {v.status} | {v.message} |" for k, v in notes]
    lines += [
        "",
        "## Headline numbers (paper vs ours)",
        "",
        "Ours: mean (std over seeds) and the number of seeds; `-` where the runs are missing. Baseline: the same "
        "runs' earliest hidden-state capture (a near-untrained network: what a network that learned nothing "
        "gets); step-matched: ours at the padded step 10, where every count has had the same number of steps "
        '(docs/analysis.md, "Baselines").',
        "",
        "| quantity | paper | ours | n | baseline | step-matched | where |",
        "|---|---|---|---|---|---|---|",
    ]
    for h in headline.itertuples():
        d = int(h.digits)
        ours = _fmt(h.ours, d) + (f" ({h.ours_std:.{d}f})" if not math.isnan(h.ours_std) else "")
        base, step = _fmt(getattr(h, "baseline", None), d), _fmt(getattr(h, "step_matched", None), d)
        lines.append(
            f"| {h.quantity} | {_fmt(h.paper, d)} | {ours} | {h.n_seeds} | {base} | {step} | {h.where} |"
        )
    lines += [
        "",
        "Smoke or short CPU runs are far from trained: their numbers are near chance and only show that the "
        "pipeline runs end to end.",
        "",
    ]
    return "\n".join(lines)
