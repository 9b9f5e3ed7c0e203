"""Budgets in optimizer steps: `budget.steps` becomes epochs per data fraction from the split CSVs' sizes and the
batch size (the cosine schedule, the validation interval and the run key follow), runs without it keep their
keys, and the grid's estimate prints one line per fraction from one timing."""

from __future__ import annotations

import math

import pytest
from omegaconf import OmegaConf

import repro.tracking.settings as settings
from repro.config import compose, repo_root
from repro.grid.cells import Cell
from repro.grid.estimate import WallTimeEstimate, fraction_lines
from repro.overrides import OverrideError
from repro.tracking.client import Tracker
from repro.tracking.identity import run_key
from repro.training.build import apply_budget, epoch_plan
from tests.conftest import write_fake_dataset

FINGERPRINT = "manifest:" + "ab" * 32
CELL = ["profile=cpu", "experiment=E3", "data.fraction=0.1", "seed=2048"]
# The run key of CELL under the cosine schedule (the profile's schedule then) before step budgets and the early stop
# existed (computed on the parent commit 3f1fb5b), for each precision the cpu profile's `auto-bf16` can become.
KEY_BEFORE = {"bf16-mixed": "be7246ca71d70431bfe3", "32-true": "adea4485195f300cfdbf"}
# The official split CSVs (repro/reference/official_splits): the paper's 94, 472 and 946 training sequences.
OFFICIAL = repo_root() / "repro" / "reference" / "official_splits"
PAPER_TRAIN = {0.1: 94, 0.5: 472, 1.0: 946}


@pytest.fixture(autouse=True)
def _runs(monkeypatch, tmp_path):
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))


def _cfg(*overrides: str, fraction: float = 0.1):
    return compose("train", [*CELL, f"data.fraction={fraction}", f"data.splits_dir={OFFICIAL}", *overrides])


def _key(cfg) -> str:
    return run_key(OmegaConf.to_container(cfg, resolve=True), FINGERPRINT)


@pytest.mark.parametrize("precision", sorted(KEY_BEFORE))
def test_a_run_without_budget_or_early_stop_keeps_its_key(monkeypatch, precision):
    monkeypatch.setattr(settings, "trainer_precision", lambda settings: precision)
    cfg = compose("train", [*CELL, "scheduler=cosine"])
    assert apply_budget(cfg) is None  # no budget: the config is left as it is
    assert _key(cfg) == KEY_BEFORE[precision]
    assert (
        _key(compose("train", [*CELL, "scheduler=cosine", "budget.steps=null", "callbacks.early_stop=null"]))
        == KEY_BEFORE[precision]
    )


@pytest.mark.parametrize(
    ("steps", "epochs"),
    [
        (1500, {0.1: 500, 0.5: 100, 1.0: 50}),  # 3, 15 and 30 steps per epoch at batch 32
        (1000, {0.1: 334, 0.5: 67, 1.0: 34}),  # ceil: at least the budget, whole epochs
    ],
)
def test_a_step_budget_becomes_epochs_per_fraction_from_the_split_csvs(steps, epochs):
    for fraction, n in PAPER_TRAIN.items():
        cfg = _cfg(f"budget.steps={steps}", "scheduler=cosine", fraction=fraction)
        plan = apply_budget(cfg)
        assert plan is not None and plan.train_sequences == n
        assert plan.steps_per_epoch == math.ceil(n / 32)
        assert cfg.trainer.max_epochs == plan.epochs == epochs[fraction]
        assert plan.steps >= steps > plan.steps - plan.steps_per_epoch
        assert cfg.scheduler.T_max == epochs[fraction]  # cosine anneals over the converted epochs
        assert plan.tags()["budget_epochs"] == str(epochs[fraction])
        assert f"{epochs[fraction]} epochs x {plan.steps_per_epoch} steps" in plan.line()
        assert apply_budget(cfg) == plan  # the grid's driver and then its job apply it to the same cell


def test_the_batch_size_accumulation_and_train_limit_enter_the_steps_per_epoch():
    assert epoch_plan(_cfg("data.batch_size=8", "budget.steps=120")).steps_per_epoch == 12  # ceil(94 / 8)
    plan = epoch_plan(_cfg("+trainer.accumulate_grad_batches=2", "budget.steps=120", fraction=1.0))
    assert (plan.steps_per_epoch, plan.epochs) == (15, 8)  # 30 batches, a step every 2
    assert epoch_plan(_cfg("data.train_limit=10", "data.batch_size=4")).steps_per_epoch == 3


def test_validation_every_n_steps_becomes_epochs_per_fraction():
    every = {f: apply_budget(_cfg("budget.val_every_steps=15", fraction=f)) for f in PAPER_TRAIN}
    assert {f: p.val_every_epochs for f, p in every.items()} == {0.1: 5, 0.5: 1, 1.0: 1}
    cfg = _cfg("budget.steps=1500", "budget.val_every_steps=30", fraction=0.5)
    apply_budget(cfg)
    assert (cfg.trainer.max_epochs, cfg.trainer.check_val_every_n_epoch) == (100, 2)
    assert cfg.tracking.checkpoint_every_n_epochs == 2  # follows the validation interval, as without a budget


