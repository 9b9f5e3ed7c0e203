"""Claims 1-4: accuracy comparisons between rows at 10 % data, under each reading.

Each comparison is the paired bootstrap over sequences and seeds (`repro.stats.paired_difference`) of the rows'
per-sequence scores on their best captures. It is judged only where every row is above its step-only floor
(`Evidence.floor`), and against the null that puts the step-only predictor, or the clock-only network, in place
of every embodied row (`Evidence.null_scores`); claim 3's null is the frames-only E3 in place of E6 where it has
runs (`shuffled`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from repro import stats
from repro.reporting.claims.evidence import CLOCK_ROW, FRAMES_ROW, JOINTS_ROW, Evidence, fmt
from repro.reporting.claims.rules import (
    CONSIDERABLE_PTS,
    EQUIVALENCE_LEVEL,
    FRACTION,
    NotTestable,
    Null,
    Outcome,
    Part,
    judge,
    short,
    sign_only,
    superiority,
)
from repro.reporting.claims.rules import equivalence as equivalent
from repro.tracking.reader import RunRecord, select

Rule = Callable[[stats.Interval, str], Part]
Comparison = tuple[str, str, Rule] | tuple[str, str, Rule, float]  # a, b, rule[, interval level]
Scores = Callable[[str], list[np.ndarray]]  # row -> per-seed per-sequence scores


def _parts(scores: Scores, tests: Sequence[Comparison]) -> list[Part]:
    out = []
    for a, b, rule, *level in tests:
        iv = stats.paired_difference(scores(a), scores(b), level=level[0] if level else stats.LEVEL)
        out.append(rule(iv, f"{a} - {b}"))
    return out


def _mean_text(scores: list[np.ndarray], row: str) -> str:
    iv = stats.mean_interval(scores)
    return f"{row} {iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}] n={iv.seeds[0]}"


def comparisons(
    ev: Evidence,
    reading: str,
    rows: Sequence[str],
    tests: Sequence[Comparison],
    extra: Callable[[], tuple[list[Part], str]] | None = None,
    show: Sequence[str] = (),
    instead: Mapping[str, str] | None = None,
) -> Outcome:
    """The comparisons ``tests`` of ``rows`` at 10 % under ``reading``, gated on the floor and judged against
    the null.

    ``extra()``: (parts the null has no value for, what they showed), judged beside them (the null's verdict
    is set beside ours on ``tests`` alone, `rules.Null.of`). ``show``: rows whose means and floors are shown
    beside ours (the clock-only network's floor too, where it has runs). ``instead``: a null that puts the
    finished runs of another row in place of a row (row -> its stand-in, the others as trained), in place of
    `Evidence.null_scores`."""
    at = ev.aligned(rows, reading)
    floor = ev.floor(rows, reading, shown=[*show, CLOCK_ROW])
    means = [_mean_text(ev.row_scores(r, reading), r) for r in rows]
    for row in show:  # finished runs, converged or not, as the floor shows them
        try:
            means.append(_mean_text(ev.finished_scores(row, at[rows[0]][0], reading), row))
        except NotTestable:
            continue
    ours = ["; ".join(means)]
    more: list[Part] = []

    def parts() -> list[Part]:
        got = _parts(lambda r: ev.row_scores(r, reading), tests)
        if extra is None:
            return got
        extra_parts, text = extra()
        ours.append(text)
        more.extend(extra_parts)
        return got + more

    def null_scores(row: str) -> list[np.ndarray]:
        if instead is None:
            return ev.null_scores(row, reading)
        if row not in instead:
            return ev.row_scores(row, reading)
        return ev.finished_scores(instead[row], at[row][0], reading)

    def nulls() -> Null:
        got = _parts(null_scores, tests)
        means = "; ".join(f"{r} {100 * np.mean(null_scores(r)):.1f}" for r in rows)
        if instead is None:
            name = ev.null_name()
        else:
            name = ", ".join(f"{b} in place of {a}" for a, b in instead.items())
        return Null(name, got, f"{means}; {short(got)}", of=range(len(tests)))

    out = judge(parts, "", floor, nulls, ev.still_learning([r for runs in at.values() for r in runs]))
    return dataclasses.replace(out, ours="; ".join(ours))


def clock_against_v1(ev: Evidence, reading: str) -> str:
    """Claim 1's clock-against-V1 null in words: the clock-only network (or the step-only predictor, where the
    store has no clock runs) in place of E3, minus V1, and what it means for the verdict; "" when it cannot be
    read (no V1 runs, no captures)."""
    try:
        v1_runs = ev.aligned(["V1"], reading)["V1"]
        v1 = float(np.mean([s.mean() for s in ev.row_scores("V1", reading)]))
    except NotTestable:
        return ""
    try:
        clock = float(np.mean([s.mean() for s in ev.null_scores("E3", reading)]))
    except (
        NotTestable
    ):  # E3 not judged (below its floor, not converged): the clock's runs, where the store has them
        if not ev.clock_runs():
            return ""
        try:
            clock = float(np.mean([s.mean() for s in ev.finished_scores(CLOCK_ROW, v1_runs[0], reading)]))
        except NotTestable:
            return ""
    name = f"the clock-only network ({CLOCK_ROW})" if ev.clock_runs() else "the step-only predictor (a clock)"
    lead = 100 * (clock - v1)
    said = (
        f"the clock-against-V1 null: {name} in place of E3 scores {100 * clock:.1f} %, V1 {100 * v1:.1f} % "
        f"({lead:+.1f} points)"
    )
    if lead > CONSIDERABLE_PTS:
        return (
            f"{said}: a clock beats V1 by more than the {CONSIDERABLE_PTS:g}-point margin, so claim 1 cannot "
            "come out reproduced (at best uninformative) while it does"
        )
    return f"{said}: within the {CONSIDERABLE_PTS:g}-point margin, a clock alone does not pass E3 - V1"


def embodied_beats_vision(
    ev: Evidence, reading: str, paper_acc: Mapping[tuple[str, float], float]
) -> Outcome:
    p = {r: paper_acc[(r, FRACTION)] for r in ("E3", "V1", "V2")}
    out = comparisons(ev, reading, ("E3", "V1", "V2"), [
        ("E3", "V1", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V1"])),
        ("E3", "V2", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V2"])),
    ])  # fmt: skip
    clock = clock_against_v1(ev, reading)
    return dataclasses.replace(out, reason=f"{out.reason}; {clock}") if clock else out


def pretrained_rows(ev: Evidence, rows: Sequence[str] = ("E9", "V3")) -> dict[str, list[RunRecord]]:
    """The converged runs of the pretrained ``rows``; `NotTestable` saying what they need when there are none."""
    try:
        return {row: ev.seeds(row) for row in rows}
    except NotTestable as err:
        raise NotTestable(f"needs the pretrained rows (ImageNet AlexNet weights): {err}") from None


def pretraining(ev: Evidence, reading: str) -> Outcome:
    pretrained_rows(ev)
    return comparisons(ev, reading, ("E9", "E3", "V1", "V3"), [
        ("E9", "E3", lambda iv, lab: superiority(iv, lab)), ("V1", "V3", lambda iv, lab: superiority(iv, lab)),
    ])  # fmt: skip


def _streams(ev: Evidence, reading: str) -> str:
    """What each stream carries for E3: E3 - E3-frames (what its joints add) and E3 - E3-joints (what its
    frames add), paired intervals at 95 % over E3's converged runs and those rows' finished runs."""
    e3 = ev.seeds("E3")
    out = []
    for row, adds in ((FRAMES_ROW, "the joints add"), (JOINTS_ROW, "the frames add")):
        try:
            other = ev.finished_scores(row, e3[0], reading)
        except NotTestable as err:
            out.append(f"E3 - {row} ({adds}): not measured ({err})")
            continue
        iv = stats.paired_difference(ev.row_scores("E3", reading), other)
        out.append(f"E3 - {row} ({adds}): {iv.text()} points")
    return "; ".join(out)


def shuffled(row: str) -> Callable[[Evidence, str], Outcome]:
    """Claim 3 on ``row`` (E6 or a variant): accuracy equivalent to E3's, joint MSE above it, read beside what
    each stream carries (`_streams`). The null is the frames-only E3 in place of ``row`` where it has finished
    runs, converged or not (a model without joints cannot be hurt by shuffling them: when it matches E3 as
    well, E3 does not use its joints), else `Evidence.null_scores` (the clock-only network or the step-only
    predictor in place of E3 and ``row``); it is judged on the accuracy alone (it has no joint MSE)."""

    def test(ev: Evidence, reading: str) -> Outcome:
        ev.aligned(("E3", row), reading)
        streams = _streams(ev, reading)

        def mse() -> tuple[list[Part], str]:
            # The joint MSE as a fraction of 1 (`best/val/joint_mse_x100` / 100), as the interval takes
            # accuracies: it reports 100x, i.e. the paper's x10^-2. One number per run: bootstrap over seeds.
            m3, m6 = (ev.values(r, scale=0.01) for r in ("E3", row))
            iv = stats.paired_difference([np.array([x]) for x in m6], [np.array([x]) for x in m3])
            part = superiority(iv, f"{row} - E3 joint MSE", unit="x10^-2")
            return [part], f"MSE x10^-2 E3 {fmt(100 * m3, 2)}, {row} {fmt(100 * m6, 2)}; {streams}"

        return comparisons(
            ev,
            reading,
            ("E3", row),
            [(row, "E3", equivalent, EQUIVALENCE_LEVEL)],
            mse,
            (FRAMES_ROW, JOINTS_ROW),
            {row: FRAMES_ROW} if select(ev.runs, FRAMES_ROW, FRACTION) else None,
        )

    return test


def curriculum(ev: Evidence, reading: str) -> Outcome:
    return comparisons(ev, reading, ("E3", "E1", "E2"), [
        ("E3", "E1", lambda iv, lab: superiority(iv, lab)), ("E3", "E2", lambda iv, lab: superiority(iv, lab)),
        ("E1", "E2", sign_only),
    ])  # fmt: skip
