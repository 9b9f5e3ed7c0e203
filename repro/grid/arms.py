"""Studies: runs beside the grid that each answer one question, read side by side under every reading.

An *arm* is one cell of the profile (a catalogue row, a data fraction, a seed) with a few overrides: the cpu
profile's E3 with a constant learning rate, V1 at 224 px, and so on. A *study* is a list of arms; the first arm
of each row and fraction is its reference, and every other arm of that row and fraction is set beside it, with a
paired bootstrap interval over the validation sequences (`repro.stats`). The studies:

- ``recipe``: the recipe choices of the cpu profile (docs/findings.md "The recipe");
- ``gap``: where the distance to the paper's Table 1 comes from (docs/findings.md "The gap decomposed");
- ``motor``: the joints' form (`model.motor_input` raw | zscore | change) for E3, E3-joints and E6, three seeds,
  each row against its own raw joints (an over-seeds table follows the per-run one);
- ``resolution``: E3 and the frames-only E3 at 64 and 128 px (the encoder's map 1x1 against 3x3), and E3 at the
  paper's 224 px (6x6).

`repro arms arms.study=recipe` prints the `repro train` command of every arm without a finished run (``arms.run=true``
trains them, one after another, each in its own process) and writes ``arms_<study>_<condition>.md`` into
``table.out_dir``. An arm is found in the store by its run key (`repro.training.build.cell_key`), so an arm
whose overrides are empty is the grid's own cell and is never trained twice.
"""

from __future__ import annotations

import dataclasses
import math
import shlex
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from repro import readings, stats
from repro.aggregate import seed_stats
from repro.overrides import compose_checked
from repro.tracking.client import Tracker
from repro.tracking.identity import dataset_condition
from repro.tracking.reader import RunRecord, load_runs
from repro.training.convergence import CONVERGED, STATUS_TAG, run_floors

# A run's length and validation cadence are given in optimizer steps (`budget.*`, turned into epochs at the arm's
# fraction by `repro.training.build.cell_key`), so that an arm means the same run under the cpu profile and under a
# budget profile (cpu-curve), whose budget would otherwise overwrite `trainer.max_epochs`. The cpu profile's
# 10 % cell is 3 optimizer steps an epoch: 750 steps are its 250 epochs, 2250 steps three times as many.
VAL_EVERY_EPOCH = (
    "budget.val_every_steps=null",
    "trainer.check_val_every_n_epoch=1",
    "tracking.checkpoint_every_n_epochs=50",
)
THREE_TIMES = ("budget.steps=2250",)
# Profile cpu-curve's budget (conf/profile/cpu-curve.yaml): 750 optimizer steps, validated every 15
CURVE = ("budget.steps=750", "budget.val_every_steps=15")


@dataclasses.dataclass(frozen=True)
class Arm:
    name: str  # what differs from the reference, in words
    row: str  # catalogue row (repro/experiments.py)
    overrides: tuple[str, ...] = ()
    fraction: float = 0.1
    seed: int = 2048
    every: int | None = None  # also read this arm's history as if validated only every n epochs
    # the row whose first arm is this arm's reference (default: the row's base, E3 of E3-joints)
    against: str | None = None

    @property
    def reference_row(self) -> str:
        return self.against or self.row.split("-")[0]

    @property
    def cell(self) -> str:
        return f"{self.row}-{round(100 * self.fraction)}pct-s{self.seed}"


