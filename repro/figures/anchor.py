"""The twin against the real recordings: the earlier models' learning curves on the twin over the authors' real ones.

The real curves (`repro.reference.real_logs`, docs/anchor.md) are the only measurements of learning on the real
data. Rows E0 and V0 are the models that made them, trained on the twin with their recipe (profile `earlier`), so
the two curves differ in the data and in what docs/anchor.md lists, not in the model, the recipe, the split or the
reading. `repro anchor` writes, into `paper_figures/anchor/`:

- `twin_vs_real.png`: one panel per (row, fraction): the twin's curve over the real one, epochs on x, the last
  real frame solid and padded step 10 dashed (V0: its one reading, every real frame), the floor dotted;
- `twin_vs_real.md` / `.csv`: per curve and reading, each selection (lowest validation loss, last epoch, the mean of
  the last 20 % of validations, max), the first epoch at 50 % and at 80 %, and the value at 750 optimizer steps
  (the paper's budget at 10 % data);
- `schedules.md` / `.csv` and `schedules.png`: E3, E6, V1 and V2 at 10 % data under a constant learning rate and
  under cosine, every reading and selection, mean (sd) over seeds beside the floor, and their curves beside the real
  embodied curve.

Everything here works on plain frames (a curve: epoch, val_loss and one column per reading, in %); `main` reads the
store and the reference data.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.tracking.select import select_runs

# The readings each family's real log holds (the single-image log has only its per-frame accuracy).
FAMILY_READINGS = {"embodied": ("last_real", "padded_final", "all_steps"), "single_image": ("all_steps",)}
ROW_FAMILY = {"E0": "embodied", "V0": "single_image"}
READING_STYLE = {"last_real": "-", "padded_final": "--", "all_steps": "-"}
THRESHOLDS = (50.0, 80.0)
PAPER_STEPS = 750  # the paper's 250 epochs at 10 % data and batch 32 (94 sequences: 3 steps per epoch)
SCHEDULE_ROWS = ("E3", "E6", "V1", "V2")
SCHEDULE_COLOURS = {"constant": "#d95f02", "cosine": "#1b9e77"}


def scheduler_name(target: str) -> str:
    """``torch.optim.lr_scheduler.ConstantLR`` -> ``constant`` (the conf/scheduler/ file); other classes: their name."""
    from repro.tracking.reader import SCHEDULER_NAMES

    leaf = str(target).rsplit(".", 1)[-1]
    return SCHEDULER_NAMES.get(leaf, leaf or "none")


def twin_curve(history: pd.DataFrame, family: str) -> pd.DataFrame:
    """A run's validation history (index: epoch, 1-based; metric columns as logged, fractions) as a curve in %:
    ``epoch, val_loss`` and one column per reading of ``family`` that the history holds."""
    out = pd.DataFrame({"epoch": history.index.astype(int)})
    out["val_loss"] = history[readings.LOSS_KEY].to_numpy() if readings.LOSS_KEY in history else math.nan
    keys = {
        "last_real": ("val/true_final_accuracy",),
        "padded_final": ("val/final_accuracy",),
        "all_steps": ("val/frame_accuracy", "val/count_accuracy")
        if family == "single_image"
        else ("val/count_accuracy",),
    }
    for name in FAMILY_READINGS[family]:
        key = next((k for k in keys[name] if k in history), None)
        out[name] = 100.0 * history[key].to_numpy() if key else math.nan
    return out.dropna(subset=["val_loss"]).reset_index(drop=True)


def summarise(curve: pd.DataFrame, reading: str, steps_per_epoch: int) -> dict[str, float]:
    """One curve at one reading: the value at the lowest validation loss (and its epoch), at the last epoch and
    at most; the first epoch at or above each of `THRESHOLDS`; the value at the last validation within
    `PAPER_STEPS` optimizer steps (NaN if none)."""
    values = curve[reading].to_numpy(dtype=float)
    if not len(values) or np.all(np.isnan(values)):
        return {}
    best = int(np.nanargmin(curve["val_loss"].to_numpy(dtype=float)))
    out = {
        "best": values[best],
        "best_epoch": int(curve["epoch"].iloc[best]),
        "last": values[-1],
        "last_epoch": int(curve["epoch"].iloc[-1]),
        # the mean of the last 20 % of the validations (`readings.late_epochs`: ceil(20 %), at least one)
        "late": float(np.nanmean(values[-max(1, math.ceil(readings.LATE_SHARE * len(values) - 1e-9)) :])),
        "max": float(np.nanmax(values)),
    }
    for threshold in THRESHOLDS:
        above = np.flatnonzero(values >= threshold)
        out[f"first_{int(threshold)}"] = int(curve["epoch"].iloc[above[0]]) if len(above) else math.nan
    within = curve["epoch"].to_numpy() * steps_per_epoch <= PAPER_STEPS
    out["at_750"] = values[within][-1] if within.any() else math.nan
    return out


def step_floor(train_counts: np.ndarray, val_counts: np.ndarray, family: str, reading: str) -> float:
    """The input-blind floor of a reading, in %: the step-only predictor (`repro.data.ceilings.floors`) for an
    embodied model; for the single-image model on every real frame (no step index), the most frequent count's
    share of the validation frames (a sequence of N balls has N + 1 frames)."""
    from repro.data.ceilings import floors

    if family == "embodied":
        return 100.0 * floors(train_counts, val_counts)[reading]
    train = np.asarray(train_counts)
    majority = int(np.bincount(train, weights=train + 1).argmax())
    val = np.asarray(val_counts)
    return 100.0 * float(((val == majority) * (val + 1)).sum() / (val + 1).sum())


def comparison(curves: Iterable[tuple[Mapping[str, Any], pd.DataFrame]]) -> pd.DataFrame:
    """One line per (curve, reading): ``meta`` (row, fraction, source, seed, steps_per_epoch, family) and
    `summarise`'s numbers."""
    lines = []
    for meta, curve in curves:
        for reading in FAMILY_READINGS[meta["family"]]:
            summary = summarise(curve, reading, int(meta["steps_per_epoch"]))
            if summary:
                lines.append({**meta, "reading": reading, **summary})
    return pd.DataFrame(lines)


