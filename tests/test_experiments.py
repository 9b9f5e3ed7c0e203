"""The catalogue of experiments (`repro.experiments`) against everything that used to restate it: the experiment
configs, the paper's Table 1 CSV, the grid's default rows, the tables' order and the figures' styles."""

from __future__ import annotations

import pandas as pd
import pytest

from repro.config import compose, conf_dir
from repro.experiments import COMPARISONS, ROW_ORDER, ROWS, row, row_label
from repro.reference import REFERENCE_DIR


def test_the_catalogue_has_the_papers_sixteen_rows_in_table_order():
    assert ROW_ORDER == ("E1", "E2", "E3", "E4", "E5", "E6", "V1", "V2",
                         "E7", "E8", "E9", "E10", "E11", "E12", "V3", "V4")  # fmt: skip
    assert row("E12").pretrained and row("E12").joint_shuffle and row("E12").curriculum == "random"
    assert row("V2").baseline == "sequence_pooling" and not row("V2").pretrained
    assert row_label("E8") == "E8 (embodied, pretrained, hard→easy)"
    assert row_label("custom") == "custom"
    with pytest.raises(KeyError, match="not a Table 1 row"):
        row("E13")


def test_every_experiment_config_is_its_catalogue_row():
    files = sorted(p.stem for p in (conf_dir() / "experiment").glob("*.yaml"))
    assert sorted(files) == sorted(ROW_ORDER)
    for r in ROWS:
        cfg = compose("train", [f"experiment={r.name}"])
        assert cfg.row == r.name
        assert cfg.model.kind == r.model_kind, r.name
        assert bool(cfg.model.pretrained) == r.pretrained, r.name
        assert cfg.data.curriculum == r.curriculum, r.name
        assert bool(cfg.data.get("joint_shuffle", False)) == r.joint_shuffle, r.name


def test_the_papers_table_design_columns_are_the_catalogue():
    paper = pd.read_csv(REFERENCE_DIR / "paper_table1.csv", keep_default_na=False)
    assert tuple(paper["model"]) == ROW_ORDER
    for line in paper.itertuples():
        r = row(line.model)
        assert (bool(line.pretrain), bool(line.joint_shuffle), line.curriculum, line.baseline) == (
            r.pretrained,
            r.joint_shuffle,
            r.curriculum,
            r.baseline,
        ), line.model


def test_grid_rows_tables_and_figure_styles_derive_from_the_catalogue():
    from repro.figures.style import ROW_COLOURS, ROW_INFO
    from repro.figures.style import ROW_ORDER as FIGURE_ORDER
    from repro.grid.table import ROW_ORDER as TABLE_ORDER

    assert list(compose("train", ["profile=paper"]).grid.rows) == list(ROW_ORDER)
    assert tuple(TABLE_ORDER) == ROW_ORDER and tuple(FIGURE_ORDER) == ROW_ORDER
    assert tuple(ROW_INFO) == ROW_ORDER and set(ROW_COLOURS) == set(ROW_ORDER)
    assert ROW_INFO["E10"] == {
        "pretrained": True,
        "shuffle": True,
        "curriculum": "easy_to_hard",
        "kind": "embodied",
    }
    for profile in ("smoke", "cpu"):
        assert set(compose("train", [f"profile={profile}"]).grid.rows) <= set(ROW_ORDER)
    assert {name for _, a, b in COMPARISONS for name in (a, b)} <= set(ROW_ORDER)
