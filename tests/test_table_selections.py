"""Table 1 under each of the four selections (`repro.readings.SELECTIONS`), the max marked optimistic with its
excess over the lowest loss per row family, and `table.selection` checked up front like every other override."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.reporting.table1.render import max_excess, row_family
from repro.reporting.table1.write import write_tables
from repro.tracking.client import Tracker
from tests.test_table_convergence import PAPER_CSV, cell, fake_run

EPOCHS = 10


def _history(accs: list[float], best_at: int) -> dict[str, list[float]]:
    """A validation history whose loss is lowest at epoch ``best_at`` (1-based), last-real accuracy ``accs``."""
    loss = [1.0 + 0.01 * e for e in range(1, EPOCHS + 1)]
    loss[best_at - 1] = 0.1
    return {"val/loss": loss, "val/true_final_accuracy": accs, "val/final_accuracy": accs}


# E3: lowest loss at epoch 2 (0.30), peak 0.90 at epoch 8, the last two validations 0.70 and 0.80.
E3 = [0.20, 0.30, 0.35, 0.40, 0.50, 0.60, 0.80, 0.90, 0.70, 0.80]
# V1: a steady curve; lowest loss at epoch 5 (0.50), peak 0.55.
V1 = [0.40, 0.45, 0.48, 0.50, 0.50, 0.52, 0.55, 0.50, 0.52, 0.54]


@pytest.fixture
def tracker(tmp_path: Path) -> Tracker:
    return Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")


@pytest.mark.parametrize(
    ("selection", "e3", "v1"),
    [("best", 30.0, 50.0), ("last", 80.0, 54.0), ("late", 75.0, 53.0), ("max", 90.0, 55.0)],
)
def test_every_cell_is_read_under_each_selection(tracker, tmp_path, selection, e3, v1):
    for seed in (1, 2):
        fake_run(tracker, "E3", seed, 0.3, history=_history(E3, 2))
        fake_run(tracker, "V1", seed, 0.5, history=_history(V1, 5))
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper", selection=selection)
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    assert float(cell(table, "E3")["acc"]) == pytest.approx(e3)
    assert float(cell(table, "V1")["acc"]) == pytest.approx(v1)
    for s, value in (("best", 30.0), ("last", 80.0), ("late", 75.0), ("max", 90.0)):
        assert float(cell(table, "E3")[f"acc_last_real_{s}"]) == pytest.approx(value)
    md = paths["md"].read_text()
    assert "mean of the last 20 % of validations" in md and "max over validations (optimistic)" in md
    bold = {"best": "30.0 (0.0)", "last": "80.0 (0.0)", "late": "75.0 (0.0)", "max": "90.0 (0.0)"}[selection]
    assert f"**{bold}**" in md
    # the max's excess per family: E3 +60.0 (90 - 30), V1 +5.0 (55 - 50); the gap inflated by 55.0
    assert "| 10% | last real frame | +60.0 (E3) | +5.0 (V1) | +55.0 |" in md
    readings_md = paths["readings_md"].read_text()
    assert "last real frame, max over validations (optimistic)" in readings_md
    for label in ("last real frame", "padded step 10", "all steps"):
        assert f"| 10% | {label} | +60.0 (E3) | +5.0 (V1) | +55.0 |" in readings_md
    assert readings_md.count("The max over validations is optimistic") == 1


def test_the_max_excess_pools_each_family_and_leaves_the_stream_ablations_out():
    assert row_family("E3") == row_family("E6") == row_family("E9") == "embodied"
    assert row_family("V1") == row_family("V2") == row_family("V0") == "vision-only"
    assert row_family("E3-clock") is row_family("E3-frames") is row_family("E3-joints") is None
    table = pd.DataFrame(
        {
            "row": ["E3", "E6", "V1", "E3-clock"],
            "fraction": [0.1] * 4,
            "n_seeds": [3, 3, 3, 3],
            "acc_last_real_best": [50.0, 50.0, 50.0, 70.0],
            "acc_last_real_max": [80.0, 70.0, 52.0, 70.7],
        }
    )
    ex = max_excess(table, "last_real").set_index("fraction")
    assert ex.loc[0.1, "embodied"] == pytest.approx(25.0) and ex.loc[0.1, "embodied_rows"] == "E3, E6"
    assert ex.loc[0.1, "vision-only"] == pytest.approx(2.0) and ex.loc[0.1, "gap_inflation"] == pytest.approx(
        23.0
    )
    assert np.isnan(ex.loc[0.5, "embodied"])


def test_table_selection_late_is_accepted_and_an_unknown_one_refused_in_one_line(
    tmp_path, monkeypatch, capsys
):
    from repro.cli import main
    from repro.overrides import compose_checked

    cfg = compose_checked("train", ["profile=smoke", "table.selection=late"])
    assert cfg.table.selection == "late"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    for key, value, line in (
        ("table.selection", "bogus", "unknown selection 'bogus'; choose one of best, last, late, max"),
        (
            "table.reading",
            "final",
            "unknown reading 'final'; choose one of last_real, padded_final, all_steps",
        ),
    ):
        assert main(["table", "profile=smoke", f"{key}={value}"]) == 2
        captured = capsys.readouterr()
        assert captured.err.splitlines() == [f"repro: error: {key}: {line}"]
        assert "Traceback" not in captured.out + captured.err