def real_curves_for(
    real: pd.DataFrame, row: str, fraction: float
) -> tuple[dict[str, Any], pd.DataFrame] | None:
    """The real curve of ``row`` (E0: the embodied log, V0: the single-image log) at ``fraction``, or None."""
    family = ROW_FAMILY[row]
    part = real[(real.family == family) & np.isclose(real.fraction, fraction)].sort_values("epoch")
    if part.empty:
        return None
    meta = {
        "row": row,
        "fraction": fraction,
        "source": "real",
        "seed": "",
        "family": family,
        "steps_per_epoch": int(part.steps_per_epoch.iloc[0]),
        "log": str(part.source.iloc[0]),
    }
    return meta, part[["epoch", "val_loss", *FAMILY_READINGS[family]]].reset_index(drop=True)


def _fmt(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def _fmt_epoch(value: Any) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else str(int(value))


def comparison_markdown(table: pd.DataFrame, floors: Mapping[tuple[str, str, float], float]) -> str:
    """`comparison`'s lines as one markdown table per reading, real first, the floor beside each value."""
    parts = []
    for reading in ("last_real", "padded_final", "all_steps"):
        part = table[table.reading == reading]
        if part.empty:
            continue
        parts.append(f"### {readings.READINGS[reading].label}\n")
        parts.append(
            "| row | data | curve | floor | lowest val loss (epoch) | last epoch (epoch) | mean of the last 20 % "
            "| max (optimistic) | first epoch ≥ 50 % | first epoch ≥ 80 % | at 750 steps |"
        )
        parts.append("|---|---|---|---|---|---|---|---|---|---|---|")
        for _, line in part.sort_values(["row", "fraction", "source"], key=_real_first).iterrows():
            floor = floors.get((str(line.row), reading, float(line.fraction)), math.nan)
            curve = f"twin s{line.seed}" if line.source == "twin" else str(line.source)
            parts.append(
                f"| {line.row} | {round(100 * line.fraction)} % | {curve} | {_fmt(floor)} | {_fmt(line.best)} "
                f"({line.best_epoch}) | {_fmt(line['last'])} ({line.last_epoch}) | {_fmt(line.get('late', math.nan))} "
                f"| {_fmt(line['max'])} "
                f"| {_fmt_epoch(line.first_50)} | {_fmt_epoch(line.first_80)} | {_fmt(line.at_750)} |"
            )
        parts.append("")
    return "\n".join(parts)


def _real_first(column: pd.Series) -> pd.Series:
    order = {"real": 0, "twin": 2}
    return column.map(lambda v: order.get(v, 1)) if column.name == "source" else column


def real_within(
    found: tuple[dict[str, Any], pd.DataFrame], horizon: int
) -> tuple[dict[str, Any], pd.DataFrame]:
    """The real curve cut at the twin's last epoch, so that every selection (lowest loss, last, max) is made over
    the same epochs as the twin's: a line ``real, epochs ≤ horizon``."""
    meta, curve = found
    return {**meta, "source": f"real, epochs ≤ {horizon}"}, curve[curve.epoch <= horizon].reset_index(
        drop=True
    )


def plot_twin_vs_real(
    panels: Sequence[tuple[str, float, list[tuple[Mapping[str, Any], pd.DataFrame]]]],
    floors: Mapping[tuple[str, str, float], float],
    path: Path,
    footer: str,
) -> Path:
    """``panels``: (row, fraction, curves); each curve is drawn per reading of its family, real in black, twin in
    colour; the floor of the solid reading dotted."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = max(1, min(3, len(panels)))
    rows = math.ceil(len(panels) / columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.6 * columns, 3.4 * rows + 0.6), squeeze=False)
    twin_colours = ("#d95f02", "#1b9e77", "#7570b3")
    for ax, (row, fraction, curves) in zip(axes.flat, panels, strict=False):
        twins = 0
        for meta, curve in curves:
            real = meta["source"] == "real"
            colour = "black" if real else meta.get("colour", twin_colours[twins % len(twin_colours)])
            twins += 0 if real else 1
            name = "real" if real else meta.get("legend", f"twin s{meta['seed']}")
            for reading in FAMILY_READINGS[meta["family"]][:2]:
                ax.plot(
                    curve["epoch"],
                    curve[reading],
                    READING_STYLE[reading],
                    color=colour,
                    lw=1.1 if real else 1.4,
                    alpha=0.85,
                    label=f"{name}, {readings.READINGS[reading].label}",
                )
        solid = FAMILY_READINGS[ROW_FAMILY.get(row, "embodied")][0]
        floor = floors.get((row, solid, fraction))
        if floor is not None and not math.isnan(floor):
            ax.axhline(floor, ls=":", color="grey", lw=1, label=f"floor, {readings.READINGS[solid].label}")
        ax.set_title(f"{row} at {round(100 * fraction)} % data")
        ends: dict[bool, int] = {}
        for meta, curve in curves:
            if len(curve):
                is_real = meta["source"] == "real"
                ends[is_real] = max(ends.get(is_real, 0), int(curve["epoch"].max()))
        if (
            True in ends and False in ends
        ):  # the real curve to twice the twin's horizon, so the twin stays legible
            shown = min(ends[True], max(2 * ends[False], 50))
            ax.set_xlim(0, shown)
            if shown < ends[True]:
                ax.set_title(
                    f"{row} at {round(100 * fraction)} % data (real: {ends[True]} epochs)", fontsize=10
                )
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation accuracy (%)")
        ax.set_ylim(0, 101)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))  # curves sharing a legend name (seeds) listed once
        ax.legend(unique.values(), unique.keys(), fontsize=6.5, loc="lower right")
    for ax in list(axes.flat)[len(panels) :]:
        ax.axis("off")
    fig.text(0.01, 0.01, footer, fontsize=6.5, va="bottom", wrap=True)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def schedule_table(frame: pd.DataFrame) -> pd.DataFrame:
    """Per (row, scheduler): seeds, and mean and sd over seeds of every `acc_<reading>_<selection>` column of
    ``frame`` (`StoreRuns.frame(finished=True, every=True)` with a `scheduler` column)."""
    columns = [c for c in frame.columns if c.startswith("acc_")]
    grouped = frame.groupby(["row", "scheduler"])
    out = grouped[columns].agg(["mean", "std"])
    out.columns = [f"{c}_{stat}" for c, stat in out.columns]
    out.insert(0, "seeds", grouped.size())
    return out.reset_index()


def schedule_markdown(
    table: pd.DataFrame, floors: Mapping[str, float], rows: Sequence[str] = SCHEDULE_ROWS
) -> str:
    """`schedule_table` as one markdown table per selection: rows x schedules, one column per reading, each
    "mean (sd) [floor distance]"."""
    parts = []
    for selection, label in readings.SELECTIONS.items():
        if not any(c.endswith(f"_{selection}_mean") for c in table.columns):
            continue  # a table made before this selection existed
        note = " (selects on the reported set)" if selection in readings.OPTIMISTIC else ""
        parts.append(f"### {label}{note}\n")
        heads = [readings.READINGS[r].label for r in readings.READINGS]
        parts.append("| row | schedule | seeds | " + " | ".join(heads) + " |")
        parts.append("|---|---|---|" + "---|" * len(heads))
        for row in rows:
            for _, line in table[table.row == row].sort_values("scheduler").iterrows():
                cells = []
                for reading in readings.READINGS:
                    mean, sd = line[f"acc_{reading}_{selection}_mean"], line[f"acc_{reading}_{selection}_std"]
                    gap = mean - floors.get(reading, math.nan)
                    cells.append(f"{_fmt(mean)} ({_fmt(sd)}) [{gap:+.1f}]")
                parts.append(f"| {row} | {line.scheduler} | {line.seeds} | " + " | ".join(cells) + " |")
        parts.append("")
    return "\n".join(parts)


# --- the command: the store and the reference data in, paper_figures/anchor/ out ----------------------
def _steps_per_epoch(record: Any, sequences: Mapping[float, int]) -> int:
    batch = int(record.params.get("data.batch_size", 32))
    accumulate = int(record.params.get("trainer.accumulate_grad_batches", 1) or 1)
    return max(1, math.ceil(math.ceil(sequences[round(record.fraction, 3)] / batch) / accumulate))


def schedule_runs(
    runs: Iterable[Any],
    rows: Iterable[str],
    fraction: float,
    dataset: str = "paper",
    plain: bool | None = True,
) -> dict[str, list[Any]]:
    """The finished runs (`repro.tracking.reader.RunRecord`s, newest first) of ``rows`` at ``fraction`` on
    ``dataset`` per learning-rate schedule, each chosen by the store's one selector
    (`repro.tracking.select.select_runs`, a schedule at a time): filtered first, then one run per (row, seed),
    so a constant-rate run never hides the cosine run of the same seed and a study's arm of a seed (another
    joint form, another image size) never hides the profile's run. ``plain`` True: the profile's cells (a run
    that differs from its cell by its schedule alone is that cell under the schedule); None: any run."""
    runs = list(runs)
    wanted = list(rows)
    schedules = dict.fromkeys(r.scheduler for r in runs if r.row in wanted)
    out = {}
    for schedule in schedules:
        chosen = select_runs(
            runs, rows=wanted, fractions=[fraction], dataset=dataset, scheduler=schedule, plain=plain
        )
        if chosen:
            out[schedule] = chosen
    return out


def main(cfg: Any) -> int:
    """`repro anchor`: the twin-versus-real figure and table, and the schedule comparison (module docstring)."""
    from repro.data.ceilings import floors as floors_of
    from repro.data.ceilings import split_counts
    from repro.data.reader import default_splits_dir
    from repro.data.splits import VAL, split_for_fraction
    from repro.reference.real_logs import REAL_CURVES_CSV, SOURCE_COMMIT, SOURCE_REPO, load_real_curves
    from repro.tracking.client import Tracker
    from repro.tracking.reader import StoreRuns, load_runs, records

    out_dir = Path(str(cfg.anchor.out_dir))
    out_dir.mkdir(parents=True, exist_ok=True)
    splits_dir = (
        Path(cfg.data.splits_dir) if cfg.data.get("splits_dir") else default_splits_dir(Path(cfg.data.root))
    )
    val_counts = split_counts(splits_dir, VAL)
    train_counts = {f: split_counts(splits_dir, split_for_fraction(f)) for f in (0.1, 0.5, 1.0)}
    sequences = {round(f, 3): len(c) for f, c in train_counts.items()}
    real = load_real_curves()
    t = cfg.tracking

    floors: dict[tuple[str, str, float], float] = {}
    for row, family in ROW_FAMILY.items():
        for f in train_counts:
            for reading in FAMILY_READINGS[family]:
                floors[(row, reading, f)] = step_floor(train_counts[f], val_counts, family, reading)

    earlier = load_runs(Tracker(str(t.uri), t.artifact_root, "repro-earlier"), rows=list(ROW_FAMILY)).runs
    panels, curves = [], []
    for row in ROW_FAMILY:
        for f in (0.1, 0.5, 1.0):
            twins = [r for r in earlier if r.row == row and math.isclose(r.fraction, f)]
            found = real_curves_for(real, row, f)
            if not twins:
                continue
            panel = [found] if found else []
            for r in sorted(twins, key=lambda r: r.seed):
                meta = {
                    "row": row,
                    "fraction": f,
                    "source": "twin",
                    "seed": r.seed,
                    "family": ROW_FAMILY[row],
                    "steps_per_epoch": _steps_per_epoch(r, sequences),
                    "log": r.run_id,
                }
                panel.append((meta, twin_curve(r.history, ROW_FAMILY[row])))
            panels.append((row, f, panel))
            curves += panel
            horizon = max(int(c.epoch.max()) for m, c in panel if m["source"] == "twin")
            if found and int(found[1].epoch.max()) > horizon:
                curves.append(real_within(found, horizon))
    written = []
    if panels:
        table = comparison(curves)
        table.to_csv(out_dir / "twin_vs_real.csv", index=False, float_format="%.2f")
        footer = (
            f"Real: the authors' real-data training logs, {SOURCE_REPO}@{SOURCE_COMMIT} Runing_Script/"
            "{Embodiment_full,Visual_CNN_only}/slurm-*.out (repro/reference/real_curves.csv; means of per-batch "
            "means, 224 px). Twin: rows E0 / V0 on the simulated twin, profile earlier, 64 px. Floor: input-blind."
        )
        written.append(plot_twin_vs_real(panels, floors, out_dir / "twin_vs_real.png", footer))
        head = (
            "# The twin against the real recordings: the earlier models, like for like\n\n"
            "Rows E0 and V0 (the authors' earlier models, `repro/models/earlier.py`) trained on the twin with their "
            "recipe (profile `earlier`), beside the authors' own training logs on the real recordings "
            f"(`{REAL_CURVES_CSV.relative_to(REAL_CURVES_CSV.parents[2])}`). Accuracies in %; epochs count completed "
            "epochs; the floor is what an input-blind predictor scores at the same reading (docs/anchor.md). "
            "`at 750 steps`: the last validation within 750 optimizer steps.\n\n"
        )
        (out_dir / "twin_vs_real.md").write_text(head + comparison_markdown(table, floors))
        written += [out_dir / "twin_vs_real.md", out_dir / "twin_vs_real.csv"]

    tracker = Tracker(str(t.uri), t.artifact_root, "repro-cpu")
    stores = [
        StoreRuns(chosen, [], chosen)
        for chosen in schedule_runs(
            records(tracker), SCHEDULE_ROWS, 0.1, dataset=str(cfg.dataset.name)
        ).values()
    ]
    runs = [
        r
        for store in stores
        for r in store.runs
        if math.isclose(r.fraction, 0.1) and r.params.get("trainer.max_epochs") == "250"
    ]
    if runs:
        by_id = {r.run_id: r for r in runs}
        frame = pd.concat([store.frame(finished=True, every=True) for store in stores], ignore_index=True)
        frame = frame[frame.run_id.isin(by_id)].copy()
        frame["scheduler"] = [
            scheduler_name(by_id[i].params.get("scheduler._target_", "")) for i in frame.run_id
        ]
        frame.to_csv(out_dir / "schedules_runs.csv", index=False, float_format="%.2f")
        table = schedule_table(frame)
        table.to_csv(out_dir / "schedules.csv", index=False, float_format="%.2f")
        step_floors = {k: 100.0 * v for k, v in floors_of(train_counts[0.1], val_counts).items()}
        head = (
            "# The schedule at 10 % data: constant learning rate against cosine\n\n"
            "E3, E6, V1 and V2 (cpu profile: 250 epochs, batch 32, 64 px, validation every 5 epochs) under the two "
            "schedules, mean (sd) over seeds in %, and in brackets the distance from the step-only floor of the "
            "reading (last real frame {last_real:.1f}, padded step 10 {padded_final:.1f}, all steps {all_steps:.1f}; "
            "a vision-only model, which has no step index, is held to the same floor).\n\n"
        ).format(**step_floors)
        (out_dir / "schedules.md").write_text(head + schedule_markdown(table, step_floors))
        written += [out_dir / "schedules.md", out_dir / "schedules.csv"]
        e0_real = real_curves_for(real, "E0", 0.1)
        schedule_panels = []
        for row in SCHEDULE_ROWS:
            panel = [e0_real] if e0_real and row.startswith("E") else []
            for r in sorted(
                (r for r in runs if r.row == row),
                key=lambda r: (r.params.get("scheduler._target_", ""), r.seed),
            ):
                family = "embodied" if r.model_kind == "embodied" else "single_image"
                meta = {
                    "row": row,
                    "fraction": 0.1,
                    "source": scheduler_name(r.params.get("scheduler._target_", "")),
                    "seed": f"{r.seed} {scheduler_name(r.params.get('scheduler._target_', ''))}",
                    "family": "embodied",
                    "steps_per_epoch": _steps_per_epoch(r, sequences),
                    "log": r.run_id,
                    "legend": f"twin, {scheduler_name(r.params.get('scheduler._target_', ''))} (each seed)",
                    "colour": SCHEDULE_COLOURS.get(
                        scheduler_name(r.params.get("scheduler._target_", "")), "grey"
                    ),
                }
                curve = twin_curve(r.history, "embodied")
                panel.append((meta, curve))
            if any(meta["source"] != "real" for meta, _ in panel):  # a row without twin runs gets no panel
                schedule_panels.append((row, 0.1, panel))
        if schedule_panels:
            footer = (
                "Black: the real embodied curve (earlier pipeline, 10 % data, constant rate). Colours: the twin's rows "
                "under each schedule and seed (cpu profile). Solid: last real frame; dashed: padded step 10."
            )
            written.append(plot_twin_vs_real(schedule_panels, {}, out_dir / "schedules.png", footer))
    for path in written:
        print(f"[anchor] wrote {path}")
    if not written:
        print(
            "[anchor] no finished runs of rows E0, V0 (profile earlier) or E3, E6, V1, V2 at 10 % (profile cpu)"
        )
        return 1
    return 0
