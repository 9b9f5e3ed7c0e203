"""Batches, curriculum order and the two joint-shuffle semantics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from repro.data.curriculum import CurriculumSampler, curriculum_order
from repro.data.datamodule import CountingDataModule, collate_sequences
from repro.data.format import DATA_DIR_NAME
from repro.data.joint_shuffle import derangement, shuffle_across_batch, shuffle_within_sequence


def _item(n: int, tag: int) -> dict:
    t = n + 1
    return {
        "frames": torch.full((t, 3, 4, 4), tag, dtype=torch.uint8)
        + torch.arange(t, dtype=torch.uint8).view(t, 1, 1, 1),
        "joints": torch.arange(t * 2, dtype=torch.float32).view(t, 2) + 100 * tag,
        "labels": torch.arange(t),
        "ball_count": n,
        "index": tag,
        "sample_id": f"s{tag}",
    }


def test_collate_keeps_distinct_frames_once_and_pads_by_repeating_the_last():
    batch = collate_sequences([_item(1, 10), _item(3, 20)], max_len=6)
    assert batch["frames"].shape[0] == 2 + 4  # distinct frames only
    assert batch["frame_index"].tolist() == [[0, 1, 1, 1, 1, 1], [2, 3, 4, 5, 5, 5]]
    assert batch["labels"].tolist() == [[0, 1, 1, 1, 1, 1], [0, 1, 2, 3, 3, 3]]
    # the frame at each padded step is the sequence's own frame
    assert batch["frames"][batch["frame_index"][1, 5], 0, 0, 0].item() == 20 + 3
    j = batch["joints"]
    assert j.shape == (2, 6, 2) and torch.equal(j[0, 5], j[0, 1]) and torch.equal(j[1, 4], j[1, 3])
    assert batch["sequence_length"].tolist() == [2, 4] and batch["ball_count"].tolist() == [1, 3]


def test_sorted_curricula_are_fixed_and_ordered_random_reshuffles_per_epoch():
    counts = np.array([3, 1, 2, 1, 3, 2, 1, 2, 3, 1])
    easy = curriculum_order(counts, "easy_to_hard")
    hard = curriculum_order(counts, "hard_to_easy")
    assert list(counts[easy]) == sorted(counts) and list(counts[hard]) == sorted(counts, reverse=True)
    assert sorted(easy) == list(range(10))
    s = CurriculumSampler(counts, "easy_to_hard", seed=1)
    first = list(s)
    s.set_epoch(5)
    assert list(s) == first  # same order every epoch (official, docs/official_code.md §1.7)
    r = CurriculumSampler(counts, "random", seed=1)
    e0 = list(r)
    r.set_epoch(1)
    e1 = list(r)
    assert sorted(e0) == sorted(e1) == list(range(10)) and e0 != e1
    r.set_epoch(0)
    assert list(r) == e0  # determined by (seed, epoch): a resumed run repeats it
    with pytest.raises(ValueError, match="curriculum"):
        curriculum_order(counts, "spiral")


def test_across_batch_shuffle_moves_whole_sequences_between_samples():
    joints = torch.arange(5 * 4 * 2, dtype=torch.float32).view(5, 4, 2)
    g = torch.Generator().manual_seed(0)
    out = shuffle_across_batch(joints, g)
    matches = [[torch.equal(out[i], joints[j]) for j in range(5)] for i in range(5)]
    assert all(sum(row) == 1 for row in matches)  # each row is exactly one other sample's sequence
    assert not any(matches[i][i] for i in range(5))  # nobody keeps its own joints
    assert torch.equal(shuffle_across_batch(joints[:1], g), joints[:1])
    for n in (2, 3, 7):
        assert (derangement(n, g) != torch.arange(n)).all()


def test_within_sequence_shuffle_permutes_steps_of_each_sequence_only():
    joints = torch.arange(3 * 11 * 2, dtype=torch.float32).view(3, 11, 2)
    out = shuffle_within_sequence(joints, torch.Generator().manual_seed(0))
    for i in range(3):
        rows_in = sorted(map(tuple, joints[i].tolist()))
        assert sorted(map(tuple, out[i].tolist())) == rows_in  # same vectors, same sequence
        assert not torch.equal(out[i], joints[i])  # but reordered in time
        assert torch.equal(out[i, :, 1] - out[i, :, 0], torch.ones(11))  # joint pairs move together


def test_datamodule_splits_fractions_and_shuffles_training_batches_only(fake_dataset: Path, tmp_path: Path):
    def make(**kw):
        dm = CountingDataModule.with_defaults(
            root=fake_dataset / DATA_DIR_NAME, cache_dir=tmp_path / "cache", image_size=64, batch_size=4, **kw
        )
        dm.setup("fit")
        return dm

    full, tenth = make(fraction=1.0), make(fraction=0.1)
    assert len(tenth.train_set) < len(full.train_set)
    assert set(tenth.train_set.rows) <= set(full.train_set.rows)
    assert not set(full.val_set.rows) & set(full.train_set.rows)
    batch = next(iter(full.val_dataloader()))
    assert batch["frames"].dtype == torch.uint8 and batch["frames"].shape[1:] == (3, 64, 64)
    assert batch["joints"].shape == (4, 11, 2) and batch["frame_index"].max() < batch["frames"].shape[0]

    dm = make(joint_shuffle=True, joint_shuffle_mode="across_batch")

    class FakeTrainer:
        training, global_step = True, 3

    dm.trainer = FakeTrainer()
    batch = next(iter(dm.train_dataloader()))
    out = dm.on_after_batch_transfer(batch, 0)
    assert not torch.equal(out["joints"], batch["joints"]) and torch.equal(out["labels"], batch["labels"])
    assert torch.equal(dm.on_after_batch_transfer(batch, 0)["joints"], out["joints"])  # seeded by global step
    FakeTrainer.training = False
    assert torch.equal(
        dm.on_after_batch_transfer(batch, 0)["joints"], batch["joints"]
    )  # validation untouched
