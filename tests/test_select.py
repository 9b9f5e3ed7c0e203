"""The store's one choice of runs (`repro.tracking.select`): each run says which cell it is when it trains (`cell_key`,
`arm_overrides`), an old store gets the tags through the key migration, and Table 1, its comparisons and the
schedules all read the runs the selector chooses, the same on every machine and on the real data. Runs are made
by `repro train` itself with its fit stubbed out (no training: the tags, params and keys are the real ones)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from repro.tracking.client import Tracker
from repro.tracking.identity import ARM_TAG, CELL_KEY_TAG, RUN_KEY_TAG
from tests.conftest import write_fake_dataset

PAPER_CSV = Path(__file__).resolve().parents[1] / "repro" / "reference" / "paper_table1.csv"
SMOKE = ["profile=smoke", "tracking.system_metrics=false"]


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory) -> Path:
    return write_fake_dataset(tmp_path_factory.mktemp("tiny") / "tiny", total=40)


def accuracy(cfg) -> float:
    """What the stubbed fit logs: a number of the run's seed and settings, so that runs tell apart."""
    return 0.30 + 0.01 * (int(cfg.seed) % 7) + 0.001 * int(cfg.data.image_size)


@pytest.fixture
def train(monkeypatch, tmp_path):
    """`repro train` of a command line, its fit replaced by logging `accuracy(cfg)` (the run is created, tagged,
    keyed and finished as a real one is); returns its `TrainResult`."""
    from repro.config import compose
    from repro.training import train as train_module

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))

    def fit(cfg, dm, run):
        acc = accuracy(cfg)
        best = {"best/val/final_accuracy": acc, "best/val/true_final_accuracy": acc, "best/epoch": 2.0}
        run.tracker.log_metrics(run.run_id, best, step=2)
        return train_module.TrainResult("finished", run.run_id, run.key, best)

    monkeypatch.setattr(train_module, "_fit", fit)

    def run(*overrides: str):
        profile = [] if any(o.startswith("profile=") for o in overrides) else ["profile=smoke"]
        return train_module.train(compose("train", [*profile, *SMOKE[1:], *overrides]))

    return run


def store(tmp_path: Path, experiment: str = "repro-smoke") -> Tracker:
    runs = tmp_path / "runs"
    return Tracker(f"sqlite:///{runs / 'mlflow.db'}", runs / "mlartifacts", experiment)


def table(tracker: Tracker, out: Path, dataset: str = "tiny", **choose) -> tuple[pd.DataFrame, pd.DataFrame]:
    from repro.reporting.table1.runs import collect_runs
    from repro.reporting.table1.write import write_tables

    found = collect_runs(tracker, profile="smoke", dataset=dataset, **choose)
    paths = write_tables(tracker, PAPER_CSV, out, "smoke", dataset, found=found)
    return pd.read_csv(paths["csv"], keep_default_na=False), pd.read_csv(paths["comparisons_csv"])


def cell(frame: pd.DataFrame, row: str, fraction: float = 0.1) -> pd.Series:
    return frame[(frame["row"] == row) & np.isclose(frame["fraction"].astype(float), fraction)].iloc[0]


def e3(seed: int, root: Path, *extra: str) -> list[str]:
    return ["experiment=E3", "data.fraction=0.1", f"seed={seed}", f"dataset.out_dir={root}", *extra]


# --- the tags, at train time and by the migration ----------------------------------------------------------------
def test_every_finished_run_of_a_fresh_store_carries_its_cell_and_a_migrated_old_store_does_too(
    train, tiny_root, tmp_path
):
    from repro.tracking.reader import records

    plain = train(*e3(1, tiny_root))
    arm = train(*e3(1, tiny_root, "model.motor_input=change"))
    other = train(*e3(2, tiny_root))
    tracker = store(tmp_path)
    runs = {r.info.run_id: r.data.tags for r in tracker.runs()}
    assert len(runs) == 3 and all(CELL_KEY_TAG in t and ARM_TAG in t for t in runs.values())
    assert runs[plain.run_id][CELL_KEY_TAG] == plain.run_key and json.loads(runs[plain.run_id][ARM_TAG]) == {}
    assert runs[arm.run_id][CELL_KEY_TAG] == plain.run_key != arm.run_key  # the arm's plain cell is seed 1's
    assert json.loads(runs[arm.run_id][ARM_TAG]) == {"model.motor_input": "change"}
    assert runs[other.run_id][CELL_KEY_TAG] == other.run_key
    # An old store: the same runs without the tags, read back: the migration writes them, the same ones.
    for run_id in runs:
        for tag in (CELL_KEY_TAG, ARM_TAG):
            tracker.client.delete_tag(run_id, tag)
    assert all(CELL_KEY_TAG not in r.data.tags for r in store(tmp_path).runs())
    migrated = {r.run_id: r.tags for r in records(store(tmp_path))}
    assert {i: (t[CELL_KEY_TAG], t[ARM_TAG]) for i, t in migrated.items()} == {
        i: (t[CELL_KEY_TAG], t[ARM_TAG]) for i, t in runs.items()
    }


