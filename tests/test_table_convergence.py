"""`repro table` on a constructed store: cells with a seed that has not converged are marked and explained,
runs from before the diagnostic are diagnosed from their history, dataset conditions sit side by side, every
accuracy stands beside its reading's step-only floor, and one Table 1 holds the cells of every profile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.data.ceilings import floors
from repro.reporting.table1.runs import collect_runs
from repro.reporting.table1.write import write_tables
from repro.tracking.client import Tracker
from repro.tracking.reader import RunRecord, StoreRuns, load_runs
from repro.training.convergence import (
    CONVERGED,
    NOT_CONVERGED_MARK,
    RULE_VERSION,
    STILL_LEARNING,
    UNKNOWN_MARK,
)

PAPER_CSV = Path(__file__).resolve().parents[1] / "repro" / "reference" / "paper_table1.csv"


def fake_run(
    tracker: Tracker,
    row: str,
    seed: int,
    acc: float,
    convergence: str | None = CONVERGED,
    condition: str = "as_recorded",
    history: dict[str, list[float]] | None = None,
    confusion: np.ndarray | None = None,
    profile: str = "cpu",
    params: dict[str, str] | None = None,
) -> str:
    tags = {"row": row, "fraction": "0.1", "seed": str(seed), "condition": condition, "profile": profile}
    tags["model_kind"] = "embodied" if row.startswith("E") else "single_image"
    if convergence is not None:
        tags |= {
            "convergence": convergence,
            "convergence_reason": f"because {row} s{seed}",
            "convergence_rule": RULE_VERSION,
        }
    run_id = tracker.create_run(
        f"{row}{seed}{condition}{profile}",
        f"{row}-{seed}",
        tags,
        {"trainer.max_epochs": "40", **(params or {})},
    )
    if confusion is not None:
        tracker.log_dict(run_id, {"40": np.asarray(confusion).tolist()}, "metrics/val_confusion.json")
    for epoch, values in enumerate(zip(*(history or {}).values(), strict=True), start=1):
        tracker.log_metrics(run_id, dict(zip(history, values, strict=True)), step=epoch)
    tracker.log_metrics(run_id, {"best/val/final_accuracy": acc, "best/epoch": 7.0}, step=40)
    tracker.terminate(run_id, "FINISHED")
    return run_id


@pytest.fixture
def tracker(tmp_path: Path) -> Tracker:
    return Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")


def cell(table: pd.DataFrame, row: str) -> pd.Series:
    return table[(table["row"] == row) & np.isclose(table["fraction"], 0.1)].iloc[0]


def test_a_cell_with_a_seed_still_learning_is_marked_and_footnoted(tracker, tmp_path):
    fake_run(tracker, "E3", 1, 0.90)
    fake_run(tracker, "E3", 2, 0.80, convergence=STILL_LEARNING)
    fake_run(tracker, "V1", 1, 0.60)
    fake_run(tracker, "V1", 2, 0.62)
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper")
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    e3, v1 = cell(table, "E3"), cell(table, "V1")
    assert e3["mark"] == NOT_CONVERGED_MARK and int(e3["n_converged"]) == 1
    assert "s2: still learning (because E3 s2)" in e3["convergence"]
    assert v1["mark"] == "" and int(v1["n_converged"]) == 2
    md = paths["md"].read_text()
    assert f"| 85.0 (7.1){NOT_CONVERGED_MARK} | 90.1 (2.7) |" in md  # never a plain number
    assert "| 61.0 (1.4) |" in md  # converged: plain
    assert f"- {NOT_CONVERGED_MARK} E3 10%: s2: still learning (because E3 s2)" in md
    assert r"$^\dagger$" in paths["tex"].read_text()
    runs = pd.read_csv(paths["runs_csv"])
    assert sorted(runs["convergence"]) == [CONVERGED, CONVERGED, CONVERGED, STILL_LEARNING]


def test_a_run_from_before_the_diagnostic_is_diagnosed_from_its_history(tracker, tmp_path):
    epochs = 40
    rising = list(np.linspace(0.3, 0.9, epochs))  # still rising at the end
    fake_run(tracker, "E3", 1, 0.9, convergence=None, history={
        "train/loss": list(np.linspace(2.0, 0.5, epochs)), "val/loss": [*np.linspace(2.0, 0.6, epochs - 1), 0.65],
        "val/final_accuracy": rising,
    })  # fmt: skip
    fake_run(tracker, "V1", 1, 0.6, convergence=None)  # no history at all: unknown
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper")
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    assert (
        cell(table, "E3")["mark"] == NOT_CONVERGED_MARK
        and "val/final_accuracy rose" in cell(table, "E3")["convergence"]
    )
    assert (
        cell(table, "V1")["mark"] == UNKNOWN_MARK
        and "convergence unknown" in cell(table, "V1")["convergence"]
    )
    assert f"60.0{UNKNOWN_MARK} |" in paths["md"].read_text()


def test_dataset_conditions_side_by_side(tracker, tmp_path):
    for seed, a, b in ((1, 0.9, 0.5), (2, 0.8, 0.6)):
        fake_run(tracker, "E3", seed, a, condition="as_recorded")
        fake_run(
            tracker,
            "E3",
            seed,
            b,
            condition="shuffled",
            convergence=STILL_LEARNING if seed == 2 else CONVERGED,
        )
    fake_run(tracker, "V1", 1, 0.6, condition="as_recorded")
    # as `condition_runs` gives them: each condition's own cells (here: its attempts, one per seed)
    every = load_runs(tracker).attempts
    split = {
        c: StoreRuns([r for r in every if r.condition == c], [], []) for c in ("as_recorded", "shuffled")
    }
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper", found=split["as_recorded"],
                         conditions=split)  # fmt: skip
    side = pd.read_csv(paths["conditions_csv"], keep_default_na=False)
    e3 = side[side["row"] == "E3"].iloc[0]
    assert float(e3["acc_as_recorded"]) == pytest.approx(85.0) and float(e3["acc_shuffled"]) == pytest.approx(
        55.0
    )
    assert float(e3["acc_diff_shuffled"]) == pytest.approx(-30.0)
    assert e3["mark_shuffled"] == NOT_CONVERGED_MARK and e3["mark_as_recorded"] == ""
    v1 = side[side["row"] == "V1"].iloc[0]
    assert int(v1["n_seeds_as_recorded"]) == 1 and v1["acc_shuffled"] == ""
    md = paths["conditions_md"].read_text()
    assert "| E3 | 10% | 90.1 | 85.0 (7.1) n=2 | 55.0 (7.1)† n=2 | -30.0 |" in md
    assert set(side["row"]) == {"E3", "V1"}  # cells run under no condition are left out


def test_one_condition_alone_writes_no_side_by_side_table(tracker, tmp_path):
    fake_run(tracker, "E3", 1, 0.9)
    found = load_runs(tracker)
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper", found=found,
                         conditions={"as_recorded": found, "shuffled": type(found)([], [], [])})  # fmt: skip
    assert "conditions_md" not in paths and not (tmp_path / "pf" / "table1_conditions.md").exists()


def record(row: str, seed: int, status: str | None) -> RunRecord:
    tags = (
        {"convergence": status, "convergence_reason": "r", "convergence_rule": RULE_VERSION} if status else {}
    )
    # every model logs both accuracies (a one-prediction model the same number under each)
    history = pd.DataFrame({"val/final_accuracy": [0.5, 0.9], "val/true_final_accuracy": [0.5, 0.9]},
                           index=pd.Index([1, 2], name="epoch"))  # fmt: skip
    return RunRecord(f"{row}{seed}", row, 0.1, seed, "embodied", tags=tags, history=history, artifacts=[],
                     best={"best/val/final_accuracy": 0.9, "best/val/true_final_accuracy": 0.9})  # fmt: skip


def test_figures_mark_and_name_the_runs_that_have_not_converged():
    import matplotlib.pyplot as plt

    from repro.figures.fig2 import accuracy_bars
    from repro.figures.figure_map import describe_runs

    runs = [record("E3", 1, CONVERGED), record("E3", 2, STILL_LEARNING), record("V1", 1, CONVERGED)]
    footer = describe_runs(runs, None)
    assert f"{NOT_CONVERGED_MARK} not converged, not a result: E3 10% s2 (still learning)" in footer
    assert "V1 10% s1" not in footer.split("not a result")[1]
    assert "not converged" not in describe_runs(runs[:1], None)
    assert "(as_recorded) |" in footer  # the lab condition of the runs, untagged runs being as recorded
    runs[0].tags["condition"] = "shuffled"
    assert "(as_recorded/shuffled) |" in describe_runs(runs, None)
    fig, ax = plt.subplots()
    accuracy_bars(ax, {"E3": runs[:2], "V1": runs[2:]}, ["E3", "V1"], fractions=[0.1], legend=False)
    assert [t.get_text() for t in ax.texts] == [NOT_CONVERGED_MARK]  # over E3's bar only
    plt.close(fig)


# A 242-sequence validation set as on the official 10 % split's step-only predictor (many one-ball sequences):
# floors 60.3 % at the last real frame, 40.5 % (the majority class) at padded step 10.
VAL_COUNTS = np.repeat(np.arange(11), [0, 98] + [16] * 9)
CONFUSION = np.diag(np.bincount(VAL_COUNTS, minlength=11))
FLOOR = {k: 100 * v for k, v in floors(VAL_COUNTS, VAL_COUNTS).items()}
COSINE = {"scheduler._target_": "torch.optim.lr_scheduler.CosineAnnealingLR", "scheduler.T_max": "40"}
CONSTANT = {"scheduler._target_": "torch.optim.lr_scheduler.ConstantLR", "scheduler.factor": "1.0"}


def test_every_accuracy_stands_beside_its_readings_step_only_floor(tracker, tmp_path):
    fake_run(tracker, "E3", 1, 0.50, confusion=CONFUSION, params=COSINE)
    fake_run(tracker, "E3", 2, 0.56, confusion=CONFUSION, params=CONSTANT)
    fake_run(tracker, "V1", 1, 0.60, confusion=CONFUSION, params={"optim.scheduler": "cosine"})
    fake_run(tracker, "V2", 1, 0.70)  # no confusion matrix: its floor is unknown
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper")
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    e3, v1 = cell(table, "E3"), cell(table, "V1")
    # the embodied model predicts at every step: the last real frame's floor; V1 sees no step: the majority
    assert float(e3["floor"]) == pytest.approx(FLOOR["last_real"]) and FLOOR["last_real"] == pytest.approx(
        60.3, 0.01
    )
    assert float(e3["acc_over_floor"]) == pytest.approx(53.0 - FLOOR["last_real"])
    assert float(e3["floor_padded_final"]) == pytest.approx(FLOOR["padded_final"])
    assert float(v1["floor"]) == pytest.approx(FLOOR["padded_final"]) == pytest.approx(40.5, 0.01)
    assert cell(table, "V2")["floor"] == ""
    md = paths["md"].read_text()
    assert "| floor | vs floor |" in md and "`floor` is the step-only floor of the reading" in md
    assert (
        f"| 53.0 (4.2) | 90.1 (2.7) | -37.1 | {FLOOR['last_real']:.1f} | {53.0 - FLOOR['last_real']:+.1f} |"
        in md
    )
    assert f"| 60.0 | 75.4 (0.01) | -15.4 | {FLOOR['padded_final']:.1f} | +19.5 |" in md
    assert "| 70.0 | 77.9 (0.01) | -7.9 | - | - |" in md
    tex = paths["tex"].read_text()
    assert rf"53.0 (4.2) [90.1 (2.7)] \{{{FLOOR['last_real']:.1f}; {53.0 - FLOOR['last_real']:+.1f}\}}" in tex
    runs = pd.read_csv(paths["runs_csv"], keep_default_na=False).set_index(["row", "seed"])
    # each run's learning-rate schedule, from its params (an older run's `optim.scheduler` too)
    assert runs.loc[("E3", 1), "scheduler"] == "cosine" and runs.loc[("E3", 2), "scheduler"] == "constant"
    assert runs.loc[("V1", 1), "scheduler"] == "cosine" and runs.loc[("V2", 1), "scheduler"] == ""
    assert float(runs.loc[("E3", 2), "floor_last_real"]) == pytest.approx(FLOOR["last_real"])
    assert float(runs.loc[("E3", 2), "acc_over_floor"]) == pytest.approx(56.0 - FLOOR["last_real"])
    assert float(runs.loc[("V1", 1), "floor_all_steps"]) == pytest.approx(FLOOR["padded_final"])
    assert runs.loc[("V2", 1), "floor_last_real"] == ""


def test_one_table_holds_every_profiles_cells_and_names_the_profile(tmp_path):
    cpu = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    paper = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-paper")
    fake_run(cpu, "E3", 1, 0.50, confusion=CONFUSION)
    fake_run(cpu, "E3", 2, 0.54, confusion=CONFUSION)
    fake_run(paper, "E3", 1, 0.90, profile="paper", confusion=CONFUSION)  # the same cell: cpu's is shown
    fake_run(paper, "V1", 1, 0.60, profile="paper", confusion=CONFUSION)  # a cell only paper has
    fake_run(cpu, "E6", 1, 0.40, profile="cpu-curve")  # another profile in the same experiment
    smoke = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-smoke")
    tiny = fake_run(smoke, "V2", 1, 0.99, profile="smoke")
    smoke.set_tags(tiny, {"dataset": "tiny"})  # another dataset's run: not this table's
    # what `repro table` reads: every experiment of the store, each cell from one profile, its own first
    found = collect_runs(cpu, profile="cpu", dataset="paper", wanted=[("E1", 0.1, 1)])
    assert sorted((r.row, r.profile) for r in found.runs) == [
        ("E3", "cpu"), ("E3", "cpu"), ("E6", "cpu-curve"), ("V1", "paper")
    ]  # fmt: skip
    paths = write_tables(cpu, PAPER_CSV, tmp_path / "pf", "cpu", "paper", found=found)
    table = pd.read_csv(paths["csv"], keep_default_na=False)
    e3, v1, e6 = cell(table, "E3"), cell(table, "V1"), cell(table, "E6")
    # a cell's seeds never mix profiles: E3 is cpu's two seeds, not paper's 90 %
    assert (e3["profile"], int(e3["n_seeds"]), float(e3["acc"])) == ("cpu", 2, pytest.approx(52.0))
    assert (v1["profile"], int(v1["n_seeds"]), float(v1["acc"])) == ("paper", 1, pytest.approx(60.0))
    assert (e6["profile"], float(e6["acc"])) == ("cpu-curve", pytest.approx(40.0))
    md = paths["md"].read_text()
    assert "| profile 10% | Acc 10% |" in md
    assert "| paper | 60.0 | 75.4 (0.01) |" in md and "| cpu | 52.0 (2.8) |" in md
    assert "another profile's runs (cpu-curve, paper)" in md
    assert "Profile 10\\%" in paths["tex"].read_text()
    # a cell no profile ran says why, with no profile
    e1 = cell(table, "E1")
    assert e1["profile"] == "" and e1["note"] == "not run" and "| - | (not run) |" in md
    # the runs handed in are chosen again by the same rule: the comparisons and Table 1 read the same cells
    loose = StoreRuns(load_runs(cpu, one_profile=False).runs + load_runs(paper).runs, [], [])
    again = write_tables(cpu, PAPER_CSV, tmp_path / "pf2", "cpu", "paper", found=loose)
    assert cell(pd.read_csv(again["csv"], keep_default_na=False), "E3")["profile"] == "cpu"


def test_a_studys_arm_is_not_a_cell_and_a_run_that_does_not_say_is_plain(tmp_path):
    """A run whose `arm_overrides` tag names a difference from its plain cell (a study's arm of the same row,
    fraction and seed) is left out of every profile's cells, even when newer than the cell's run of that seed;
    a run without the tag (a store made by hand, a run whose config is lost) counts as plain."""
    import json

    from repro.tracking.identity import ARM_TAG

    cpu = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    grid = fake_run(cpu, "E3", 1, 0.50, confusion=CONFUSION)
    cpu.set_tags(grid, {ARM_TAG: "{}"})
    arm_of_cpu = fake_run(cpu, "E3", 1, 0.95, confusion=CONFUSION)  # newer, the same seed
    cpu.set_tags(arm_of_cpu, {ARM_TAG: json.dumps({"data.image_size": 128})})
    curve = fake_run(cpu, "E6", 1, 0.40, profile="cpu-curve")  # no tag: plain
    curve_arm = fake_run(cpu, "E6", 2, 0.99, profile="cpu-curve")
    cpu.set_tags(curve_arm, {ARM_TAG: json.dumps({"model.motor_input": "change"})})
    store = collect_runs(cpu, profile="cpu", dataset="paper")
    assert {r.run_id for r in store.runs} == {grid, curve}
    assert {r.run_id for r in load_runs(cpu, plain=False).runs} == {arm_of_cpu, curve_arm}
