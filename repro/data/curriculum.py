"""Sample order within an epoch (paper, "Learning trajectory mirrors human numerical development").

The official code (docs/official_code.md §1.7) implements a curriculum as a fixed order: the training rows are
sorted by ball count once (ascending for easy-to-hard, descending for hard-to-easy) and the DataLoader's
shuffling is turned off, so every epoch sees the same order and batches are (nearly) single-count. There is
no schedule over epochs. The paper's Figure 4a describes the same thing ("samples are ordered by
numerosity"). `random` reshuffles every epoch. docs/training.md ("What else curriculum could mean") discusses
other meanings of "curriculum".
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch
from torch.utils.data import Sampler

CURRICULA = ("random", "easy_to_hard", "hard_to_easy")


def curriculum_order(ball_count: np.ndarray, curriculum: str, order_seed: int = 42) -> np.ndarray:
    """Positions 0..n-1 in the fixed order of a sorted curriculum.

    Within one ball count the order is a fixed shuffle (`order_seed`, 42 in the official code, which
    shuffles with seed 42 and then sorts with a non-stable sort); the sort itself is stable.
    """
    if curriculum not in CURRICULA:
        raise ValueError(f"unknown curriculum {curriculum!r}; choose one of {CURRICULA}")
    n = len(ball_count)
    shuffled = np.random.default_rng(order_seed).permutation(n)
    if curriculum == "random":
        return shuffled
    key = np.asarray(ball_count)[shuffled]
    if curriculum == "hard_to_easy":
        key = -key
    return shuffled[np.argsort(key, kind="stable")]


class CurriculumSampler(Sampler[int]):
    """Yields dataset positions: a fresh permutation per epoch for `random`, the fixed order otherwise.

    The permutation is drawn from `(seed, epoch)`, so a run resumed at epoch k sees the same order as an
    uninterrupted one (Lightning calls `set_epoch` before every epoch).
    """

    def __init__(self, ball_count: np.ndarray, curriculum: str, seed: int, order_seed: int = 42) -> None:
        self.curriculum = curriculum
        self.seed = int(seed)
        self.epoch = 0
        self.order = curriculum_order(ball_count, curriculum, order_seed)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.order)

    def __iter__(self) -> Iterator[int]:
        if self.curriculum == "random":
            g = torch.Generator().manual_seed(self.seed * 100_003 + self.epoch)
            return iter(torch.randperm(len(self.order), generator=g).tolist())
        return iter(self.order.tolist())