# One question per arm; each row's and fraction's first arm is the reference (the profile as it is).
STUDIES: dict[str, tuple[Arm, ...]] = {
    "recipe": (
        Arm("the profile (constant rate, validated every 5, dropout 0.3, no gate)", "E3"),
        Arm("validated every epoch", "E3", VAL_EVERY_EPOCH, every=5),
        Arm("cosine learning rate (official code)", "E3", ("scheduler=cosine",)),
        Arm("LSTM dropout 0.1 (official code)", "E3", ("model.lstm_dropout=0.1",)),
        Arm("modality gate on (official code)", "E3", ("model.modality_gate=true",)),
        Arm("the profile (constant rate, validated every 5)", "V1"),
        Arm("validated every epoch", "V1", VAL_EVERY_EPOCH, every=5),
        Arm("cosine learning rate (official code)", "V1", ("scheduler=cosine",)),
    ),
    "gap": (
        Arm("the profile (64 px, 750 optimizer steps)", "E3"),
        Arm("joints only (E3-joints)", "E3-joints"),
        Arm("joints only, three times the optimizer steps", "E3-joints", THREE_TIMES),
        # validated every 45 steps, 15 epochs at 10 % (50 validations, as many as the profile's run): every 5
        # epochs would add 100 validations, about 15 minutes on two AVX2 cores, to a run of about 35
        Arm(
            "three times the optimizer steps (validated every 15 epochs)",
            "E3",
            (*THREE_TIMES, "budget.val_every_steps=45"),
        ),
        Arm("the profile (64 px, 750 optimizer steps)", "V1"),
        Arm("every padded frame (V1-allframes, the official V1)", "V1-allframes"),
        Arm("three times the optimizer steps", "V1", THREE_TIMES),
        Arm("the paper's image size (224 px)", "V1", ("data.image_size=224",)),
        # the cells of profile cpu-curve at 50 and 100 % (its budget: one run key each)
        Arm("50 % data, the same 750 optimizer steps", "E3", CURVE, fraction=0.5),
        Arm("joints only (E3-joints)", "E3-joints", ("budget.steps=750",), fraction=0.5),
        Arm("50 % data, the same 750 optimizer steps", "V1", CURVE, fraction=0.5),
        Arm("100 % data, the same 750 optimizer steps", "E3", CURVE, fraction=1.0),
        Arm("100 % data, the same 750 optimizer steps", "V1", CURVE, fraction=1.0),
        Arm(
            "100 % data, three times the optimizer steps",
            "E3",
            (*THREE_TIMES, "budget.val_every_steps=15"),
            fraction=1.0,
        ),
    ),
    # the form the joints enter the model in (`model.motor_input`, conf/model/embodied.yaml): does a model
    # that can read its joints count better, and does shuffling them (E6) then cost accuracy?
    # Three seeds, so that the differences have intervals over seeds as well as sequences; each row is set
    # against its own raw joints.
    "motor": tuple(
        Arm(
            f"joints as {form}" + (" (official)" if form == "raw" else ""),
            row,
            () if form == "raw" else (f"model.motor_input={form}",),
            seed=seed,
            against=row,
        )
        for row in ("E3", "E3-joints", "E6")
        for form in ("raw", "zscore", "change")
        for seed in (2048, 4096, 8192)
    ),
    # the encoder's map: AlexNet's features leave a 1x1 map at 64 px, 3x3 at 128 px, 6x6 at 224 px
    "resolution": (
        Arm("the profile (64 px, a 1x1 map)", "E3"),
        Arm("128 px (a 3x3 map)", "E3", ("data.image_size=128",)),
        Arm("224 px, the paper's (a 6x6 map)", "E3", ("data.image_size=224",)),
        Arm("the profile (64 px, a 1x1 map)", "E3-frames", against="E3-frames"),
        Arm("128 px (a 3x3 map)", "E3-frames", ("data.image_size=128",), against="E3-frames"),
    ),
}

# (reading, selection) columns of the report, the Table 1 default first.
COLUMNS = [(r, s) for r in readings.READINGS for s in readings.SELECTIONS]


def study(name: str) -> tuple[Arm, ...]:
    if name not in STUDIES:
        raise ValueError(f"arms.study={name!r}: not a study; the studies are {', '.join(STUDIES)}")
    return STUDIES[name]


def arm_overrides(arm: Arm, base: Sequence[str]) -> list[str]:
    """The `repro train` overrides of ``arm`` on top of the command line's ``base`` (profile, condition, ...)."""
    return [
        *base,
        f"experiment={arm.row}",
        f"data.fraction={arm.fraction}",
        f"seed={arm.seed}",
        *arm.overrides,
    ]


@dataclasses.dataclass(frozen=True)
class ArmCell:
    """An arm as a store cell (`repro.tracking.reader.CellLike`)."""

    arm: Arm
    key: str
    overrides: tuple[str, ...]

    row = property(lambda self: self.arm.row)
    fraction = property(lambda self: self.arm.fraction)
    seed = property(lambda self: self.arm.seed)


def arm_cells(arms: Sequence[Arm], base: Sequence[str]) -> list[ArmCell]:
    """Each arm as a store cell, keyed as its own `repro train` keys it (`repro.training.build.cell_key`)."""
    from repro.training.build import cell_key, dataset_fingerprint

    cells, fingerprints = [], {}
    for arm in arms:
        overrides = arm_overrides(arm, base)
        cfg = compose_checked("train", overrides)
        where = (str(cfg.data.root), str(cfg.data.get("splits_dir")), float(cfg.data.fraction))
        if where not in fingerprints:
            fingerprints[where] = dataset_fingerprint(cfg)  # without building a cache at the arm's image size
        cells.append(ArmCell(arm, cell_key(cfg, fingerprints[where]), tuple(overrides)))
    return cells


def subsampled(history: Any, every: int) -> dict[str, float]:
    """Every reading of a history validated every epoch, as if it had been validated every ``every`` epochs
    only: the selection interval's effect within one training trajectory."""
    kept = history[history.index.to_series().mod(every) == 0]
    return readings.history_readings(kept)


def _scores(run: RunRecord, reading: str) -> tuple[np.ndarray, np.ndarray] | None:
    try:
        return run.sequence_scores(reading)
    except LookupError:
        return None