def test_a_store_made_in_bf16_reads_the_same_on_a_machine_without_native_bf16(
    train, tiny_root, tmp_path, monkeypatch
):
    """Trained where `auto-bf16` is bf16-mixed (a CPU with native bf16), read where it would be 32-true: the
    same cells and numbers, and an old store of those runs migrates to the same tags and keys."""
    import repro.tracking.settings as settings
    from repro.tracking.reader import records

    monkeypatch.setattr(settings, "native_bf16", lambda *a, **k: True)
    bf16 = ["profile=cpu"]  # trainer.precision: auto-bf16
    made = [train(*e3(s, tiny_root, *bf16)) for s in (1, 2)]
    made.append(train(*e3(1, tiny_root, *bf16, "model.motor_input=change")))  # an arm
    assert {r.data.tags["precision"] for r in store(tmp_path, "repro-cpu").runs()} == {"bf16-mixed"}
    before, before_comp = table(store(tmp_path, "repro-cpu"), tmp_path / "a", dataset="paper")

    monkeypatch.setattr(settings, "native_bf16", lambda *a, **k: False)  # the reading machine
    assert settings.trainer_precision({"precision": "auto-bf16", "accelerator": "cpu"}) == "32-true"
    after, after_comp = table(store(tmp_path, "repro-cpu"), tmp_path / "b", dataset="paper")
    pd.testing.assert_frame_equal(before, after)
    pd.testing.assert_frame_equal(before_comp, after_comp)
    e = cell(after, "E3")
    assert int(e["n_seeds"]) == 2 and e["seeds"] == "1,2"  # the arm is no cell's seed
    # The old store, migrated on this machine: keys and cell tags from the precision the runs ran in.
    tracker = store(tmp_path, "repro-cpu")
    tags = {r.info.run_id: dict(r.data.tags) for r in tracker.runs()}
    for run_id in tags:
        tracker.client.delete_tag(run_id, CELL_KEY_TAG)
        tracker.client.delete_tag(run_id, ARM_TAG)
        tracker.set_tags(run_id, {"repro.key_scheme": "2"})  # re-keyed from its config.json
    migrated = {r.run_id: r.tags for r in records(store(tmp_path, "repro-cpu"))}
    for run_id, old in tags.items():
        assert migrated[run_id][RUN_KEY_TAG] == old[RUN_KEY_TAG]
        assert (migrated[run_id][CELL_KEY_TAG], migrated[run_id][ARM_TAG]) == (
            old[CELL_KEY_TAG],
            old[ARM_TAG],
        )
    pd.testing.assert_frame_equal(
        before, table(store(tmp_path, "repro-cpu"), tmp_path / "c", dataset="paper")[0]
    )


def test_a_real_data_store_counts_its_cells_and_its_arms_as_arms(train, tiny_root, tmp_path, monkeypatch):
    """`dataset=real` (a root in the real recordings' format; conf/dataset/real.yaml has no conditions): every
    run has its plain cell, the table counts the cells' seeds, and the arms are arms."""
    from repro.tracking.reader import records
    from repro.tracking.select import select_runs

    monkeypatch.setenv("REPRO_REAL_DATA", str(tiny_root))
    real = ["dataset=real", "experiment=E3", "data.fraction=0.1"]
    plain = [train(*real, f"seed={s}") for s in (1, 2)]
    arm = train(*real, "seed=2", "data.image_size=72")  # trained after seed 2's plain run
    tracker = store(tmp_path)
    tags = {r.info.run_id: r.data.tags for r in tracker.runs()}
    assert all(t["dataset"] == "real" and t[CELL_KEY_TAG] for t in tags.values())
    assert json.loads(tags[arm.run_id][ARM_TAG]) == {"data.image_size": 72}
    frame, _ = table(tracker, tmp_path / "pf", dataset="real")
    e = cell(frame, "E3")
    assert int(e["n_seeds"]) == 2 and e["seeds"] == "1,2"
    assert float(e["acc"]) == pytest.approx(
        100 * np.mean([r.best["best/val/true_final_accuracy"] for r in plain])
    )
    every = records(tracker)
    assert [r.run_id for r in select_runs(every, dataset="real", plain=False)] == [arm.run_id]
    assert {r.run_id for r in select_runs(every, dataset="real")} == {r.run_id for r in plain}
    assert select_runs(every, dataset="tiny", plain=None) == []  # another dataset's table counts none


