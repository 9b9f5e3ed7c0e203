"""The data's floors (step number only) and ceilings (visible balls, joints), on hand-computed cases and the
official split CSVs."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from repro.data.ceilings import (
    CEILINGS,
    FLOORS,
    ceilings,
    floors,
    load,
    main,
    oracle_predict,
    padded_visible,
    split_counts,
    step_predictor,
    table,
)
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME
from repro.data.splits import TRAIN, TRAIN_10, TRAIN_50, VAL

OFFICIAL = Path(__file__).resolve().parents[1] / "repro" / "reference" / "official_splits"


# --- floors ---------------------------------------------------------------------------------------
def test_step_predictor_and_floors_by_hand():
    # Running counts min(t, N) of train [1, 2, 2, 3, 3, 3] at t = 0..3: the majority is t itself at every step.
    train = [1, 2, 2, 3, 3, 3]
    assert step_predictor(train, steps=4).tolist() == [0, 1, 2, 3]
    got = floors(train, [1, 2, 3], steps=4)
    assert got["padded_final"] == pytest.approx(1 / 3)  # f(3) = 3: only the 3-ball sequence
    assert got["last_real"] == pytest.approx(1.0)  # f(N) = N for every N
    # N=1: [0,1,1,1] vs [0,1,2,3] 2 of 4; N=2: 3 of 4; N=3: 4 of 4.
    assert got["all_steps"] == pytest.approx((2 + 3 + 4) / 12)


def test_step_predictor_breaks_ties_to_the_smaller_count():
    # At t = 2 the running counts of [1, 1, 2, 2] are [1, 1, 2, 2]: a tie, resolved to 1.
    assert step_predictor([1, 1, 2, 2], steps=3).tolist() == [0, 1, 1]
    got = floors([1, 1, 2, 2], [2], steps=3)
    assert {k: got[k] for k in FLOORS[:3]} == {
        "padded_final": 0.0,
        "last_real": 0.0,
        "all_steps": pytest.approx(2 / 3),
    }
    assert math.isnan(got["last_real_5up"])  # no sequence of 5 balls or more


def test_the_last_real_frame_on_five_balls_and_up():
    # train [5, 5, 6]: f(5) = 5, f(6) = 5 (min(6, N) = 5, 5, 6): right on the 5-ball sequence, wrong on the 6
    assert step_predictor([5, 5, 6], steps=7).tolist()[5:] == [5, 5]
    got = floors([5, 5, 6], [1, 5, 6], steps=7)
    assert got["last_real_5up"] == pytest.approx(1 / 2) and got["last_real"] == pytest.approx(2 / 3)


def test_a_majority_heavy_prior_predicts_the_majority_once_the_step_passes_the_bulk():
    # Like the paper's Zipf counts: many 1s, so from some step on the prior's 1 beats "at least t balls".
    train = [1] * 5 + [2, 3, 4]
    assert step_predictor(train, steps=5).tolist() == [0, 1, 1, 1, 1]  # at t=2: five 1s against three >= 2


def test_the_step_predictor_is_bayes_optimal_per_step():
    """Scored on its own training counts, no step-only predictor does better on padded_final or all_steps."""
    train = np.array([1, 1, 1, 2, 2, 3, 3, 3, 3])
    steps = 4
    labels = np.minimum(np.arange(steps)[None, :], train[:, None])
    best_all = max(
        np.mean(np.array(f)[None, :] == labels) for f in itertools.product(range(steps), repeat=steps)
    )
    got = floors(train, train, steps)
    assert got["all_steps"] == pytest.approx(best_all)
    assert got["padded_final"] == pytest.approx(np.bincount(train).max() / train.size)


def test_floors_reject_counts_beyond_the_padded_steps():
    with pytest.raises(ValueError, match="11 balls"):
        floors([1, 2], [11])
    with pytest.raises(ValueError, match="train_counts"):
        floors([], [1])


@pytest.mark.parametrize("split", [TRAIN_10, TRAIN_50, TRAIN])
def test_official_csvs_give_the_known_floors(split):
    """33.5 % (padded step 10), 70.7 % (last real frame), 50.4 % (all steps) from the official split CSVs."""
    got = floors(split_counts(OFFICIAL, split), split_counts(OFFICIAL, VAL))
    assert len(split_counts(OFFICIAL, VAL)) == 242
    assert round(100 * got["padded_final"], 1) == 33.5
    assert round(100 * got["last_real"], 1) == 70.7
    assert round(100 * got["all_steps"], 1) == 50.4
    assert got["last_real_5up"] == 0.0  # from step 5 on the prior's 1: no clock passes it
    assert step_predictor(split_counts(OFFICIAL, split)).tolist() == [0, 1, 2, 3, 4, 1, 1, 1, 1, 1, 1]


def test_split_counts_names_the_file_of_a_bad_column(tmp_path):
    (tmp_path / "ball_counting_dataset_val.csv").write_text("sample_id,ball_count\na,x\n")
    with pytest.raises(DatasetError, match="ball_counting_dataset_val.csv.*ball_count"):
        split_counts(tmp_path, VAL)


# --- ceilings -------------------------------------------------------------------------------------
TRAIN_VISIBLE = [[1, 1], [2, 2, 1], [2, 2, 2], [3, 2, 2, 2]]
TRAIN_N = [1, 2, 2, 3]
VAL_VISIBLE = [[1, 1], [2, 1, 1], [3, 3, 2, 2]]
VAL_N = [1, 2, 3]


def test_padded_visible_repeats_the_last_real_frame():
    assert padded_visible([[2, 1], [3, 3, 2, 2]], steps=4).tolist() == [[2, 1, 1, 1], [3, 3, 2, 2]]
    with pytest.raises(ValueError, match="5 frames"):
        padded_visible([[1, 1, 1, 1, 1]], steps=4)


def test_oracle_predict_takes_the_posterior_mode_and_falls_back_to_the_majority():
    # visible 1 -> counts {1, 1, 2}: 1; visible 2 -> {2, 3}: a tie, the smaller; visible 5 unseen: majority 1.
    assert oracle_predict([1, 1, 1, 2, 2], [1, 1, 2, 2, 3], [1, 2, 5]).tolist() == [1, 2, 1]


def test_ceilings_by_hand():
    got = ceilings(TRAIN_VISIBLE, TRAIN_N, VAL_VISIBLE, VAL_N, steps=4)
    # Final frames: visible 1 -> {1, 2} tie -> 1, visible 2 -> {2, 3} tie -> 2. Val finals 1, 1, 2 -> 1, 1, 2:
    # only the 1-ball sequence is right.
    assert got["final_frame"] == pytest.approx(1 / 3)
    # Every padded frame: visible 1 -> N=1 four times, N=2 twice: 1; visible 2 -> N=2 six, N=3 three: 2;
    # visible 3 -> 3. Val frames [1,1,1,1] (N=1) 4 right, [2,1,1,1] (N=2) 1 right, [3,3,2,2] (N=3) 2 right.
    assert got["every_padded_frame"] == pytest.approx(7 / 12)
    # The most balls any frame shows is N in every sequence here: the oracle reads it off.
    assert got["max_over_frames"] == pytest.approx(1.0)


def test_ceilings_need_one_visible_array_per_sequence():
    with pytest.raises(ValueError, match="one visible_balls array per sequence"):
        ceilings(TRAIN_VISIBLE[:2], TRAIN_N, VAL_VISIBLE, VAL_N, steps=4)


# --- a dataset on disk ----------------------------------------------------------------------------
def _sidecars(dataset: Path) -> list[Path]:
    return sorted((dataset / DATA_DIR_NAME).glob("*_balls/sim/*_sim.json"))


def test_load_reads_the_sidecars_and_the_joints(fake_dataset):
    # The fake recordings show every ball in every frame, and their joints move at every step.
    first = _sidecars(fake_dataset)[0]
    doc = json.loads(first.read_text())
    n = len(doc["visible_balls"]) - 1
    doc["visible_balls"] = list(range(n + 1))
    first.write_text(json.dumps(doc))
    data = load(fake_dataset, [TRAIN_10])
    row = data.sample_ids.index(doc["sample_id"])
    assert data.visible_balls[row].tolist() == list(range(n + 1))
    assert np.array_equal(data.joint_count, data.ball_count)
    assert set(data.splits) == {TRAIN_10, VAL}
    rows = {r["name"]: r for r in table(data, [TRAIN_10])}
    assert set(rows) == set(FLOORS) | set(CEILINGS)
    assert rows["joint_change_rule"][TRAIN_10] == 100.0
    expected = floors(data.ball_count[data.rows(TRAIN_10)], data.ball_count[data.rows(VAL)])
    assert rows["last_real"][TRAIN_10] == pytest.approx(100 * expected["last_real"])


def test_load_without_sidecars_gives_floors_only(fake_dataset, capsys):
    for p in _sidecars(fake_dataset):
        p.unlink()
    data = load(fake_dataset)
    assert data.visible_balls is None
    names = [r["name"] for r in table(data)]
    assert names == [*FLOORS, "joint_change_rule"]
    assert main([str(fake_dataset)]) == 0
    assert "no simulation sidecars" in capsys.readouterr().out


def test_load_names_a_missing_or_broken_sidecar(fake_dataset):
    first, second = _sidecars(fake_dataset)[:2]
    original = first.read_text()
    first.unlink()
    with pytest.raises(DatasetError, match=f"{first.name}: simulation sidecar missing"):
        load(fake_dataset)
    first.write_text("{")
    with pytest.raises(DatasetError, match=f"{first.name}: unreadable simulation sidecar"):
        load(fake_dataset)
    first.write_text(original)
    doc = json.loads(second.read_text())
    doc["visible_balls"] = doc["visible_balls"][:-1]
    second.write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match=f"{second.name}: visible_balls .* is not"):
        load(fake_dataset)


def test_main_prints_a_table_and_fails_cleanly(fake_dataset, capsys, tmp_path):
    assert main([str(fake_dataset), "--split", TRAIN_10, "--split", TRAIN_50]) == 0
    out = capsys.readouterr().out
    assert "| fitted on train_10 | fitted on train_50 | fitted on val itself |" in out
    assert "last real frame" in out and "100.0" in out
    assert main([str(fake_dataset), "--split", "train_7"]) == 2
    assert "unknown split 'train_7'" in capsys.readouterr().err
    assert main([str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err
