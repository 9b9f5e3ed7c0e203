"""Which runs Table 1 reads: the cells' runs from the store (`collect_runs`), every other profile's finished runs
beside them (`every_profile`, `with_other_profiles`), and the grid's runs under each dataset condition with runs
(`condition_runs`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from repro.experiments import row_index
from repro.tracking.client import Tracker
from repro.tracking.identity import CONDITION_TAG, DEFAULT_CONDITION, RUN_KEY_TAG
from repro.tracking.reader import CellLike, StoreRuns, load_runs


def collect_runs(tracker: Tracker, keys: Iterable[CellLike] | None = None) -> StoreRuns:
    """The runs that count (`repro.tracking.reader.load_runs`: only the cells ``keys`` when given)."""
    return load_runs(tracker, keys)


def every_profile(
    tracker: Tracker,
    found: StoreRuns,
    artifact_root: str | Path,
    dataset: str,
    plain: Callable[[Mapping[str, str]], str | None] | None = None,
    profile: str | None = None,
) -> StoreRuns:
    """``found`` (the runs of the table's own profile, from ``tracker``'s experiment) with the finished runs of
    every experiment in the same store (one per profile, conf/train.yaml `experiment_name`) on ``dataset``
    (the runs' `dataset` tag; a run without the tag counts): `with_other_profiles`. With ``plain``
    (`repro.training.build.plain_cell_key`), a run whose plain cell key is known and is not its own key is a
    study's arm (`repro arms`: another joint form, another image size, the same row, fraction and seed) and is
    left out: a grid cell holds only its own runs. With ``profile`` (the table's own), that profile's runs come
    from ``found`` alone, the cells as configured: a run of it that ``found`` does not hold was trained under
    other overrides (a study's arm, another schedule) and is not one of its cells."""
    others = []
    for exp in tracker.client.search_experiments():
        if exp.name == "Default":
            continue
        other = load_runs(Tracker(tracker.uri, artifact_root, exp.name))
        runs = [
            r
            for r in other.runs
            if r.tags.get("dataset", dataset) == dataset
            and not (plain is not None and _is_arm(r, plain))
            and not (profile is not None and r.profile == profile)
        ]
        others.append(StoreRuns(runs, [], []))
    return with_other_profiles(found, others)


def _is_arm(run: Any, plain: Callable[[Mapping[str, str]], str | None]) -> bool:
    key = plain(run.tags)
    return key is not None and key != run.tags.get(RUN_KEY_TAG)


def with_other_profiles(found: StoreRuns, others: Iterable[StoreRuns]) -> StoreRuns:
    """``found`` (the table's own profile's runs) and every finished run of ``others`` (the other profiles'
    runs, e.g. `load_runs` of every experiment of the store) under the same dataset condition, each run once:
    Table 1 shows every cell with a finished run, whatever profile produced it (`cell_runs` picks one profile
    per cell)."""
    seen = {r.run_id for r in found.runs}
    conditions = {r.condition for r in found.runs} or {DEFAULT_CONDITION}
    extra = []
    for other in others:
        for r in other.runs:
            if r.run_id not in seen and r.condition in conditions:
                seen.add(r.run_id)
                extra.append(r)
    runs = sorted([*found.runs, *extra], key=lambda r: (row_index(r.row), r.fraction, r.seed, r.profile))
    return StoreRuns(runs, found.missing, [*found.attempts, *extra])


def condition_runs(
    tracker: Tracker,
    cfg: Any,
    overrides: Sequence[str],
    keys: Iterable[CellLike],
    cache_dir: str | Path | None = None,
) -> dict[str, StoreRuns]:
    """The grid's runs under each dataset condition that has runs in the store: the configured condition's
    (its cells ``keys``), and every other condition's cells composed with ``dataset.conditions=<c>`` and the
    same overrides (each condition's run keys hold its own dataset's content hash)."""
    from repro.config import compose
    from repro.data.format import CONDITIONS
    from repro.grid.cells import grid_cells

    configured = str(cfg.dataset.get("conditions") or DEFAULT_CONDITION)
    out = {configured: load_runs(tracker, keys, cache_dir=cache_dir)}
    tagged = {r.data.tags.get(CONDITION_TAG, DEFAULT_CONDITION) for r in tracker.runs()}
    base = [o for o in overrides if o.lstrip("+").split("=", 1)[0] != "dataset.conditions"]
    for c in CONDITIONS:
        if c == configured or c not in tagged:
            continue
        extra = [*base, f"dataset.conditions={c}"]
        try:
            cells = grid_cells(compose("train", [f"profile={cfg.profile_name}", *extra]), extra)
        except Exception as err:  # noqa: BLE001 - that condition's dataset is gone: say so, table the rest
            print(f"[table] dataset condition {c}: its runs cannot be matched ({type(err).__name__}: {err})")
            continue
        out[c] = load_runs(tracker, cells, cache_dir=cache_dir)
    return out