def test_a_run_on_other_split_csvs_is_not_skipped_as_done(train, tmp_path):
    """A simulated dataset's fingerprint is its manifest's hash, which covers the split CSVs written with it:
    a run on other split CSVs over the same recordings is another run; on the same CSVs anywhere, the same."""
    from repro.data.format import SPLITS_DIR_NAME
    from repro.data.splits import TRAIN_10, split_csv_name
    from repro.tracking.identity import SPLITS_PART

    root = write_fake_dataset(tmp_path / "sim", total=40)
    splits = root / SPLITS_DIR_NAME
    files = {f"{SPLITS_DIR_NAME}/{p.name}": __import__("hashlib").sha256(p.read_bytes()).hexdigest()
             for p in splits.glob("*.csv")}  # fmt: skip
    (root / "manifest.json").write_text(json.dumps({"dataset_sha256": "ab" * 32, "files": files}))
    first = train(*e3(1, root))
    assert first.status == "finished"
    assert train(*e3(1, root)).status == "skipped"
    same = tmp_path / "same-splits"
    shutil.copytree(splits, same)
    assert train(*e3(1, root, f"data.splits_dir={same}")).status == "skipped"  # the same content
    other = tmp_path / "other-splits"
    shutil.copytree(splits, other)
    csv = other / split_csv_name(TRAIN_10)
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(lines[:-1]))  # one training sequence fewer
    moved = train(*e3(1, root, f"data.splits_dir={other}"))
    assert moved.status == "finished" and moved.run_key != first.run_key
    fingerprints = {r.data.tags["dataset_fingerprint"] for r in store(tmp_path).runs()}
    assert f"manifest:{'ab' * 32}" in fingerprints and any(SPLITS_PART in f for f in fingerprints)


# --- one choice for every reader ---------------------------------------------------------------------------------
def fake(tracker: Tracker, row: str, seed: int, acc: float, profile: str = "smoke", arm: dict | None = None,
         scheduler: str = "ConstantLR") -> str:  # fmt: skip
    tags = {"row": row, "fraction": "0.1", "seed": str(seed), "profile": profile, "dataset": "tiny",
            "model_kind": "embodied" if row.startswith("E") else "single_image",
            "convergence": "converged", "convergence_rule": "5", ARM_TAG: json.dumps(arm or {})}  # fmt: skip
    params = {"scheduler._target_": f"torch.optim.lr_scheduler.{scheduler}", "trainer.max_epochs": "4"}
    run_id = tracker.create_run(f"{row}{seed}{profile}{acc}", f"{row}-{seed}", tags, params)
    tracker.log_metrics(run_id, {"best/val/final_accuracy": acc, "best/epoch": 2.0}, step=4)
    tracker.terminate(run_id, "FINISHED")
    return run_id


def test_an_arm_trained_after_its_seeds_plain_run_does_not_take_that_seed_from_the_cell(tmp_path):
    from repro.tracking.reader import load_runs

    tracker = store(tmp_path)
    fake(tracker, "E3", 1, 0.50)
    fake(tracker, "E3", 2, 0.60)
    fake(tracker, "E3", 2, 0.99, arm={"trainer.max_epochs": 12})  # the gap study's longer run, newer
    found = load_runs(tracker, profile="smoke", wanted=[("E3", 0.1, 1), ("E3", 0.1, 2)])
    assert sorted((r.seed, r.best["best/val/final_accuracy"]) for r in found.runs) == [(1, 0.5), (2, 0.6)]
    assert found.missing == []
    frame, _ = table(tracker, tmp_path / "pf")
    e = cell(frame, "E3")
    assert (int(e["n_seeds"]), e["seeds"], float(e["acc"])) == (2, "1,2", pytest.approx(55.0))
    arms = load_runs(tracker, plain=False).runs
    assert [(r.seed, r.best["best/val/final_accuracy"]) for r in arms] == [(2, 0.99)]


