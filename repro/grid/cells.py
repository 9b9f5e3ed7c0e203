"""The grid's cells: every (row, data fraction, seed) a profile's `grid` asks for, each with its composed config
and run key, and whether a composed config is one of them.

A row runs at `grid.fractions` and `grid.seeds` unless `grid.by_row` / `grid.by_fraction` give it its own (the
most particular setting wins). Every cell is composed, its overrides checked, before anything is built.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf

from repro.overrides import OverrideError, compose_checked


@dataclasses.dataclass(frozen=True)
class Cell:
    row: str
    fraction: float
    seed: int
    key: str
    cfg: DictConfig | None = dataclasses.field(
        default=None, compare=False, repr=False
    )  # the cell's composed config

    @property
    def name(self) -> str:
        return f"{self.row}-{round(100 * self.fraction)}pct-s{self.seed}"


def grid_cells(cfg: DictConfig, overrides: Sequence[str] = ()) -> list[Cell]:
    """The grid of a composed config (`cfg.grid`), with each cell's run key. Every cell is composed (and its
    values checked) before the dataset's cache is read: an override that does not apply to a row is an
    `OverrideError` naming the key and the row, raised before anything is built."""
    from repro.training.build import cell_key
    from repro.training.train import build_datamodule

    profile = str(cfg.profile_name)
    composed = []
    for row, fraction, seed in grid_triples(cfg.grid):
        base = [
            f"profile={profile}",
            f"experiment={row}",
            f"data.fraction={fraction}",
            f"seed={seed}",
        ]
        try:
            cell_cfg = compose_checked("train", [*base, *overrides])
        except OverrideError as err:
            raise _row_error(err, str(row), base) from err
        composed.append((str(row), float(fraction), int(seed), cell_cfg))
    fingerprint = build_datamodule(cfg).load_cache().meta["fingerprint"]
    return [Cell(row, fraction, seed, cell_key(c, fingerprint), c) for row, fraction, seed, c in composed]


def row_fractions(grid: DictConfig, row: str) -> list[float]:
    """The data fractions the grid runs ``row`` at: `grid.by_row.<row>.fractions` where the profile gives the
    row its own (profile cpu-curve runs its curricula at 10 % only), else `grid.fractions`."""
    own = (grid.get("by_row") or {}).get(row) or {}
    return [float(f) for f in (own["fractions"] if "fractions" in own else grid.fractions)]


def cell_seeds(grid: DictConfig, row: str, fraction: float) -> list[int]:
    """The seeds of ``row`` at ``fraction``, the most particular setting first: `grid.by_row.<row>.by_fraction.
    <fraction>.seeds` (profile cpu-curve: E3's second seed at 50 and 100 %, for claim 9), else `grid.by_row.<row>.
    seeds`, else `grid.by_fraction.<fraction>.seeds` (cpu-curve: one seed at 50 and 100 %, the cpu profile's three
    at 10 %), else `grid.seeds`."""
    own = (grid.get("by_row") or {}).get(row) or {}
    own_at = _at_fraction(own.get("by_fraction"), fraction)
    if own_at is not None:
        return own_at
    if "seeds" in own:
        return [int(x) for x in own["seeds"]]
    at = _at_fraction(grid.get("by_fraction"), fraction)
    return at if at is not None else [int(x) for x in grid.seeds]


def _at_fraction(by_fraction: Any, fraction: float) -> list[int] | None:
    """The seeds a ``by_fraction`` mapping gives ``fraction``, or None where it gives none."""
    for at, spec in (by_fraction or {}).items():
        if math.isclose(float(at), float(fraction)) and spec and "seeds" in spec:
            return [int(x) for x in spec["seeds"]]
    return None


def grid_triples(grid: DictConfig) -> list[tuple[str, float, int]]:
    """Every (row, fraction, seed) of the grid, in the order rows, fractions, seeds."""
    return [
        (str(row), f, seed)
        for row in grid.rows
        for f in row_fractions(grid, str(row))
        for seed in cell_seeds(grid, str(row), f)
    ]


def sweep_axis(grid: DictConfig, axis: str) -> list:
    """Every fraction (``axis="fractions"``) or seed (``"seeds"``) of some cell, in order: Hydra's multirun
    sweeps rows x these fractions x these seeds, and a job outside the grid (`in_grid`) returns at once."""
    index = {"fractions": 1, "seeds": 2}[axis]
    return sorted({t[index] for t in grid_triples(grid)})


def in_grid(cfg: DictConfig) -> bool:
    """Whether a composed cell (row, data fraction, seed) is one of the grid's cells (`grid_triples`)."""
    row, fraction, seed = str(cfg.get("row")), float(cfg.data.fraction), int(cfg.seed)
    return any(r == row and math.isclose(f, fraction) and s == seed for r, f, s in grid_triples(cfg.grid))


def _row_error(err: OverrideError, row: str, base: list[str]) -> OverrideError:
    """An override that fails for one row of the grid: the grid applies every override to every row (an
    override is not dropped for the rows it does not fit), so say which row and how to run without it."""
    where = f"row {row} (experiment={row})"
    if err.reason.startswith("no such setting"):
        kind = OmegaConf.select(compose_checked("train", base), "model.kind", default="?")
        where = f"not a setting of {where}, whose model is {kind}"
    else:
        where = f"{err.reason}, in {where}"
    return OverrideError(
        err.key,
        f"{where}; the grid applies each override to every row: leave the row out (grid.rows=[...]) "
        f"or train it alone (repro train experiment={row} ...)",
    )