def test_the_key_holds_the_converted_epochs_not_the_budget():
    """750 steps at 3 per epoch are the cpu profile's 250 epochs: the same training, the same key."""
    same = _cfg("budget.steps=750")
    apply_budget(same)
    assert _key(same) == _key(_cfg())
    longer = _cfg("budget.steps=1500")
    apply_budget(longer)
    assert _key(longer) == _key(_cfg("trainer.max_epochs=500")) != _key(_cfg())


@pytest.mark.parametrize("value", ["0", "-5", "abc", "1.5", "true"])
def test_a_bad_budget_is_an_error_naming_the_key(value):
    with pytest.raises(OverrideError, match="budget.steps"):
        apply_budget(_cfg(f"budget.steps={value}"))


def test_the_csv_sizes_are_the_datamodules_batches(tmp_path):
    """The plan reads the split CSV; the DataModule trains on the rows of the cache built from it: the same."""
    from repro.training.build import datamodule_from_config

    data = write_fake_dataset(tmp_path / "fake", total=60)
    for fraction in PAPER_TRAIN:
        for extra in ([], ["data.train_limit=5"]):
            cfg = compose(
                "train",
                [
                    "profile=smoke",
                    f"dataset.out_dir={data}",
                    f"data.fraction={fraction}",
                    "data.batch_size=4",
                    *extra,
                ],
            )
            dm = datamodule_from_config(cfg)
            dm.setup("fit")
            assert epoch_plan(cfg).steps_per_epoch == len(dm.train_dataloader()), (fraction, extra)


def test_the_estimate_prints_one_line_per_fraction_from_one_timing():
    cells = []
    for fraction in (1.0, 0.1, 0.5):
        for seed in (2048, 4096):
            cfg = _cfg("budget.steps=1500", fraction=fraction)
            apply_budget(cfg)
            cells.append(Cell("E3", fraction, seed, f"k{fraction}{seed}", cfg))
    estimate = WallTimeEstimate(
        cell=cells[0], steps_measured=5, train_step_s=0.5, val_pass_s=2.0, epoch_overhead_s=1.0,
        train_batches=30, epochs=50, val_epochs=10, checkpoint_epochs=10,
    )  # fmt: skip
    lines = fraction_lines(estimate, cells, parallel=2)
    per_fraction = [line for line in lines if "% data:" in line]
    assert [line.split("% data")[0].split()[-1] for line in per_fraction] == ["10", "50", "100"]
    # 10 %: 500 epochs x 3 steps x 0.5 s + 100 validations (every 5) x 2 s + 100 checkpoints x 1 s = 1050 s
    # 50 %: 100 x 15 x 0.5 + 20 x 2 + 20 x 1 = 810 s; 100 %: 50 x 30 x 0.5 + 10 x 2 + 10 x 1 = 780 s
    for line, (per_epoch, epochs, minutes) in zip(
        per_fraction, [(3, 500, 17.5), (15, 100, 13.5), (30, 50, 13.0)], strict=True
    ):
        assert f"{per_epoch} steps per epoch" in line and f"x {epochs} epochs" in line, line
        assert f"about {minutes:.1f} min per run; 2 runs" in line, line
    assert lines[-1].endswith(
        f"all fractions: about {(1050 + 810 + 780) / 60:.1f} min"
    )  # one run each, 2 at a time
    assert "0.50 s" in lines[0] and cells[0].name in lines[0]


def test_the_grid_keys_a_budgeted_cell_as_its_job_does(tmp_path):
    """The driver's cells are keyed with the budget applied, as `repro train` applies it in each job."""
    from repro.grid.cells import grid_cells
    from repro.training.build import datamodule_from_config

    data = write_fake_dataset(tmp_path / "fake", total=60)
    over = [f"dataset.out_dir={data}", "budget.steps=40", "data.batch_size=4", "grid.fractions=[0.1,1.0]"]
    cells = grid_cells(compose("train", ["profile=smoke", *over]), over)
    assert {c.fraction for c in cells} == {0.1, 1.0}
    for cell in cells:
        alone = compose(
            "train",
            [
                "profile=smoke",
                f"experiment={cell.row}",
                f"data.fraction={cell.fraction}",
                f"seed={cell.seed}",
                *over,
            ],
        )
        plan = apply_budget(alone)
        assert cell.cfg.trainer.max_epochs == plan.epochs == math.ceil(40 / plan.steps_per_epoch)
        fingerprint = str(datamodule_from_config(alone).load_cache().meta["fingerprint"])
        assert cell.key == run_key(OmegaConf.to_container(alone, resolve=True), fingerprint)
    assert len({c.cfg.trainer.max_epochs for c in cells}) == 2  # the fractions train different epochs


def _cell_cfg(profile: str, row: str, fraction: float, *overrides: str):
    cfg = compose(
        "train",
        [
            f"profile={profile}",
            f"experiment={row}",
            f"data.fraction={fraction}",
            "seed=2048",
            f"data.splits_dir={OFFICIAL}",
            *overrides,
        ],
    )
    apply_budget(cfg)
    return cfg