def test_the_comparisons_read_exactly_table_1s_cells(tmp_path):
    """Two profiles hold E3 and V1: Table 1 reads each cell from one (its own first), and each comparison is
    made on exactly those runs, not on every profile's."""
    smoke, paper = store(tmp_path), store(tmp_path, "repro-paper")
    ids = {"E3": [fake(smoke, "E3", 1, 0.50), fake(smoke, "E3", 2, 0.54)],
           "V1": [fake(paper, "V1", 1, 0.40, "paper"), fake(paper, "V1", 2, 0.46, "paper")]}  # fmt: skip
    fake(paper, "E3", 1, 0.95, "paper")  # the same cell in another profile: not Table 1's
    fake(paper, "E3", 2, 0.97, "paper")
    fake(paper, "E3", 3, 0.91, "paper")
    fake(smoke, "V1", 3, 0.10, "smoke", arm={"data.image_size": 32})  # an arm of the table's own profile
    frame, comp = table(smoke, tmp_path / "pf")
    e, v = cell(frame, "E3"), cell(frame, "V1")
    assert (e["profile"], int(e["n_seeds"])) == ("smoke", 2) and (v["profile"], int(v["n_seeds"])) == (
        "paper",
        2,
    )
    line = comp[(comp["a"] == "E3") & (comp["b"] == "V1") & np.isclose(comp["fraction"], 0.1)]
    line = line[line["metric"].str.startswith("accuracy")].iloc[0]
    assert set(line["run_ids_a"].split(",")) == set(ids["E3"]) and set(line["run_ids_b"].split(",")) == set(
        ids["V1"]
    )
    assert (line["n_a"], line["n_b"]) == (e["n_seeds"], v["n_seeds"])
    assert line["mean_a"] == pytest.approx(float(e["acc"])) and line["mean_b"] == pytest.approx(
        float(v["acc"])
    )
    for _, c in comp[comp["metric"].str.startswith("accuracy")].iterrows():  # every comparison, every cell
        for side in ("a", "b"):
            at = cell(frame, c[side], c["fraction"])
            assert c[f"n_{side}"] == int(at["n_seeds"])
            if c[f"n_{side}"]:
                assert c[f"mean_{side}"] == pytest.approx(float(at["acc"]))


def test_a_cosine_table_reads_cosine_runs_and_never_fills_with_constant_rate_ones(tmp_path):
    from repro.config import compose
    from repro.reporting.table1.runs import table_scheduler

    smoke, paper = store(tmp_path), store(tmp_path, "repro-paper")
    cosine = {"scheduler._target_": "torch.optim.lr_scheduler.CosineAnnealingLR", "scheduler.T_max": 4}
    fake(smoke, "E3", 1, 0.50)  # the profile's constant rate
    fake(smoke, "E3", 1, 0.70, arm=cosine, scheduler="CosineAnnealingLR")  # the same cell under cosine
    fake(smoke, "E3", 2, 0.90, arm={"data.image_size": 32, **cosine}, scheduler="CosineAnnealingLR")  # an arm
    fake(paper, "V1", 1, 0.40, "paper")  # another profile's constant-rate cell: not a cosine table's
    fake(paper, "V2", 1, 0.45, "paper", scheduler="CosineAnnealingLR")  # another profile's cosine cell
    cfg = compose("train", [*SMOKE, "scheduler=cosine"])
    assert table_scheduler(cfg, ["scheduler=cosine"]) == "cosine" and table_scheduler(cfg, []) is None
    frame, _ = table(smoke, tmp_path / "cos", scheduler="cosine")
    assert (int(cell(frame, "E3")["n_seeds"]), float(cell(frame, "E3")["acc"])) == (1, pytest.approx(70.0))
    assert int(cell(frame, "V1")["n_seeds"]) == 0 and int(cell(frame, "V2")["n_seeds"]) == 1
    frame, _ = table(smoke, tmp_path / "own")  # each profile's own schedule: its plain cells
    assert float(cell(frame, "E3")["acc"]) == pytest.approx(50.0) and int(cell(frame, "V1")["n_seeds"]) == 1