def _pct(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def report(arms: Sequence[ArmCell], found: dict[str, RunRecord], study_name: str, condition: str) -> str:
    """The study's table: each arm's every reading, and beside each non-reference arm its difference from its
    reference (last real frame at the best checkpoint) with a 95 % bootstrap interval over sequences."""
    head = ["arm", "cell", "epochs", "best epoch"]
    head += [f"{readings.READINGS[r].label}, {s}" for r, s in COLUMNS]
    head += ["5+ balls, best", "floor", "vs floor", "diff vs reference [95 % CI]", "converged", "wall s"]
    lines = [
        f"Study `{study_name}` ({condition}): accuracy (%) of one run per arm, under every reading "
        f'(docs/discrepancies.md "The read-out"); `best` is the lowest validation loss, `last` the last '
        f"epoch, `max` the highest over validations. The difference is the last real frame at the best "
        f"checkpoint, against the first arm of the same row, data fraction and seed, paired over the validation "
        f"sequences (one seed: the interval is the sequences' sampling error only). `5+ balls` is the last real "
        f"frame on the sequences of {readings.MANY_BALLS} balls and up, at the best checkpoint (a step-only "
        f"predictor scores 0 % there); `floor` is the step-only floor of the last real frame on the run's "
        f"validation counts (`repro.training.convergence.run_floors`), `vs floor` the best checkpoint's accuracy "
        f"minus it: a number below its floor is not a result.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    refs: dict[tuple[str, float, int], RunRecord] = {}
    for cell in arms:
        arm, run = cell.arm, found.get(cell.key)
        if run is None:
            lines.append(f"| {arm.name} | {arm.cell} | (no finished run) |" + " |" * (len(head) - 3))
            continue
        ref = refs.setdefault((arm.reference_row, arm.fraction, arm.seed), run)
        values = run.readings()
        epochs = int(run.history.index.max()) if len(run.history) else 0
        cols = [arm.name, arm.cell, str(epochs), str(int(values.get("best/epoch", 0)))]
        cols += [_pct(values.get(readings.metric_name(r, s), math.nan)) for r, s in COLUMNS]
        cols += _floor_columns(run, values)
        diff = "reference"
        if ref is not run:
            a, b = _scores(run, readings.DEFAULT_READING), _scores(ref, readings.DEFAULT_READING)
            if a is not None and b is not None and np.array_equal(a[0], b[0]):
                diff = stats.paired_difference([a[1]], [b[1]]).text()
            else:
                diff = "(no aligned capture)"
        cols += [diff, run.tags.get(STATUS_TAG, "?"), run.tags.get("train_wall_s", "-").split(".")[0]]
        lines.append("| " + " | ".join(cols) + " |")
        if arm.every:
            sub = subsampled(run.history, arm.every)
            sel = [f"{arm.name}, selected as if validated every {arm.every}", arm.cell, str(epochs)]
            sel.append(str(int(sub.get("best/epoch", 0))))
            sel += [_pct(sub.get(readings.metric_name(r, s), math.nan)) for r, s in COLUMNS]
            lines.append("| " + " | ".join([*sel, "", "", "", "(same run)", "", ""]) + " |")
    return "\n".join(lines) + "\n" + over_seeds(arms, found)


def _floor_columns(run: RunRecord, values: dict[str, float]) -> list[str]:
    """The 5+ balls accuracy at the best checkpoint, the run's step-only floor of the default reading, and the
    best checkpoint's distance from it (points)."""
    many = run.best.get(f"best/{readings.LAST_REAL_MANY_KEY}", math.nan) if run.best else math.nan
    floor = run_floors(run).get(readings.DEFAULT_READING, math.nan)
    acc = values.get(readings.metric_name(readings.DEFAULT_READING, readings.DEFAULT_SELECTION), math.nan)
    over = "-" if not (math.isfinite(floor) and math.isfinite(acc)) else f"{100 * (acc - floor):+.1f}"
    return [_pct(many), _pct(floor), over]


def _mean_sd(values: Sequence[float]) -> str:
    """Mean (sd over seeds) in % of the seeds' values (fractions), by the seeds' one rule (`seed_stats`)."""
    st = seed_stats(100 * x for x in values)
    if not st.n:
        return "-"
    return f"{st.mean:.1f}" + ("" if math.isnan(st.std) else f" ({st.std:.1f})")


def over_seeds(arms: Sequence[ArmCell], found: dict[str, RunRecord]) -> str:
    """Each arm over its seeds, where a study has arms of more than one seed: mean (sd over seeds) of every
    reading at every selection and of the 5+ balls accuracy at the best checkpoint, the mean distance from the step-only floor (last real
    frame, best checkpoint), and the difference (last real frame, best checkpoint)
    from the reference arm, paired over the seeds both have and over the validation sequences, with a 95 %
    bootstrap interval (`repro.stats.paired_difference`). Empty when every arm has one seed."""
    groups: dict[tuple[str, str, float], list[ArmCell]] = {}
    for cell in arms:
        groups.setdefault((cell.arm.name, cell.arm.row, cell.arm.fraction), []).append(cell)
    if all(len({c.arm.seed for c in group}) < 2 for group in groups.values()):
        return ""
    reference: dict[tuple[str, float], tuple[str, str, float]] = {}
    for key, group in groups.items():
        reference.setdefault((group[0].arm.reference_row, key[2]), key)
    head = ["arm", "row", "data", "seeds", *[f"{readings.READINGS[r].label}, {s}" for r, s in COLUMNS]]
    head += ["5+ balls, best", "vs floor", "diff vs reference [95 % CI]", "converged"]
    lines = [
        "",
        "Over seeds: mean (sd over seeds) of each arm's finished runs; the difference is paired over the seeds "
        "that the arm and its reference both have, and over the validation sequences.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for key, group in groups.items():
        name, row, fraction = key
        runs = {c.arm.seed: found[c.key] for c in group if c.key in found}
        ref_key = reference[(group[0].arm.reference_row, fraction)]
        ref_runs = {c.arm.seed: found[c.key] for c in groups[ref_key] if c.key in found}
        values = [run.readings() for run in runs.values()]
        out = [name, row, f"{round(100 * fraction)} %", f"{len(runs)} of {len(group)}"]
        many = [r.best.get(f"best/{readings.LAST_REAL_MANY_KEY}", math.nan) for r in runs.values()]
        for xs in [[v.get(readings.metric_name(r, s), math.nan) for v in values] for r, s in COLUMNS] + [
            many
        ]:
            out.append(_mean_sd(xs))
        best = readings.metric_name(readings.DEFAULT_READING, readings.DEFAULT_SELECTION)
        over = [
            v.get(best, math.nan) - run_floors(run).get(readings.DEFAULT_READING, math.nan)
            for v, run in zip(values, runs.values(), strict=True)
        ]
        over = 100 * np.array([x for x in over if math.isfinite(x)])
        out.append(f"{over.mean():+.1f}" if over.size else "-")
        if ref_key == key:
            diff = "reference"
        else:
            a, b = [], []
            for seed in sorted(set(runs) & set(ref_runs)):
                sa = _scores(runs[seed], readings.DEFAULT_READING)
                sb = _scores(ref_runs[seed], readings.DEFAULT_READING)
                if sa is not None and sb is not None and np.array_equal(sa[0], sb[0]):
                    a.append(sa[1])
                    b.append(sb[1])
            diff = f"{stats.paired_difference(a, b).text()} ({len(a)} seeds)" if a else "(no aligned capture)"
        converged = sum(run.tags.get(STATUS_TAG) == CONVERGED for run in runs.values())
        out += [diff, f"{converged} of {len(runs)}"]
        lines.append("| " + " | ".join(out) + " |")
    return "\n".join(lines) + "\n"


def train_command(cell: ArmCell) -> str:
    return "repro train " + " ".join(shlex.quote(o) for o in cell.overrides)


def main(cfg: DictConfig, base: Sequence[str]) -> int:
    """`repro arms`: report the study (and with ``arms.run=true`` train its missing arms first)."""
    options = cfg.get("arms") or {}
    name = str(options.get("study", "recipe"))
    cells = arm_cells(study(name), base)
    tracker = Tracker(str(cfg.tracking.uri), str(cfg.tracking.artifact_root), str(cfg.experiment_name))

    def finished() -> dict[str, RunRecord]:
        # One cell at a time: the store reader counts one run per (row, fraction, seed), and arms of one
        # cell differ only by their keys.
        out = {}
        for c in cells:
            runs = load_runs(tracker, [c]).runs
            if runs:
                out[c.key] = runs[0]
        return out

    found = finished()
    missing = [c for c in cells if c.key not in found]
    failed = 0
    for c in missing:
        print(f"[arms] {c.arm.cell} {c.arm.name}: no finished run: {train_command(c)}", flush=True)
        if options.get("run", False):
            failed += subprocess.call([sys.executable, "-m", "repro.cli", "train", *c.overrides]) != 0
    if options.get("run", False) and missing:
        found = finished()
    condition = dataset_condition(OmegaConf.to_container(cfg, resolve=True))
    out = Path(str(cfg.table.out_dir)) / f"arms_{name}_{condition}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report(cells, found, name, condition))
    print(out.read_text())
    print(f"[arms] wrote {out}")
    left = sum(c.key not in found for c in cells)
    if left:
        print(f"[arms] incomplete: {left} of {len(cells)} arms have no finished run", flush=True)
    return 1 if left or failed else 0
