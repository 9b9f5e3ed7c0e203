"""Which runs Table 1 reads, all through the store's one selector (`repro.tracking.select.select_runs`, by way of
`repro.tracking.reader.load_runs`): the plain cells of every profile of the store on the table's dataset and
condition (and schedule, where the command line names one), each cell from one profile, the table's own first
(`collect_runs`); and the same under each other dataset condition with runs (`condition_runs`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from repro.tracking.client import Tracker
from repro.tracking.identity import CONDITION_TAG, DEFAULT_CONDITION
from repro.tracking.reader import CellLike, StoreRuns, load_runs


def collect_runs(
    tracker: Tracker,
    keys: Iterable[CellLike] | None = None,
    *,
    profile: str | None = None,
    dataset: str | None = None,
    condition: str | None = DEFAULT_CONDITION,
    scheduler: str | None = None,
    arm: Mapping[str, Any] | None = None,
    wanted: Iterable[tuple[str, float, int]] | None = None,
    cache_dir: str | Path | None = None,
    every_experiment: bool = True,
) -> StoreRuns:
    """The runs Table 1 counts: with ``keys``, exactly those cells (`load_runs` by run key); otherwise the plain
    cells of every experiment of the store (one per profile) on ``dataset`` under ``condition`` (None: any)
    and ``scheduler`` (None: each profile's own), or with ``arm`` that study's arm's runs (`table_arm`), each (row, fraction) from one profile, ``profile`` (the
    table's own) where it has runs of it. ``wanted``: the table's grid (row, fraction, seed), whose cells
    without a finished run say why (`StoreRuns.missing`). ``every_experiment`` False: ``tracker``'s
    experiment's runs alone (the figures: one profile's)."""
    if keys is not None:
        return load_runs(tracker, keys, cache_dir=cache_dir)
    return load_runs(
        tracker,
        cache_dir=cache_dir,
        every_experiment=every_experiment,
        wanted=wanted,
        prefer=profile,
        plain=True,
        dataset=dataset,
        condition=condition,
        scheduler=scheduler,
        arm=arm,
    )


def condition_runs(
    tracker: Tracker,
    configured: str,
    cache_dir: str | Path | None = None,
    **choose: Any,
) -> dict[str, StoreRuns]:
    """Table 1's runs (`collect_runs` with ``choose``: profile, dataset, scheduler, wanted) under each dataset
    condition that has runs in the store, the ``configured`` one first (present even without runs)."""
    from repro.data.format import CONDITIONS

    tagged = {r.data.tags.get(CONDITION_TAG, DEFAULT_CONDITION) for r in tracker.runs()}
    out = {configured: collect_runs(tracker, condition=configured, cache_dir=cache_dir, **choose)}
    for c in CONDITIONS:
        if c != configured and c in tagged:
            out[c] = collect_runs(tracker, condition=c, cache_dir=cache_dir, **choose)
    return out


def table_scheduler(cfg: Any, overrides: Sequence[str] = ()) -> str | None:
    """The learning-rate schedule a table reads (`repro.tracking.reader.RunRecord.scheduler`'s names) where the
    command line chooses one (`scheduler=cosine`, `scheduler.<key>=...`); None: each profile's own."""
    if not any(o.lstrip("+~").split("=", 1)[0].split(".", 1)[0] == "scheduler" for o in overrides):
        return None
    from repro.tracking.reader import scheduler_name

    section = cfg.get("scheduler")
    return scheduler_name(str(section.get("_target_", "")) if section is not None else None)


# What a table's command line may name without making it a study's arm: where to read and write, which data.
_NOT_ARM = ("profile", "dataset", "scheduler", "table", "tracking", "grid", "hydra", "runs_dir")


def table_arm(cfg: Any, overrides: Sequence[str] = ()) -> dict[str, Any] | None:
    """The study's arm a table reads where its command line overrides a setting of the runs (e.g.
    `data.image_size=128`): what differs between the identity of the profile's first grid cell under those
    overrides and its plain cell's (`repro.tracking.identity.arm_difference`, the schedule left to
    `table_scheduler`); None (its plain cells) when nothing differs or the command line names no such setting.
    Composes the command's own cell, never a stored run's."""
    named = [o for o in overrides if o.lstrip("+~").split("=", 1)[0].split(".", 1)[0] not in _NOT_ARM]
    if not named:
        return None
    from omegaconf import OmegaConf

    from repro.grid.cells import grid_triples
    from repro.overrides import compose_checked
    from repro.tracking.cells import plain_cell_config, with_budget
    from repro.tracking.identity import arm_difference, run_identity

    row, fraction, seed = grid_triples(cfg.grid)[0]
    cell = [f"experiment={row}", f"data.fraction={fraction}", f"seed={seed}"]
    # a budget in steps turned into epochs on the same made-up sequences on both sides: no split CSV read
    composed = with_budget(compose_checked("train", [f"profile={cfg.profile_name}", *overrides, *cell]), 1)
    mine = OmegaConf.to_container(composed, resolve=True)
    plain = OmegaConf.to_container(plain_cell_config(mine, sequences=1), resolve=True)
    diff = arm_difference(run_identity(plain, "-"), run_identity(mine, "-"))
    diff = {k: v for k, v in diff.items() if not k.startswith("scheduler.")}
    return diff or None