def test_the_schedules_of_the_anchor_and_predictions_are_the_selectors(tmp_path):
    from repro.figures.anchor import schedule_runs
    from repro.tracking.reader import records

    tracker = store(tmp_path)
    cosine = {"scheduler._target_": "torch.optim.lr_scheduler.CosineAnnealingLR"}
    const = fake(tracker, "E3", 1, 0.50)
    cos = fake(tracker, "E3", 1, 0.70, arm=cosine, scheduler="CosineAnnealingLR")
    fake(tracker, "E3", 1, 0.99, arm={"model.motor_input": "change"})  # a newer arm of the same seed
    by = schedule_runs(records(tracker), ["E3", "V1"], 0.1, dataset="tiny")
    assert {s: [r.run_id for r in v] for s, v in by.items()} == {"constant": [const], "cosine": [cos]}
    assert [r.best["best/val/final_accuracy"] for r in schedule_runs(records(tracker), ["E3"], 0.1, "tiny", plain=None)[
        "constant"]] == [0.99]  # fmt: skip


def test_repro_table_imports_no_lightning(tmp_path):
    """`repro table` on a store: it reads stored numbers only, and neither it nor the store's reader, the
    selector, the convergence rule or the claims' evidence loads Lightning (nor the figure stage's anchor)."""
    tracker = store(tmp_path)
    fake(tracker, "E3", 1, 0.50)
    fake(tracker, "E3", 2, 0.54)
    code = (
        "import sys\n"
        "from repro.cli import main\n"
        f"rc = main(['table', 'profile=smoke', 'table.out_dir={tmp_path / 'pf'}', 'scheduler=constant'])\n"
        "import repro.figures.anchor, repro.figures.predictions, repro.figures.diagnostics, repro.figures.report\n"
        "import repro.reporting.claims.report, repro.reporting.table2, repro.tracking.select\n"
        "loaded = sorted(m for m in sys.modules if m == 'lightning' or m.startswith(('lightning.', 'pytorch_lightning')))\n"
        "print('LOADED', loaded)\n"
        "sys.exit(rc or (3 if loaded else 0))\n"
    )
    env = {**__import__("os").environ, "REPRO_RUNS_DIR": str(tmp_path / "runs")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "LOADED []" in done.stdout
    frame = pd.read_csv(tmp_path / "pf" / "table1.csv", keep_default_na=False)
    assert int(cell(frame, "E3")["n_seeds"]) == 2 and float(cell(frame, "E3")["acc"]) == pytest.approx(52.0)


def test_a_profile_is_composed_for_the_plain_cell_without_data_under_a_budget(tmp_path):
    """Under a budget profile (cpu-curve) the migration composes a stored run's plain cell with no dataset on
    disk, from its `train_sequences` tag."""
    from repro.config import compose
    from repro.tracking.cells import plain_cell_config

    cfg = OmegaConf.to_container(
        compose(
            "train",
            [
                "profile=cpu-curve",
                "experiment=E3",
                "data.fraction=0.1",
                "seed=1",
                f"dataset.out_dir={tmp_path / 'nowhere'}",
            ],
        ),  # fmt: skip
        resolve=True,
    )
    plain = plain_cell_config(cfg, sequences=94)
    assert int(plain.trainer.max_epochs) >= 1 and str(plain.data.root).startswith(str(tmp_path))


def test_a_table_under_an_arms_override_reads_that_arms_runs(tmp_path):
    """`repro table data.image_size=128`: the study's arm those overrides make (`table_arm`), its runs alone."""
    from repro.config import compose
    from repro.reporting.table1.runs import table_arm

    tracker = store(tmp_path)
    fake(tracker, "E3", 1, 0.50)
    fake(tracker, "E3", 1, 0.80, arm={"data.image_size": 128})
    fake(tracker, "E3", 2, 0.84, arm={"data.image_size": 128})
    fake(tracker, "E3", 2, 0.99, arm={"data.image_size": 128, "model.motor_input": "change"})
    arm = table_arm(compose("train", [*SMOKE, "data.image_size=128"]), ["data.image_size=128"])
    assert arm == {"data.image_size": 128}
    assert table_arm(compose("train", SMOKE), ["table.out_dir=/tmp/x", "dataset=tiny"]) is None
    frame, _ = table(tracker, tmp_path / "arm", arm=arm)
    assert (int(cell(frame, "E3")["n_seeds"]), float(cell(frame, "E3")["acc"])) == (2, pytest.approx(82.0))
    frame, _ = table(tracker, tmp_path / "plain")
    assert (int(cell(frame, "E3")["n_seeds"]), float(cell(frame, "E3")["acc"])) == (1, pytest.approx(50.0))
