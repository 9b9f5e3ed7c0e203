"""Studies beside the grid (repro/grid/arms.py): each arm is its own run, found by its key, read every way."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.grid import arms
from repro.readings import history_readings
from repro.tracking.client import Tracker
from tests.conftest import write_fake_dataset


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    return write_fake_dataset(tmp_path / "tiny", total=40)


def _history(losses: dict[int, float], acc: dict[int, float]) -> pd.DataFrame:
    h = pd.DataFrame({"val/loss": losses, "val/true_final_accuracy": acc, "val/final_accuracy": acc})
    h["val/count_accuracy"] = h["val/final_accuracy"]
    return h.sort_index()


def test_a_history_validated_every_epoch_is_read_as_if_validated_every_fifth():
    """The selection interval's effect within one run: the lowest loss at epoch 3 is not seen by a run that
    validates every 5 epochs, which keeps epoch 10, its lowest among 5, 10 and 15."""
    epochs = range(1, 16)
    losses = {e: 1.0 for e in epochs} | {3: 0.2, 10: 0.5, 5: 0.7, 15: 0.6}
    acc = {e: e / 100 for e in epochs}
    h = _history(losses, acc)
    assert history_readings(h)["best/epoch"] == 3
    sub = arms.subsampled(h, 5)
    assert sub["best/epoch"] == 10
    assert sub["best/val/last_real_accuracy"] == pytest.approx(0.10)
    assert sub["last/val/last_real_accuracy"] == pytest.approx(0.15)
    assert sub["max/val/last_real_accuracy"] == pytest.approx(0.15)


def test_every_declared_arm_is_its_own_run_under_a_budget_profile_and_an_unknown_study_is_refused(tiny):
    """Under profile cpu-curve (the cpu profile with a step budget) every arm composes, and no arm's length or
    validation cadence is overwritten by the budget: the arms of a study have as many run keys as arms."""
    for name, declared in arms.STUDIES.items():
        assert declared, name
        cells = arms.arm_cells(declared, ["profile=cpu-curve", f"dataset.out_dir={tiny}"])
        assert len({c.key for c in cells}) == len(declared), name
    with pytest.raises(ValueError, match="arms.study='nope'"):
        arms.study("nope")


def _base(tiny: Path) -> list[str]:
    return ["profile=smoke", f"dataset.out_dir={tiny}", "tracking.system_metrics=false"]


def test_the_reference_arm_is_the_grids_own_cell_and_an_override_is_another_run(tiny, tmp_path, monkeypatch):
    from repro.config import compose
    from repro.grid.cells import grid_cells

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    cfg = compose("train", _base(tiny))
    (cell, *_) = grid_cells(cfg, _base(tiny)[1:])
    ref = arms.Arm("the profile", cell.row, fraction=cell.fraction, seed=cell.seed)
    other = arms.Arm("cosine", cell.row, ("scheduler=cosine",), fraction=cell.fraction, seed=cell.seed)
    a, b = arms.arm_cells([ref, other], _base(tiny))
    assert a.key == cell.key
    assert b.key != cell.key


def test_under_a_budget_profile_an_arm_is_keyed_as_its_own_repro_train_and_the_grids_cell(
    tiny, tmp_path, monkeypatch
):
    """Profile cpu-curve gives the run's length in optimizer steps, turned into epochs at each fraction: an
    arm's key is the key `repro train` runs the arm's overrides under, and the grid's key of the same cell."""
    from types import SimpleNamespace

    from repro.config import compose
    from repro.grid.cells import grid_cells
    from repro.training import train as train_module

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    base = ["profile=cpu-curve", f"dataset.out_dir={tiny}", "tracking.system_metrics=false"]
    declared = [
        arms.Arm("reference", "E3", fraction=0.1),
        arms.Arm("reference", "E3", fraction=0.5),
        arms.Arm("cosine", "E3", ("scheduler=cosine",), fraction=0.5),
    ]
    cells = arms.arm_cells(declared, base)
    keyed: list[str] = []

    class Keyed:  # stands in for the MLflow run: keeps the key `repro train` computed, trains nothing
        def __init__(self, tracker, key, *args, **kwargs) -> None:
            keyed.append(key)

        def __enter__(self):
            return SimpleNamespace(training=False, state="skipped", run_id=None, best={})

        def __exit__(self, *exc) -> bool:
            return False

    monkeypatch.setattr(train_module, "TrackedRun", Keyed)
    for cell in cells:
        assert train_module.train(compose("train", list(cell.overrides))).run_key == cell.key
    assert keyed == [c.key for c in cells] and len(set(keyed)) == 3
    grid = compose("train", [*base, "grid.rows=[E3]", "grid.seeds=[2048]"])
    grid_keys = {(c.row, c.fraction, c.seed): c.key for c in grid_cells(grid, base[1:])}
    assert grid_keys[("E3", 0.1, 2048)] == cells[0].key and grid_keys[("E3", 0.5, 2048)] == cells[1].key


