"""How many sequences of each ball count, and which split each one belongs to.

The paper (Supplementary, "Data collection") reports 1,188 sequences with the Zipf-like counts
405, 206, 134, 102, 81, 66, 58, 51, 45, 40 for 1..10 balls, a fixed validation set of 242 and training
subsets of 94 (10 %), 472 (50 %) and 946 (100 %). The per-count split sizes below are the ones of the
official CSV files (docs/official_code.md §1.6); the paper gives only the totals.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

# Paper, Supplementary "Data collection".
PAPER_COUNTS: dict[int, int] = {1: 405, 2: 206, 3: 134, 4: 102, 5: 81, 6: 66, 7: 58, 8: 51, 9: 45, 10: 40}

# Official CSVs, counted per ball count (docs/official_code.md §1.6). train_10 does not follow any simple rule
# of the official subset script, so it is a table; val and train_50 follow the rules in `split_sizes`.
OFFICIAL_TRAIN_10: dict[int, int] = {1: 33, 2: 16, 3: 11, 4: 8, 5: 6, 6: 5, 7: 5, 8: 4, 9: 3, 10: 3}

# Split names are the suffixes of the official file names `ball_counting_dataset_<suffix>.csv`.
TRAIN, TRAIN_50, TRAIN_10, TRAIN_5, VAL = "train", "train_50", "train_10", "train_5", "val"
SPLITS: tuple[str, ...] = (TRAIN, TRAIN_50, TRAIN_10, VAL)  # the splits training and checks read
# The generator also writes train_5, as the official Tools_script does (a prefix of train_10 per count).
WRITTEN_SPLITS: tuple[str, ...] = (TRAIN, TRAIN_50, TRAIN_10, TRAIN_5, VAL)
FRACTION_TO_SPLIT: dict[float, str] = {1.0: TRAIN, 0.5: TRAIN_50, 0.1: TRAIN_10}
DISTRIBUTIONS = ("zipf", "balanced")


def split_csv_name(split: str) -> str:
    check_split(split)
    return f"ball_counting_dataset_{split}.csv"


def check_split(split: str) -> str:
    if split not in WRITTEN_SPLITS:
        raise ValueError(f"unknown split {split!r}; known splits: {', '.join(WRITTEN_SPLITS)}")
    return split


def split_for_fraction(fraction: float) -> str:
    for value, split in FRACTION_TO_SPLIT.items():
        if math.isclose(float(fraction), value):
            return split
    raise ValueError(
        f"data fraction {fraction!r} has no split; choose one of {sorted(FRACTION_TO_SPLIT)} (10/50/100 %)"
    )


def sequence_counts(
    distribution: str = "zipf", max_count: int = 10, total: int | None = None
) -> dict[int, int]:
    """Sequences per ball count 1..max_count.

    `zipf` with `max_count=10` and `total=None` (or 1188) is the paper's dataset; with `total=None`, counts
    beyond 10 continue the paper's ~405/n law on top of it. `balanced` spreads `total` (default 1188) evenly, the paper's suggested control
    for its Zipf-distribution limitation (Discussion). Another `total` rescales the shape (>= 2 per count,
    so that every count has a validation and a training sequence).
    """
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"unknown distribution {distribution!r}; choose one of {DISTRIBUTIONS}")
    if max_count < 1:
        raise ValueError(f"max_count must be >= 1, got {max_count}")
    if distribution == "zipf":
        shape = {n: PAPER_COUNTS.get(n, round(PAPER_COUNTS[1] / n)) for n in range(1, max_count + 1)}
    else:
        shape = dict.fromkeys(range(1, max_count + 1), 1)
    paper_total = sum(PAPER_COUNTS.values())
    if distribution == "zipf" and (total is None or (max_count == 10 and total == paper_total)):
        return shape  # the paper's counts, continued by ~405/n beyond 10
    target = paper_total if total is None else int(total)
    if target < 2 * max_count:
        raise ValueError(
            f"total={target} is too small: need at least 2 sequences per count ({2 * max_count})"
        )
    weight = sum(shape.values())
    counts = {n: max(2, round(target * w / weight)) for n, w in shape.items()}
    return counts


def split_sizes(counts: dict[int, int]) -> dict[int, dict[str, int]]:
    """Per ball count, the number of sequences in each split.

    Official rules (docs/official_code.md §1.6): val = ceil(0.2 n), train = n - val, train_50 = max(1, int(0.5 train)).
    train_10 is the official table for the paper's dataset and max(1, round(0.1 train)) otherwise.
    """
    paper = counts == PAPER_COUNTS
    sizes: dict[int, dict[str, int]] = {}
    for n, total in sorted(counts.items()):
        val = math.ceil(0.2 * total)
        train = total - val
        if train < 1:
            raise ValueError(f"ball count {n}: {total} sequence(s) leave none for training")
        t50 = max(1, int(0.5 * train))
        t10 = OFFICIAL_TRAIN_10[n] if paper else max(1, round(0.1 * train))
        sizes[n] = {TRAIN: train, TRAIN_50: t50, TRAIN_10: min(t10, t50), VAL: val}
    return sizes


@dataclasses.dataclass(frozen=True)
class PlannedSequence:
    ball_count: int
    index: int  # 0-based index among the sequences of this ball count
    splits: tuple[str, ...]  # e.g. ("train", "train_50") or ("val",)


def plan_splits(counts: dict[int, int], seed: int) -> list[PlannedSequence]:
    """Assign every sequence to its splits, deterministically from `seed`.

    Per ball count the sequences are permuted; the first `val` go to validation, the rest to training,
    and the training subsets are nested prefixes: train_10 within train_50 within train (the official
    train_10 ids lie inside train_100, docs/official_code.md §1.6).
    """
    sizes = split_sizes(counts)
    plan: list[PlannedSequence] = []
    for n in sorted(counts):
        order = np.random.default_rng([seed, 7919, n]).permutation(counts[n])
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        s = sizes[n]
        for index in range(counts[n]):
            r = int(rank[index])
            if r < s[VAL]:
                splits: tuple[str, ...] = (VAL,)
            else:
                t = r - s[VAL]
                splits = (
                    (TRAIN,)
                    + ((TRAIN_50,) if t < s[TRAIN_50] else ())
                    + ((TRAIN_10,) if t < s[TRAIN_10] else ())
                )
            plan.append(PlannedSequence(ball_count=n, index=index, splits=splits))
    return plan
