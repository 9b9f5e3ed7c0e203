"""The model kinds are declared once (repro/kinds.py), and every reader of a kind refuses one it does not know."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from repro import experiments
from repro.grid.cells import Cell
from repro.grid.estimate import slowest_cell
from repro.kinds import KINDS, kind
from repro.training import convergence, modules


def test_every_catalogue_row_and_every_reader_use_the_declared_kinds() -> None:
    assert {row.model_kind for row in experiments.ROWS} <= set(KINDS)
    assert (
        set(experiments.KIND_LABELS) == set(modules.NETWORKS) == set(convergence.PER_STEP_KINDS) == set(KINDS)
    )
    assert convergence.PER_STEP_KINDS == {"embodied": True, "single_image": False, "sequence_pooling": False}


def test_an_unknown_kind_is_refused_in_one_line_naming_it() -> None:
    with pytest.raises(ValueError, match=r"unknown model kind 'lstm'; choose one of \['embodied'"):
        kind("lstm")
    with pytest.raises(ValueError, match="unknown model kind 'lstm'"):
        modules.build_module("lstm")
    cell = Cell("E9", 0.1, 2048, "k", OmegaConf.create({"model": {"kind": "lstm"}}))
    with pytest.raises(
        ValueError, match="unknown model kind 'lstm'"
    ):  # no silent cost for a kind it does not know
        slowest_cell([cell])


def test_the_slowest_cell_is_the_costliest_kind_at_the_largest_fraction() -> None:
    def cell(row: str, model_kind: str, fraction: float = 0.1) -> Cell:
        return Cell(row, fraction, 2048, row, OmegaConf.create({"model": {"kind": model_kind}}))

    cells = [cell("V1", "single_image"), cell("V2", "sequence_pooling"), cell("E3", "embodied")]
    assert slowest_cell(cells).row == "E3"
    assert slowest_cell([*cells, cell("V1", "single_image", 0.5)]).row == "V1"