def _finished(tracker: Tracker, cell: arms.ArmCell, h: pd.DataFrame) -> None:
    tags = {"row": cell.row, "fraction": str(cell.fraction), "seed": str(cell.seed), "train_wall_s": "12.5"}
    run = tracker.create_run(cell.key, cell.arm.cell, tags, {})
    for epoch, values in h.iterrows():
        tracker.log_metrics(run, {k: float(v) for k, v in values.items() if np.isfinite(v)}, step=int(epoch))
    tracker.terminate(run, "FINISHED")


def _study(base: list[str], tmp_path: Path, monkeypatch) -> tuple[list[arms.ArmCell], Tracker]:
    """Declare study `test`: three arms of one cell (reference, cosine rate, gate), with a finished run of
    the reference only; its cells under the command line ``base``, and the store's tracker."""
    from repro.config import compose

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    cfg = compose("train", base)
    row, fraction, seed = "E3", float(cfg.grid.fractions[0]), int(cfg.grid.seeds[0])
    declared = (
        arms.Arm("reference", row, fraction=fraction, seed=seed),
        arms.Arm("cosine", row, ("scheduler=cosine",), fraction=fraction, seed=seed),
        arms.Arm("gate", row, ("model.modality_gate=true",), fraction=fraction, seed=seed),
    )
    monkeypatch.setitem(arms.STUDIES, "test", declared)
    cells = arms.arm_cells(declared, base)
    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    _finished(tracker, cells[0], _history({5: 0.9, 10: 0.4}, {5: 0.30, 10: 0.60}))
    return cells, tracker


def test_the_report_reads_each_arm_from_its_own_run_and_a_missing_arm_fails_the_command(
    tiny, tmp_path, monkeypatch, capsys
):
    """Two arms of one cell (same row, fraction and seed) are two runs: each line of the report reads its own
    run, and an arm without a finished run is listed with its `repro train` command and exits 1."""
    from repro import cli

    out_dir = tmp_path / "out"
    base = [*_base(tiny), f"table.out_dir={out_dir}"]
    cells, tracker = _study(base, tmp_path, monkeypatch)
    _finished(tracker, cells[1], _history({5: 0.3, 10: 0.8}, {5: 0.70, 10: 0.20}))
    code = cli.main(["arms", *base, "arms.study=test"])
    assert code == 1
    text = (out_dir / "arms_test_as_recorded.md").read_text()
    lines = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    # reference: best (lowest loss) at epoch 10, 60.0 %; the cosine arm: best at epoch 5, 70.0 %
    assert " 10 | 60.0 |" in lines["reference"] and lines["reference"].count("reference") == 2
    assert " 5 | 70.0 |" in lines["cosine"]
    assert "(no finished run)" in lines["gate"]
    printed = capsys.readouterr().out
    assert "model.modality_gate=true" in printed and "incomplete: 1 of 3 arms" in printed


def test_arms_run_trains_only_the_missing_arms_and_a_failed_training_fails_the_command(
    tiny, tmp_path, monkeypatch, capsys
):
    """`arms.run=true` trains each arm without a finished run, in its own `repro train` process with that arm's
    overrides, reads the store again, and reports it; an arm whose training exits non-zero fails the command."""
    from repro import cli

    out_dir = tmp_path / "out"
    base = [*_base(tiny), f"table.out_dir={out_dir}"]  # what the command passes on to each `repro train`
    cells, tracker = _study(base, tmp_path, monkeypatch)
    trained: list[list[str]] = []

    def train(argv: list[str]) -> int:  # stands in for the `repro train` process: the cosine arm trains
        assert argv[1:4] == ["-m", "repro.cli", "train"]
        overrides = tuple(argv[4:])
        trained.append(overrides)
        if overrides == cells[1].overrides:
            _finished(tracker, cells[1], _history({5: 0.3, 10: 0.8}, {5: 0.70, 10: 0.20}))
            return 0
        return 1  # the gate arm's training fails

    monkeypatch.setattr(arms.subprocess, "call", train)
    code = cli.main(["arms", *base, "arms.study=test", "arms.run=true"])
    assert code == 1
    assert trained == [
        tuple(cells[1].overrides),
        tuple(cells[2].overrides),
    ]  # the reference had a finished run
    lines = (out_dir / "arms_test_as_recorded.md").read_text()
    assert "| cosine | " in lines and " 5 | 70.0 |" in lines
    assert "| gate | E3-" in lines and "(no finished run)" in lines
    assert "incomplete: 1 of 3 arms" in capsys.readouterr().out


