"""The catalogue of experiments (`repro.experiments`): every row declared once, and everything that derives from
the declaration (the experiment configs, the paper's Table 1 CSV, the grid's default rows, the tables' lines, the
figures' rows and colours). The last test declares a new row and sees it everywhere."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from repro import experiments
from repro.config import compose
from repro.experiments import (
    COMPARISONS,
    PAPER_ROWS,
    ROW_ORDER,
    ROWS,
    Row,
    row,
    row_colour,
    row_label,
    rows_in,
)
from repro.reference import REFERENCE_DIR

PAPER_CSV = REFERENCE_DIR / "paper_table1.csv"


def test_the_paper_rows_are_table_1_in_its_order():
    assert PAPER_ROWS == ("E1", "E2", "E3", "E4", "E5", "E6", "V1", "V2",
                          "E7", "E8", "E9", "E10", "E11", "E12", "V3", "V4")  # fmt: skip
    assert ROW_ORDER[: len(PAPER_ROWS)] == PAPER_ROWS  # the other rows come after the paper's
    assert row("E12").pretrained and row("E12").joint_shuffle and row("E12").curriculum == "random"
    assert row("V2").baseline == "sequence_pooling" and not row("V2").pretrained
    assert row_label("E8") == "E8 (embodied, pretrained, hard→easy)"
    assert row_label("custom") == "custom" and row_colour("custom") == experiments.OTHER_COLOUR
    with pytest.raises(KeyError, match="not a row of the catalogue"):
        row("E13")


def test_the_variants_are_declared_as_variants_of_paper_rows():
    v1, e6 = row("V1-allframes"), row("E6-within")
    assert (v1.variant_of, v1.in_paper, dict(v1.overrides)) == (
        "V1",
        False,
        {"model.frames_mode": "all_padded"},
    )
    assert (e6.variant_of, e6.in_paper) == ("E6", False)
    assert dict(e6.overrides) == {"data.joint_shuffle_mode": "within_sequence"}
    for r in (v1, e6):  # the base row's factors, only the overrides differ
        base = row(r.variant_of)
        assert (r.model_kind, r.pretrained, r.joint_shuffle, r.curriculum) == (
            base.model_kind, base.pretrained, base.joint_shuffle, base.curriculum)  # fmt: skip
    assert row_label("V1-allframes") == "V1-allframes (single image, random init, loss on every padded frame)"
    joints = row("E3-joints")  # beyond the paper: the embodied model on its joints alone
    assert (joints.variant_of, joints.in_paper, dict(joints.overrides)) == (
        "E3",
        False,
        {"model.visual_stream": False},
    )
    assert compose("train", ["experiment=E3-joints"]).model.visual_stream is False
    assert compose("train", ["experiment=E3"]).model.visual_stream is True


def test_every_row_composes_its_declaration():
    for r in ROWS:
        cfg = compose("train", [f"experiment={r.name}"])
        assert cfg.row == r.name
        assert cfg.model.kind == r.model_kind, r.name
        assert bool(cfg.model.pretrained) == r.pretrained, r.name
        assert cfg.data.curriculum == r.curriculum, r.name
        assert bool(cfg.data.joint_shuffle) == r.joint_shuffle, r.name
        for dotted, value in r.overrides.items():
            assert OmegaConf.select(cfg, dotted) == value, (r.name, dotted)
    base, variant = (compose("train", [f"experiment={n}"]) for n in ("V1", "V1-allframes"))
    assert base.model.frames_mode == "final" and variant.model.frames_mode == "all_padded"
    assert compose("train", ["experiment=E6"]).data.joint_shuffle_mode == "across_batch"


def test_a_users_experiment_file_still_works(tmp_path, monkeypatch):
    conf = tmp_path / "conf"
    import shutil

    from repro.config import conf_dir

    shutil.copytree(conf_dir(), conf)
    (conf / "experiment").mkdir(exist_ok=True)
    (conf / "experiment" / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /model: single_image\nrow: mine\nmodel:\n  pretrained: true\n"
    )
    (conf / "experiment" / "E9.yaml").write_text(  # a file of a declared row's name is used instead
        "# @package _global_\ndefaults:\n  - override /model: embodied\nrow: E9\nmodel:\n  pretrained: false\n"
    )
    monkeypatch.setenv("REPRO_CONF_DIR", str(conf))
    mine, e9 = compose("train", ["experiment=mine"]), compose("train", ["experiment=E9"])
    assert (mine.row, mine.model.kind, mine.model.pretrained) == ("mine", "single_image", True)
    assert (e9.row, e9.model.pretrained) == ("E9", False)
    monkeypatch.delenv("REPRO_CONF_DIR")
    assert compose("train", ["experiment=E9"]).model.pretrained  # the declaration again


def test_the_papers_csv_lists_exactly_the_paper_rows_with_their_design():
    paper = pd.read_csv(PAPER_CSV, keep_default_na=False)
    assert tuple(paper["model"]) == PAPER_ROWS  # variants and rows beyond the paper have no paper value
    for line in paper.itertuples():
        r = row(line.model)
        assert (bool(line.pretrain), bool(line.joint_shuffle), line.curriculum, line.baseline) == (
            r.pretrained,
            r.joint_shuffle,
            r.curriculum,
            r.baseline,
        ), line.model


def test_grid_rows_tables_and_figures_derive_from_the_catalogue():
    from repro.figures import fig3, fig4
    from repro.figures.figure_map import SPECS
    from repro.figures.style import row_colour as figure_colour
    from repro.reporting import table2

    assert list(compose("train", ["profile=paper"]).grid.rows) == list(PAPER_ROWS)
    assert {r.name: figure_colour(r.name) for r in ROWS} == {r.name: r.colour for r in ROWS}
    assert len({r.colour for r in ROWS if r.in_paper}) == 12  # E1/E4, E2/E5, E7/E10, E8/E11 share theirs
    from repro.experiments import row

    for profile in ("smoke", "cpu"):  # the paper's rows, and catalogue variants of them
        for name in compose("train", [f"profile={profile}"]).grid.rows:
            assert name in PAPER_ROWS or row(name).variant_of in PAPER_ROWS, name
    assert {name for _, a, b in COMPARISONS for name in (a, b)} <= set(PAPER_ROWS)
    assert rows_in("table1") == ROW_ORDER
    assert rows_in("table2") == table2.TABLE2_ROWS == ("E3", "E6", "E9", "E12")
    assert rows_in("fig3") == fig3.ROWS and set(fig3.SHUFFLED) == {"E6", "E12"}
    assert (fig4.PRETRAINED, fig4.RANDOM_INIT) == (("E7", "E8", "E9"), ("E1", "E2", "E3"))
    assert set(SPECS["fig2"].rows) == set(rows_in("fig2")) == {"E3", "E9", "V1", "V3"}
    with pytest.raises(KeyError, match="not a view"):
        rows_in("fig9")


def test_a_bad_declaration_is_refused_with_the_row_named():
    with pytest.raises(ValueError, match="row X1: unknown model kind 'robot'"):
        Row("X1", "robot", False)
    with pytest.raises(ValueError, match="row X1: unknown views"):
        Row("X1", "embodied", False, views=("fig9",))
    with pytest.raises(ValueError, match="declared twice"):
        experiments._index((*ROWS, ROWS[0]))
    with pytest.raises(ValueError, match="variant of 'Z9'"):
        experiments._index((*ROWS, Row("X1", "embodied", False, variant_of="Z9")))


def test_a_new_row_is_one_declaration(monkeypatch, tmp_path: Path):
    """Declare a row beyond the paper: it gets a config that composes, a label, a colour, and a Table 1 line
    with paper value "-" once it has a run; nothing else is edited."""
    from repro.figures.style import row_colour as figure_colour
    from repro.reporting.table1.compute import paper_table
    from repro.reporting.table1.write import write_tables
    from repro.tracking.client import Tracker

    new = Row("E3-lr", "embodied", False, colour="#123456", variant_of="E3", note="lr 3e-4",
              overrides={"optim.lr": 3.0e-4})  # fmt: skip
    monkeypatch.setattr(experiments, "ROWS", (*ROWS, new))
    cfg = compose("train", ["experiment=E3-lr", "profile=smoke"])
    assert (cfg.row, cfg.model.kind, cfg.optim.lr, cfg.data.curriculum) == (
        "E3-lr",
        "embodied",
        3.0e-4,
        "random",
    )
    assert row_label("E3-lr") == "E3-lr (embodied, random init, lr 3e-4)"
    assert figure_colour("E3-lr") == "#123456"
    assert experiments.row_order()[-1] == "E3-lr" and "E3-lr" not in experiments.paper_rows()
    assert "E3-lr" not in set(paper_table(PAPER_CSV)["row"])  # no paper value, and no line before it has runs

    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    for seed, acc in ((1, 0.91), (2, 0.93)):
        run_id = tracker.create_run(f"k{seed}", f"E3-lr-{seed}", {"row": "E3-lr", "fraction": "0.1",
                                    "seed": str(seed)}, {"trainer.max_epochs": "4"})  # fmt: skip
        tracker.log_metrics(run_id, {"best/val/final_accuracy": acc, "best/val/joint_mse_x100": 1.5}, step=4)
        tracker.terminate(run_id, "FINISHED")
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper")
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    line = table[(table["row"] == "E3-lr") & np.isclose(table["fraction"], 0.1)].iloc[0]
    assert (float(line["acc"]), line["paper_acc"], line["acc_diff"]) == (92.0, "", "")
    main_table = paths["md"].read_text().split("Every cell under each selection")[0]  # Table 1 itself
    md = [m for m in main_table.splitlines() if m.startswith("| E3-lr")]
    assert len(md) == 1 and "variant of E3" in md[0]
    cells = [c.strip() for c in md[0].split("|")[1:-1]]
    assert cells[4] == "-"  # the runs name no profile
    assert cells[5:8] == ["92.0 (1.4)?", "-", "-"]  # ours (?: no history), paper "-", no difference
    assert dataclasses.replace(new, name="E3-lr2").config()["optim"] == {"lr": 3.0e-4}


# The experiment files the declarations replaced, as they were committed (E9, V2): a file holding them composes
# byte for byte the config the declaration composes.
FORMER_FILES = {
    "E9": "# @package _global_\ndefaults:\n  - override /model: embodied\n\nrow: E9\nmodel:\n  pretrained: true\n"
    "data:\n  curriculum: random\n  joint_shuffle: false\n",
    "V2": "# @package _global_\ndefaults:\n  - override /model: sequence_pooling\n\nrow: V2\nmodel:\n  pretrained: false\n"
    "data:\n  curriculum: random\n",
}


@pytest.mark.parametrize("name", sorted(FORMER_FILES))
def test_a_declaration_composes_what_its_former_file_did(name, tmp_path, monkeypatch):
    import shutil

    from repro.config import conf_dir

    overrides = [f"experiment={name}", "profile=smoke", "data.fraction=0.5"]
    declared = OmegaConf.to_yaml(compose("train", overrides))
    shutil.copytree(conf_dir(), tmp_path / "conf")
    (tmp_path / "conf" / "experiment").mkdir(exist_ok=True)
    (tmp_path / "conf" / "experiment" / f"{name}.yaml").write_text(FORMER_FILES[name])
    monkeypatch.setenv("REPRO_CONF_DIR", str(tmp_path / "conf"))
    assert OmegaConf.to_yaml(compose("train", overrides)) == declared


def test_a_row_declared_for_a_while_leaves_hydras_options_when_it_goes(monkeypatch):
    """The ConfigStore is process-wide: a row that was declared and is gone again (a catalogue changed at run
    time) is not an `experiment=` option any more, so Hydra's list of options is the catalogue's."""
    from hydra.core.config_store import ConfigStore

    from repro.config import register_experiments

    def options() -> set[str]:
        return {n.removesuffix(".yaml") for n in ConfigStore.instance().repo.get("experiment", {})}

    with monkeypatch.context() as m:
        m.setattr(experiments, "ROWS", (*ROWS, Row("E3-tmp", "embodied", False)))
        register_experiments()
        assert "E3-tmp" in options()
    register_experiments()
    assert "E3-tmp" not in options() and set(experiments.row_order()) <= options()
    with pytest.raises(Exception, match="E3-tmp"):
        compose("train", ["experiment=E3-tmp"])


def test_only_an_embodied_row_given_its_joints_has_a_joint_mse_to_report():
    """E3-frames and E3-clock are given zeros for their joints and predict a zero target: their joint MSE is
    not a measurement, and Table 1 shows none for them, nor for a vision-only row."""
    from repro.experiments import row

    assert row("E3").predicts_joints and row("E6").predicts_joints and row("E3-joints").predicts_joints
    assert not row("E3-frames").predicts_joints and not row("E3-clock").predicts_joints
    assert not row("V1").predicts_joints