@pytest.mark.parametrize("row", ["E3", "E6", "V1", "V2"])
def test_profile_cpu_curve_holds_the_cpu_profiles_cells_as_the_same_runs(row):
    """cpu-curve's budget (750 steps) is the cpu profile's 10 % cell: one run key and one MLflow experiment, so
    `repro grid profile=cpu-curve` trains only the 50 % and 100 % cells; there the same 750 steps are 50 and 25
    epochs validated every epoch (every 15 steps), the keys of the gap study's equal-step arms (`repro arms`)."""
    curve, cpu = _cell_cfg("cpu-curve", row, 0.1), _cell_cfg("cpu", row, 0.1)
    assert (curve.trainer.max_epochs, curve.trainer.check_val_every_n_epoch) == (250, 5)
    assert _key(curve) == _key(cpu)
    assert curve.experiment_name == cpu.experiment_name
    for fraction, epochs in ((0.5, 50), (1.0, 25)):
        big = _cell_cfg("cpu-curve", row, fraction)
        assert big.trainer.max_epochs == epochs
        assert big.trainer.check_val_every_n_epoch == 1  # every 15 steps: every epoch there
        same = _cell_cfg(
            "cpu", row, fraction, f"trainer.max_epochs={epochs}", "trainer.check_val_every_n_epoch=1"
        )
        assert _key(big) == _key(same)
        assert _key(big) != _key(curve)


def test_grid_by_row_and_by_fraction_give_cells_their_own_fractions_and_seeds(tmp_path):
    """`grid.by_row` gives a row its own fractions and seeds, `grid.by_fraction` a fraction its own seeds (a row's
    own seeds win); the multirun sweeps the product of rows and every fraction and seed, and a job outside the
    grid returns without a run."""
    from repro.grid import sweep
    from repro.grid.cells import grid_cells, in_grid
    from repro.grid.job import run_cell
    from repro.grid.launch import job_layout, sweep_argv

    data = write_fake_dataset(tmp_path / "fake", total=60)
    over = [
        f"dataset.out_dir={data}",
        "grid.fractions=[0.1,1.0]",
        "grid.seeds=[2048,4096]",
        "grid.by_fraction={1.0: {seeds: [2048]}}",
        "grid.by_row={V1: {fractions: [0.1], seeds: [8192]}, V2: {fractions: [0.1,1.0], by_fraction: {1.0: {seeds: [4096]}}}}",
        "grid.rows=[E3,V1,V2]",
    ]
    cfg = compose("train", ["profile=smoke", *over])
    cells = grid_cells(cfg, over)
    assert [(c.row, c.fraction, c.seed) for c in cells] == [
        ("E3", 0.1, 2048),
        ("E3", 0.1, 4096),
        ("E3", 1.0, 2048),
        ("V1", 0.1, 8192),
        ("V2", 0.1, 2048),  # a row's own by_fraction gives 1.0 its seed; at 0.1 the grid's seeds
        ("V2", 0.1, 4096),
        ("V2", 1.0, 4096),  # the row's own seed at 1.0 wins over grid.by_fraction's 2048
    ]
    argv = sweep_argv(cfg, job_layout(cfg, "local", 1), over)
    assert {"experiment=E3,V1,V2", "data.fraction=0.1,1.0", "seed=2048,4096,8192"} <= set(argv)
    assert sweep._shape(cfg.grid).startswith("3 rows at 2 fractions with 3 seeds")

    def cell(row: str, fraction: float, seed: int):
        return compose(
            "train",
            ["profile=smoke", f"experiment={row}", f"data.fraction={fraction}", f"seed={seed}", *over],
        )

    assert all(in_grid(cell(c.row, c.fraction, c.seed)) for c in cells)
    outside = [
        cell("V1", 1.0, 8192),
        cell("V1", 0.1, 2048),
        cell("E3", 1.0, 4096),
        cell("E3", 0.1, 8192),
        cell("V2", 1.0, 2048),
    ]
    assert not any(in_grid(c) for c in outside)
    assert [run_cell(c) for c in outside] == ["not in grid"] * 5
    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    assert tracker.runs() == []  # nothing was trained or recorded for them


def test_profile_cpu_curve_cells():
    """cpu-curve: the four rows at 10 % with the cpu profile's three seeds, at 50 and 100 % with one, E3 with two
    there (claim 9 reads its jPCA at every fraction); the curricula at 10 % with two: 4 x 3 + 3 x 2 + 2 x 2 + 2 x 2
    = 26 cells."""
    from repro.grid.cells import grid_triples

    g = compose("train", ["profile=cpu-curve"]).grid
    triples = grid_triples(g)
    assert len(triples) == 26
    assert {s for r, f, s in triples if r == "E3" and f == 0.1} == {2048, 4096, 8192}
    assert {(f, s) for r, f, s in triples if r == "E3" and f > 0.1} == {
        (f, s) for f in (0.5, 1.0) for s in (2048, 4096)
    }
    assert {s for r, f, s in triples if r == "V2" and f == 1.0} == {2048}
    assert {(f, s) for r, f, s in triples if r == "E1"} == {(0.1, 2048), (0.1, 4096)}
