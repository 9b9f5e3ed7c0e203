"""The one choice of runs: which stored runs a table, a comparison, a claim, the anchor, the predictions and the
figures count (`select_runs`).

    runs = select_runs(records, profile=None, prefer="cpu", dataset="paper", scheduler="cosine")

It filters first, and only then collapses: the filters (the rows and fractions, the profile, plain cells or a
study's arms, the dataset, the dataset condition, the learning-rate schedule) keep the runs of the cells
wanted; then each cell of each profile, (profile, row, fraction, seed, condition), keeps its newest FINISHED run
(`repro.tracking.identity.counted_run`, the rule `repro train` skips by); then each (row, fraction, condition)
is read from one profile (``profile``, else ``prefer`` where it has runs of it, else the profile with the most
runs, ties by name), so a cell's seeds never mix profiles. An arm trained after its seed's plain run is dropped
by the filter before the collapse, so it never takes that seed away from the cell.

Whether a run is a plain cell or a study's arm is read from its tags, written when it trained
(`repro.tracking.identity.arm_tags`: `cell_key`, the key of its profile's plain cell, and `arm_overrides`, what
differs from it) or by the key migration for an older store (`repro.tracking.migration.upgrade_run_keys`).
Reading composes no config, needs no dataset on disk and gives the same answer on every machine. A run that
carries no such tag (a store made by hand, a run whose config is lost) is taken as plain.

The records are duck-typed (`repro.tracking.reader.RunRecord`: row, fraction, seed, status, profile,
condition, scheduler, tags), newest first.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, TypeVar

from repro.tracking.identity import ARM_TAG, CELL_KEY_TAG, RUN_KEY_TAG, counted_run

T = TypeVar("T")
# The sections of the identity a schedule filter lets differ from the plain cell's: a run of profile cpu under
# `scheduler=cosine` is that profile's cell under that schedule, not a study's arm.
SCHEDULE_SECTION = "scheduler."


def arm_of(run: Any) -> dict[str, Any] | None:
    """What makes a run an arm: the identity entries (flattened, `section.key`) in which it differs from its
    profile's plain cell (its `arm_overrides` tag; {} for a plain cell); None when the run does not say (no tag:
    a store made by hand)."""
    tags = getattr(run, "tags", None) or {}
    text = tags.get(ARM_TAG)
    if text is None:
        if tags.get(CELL_KEY_TAG) and tags.get(RUN_KEY_TAG):
            return {} if tags[CELL_KEY_TAG] == tags[RUN_KEY_TAG] else {"?": "differs from its cell_key"}
        return None
    try:
        found = json.loads(text)
    except ValueError:
        return {"?": text}
    return found if isinstance(found, dict) else {"?": text}


def is_plain(run: Any, allow: Sequence[str] = ()) -> bool:
    """Is ``run`` its profile's plain cell, but for the identity sections in ``allow`` (prefixes such as
    `SCHEDULE_SECTION`)? A run that does not say (`arm_of` None) is plain."""
    arm = arm_of(run)
    return arm is None or all(any(k.startswith(p) for p in allow) for k in arm)


def _normal(values: Mapping[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(dict(values), sort_keys=True, default=str))


def _in(value: float, wanted: Iterable[float]) -> bool:
    return any(math.isclose(float(value), float(w)) for w in wanted)


def filter_runs(
    runs: Iterable[T],
    *,
    rows: Iterable[str] | None = None,
    fractions: Iterable[float] | None = None,
    profile: str | None = None,
    plain: bool | None = True,
    dataset: str | None = None,
    condition: str | None = None,
    scheduler: str | None = None,
    arm: Mapping[str, Any] | None = None,
) -> list[T]:
    """The runs of ``runs`` (any status) that the filters keep, in their order: `select_runs` before it
    collapses. ``arm``: only the runs of that arm (what differs from their plain cell, `arm_of`, is exactly
    ``arm``, but for the schedule where ``scheduler`` is given); it replaces ``plain``."""
    want_arm = _normal(arm) if arm is not None else None
    want_rows = set(rows) if rows is not None else None
    want_fractions = list(fractions) if fractions is not None else None
    allow = (SCHEDULE_SECTION,) if scheduler is not None else ()
    kept = []
    for r in runs:
        if want_rows is not None and r.row not in want_rows:
            continue
        if want_fractions is not None and not _in(r.fraction, want_fractions):
            continue
        if profile is not None and _profile(r) != profile:
            continue
        if dataset is not None and r.tags.get("dataset", dataset) != dataset:
            continue
        if condition is not None and r.condition != condition:
            continue
        if scheduler is not None and r.scheduler != scheduler:
            continue
        if want_arm is not None:
            if _normal({k: v for k, v in (arm_of(r) or {}).items() if not k.startswith(allow)}) != want_arm:
                continue
        elif plain is not None and is_plain(r, allow) != plain:
            continue
        kept.append(r)
    return kept


def select_runs(
    runs: Iterable[T],
    *,
    prefer: str | None = None,
    one_profile: bool = True,
    **filters: Any,
) -> list[T]:
    """The runs that count (module docstring): one FINISHED run per cell, filtered first (`filter_runs`).

    filters: rows, fractions: only these; arm: only that study's arm (`filter_runs`); profile: only this profile's runs (None: every profile's, one per
    cell, with ``prefer`` first); plain: True only plain cells (`is_plain`; with ``scheduler`` a run that
    differs from its cell by its schedule alone is that cell under the schedule), False only a study's arms,
    None both; dataset: the runs' `dataset` tag (a run without it counts); condition: the dataset condition
    (`condition` tag); scheduler: the learning-rate schedule (`RunRecord.scheduler`: cosine, constant, ...).
    one_profile: each (row, fraction, condition) from one profile (`pick_profile`). ``runs`` newest first; the
    result in that order."""
    kept = filter_runs(runs, **filters)
    cells: dict[tuple, list[T]] = {}
    for r in kept:
        cells.setdefault((_profile(r), *_where(r), r.seed), []).append(r)
    counted = [
        c for c in (counted_run(group, lambda r: r.status) for group in cells.values()) if c is not None
    ]
    if one_profile:
        chosen = {
            where: pick_profile(by_profile, prefer)
            for where, by_profile in _by_cell(
                counted
            ).items()  # (row, fraction, condition) -> profile -> runs
        }
        counted = [r for r in counted if chosen[_where(r)] == _profile(r)]
    ids = {id(r) for r in counted}
    return [r for r in kept if id(r) in ids]


def _profile(r: Any) -> str:
    """A record's profile ('' for a record that names none, as a hand-made one)."""
    return str(getattr(r, "profile", None) or "")


def _where(r: Any) -> tuple:
    return (r.row, round(float(r.fraction), 6), r.condition)


def _by_cell(runs: Iterable[T]) -> dict[tuple, dict[str, list[T]]]:
    out: dict[tuple, dict[str, list[T]]] = {}
    for r in runs:
        out.setdefault(_where(r), {}).setdefault(_profile(r), []).append(r)
    return out


def pick_profile(by_profile: dict[str, list[Any]], prefer: str | None = None) -> str:
    """The profile a cell is read from: ``prefer`` where it has runs of the cell, else the one with the most runs
    (ties: the first by name)."""
    if prefer is not None and prefer in by_profile:
        return prefer
    return min(by_profile, key=lambda p: (-len(by_profile[p]), p))
