from __future__ import annotations

import pytest

from repro.data.splits import (
    PAPER_COUNTS,
    TRAIN,
    TRAIN_10,
    TRAIN_50,
    VAL,
    plan_splits,
    sequence_counts,
    split_for_fraction,
    split_sizes,
)

# docs/official_code.md §1.6, counted from the official CSVs.
OFFICIAL = {
    VAL: [81, 42, 27, 21, 17, 14, 12, 11, 9, 8],
    TRAIN: [324, 164, 107, 81, 64, 52, 46, 40, 36, 32],
    TRAIN_50: [162, 82, 53, 40, 32, 26, 23, 20, 18, 16],
    TRAIN_10: [33, 16, 11, 8, 6, 5, 5, 4, 3, 3],
}


def test_paper_counts_are_the_zipf_counts_of_the_paper():
    counts = sequence_counts()
    assert counts == {1: 405, 2: 206, 3: 134, 4: 102, 5: 81, 6: 66, 7: 58, 8: 51, 9: 45, 10: 40}
    assert sum(counts.values()) == 1188


def test_split_sizes_equal_the_official_csvs_per_count():
    sizes = split_sizes(PAPER_COUNTS)
    for split, expected in OFFICIAL.items():
        assert [sizes[n][split] for n in range(1, 11)] == expected, split
    totals = {s: sum(sizes[n][s] for n in sizes) for s in OFFICIAL}
    assert totals == {VAL: 242, TRAIN: 946, TRAIN_50: 472, TRAIN_10: 94}


def test_plan_assigns_exact_sizes_nested_and_disjoint():
    plan = plan_splits(PAPER_COUNTS, seed=0)
    assert len(plan) == 1188
    for split, expected in OFFICIAL.items():
        got = [sum(1 for p in plan if p.ball_count == n and split in p.splits) for n in range(1, 11)]
        assert got == expected, split
    for p in plan:
        assert (VAL in p.splits) != (TRAIN in p.splits)  # val and train are disjoint and cover everything
        if TRAIN_10 in p.splits:
            assert TRAIN_50 in p.splits  # nested subsets
        if TRAIN_50 in p.splits:
            assert TRAIN in p.splits


def test_plan_is_determined_by_seed():
    assert plan_splits(PAPER_COUNTS, 3) == plan_splits(PAPER_COUNTS, 3)
    assert plan_splits(PAPER_COUNTS, 3) != plan_splits(PAPER_COUNTS, 4)


def test_balanced_and_beyond_ten_options():
    balanced = sequence_counts("balanced")
    assert set(balanced.values()) == {119} and len(balanced) == 10
    big = sequence_counts("zipf", max_count=15)
    assert [big[n] for n in range(1, 11)] == [PAPER_COUNTS[n] for n in range(1, 11)]
    assert big[12] == round(405 / 12) and max(big) == 15
    tiny = sequence_counts("zipf", total=40)
    assert min(tiny.values()) >= 2 and tiny[1] > tiny[10]
    sizes = split_sizes(tiny)
    assert all(s[VAL] >= 1 and s[TRAIN_10] >= 1 for s in sizes.values())


def test_bad_options_are_rejected():
    with pytest.raises(ValueError, match="distribution"):
        sequence_counts("uniformish")
    with pytest.raises(ValueError, match="too small"):
        sequence_counts(total=5)
    with pytest.raises(ValueError, match="fraction"):
        split_for_fraction(0.3)
    assert split_for_fraction(0.1) == TRAIN_10
