"""The data audit's readouts: each finds count information that was planted, and none finds it when it is absent."""

from __future__ import annotations

import numpy as np
import pytest

from repro.data.audit import (
    PIXELS_PX,
    READOUTS,
    AuditData,
    audit,
    audit_table,
    colour_statistics,
    joint_change_count,
    load_audit_data,
)
from repro.data.splits import TRAIN, TRAIN_10, VAL

COUNTS = 5
PER_COUNT = 60


def constructed(planted: set[str], seed: int = 0) -> AuditData:
    """A balanced 5-count dataset whose only count information is what `planted` names."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(1, COUNTS + 1), PER_COUNT)
    rng.shuffle(y)
    n = len(y)
    start = rng.uniform(0, 1e6, n)
    if "recording_time" in planted:  # each count in its own block of time
        start = y * 1e6 + rng.uniform(0, 5e5, n)
    duration = rng.uniform(10, 120, n)
    if "duration" in planted:
        duration = 11.6 * y + rng.normal(0, 1.0, n)

    def frames(plant: bool) -> np.ndarray:
        noise = rng.integers(0, 256, (n, PIXELS_PX, PIXELS_PX, 3))
        if plant:  # a brightness that grows with the count
            noise = np.clip(noise * 0.2 + 40 * y[:, None, None, None], 0, 255)
        return noise.astype(np.uint8)

    colour = rng.uniform(0, 1, (n, 7))
    if "final_frame_colour" in planted:
        colour[:, 6] = 0.05 * y + rng.normal(0, 0.005, n)
    joints = []
    for count in y:
        q = np.tile(rng.uniform(-1, 1, 7), (count + 1, 1))
        if "final_joints" in planted:
            q[-1] = 0.3 * count + rng.normal(0, 0.02, 7)
        if "joint_change_rule" in planted:  # joint1 moves at every visit
            q[1:, 0] += np.cumsum(rng.uniform(0.1, 0.3, count))
        joints.append(q)
    order = np.arange(n)
    val = order[: n // 5]
    train = order[n // 5 :]
    return AuditData(
        sample_ids=tuple(f"s{i}" for i in range(n)),
        ball_count=y,
        start_s=start,
        duration_s=duration,
        final_frame=frames("final_frame_pixels" in planted),
        home_frame=frames("home_frame_pixels" in planted),
        final_colour=colour,
        joints=tuple(joints),
        splits={TRAIN: train, TRAIN_10: train[: len(train) // 4], VAL: val},
    )


PLANTABLE = [r for r in READOUTS if r != "majority"]


@pytest.mark.parametrize("readout", PLANTABLE)
def test_each_readout_finds_planted_information(readout):
    result = audit(constructed({readout}), readouts=[readout])
    assert result.loc[readout, TRAIN] > 90
    assert result.loc[readout, TRAIN_10] > 80


@pytest.mark.parametrize("readout", PLANTABLE)
def test_no_readout_finds_information_that_is_not_there(readout):
    # Every other readout's information is planted; this one's is not.
    data = constructed(set(PLANTABLE) - {readout})
    result = audit(data, readouts=[readout])
    assert result.loc[readout, TRAIN] < 100 / COUNTS + 15


def test_majority_scores_the_share_of_the_most_frequent_training_count():
    data = constructed(set())
    y = data.ball_count
    skewed = AuditData(**{**data.__dict__, "ball_count": np.where(np.arange(len(y)) % 3 == 0, 2, y)})
    result = audit(skewed, readouts=["majority"])
    val = skewed.ball_count[skewed.rows(VAL)]
    assert result.loc["majority", TRAIN] == pytest.approx(100 * np.mean(val == 2))


def test_joint_change_count_counts_the_visits():
    q = np.zeros((6, 7))
    q[1:, 0] = np.cumsum(np.full(5, 0.2))  # five visits moving joint1
    assert joint_change_count(q) == 5
    q[3:, 5] += 0.0005  # below the threshold: not a visit
    assert joint_change_count(q) == 5
    assert joint_change_count(np.zeros((4, 7))) == 0


def test_colour_statistics_see_saturated_balls_on_a_grey_table():
    grey = np.full((40, 40, 3), 128, np.uint8)
    balls = grey.copy()
    balls[:10, :10] = (220, 20, 20)
    assert colour_statistics(grey)[6] == 0.0
    assert colour_statistics(balls)[6] == pytest.approx(100 / 1600)


def test_audit_table_puts_conditions_side_by_side_with_the_paper_lines():
    a = audit(constructed({"duration"}), readouts=["majority", "duration"])
    b = audit(constructed(set()), readouts=["majority", "duration"])
    table = audit_table({"as_recorded": a, "shuffled": b})
    assert list(table.columns) == [
        "as_recorded train_10",
        "as_recorded train",
        "shuffled train_10",
        "shuffled train",
    ]
    assert table.loc["paper V1 (reference)", "shuffled train_10"] == 75.4
    assert table.loc["duration", "as_recorded train"] > table.loc["duration", "shuffled train"]


def test_load_audit_data_reads_a_dataset_in_the_real_format(fake_dataset):
    from repro.data.format import DATA_DIR_NAME

    data = load_audit_data(fake_dataset / DATA_DIR_NAME)
    assert data.final_frame.shape[1:] == (PIXELS_PX, PIXELS_PX, 3)
    assert len(data.sample_ids) == len(data.ball_count) == len(data.joints)
    assert set(data.splits) >= {TRAIN, TRAIN_10, VAL}
    # The synthetic log's durations follow the real pace (about 11.6 s per ball).
    per_ball = data.duration_s / data.ball_count
    assert 6 < np.median(per_ball) < 20
    # The fake frames encode the count in their blue channel (10 * n), so the final-frame readout finds it.
    assert np.all(data.final_frame[..., 2].mean(axis=(1, 2)) > 0)
