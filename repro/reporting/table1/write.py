"""`repro table`'s files: Table 1 (`table1.{md,csv,tex}`, `table1_readings.md`, `table1_runs.csv`), the comparisons
(`table1_comparisons.{md,csv}`) and, with runs of more than one dataset condition, `table1_conditions.{md,csv}`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from pathlib import Path

from repro import readings
from repro.reporting.table1.comparisons import comparisons
from repro.reporting.table1.compute import conditions_table, paper_table, table1
from repro.reporting.table1.render import (
    caption_for,
    readings_caption,
    render_comparisons,
    render_conditions,
    render_latex,
    render_markdown,
    render_readings,
    render_selections,
    wall_time_note,
)
from repro.reporting.table1.runs import collect_runs
from repro.tracking.client import Tracker
from repro.tracking.reader import CellLike, StoreRuns
from repro.training.convergence import run_convergence, run_floors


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
    """Table 1 and the comparisons into ``out_dir``, from the runs of the cells ``keys`` (None: the plain cells of
    ``tracker``'s experiment, `collect_runs`), or from ``found`` when the caller has read the store already
    (`repro table`: `collect_runs` over every experiment). Table 1 and the comparisons read the same runs of each
    cell (`repro.reporting.table1.compute.cell_runs`, ``profile`` first). ``conditions``: dataset condition -> its runs
    (the configured one included); where more than one has runs, `table1_conditions.{md,csv}` as well.
    ``reading``/``selection``: how Table 1 reads the accuracy (`repro.readings`); `table1_readings.md` has every
    reading."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if (
        found is None
    ):  # this experiment's plain cells (or the cells ``keys``), as the store's selector chooses
        found = collect_runs(tracker, keys, profile=profile, condition=None, every_experiment=False)
    runs = found.frame(reading=reading, selection=selection, every=True)
    paper = paper_table(paper_csv)
    table = table1(found, paper, reading, selection, profile)
    comp = comparisons(found, paper, reading, selection, profile)  # the runs of Table 1's cells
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
    paths["md"].write_text(
        render_markdown(table, caption) + render_selections(table, reading) + wall_time_note(runs)
    )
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
        side = conditions_table(
            {c: table1(f, paper, reading, selection, profile) for c, f in conditions.items()}
        )
        paths["conditions_md"] = out_dir / "table1_conditions.md"
        paths["conditions_csv"] = out_dir / "table1_conditions.csv"
        paths["conditions_md"].write_text(render_conditions(side, profile))
        side.to_csv(paths["conditions_csv"], index=False)
    return paths
