"""Claims 1-4: accuracy comparisons between rows at 10 % data, under each reading.

Each comparison is the paired bootstrap over sequences and seeds (`repro.stats.paired_difference`) of the rows'
per-sequence scores on their best captures. It is judged only where every row is above its step-only floor
(`Evidence.floor`), and against the null that puts the step-only predictor, or the clock-only network, in place
of every embodied row (`Evidence.null_scores`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from repro import stats
from repro.claims.evidence import FRAMES_ROW, JOINTS_ROW, Evidence, fmt
from repro.claims.rules import (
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
from repro.claims.rules import equivalence as equivalent
from repro.experiments import row as catalogue_row
from repro.store import RunRecord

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
) -> Outcome:
    """The comparisons ``tests`` of ``rows`` at 10 % under ``reading``, gated on the floor and judged against
    the null. ``extra()``: (parts the null has no value for, what they showed), judged beside them; ``show``:
    rows whose means are shown beside ours."""
    at = ev.aligned(rows, reading)
    floor = ev.floor(rows, reading)
    ours = ["; ".join(_mean_text(ev.row_scores(r, reading), r) for r in [*rows, *show])]

    def parts() -> list[Part]:
        got = _parts(lambda r: ev.row_scores(r, reading), tests)
        if extra is None:
            return got
        more, text = extra()
        ours.append(text)
        return got + more

    def nulls() -> Null:
        got = _parts(lambda r: ev.null_scores(r, reading), tests)
        means = "; ".join(f"{r} {100 * np.mean(ev.null_scores(r, reading)):.1f}" for r in rows)
        return Null(ev.null_name(), got, f"{means}; {short(got)}")

    out = judge(parts, "", floor, nulls, ev.still_learning([r for runs in at.values() for r in runs]))
    return dataclasses.replace(out, ours="; ".join(ours))


def embodied_beats_vision(
    ev: Evidence, reading: str, paper_acc: Mapping[tuple[str, float], float]
) -> Outcome:
    p = {r: paper_acc[(r, FRACTION)] for r in ("E3", "V1", "V2")}
    return comparisons(ev, reading, ("E3", "V1", "V2"), [
        ("E3", "V1", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V1"])),
        ("E3", "V2", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V2"])),
    ])  # fmt: skip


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


def streams(ev: Evidence) -> None:
    """Claim 3 is read beside the embodied model on its frames alone and on its joints alone: `NotTestable`
    naming the row that the catalogue lacks or that has no converged runs."""
    for row, what in ((FRAMES_ROW, "frames-only E3"), (JOINTS_ROW, "joints-only E3")):
        try:
            catalogue_row(row)
        except KeyError:
            raise NotTestable(
                f"needs a {what} beside E3 to tell which input E3 counts from: the catalogue has no row {row}"
            ) from None
        try:
            ev.seeds(row)
        except NotTestable as err:
            raise NotTestable(f"needs a {what} beside E3 to tell which input E3 counts from: {err}") from None


def shuffled(row: str) -> Callable[[Evidence, str], Outcome]:
    """Claim 3 on ``row`` (E6 or a variant): accuracy equivalent to E3's, joint MSE above it."""

    def test(ev: Evidence, reading: str) -> Outcome:
        ev.aligned(("E3", row), reading)
        streams(ev)

        def mse() -> tuple[list[Part], str]:
            # The joint MSE as a fraction of 1 (`best/val/joint_mse_x100` / 100), as the interval takes
            # accuracies: it reports 100x, i.e. the paper's x10^-2. One number per run: bootstrap over seeds.
            m3, m6 = (ev.values(r, scale=0.01) for r in ("E3", row))
            iv = stats.paired_difference([np.array([x]) for x in m6], [np.array([x]) for x in m3])
            part = superiority(iv, f"{row} - E3 joint MSE", unit="x10^-2")
            # The null has no joint head, and is judged on the accuracy alone: any model trained to predict
            # shuffled joints predicts them worse, so the MSE part cannot tell a model that learned.
            return [part], f"MSE x10^-2 E3 {fmt(100 * m3, 2)}, {row} {fmt(100 * m6, 2)}"

        return comparisons(
            ev,
            reading,
            ("E3", row),
            [(row, "E3", equivalent, EQUIVALENCE_LEVEL)],
            mse,
            (FRAMES_ROW, JOINTS_ROW),
        )

    return test


def curriculum(ev: Evidence, reading: str) -> Outcome:
    return comparisons(ev, reading, ("E3", "E1", "E2"), [
        ("E3", "E1", lambda iv, lab: superiority(iv, lab)), ("E3", "E2", lambda iv, lab: superiority(iv, lab)),
        ("E1", "E2", sign_only),
    ])  # fmt: skip
