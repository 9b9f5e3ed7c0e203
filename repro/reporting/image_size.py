"""One profile's cells beside another's that differs from it in the image size only (profile cpu-224 against
cpu: the paper's 224 px against 64 px), at every reading and every checkpoint selection, paired.

    md = image_size_table(small, large, small_label="64 px", large_label="224 px")

``small`` and ``large`` map (row, seed) to one finished run each (the runs Table 1 counts for the two profiles).
For each row and each (reading, selection) the table gives each side's mean (sd over seeds), the difference
paired over the seeds both sides have (mean and a t interval on the seeds' df), and, where both runs have the
selected checkpoint's capture (the lowest-loss and the last checkpoints are captured), the difference paired over
seeds and validation sequences with a bootstrap interval (`repro.stats.paired_difference`). Beside them: how many
of the large side's seeds read more than 5 points above their step-only floor of that reading under that
selection (the convergence rule's margin for a run that has learned).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from repro import readings, stats
from repro.aggregate import seed_stats
from repro.experiments import row_order

# The capture that holds each selection's checkpoint, where one does (None: no capture of that checkpoint)
CAPTURE_OF_SELECTION = {"best": "best", "last": "last"}

Key = tuple[str, int]


def _mean_sd(values: Sequence[float]) -> str:
    st = seed_stats(100 * v for v in values if v is not None and math.isfinite(v))
    if not st.n:
        return "-"
    return f"{st.mean:.1f}" + ("" if math.isnan(st.std) else f" ({st.std:.1f})")


def seed_paired(a: Sequence[float], b: Sequence[float], level: float = 0.95) -> str:
    """mean(a - b) over paired seeds, in points, with a t interval on n - 1 df; one seed: the difference alone."""
    d = 100 * (np.asarray(a, float) - np.asarray(b, float))
    d = d[np.isfinite(d)]
    if d.size == 0:
        return "-"
    if d.size == 1:
        return f"{d[0]:+.1f} (1 seed)"
    half = stats.t_quantile(0.5 + level / 2, d.size - 1) * d.std(ddof=1) / math.sqrt(d.size)
    return f"{d.mean():+.1f} [{d.mean() - half:+.1f}, {d.mean() + half:+.1f}] ({d.size} seeds)"


def _capture_scores(run: Any, selection: str, reading: str) -> tuple[np.ndarray, np.ndarray] | None:
    capture = CAPTURE_OF_SELECTION.get(selection)
    if capture == "last":
        capture = run.last_capture()
    if capture is None:
        return None
    try:
        return run.sequence_scores(reading, capture)
    except (LookupError, FileNotFoundError):
        return None


def sequence_paired(small: Sequence[Any], large: Sequence[Any], selection: str, reading: str) -> str:
    """large - small paired over seeds and validation sequences at the checkpoint ``selection`` keeps, where
    both runs of a seed have its capture on the same sequences; '-' where no seed has."""
    a, b = [], []
    for s, g in zip(small, large, strict=True):
        sa, sb = _capture_scores(s, selection, reading), _capture_scores(g, selection, reading)
        if sa is not None and sb is not None and np.array_equal(sa[0], sb[0]):
            a.append(sb[1])
            b.append(sa[1])
    if not a:
        return "-"
    return f"{stats.paired_difference(a, b).text()} ({len(a)} seeds)"


def image_size_table(
    small: Mapping[Key, Any],
    large: Mapping[Key, Any],
    small_label: str,
    large_label: str,
    floors: Mapping[Key, Mapping[str, float]] | None = None,
    learned_margin: float = 0.05,
) -> str:
    """The markdown comparison (module docstring). ``floors`` gives each large-side run's step-only floor of each
    reading (fractions, `repro.training.convergence.run_floors`), for the 'clears the floor' column; without it
    the column says '-'."""
    present = {r for r, _ in large} | {r for r, _ in small}
    rows = [r for r in row_order() if r in present] + sorted(present - set(row_order()))
    lines = [
        f"Each row at {large_label} beside {small_label}, the same recipe otherwise: accuracy (%), mean (sd over "
        "seeds), under every reading and every checkpoint selection (`best`: the lowest validation loss, `last`: "
        "the last epoch, `max`: the highest over validations, optimistic, as it selects on the reported set; "
        "`late`, where recorded: the mean over the last 20 % of validations). The difference is "
        f"{large_label} minus {small_label} in points, paired over the seeds both have (t interval, 95 %), and "
        "over seeds and validation sequences where both runs captured the selected checkpoint (bootstrap, 95 %). "
        f"`clears the floor`: the {large_label} seeds that read more than {100 * learned_margin:.0f} points above "
        "the step-only floor of that reading under that selection (the margin by which the convergence rule "
        "calls a run learned).",
        "",
        f"| row | reading | selection | {small_label} | {large_label} | n | difference over seeds | "
        "difference over seeds and sequences | clears the floor |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        seeds = sorted({s for r, s in large if r == row} & {s for r, s in small if r == row})
        g_runs = [large[(row, s)] for s in seeds]
        s_runs = [small[(row, s)] for s in seeds]
        all_large = [run for (r, _), run in sorted(large.items()) if r == row]
        all_small = [run for (r, _), run in sorted(small.items()) if r == row]
        for reading in readings.READINGS:
            for selection in readings.SELECTIONS:
                name = readings.metric_name(reading, selection)
                va = [run.readings().get(name, math.nan) for run in all_small]
                vb = [run.readings().get(name, math.nan) for run in all_large]
                pa = [run.readings().get(name, math.nan) for run in s_runs]
                pb = [run.readings().get(name, math.nan) for run in g_runs]
                cleared = _cleared(row, large, floors, learned_margin, reading, selection)
                lines.append(
                    f"| {row} | {readings.READINGS[reading].label} | {selection} | {_mean_sd(va)} | "
                    f"{_mean_sd(vb)} | {len(all_small)} / {len(all_large)} | {seed_paired(pb, pa)} | "
                    f"{sequence_paired(s_runs, g_runs, selection, reading)} | {cleared} |"
                )
    return "\n".join(lines) + "\n"


def _cleared(
    row: str,
    large: Mapping[Key, Any],
    floors: Mapping[Key, Mapping[str, float]] | None,
    margin: float,
    reading: str,
    selection: str,
) -> str:
    """How many of the row's large-side runs read more than ``margin`` above their step-only floor of
    ``reading`` under ``selection``; a run whose floor is unknown does not clear it."""
    if floors is None:
        return "-"
    name = readings.metric_name(reading, selection)
    keys = [k for k in sorted(large) if k[0] == row]
    ok = 0
    for k in keys:
        floor = (floors.get(k) or {}).get(reading, math.nan)
        value = large[k].readings().get(name, math.nan)
        ok += bool(math.isfinite(floor) and math.isfinite(value) and value > floor + margin)
    return f"{ok} of {len(keys)}"
