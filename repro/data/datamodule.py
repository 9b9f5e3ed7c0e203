"""The LightningDataModule: training fractions, curricula, joint shuffling, padded batches.

A batch (see `collate_sequences`) holds each sequence's distinct frames once, plus an index that pads
every sequence to `max_len` steps by repeating its last frame (official semantics, docs/official_code.md §2):

    frames          uint8   [F, 3, S, S]   distinct frames of the batch, sequence after sequence
    frame_index     int64   [B, L]         step -> row of `frames`
    joints          float32 [B, L, J]      selected joints, padded by repetition (shuffled if configured)
    labels          int64   [B, L]         count so far at each step, padded by repetition
    ball_count      int64   [B]
    sequence_length int64   [B]            real frames, ball_count + 1
    index           int64   [B]            row of the sequence in the frame cache
    sample_id       list[str]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from repro.data.cache import FrameCache, build_cache
from repro.data.curriculum import CurriculumSampler
from repro.data.joint_shuffle import MODES, shuffle_joints
from repro.data.reader import BallCountingDataset, Ranges, default_splits_dir, read_dataset
from repro.data.splits import SPLITS, VAL, split_csv_name, split_for_fraction


class SequenceDataset(Dataset):
    """Sequences of a frame cache, by cache row."""

    def __init__(
        self, cache: FrameCache, rows: np.ndarray, joint_indices: tuple[int, ...], max_len: int
    ) -> None:
        self.cache = cache
        self.rows = np.asarray(rows, dtype=np.int64)
        self.joint_indices = list(joint_indices)
        self.max_len = int(max_len)
        too_long = [int(r) for r in self.rows if cache.sequence_length(int(r)) > self.max_len]
        if too_long:
            raise ValueError(
                f"{len(too_long)} sequence(s) have more than max_len={self.max_len} frames "
                f"(e.g. {cache.sample_ids[too_long[0]]}); raise dataset.max_count"
            )

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def ball_count(self) -> np.ndarray:
        return self.cache.ball_count[self.rows]

    def __getitem__(self, i: int) -> dict[str, Any]:
        row = int(self.rows[i])
        a, b = int(self.cache.offsets[row]), int(self.cache.offsets[row + 1])
        frames = np.ascontiguousarray(self.cache.frames[a:b].transpose(0, 3, 1, 2))
        return {
            "frames": torch.from_numpy(frames),
            "joints": torch.from_numpy(self.cache.joints[a:b][:, self.joint_indices].copy()),
            "labels": torch.from_numpy(self.cache.labels[a:b].copy()),
            "ball_count": int(self.cache.ball_count[row]),
            "index": row,
            "sample_id": str(self.cache.sample_ids[row]),
        }


def pad_index(lengths: torch.Tensor, max_len: int) -> torch.Tensor:
    """`[B, max_len]` step -> position within each sequence, repeating the last real frame."""
    steps = torch.arange(max_len).unsqueeze(0)
    return torch.minimum(steps, (lengths - 1).unsqueeze(1))


def collate_sequences(items: list[dict[str, Any]], max_len: int) -> dict[str, Any]:
    lengths = torch.tensor([it["frames"].shape[0] for it in items], dtype=torch.int64)
    starts = torch.cumsum(lengths, 0) - lengths
    within = pad_index(lengths, max_len)
    rows = torch.arange(len(items)).unsqueeze(1).expand_as(within)
    joints = torch.stack([it["joints"][within[i]] for i, it in enumerate(items)])
    labels = torch.stack([it["labels"][within[i]] for i, it in enumerate(items)])
    return {
        "frames": torch.cat([it["frames"] for it in items]),
        "frame_index": starts[rows] + within,
        "joints": joints,
        "labels": labels,
        "ball_count": torch.tensor([it["ball_count"] for it in items], dtype=torch.int64),
        "sequence_length": lengths,
        "index": torch.tensor([it["index"] for it in items], dtype=torch.int64),
        "sample_id": [it["sample_id"] for it in items],
    }


class _Collate:
    def __init__(self, max_len: int) -> None:
        self.max_len = max_len

    def __call__(self, items: list[dict[str, Any]]) -> dict[str, Any]:
        return collate_sequences(items, self.max_len)


class CountingDataModule(L.LightningDataModule):
    """The training and validation batches of a run. Every setting is required: their values live in one place,
    conf/data/default.yaml (the run's `seed` from conf/train.yaml), and `datamodule_from_config` passes them;
    `with_defaults` fills those not given from there."""

    def __init__(
        self,
        *,
        root: str | Path,
        splits_dir: str | Path | None,
        cache_dir: str | Path,
        image_size: int,
        fraction: float,
        curriculum: str,
        joint_shuffle: bool,
        joint_shuffle_mode: str,
        joint_indices: tuple[int, ...],
        max_len: int,
        batch_size: int,
        num_workers: int,
        order_seed: int,
        seed: int,
        train_limit: int | None,
    ) -> None:
        super().__init__()
        if joint_shuffle_mode not in MODES:
            raise ValueError(f"unknown joint_shuffle_mode {joint_shuffle_mode!r}; choose one of {MODES}")
        self.root = Path(root)
        self.splits_dir = Path(splits_dir) if splits_dir else None
        self.cache_dir = Path(cache_dir)
        self.image_size = int(image_size)
        self.train_split = split_for_fraction(fraction)
        self.curriculum = curriculum
        self.joint_shuffle = bool(joint_shuffle)
        self.joint_shuffle_mode = joint_shuffle_mode
        self.joint_indices = tuple(int(i) for i in joint_indices)
        self.max_len = int(max_len)
        self.batch_size = int(batch_size)
        self.num_workers = int(num_workers)
        self.order_seed = int(order_seed)
        self.seed = int(seed)
        self.train_limit = train_limit
        self.cache: FrameCache | None = None

    @classmethod
    def with_defaults(cls, **settings: Any) -> CountingDataModule:
        """A DataModule with ``settings`` and, for every other setting, the value of the composed `train` config
        (conf/data/default.yaml and `seed`): for tests and notebooks that change a few settings."""
        from omegaconf import OmegaConf

        from repro.config import compose

        cfg = compose("train")
        data = OmegaConf.to_container(cfg.data, resolve=True)
        assert isinstance(data, dict)
        data.pop("_target_", None)
        if "root" in settings:  # the config's split folder is its own dataset's: find the one beside `root`
            data["splits_dir"] = None
        return cls(**{**data, "seed": int(cfg.seed), **settings})

    def read(self) -> BallCountingDataset:
        """The dataset as the cache holds it: every split present goes into one cache, so that all data
        fractions share it and its rows (its `fingerprint` is the one a run key holds). Its values are held to
        the ranges `repro check-data` holds them to (`repro.data.reader.Ranges`): ball counts up to
        `max_len - 1` (`dataset.max_count`), the Panda's joint limits."""
        splits_dir = self.splits_dir or default_splits_dir(self.root)
        splits = [
            s for s in SPLITS if s in (self.train_split, VAL) or (splits_dir / split_csv_name(s)).is_file()
        ]
        return read_dataset(self.root, splits_dir, splits=splits, ranges=Ranges.panda(self.max_len - 1))

    def load_cache(self) -> FrameCache:
        if self.cache is None:
            self.cache = build_cache(self.read(), self.image_size, self.cache_dir)
        return self.cache

    def prepare_data(self) -> None:
        self.load_cache()

    def setup(self, stage: str | None = None) -> None:
        cache = self.load_cache()
        train_rows = cache.splits[self.train_split]
        if self.train_limit:
            train_rows = train_rows[: int(self.train_limit)]
        self.train_set = SequenceDataset(cache, train_rows, self.joint_indices, self.max_len)
        self.val_set = SequenceDataset(cache, cache.splits[VAL], self.joint_indices, self.max_len)

    def joint_statistics(self) -> dict[str, np.ndarray]:
        """Per selected joint, over the training split's real frames: ``mean`` and ``std`` of the angles, and
        ``change_std``, the standard deviation of the step-to-step changes within a sequence (0 at step 0 is
        not counted). What `model.motor_input` standardises with (repro.training.modules.EmbodiedModule)."""
        if not hasattr(self, "train_set"):
            self.setup("fit")
        cache, rows, cols = self.train_set.cache, self.train_set.rows, self.train_set.joint_indices
        angles, changes = [], []
        for row in rows:
            a, b = int(cache.offsets[row]), int(cache.offsets[row + 1])
            joints = np.asarray(cache.joints[a:b][:, cols], dtype=np.float64)
            angles.append(joints)
            changes.append(np.diff(joints, axis=0))
        angles_all, changes_all = np.concatenate(angles), np.concatenate(changes)
        return {"mean": angles_all.mean(0), "std": angles_all.std(0), "change_std": changes_all.std(0)}

    def train_dataloader(self) -> DataLoader:
        sampler = CurriculumSampler(self.train_set.ball_count, self.curriculum, self.seed, self.order_seed)
        return DataLoader(
            self.train_set,
            batch_size=self.batch_size,
            sampler=sampler,
            collate_fn=_Collate(self.max_len),
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def val_dataloader(self) -> DataLoader:
        return DataLoader(
            self.val_set,
            batch_size=self.batch_size,
            shuffle=False,
            collate_fn=_Collate(self.max_len),
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def on_after_batch_transfer(self, batch: dict[str, Any], dataloader_idx: int) -> dict[str, Any]:
        """Joint shuffling of training batches, seeded by (seed, global step) so a resumed run repeats it."""
        trainer = self.trainer
        if self.joint_shuffle and trainer is not None and trainer.training:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + int(trainer.global_step))
            batch = dict(batch)
            batch["joints_original"] = batch["joints"]
            batch["joints"] = shuffle_joints(batch["joints"], self.joint_shuffle_mode, g)
        return batch


def datamodule_from_config(cfg: Any) -> CountingDataModule:
    """The DataModule of a composed `train` config: `hydra.utils.instantiate` of its `data:` section
    (`_target_: repro.data.datamodule.CountingDataModule`, conf/data/default.yaml) with the run's `seed`."""
    from hydra.utils import instantiate

    return instantiate(cfg.data, seed=int(cfg.seed), _convert_="all")