class _SeedRun:
    """A finished run as the report reads it: its readings, its per-sequence scores and its tags."""

    def __init__(self, best: float, last: float, scores: np.ndarray, status: str = "converged"):
        from repro.readings import READINGS, metric_name

        self.values = {metric_name(r, "best"): best for r in READINGS}
        self.values.update({metric_name(r, "last"): last for r in READINGS})
        self.values.update({metric_name(r, "late"): last for r in READINGS})  # a flat end: the late mean
        self.values.update({metric_name(r, "max"): max(best, last) for r in READINGS})
        self.scores, self.tags, self.history = scores, {"convergence": status}, pd.DataFrame()
        self.best = {"best/val/true_final_accuracy_5up": best / 2}
        self._floors = {"last_real": 0.5}  # the step-only floor, as `run_floors` caches it

    def readings(self) -> dict[str, float]:
        return self.values

    def sequence_scores(self, reading: str) -> tuple[np.ndarray, np.ndarray]:
        return np.arange(self.scores.size), self.scores


def test_a_study_over_seeds_is_summarised_per_arm_and_paired_against_its_own_rows_reference_seed_by_seed():
    """Arms of three seeds: the over-seeds table gives each arm's mean (sd) over its finished seeds, and its
    difference from the reference arm of its own row (`against`), paired seed by seed over the sequences: a
    missing seed is counted, not averaged in, and a single-seed study writes no such table."""
    n = 40
    ones, half = np.ones(n), np.r_[np.ones(n // 2), np.zeros(n // 2)]
    cells, found = [], {}
    for name, over in (("raw", ()), ("zscore", ("model.motor_input=zscore",))):
        for seed in (1, 2, 3):
            arm = arms.Arm(name, "E3-joints", over, seed=seed, against="E3-joints")
            cell = arms.ArmCell(arm, f"{name}{seed}", ())
            cells.append(cell)
            if name == "zscore" and seed == 3:
                continue  # not finished
            base = 0.5 if name == "raw" else 1.0
            found[cell.key] = _SeedRun(base + 0.01 * seed, base, half if name == "raw" else ones)
    text = arms.over_seeds(cells, found)
    lines = {line.split(" | ")[0].lstrip("| "): line for line in text.splitlines() if line.startswith("| ")}
    assert (
        "| raw | E3-joints | 10 % | 3 of 3 | 52.0 (1.0) | 50.0 (0.0) | 50.0 (0.0) | 52.0 (1.0) |"
        in lines["raw"]
    )
    assert lines["raw"].endswith("| 26.0 (0.5) | +2.0 | reference | 3 of 3 |")
    assert "| 2 of 3 | 101.5 (0.7) | 100.0 (0.0) | 100.0 (0.0) | 101.5 (0.7) |" in lines["zscore"]
    assert (
        "+50.0 " in lines["zscore"]
        and "(2 seeds)" in lines["zscore"]
        and lines["zscore"].endswith("| 2 of 2 |")
    )
    one_seed = [c for c in cells if c.arm.seed == 1]
    assert arms.over_seeds(one_seed, found) == ""


def test_a_runs_cell_tags_give_its_grid_cells_key_and_an_arm_of_the_same_cell_another(
    tiny, tmp_path, monkeypatch
):
    """`cell_tags` (what `repro train` tags a run with): a plain run's `cell_key` is its own key, the grid cell's,
    with nothing in `arm_overrides`; an arm of the same (row, fraction, seed) has that cell's key as its
    `cell_key` and says what differs (a table counting it would average a study's arm into a grid cell); a run
    whose plain cell cannot be composed is no cell."""
    import json

    from omegaconf import OmegaConf

    from repro.config import compose
    from repro.tracking.cells import cell_tags, key_fingerprint
    from repro.tracking.identity import ARM_TAG, CELL_KEY_TAG
    from repro.tracking.select import is_plain
    from repro.training.build import apply_budget, dataset_fingerprint

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    ref = arms.Arm("the profile", "E3", fraction=0.1, seed=2048)
    other = arms.Arm("joints as changes", "E3", ("model.motor_input=change",), fraction=0.1, seed=2048)
    a, b = arms.arm_cells([ref, other], _base(tiny))

    def tags_of(cell: arms.ArmCell) -> dict[str, str]:
        cfg = compose("train", list(cell.overrides))
        apply_budget(cfg)
        fingerprint = key_fingerprint(cfg, dataset_fingerprint(cfg))
        return cell_tags(OmegaConf.to_container(cfg, resolve=True), fingerprint)

    plain, arm = tags_of(a), tags_of(b)
    assert plain[CELL_KEY_TAG] == a.key and json.loads(plain[ARM_TAG]) == {}
    assert arm[CELL_KEY_TAG] == a.key != b.key and json.loads(arm[ARM_TAG]) == {"model.motor_input": "change"}
    record = type("Run", (), {"tags": arm})()
    assert not is_plain(record) and is_plain(type("Run", (), {"tags": plain})())
    cfg = OmegaConf.to_container(compose("train", list(a.overrides)), resolve=True)
    lost = cell_tags({**cfg, "row": "no-such-row"}, "content:x")
    assert lost[CELL_KEY_TAG] == "" and not is_plain(type("Run", (), {"tags": lost})())
