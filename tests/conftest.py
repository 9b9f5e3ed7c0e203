"""Shared fixtures: a small dataset in the real format, written without the simulator."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
import torch  # noqa: F401 - before any dm_control import: see repro/sim/__init__.py (EGL vs Triton LLVM)
import torchvision  # noqa: F401

os.environ.setdefault("MUJOCO_GL", "egl")  # the Menagerie copy: repro.config.menagerie_root

FAST_TIER_DIR = Path(__file__).resolve().parent / "fast_tier"
if os.environ.get("REPRO_FAST_TIER") == "1":  # `make test-fast`: no test of this tier may train (fast_tier/)
    import importlib.util

    _spec = importlib.util.spec_from_file_location("repro_fast_tier", FAST_TIER_DIR / "sitecustomize.py")
    _guard = importlib.util.module_from_spec(_spec)
    _spec.loader.exec_module(_guard)  # installs the guard in this process
    os.environ["PYTHONPATH"] = os.pathsep.join(
        p for p in (str(FAST_TIER_DIR), os.environ.get("PYTHONPATH", "")) if p
    )  # and in every subprocess a test starts


@dataclasses.dataclass(frozen=True)
class FakeRecord:
    """Stands in for `repro.sim.EpisodeRecord`: the fields the dataset writer reads."""

    ball_count: int
    frames: np.ndarray
    joints: np.ndarray
    labels: np.ndarray
    ball_positions_m: np.ndarray
    ball_rgb: np.ndarray
    visited_ball_px: np.ndarray
    visible_balls: np.ndarray
    visited_ball_diameter_px: np.ndarray
    layout: str = "scattered"
    exposure_gain: np.ndarray | None = None


def _within_panda_limits(u: np.ndarray) -> np.ndarray:
    """Joint angles in radians at the fractions ``u`` of the Panda's ranges (what `repro check-data` accepts)."""
    from repro.menagerie import panda_joint_limits

    lo, hi = panda_joint_limits().T
    return lo + (hi - lo) * u


def fake_record(ball_count: int, seed: tuple[int, ...], height: int = 48, width: int = 64) -> FakeRecord:
    rng = np.random.default_rng(list(seed))
    n = ball_count
    # Smooth images (JPEG keeps them nearly intact): a gradient whose brightness encodes the frame index.
    yy, xx = np.mgrid[0:height, 0:width]
    frames = np.stack(
        [
            np.stack([(xx * 3 + 20 * k) % 256, (yy * 4) % 256, np.full_like(xx, 10 * n)], -1)
            for k in range(n + 1)
        ]
    ).astype(np.uint8)
    px = np.full((n + 1, 2), np.nan)
    px[1:] = [width / 2, height / 2]
    return FakeRecord(
        ball_count=n,
        frames=frames,
        joints=_within_panda_limits(rng.uniform(0.0, 1.0, size=(n + 1, 7))),
        labels=np.arange(n + 1),
        ball_positions_m=rng.uniform(0.2, 0.8, size=(n, 3)),
        ball_rgb=rng.uniform(0, 1, size=(n, 3)),
        visited_ball_px=px,
        visible_balls=np.full(n + 1, n),
        visited_ball_diameter_px=np.concatenate([[np.nan], np.full(n, 40.0)]),
    )


def write_fake_dataset(out_dir: Path, total: int = 24, seed: int = 0) -> Path:
    """A dataset in the real format with fake frames; returns `out_dir`."""
    from repro.data.format import DATA_DIR_NAME, SPLITS_DIR_NAME
    from repro.data.generate.config import SimulateConfig
    from repro.data.generate.plan import collection_log, plan_jobs
    from repro.data.generate.write import write_sequence, write_split_csvs

    cfg = SimulateConfig(out_dir=out_dir, seed=seed, total=total, width=64, height=48)
    log = collection_log(cfg)
    data_root = out_dir / DATA_DIR_NAME
    for job in plan_jobs(cfg, log):
        write_sequence(job, fake_record(job.ball_count, job.seed), data_root)
    write_split_csvs(log, out_dir / SPLITS_DIR_NAME, data_root)
    return out_dir


@pytest.fixture
def fake_dataset(tmp_path: Path) -> Path:
    """A fresh writable copy per test (tests corrupt it)."""
    return write_fake_dataset(tmp_path / "fake")


def tiny_lightning_fit(callbacks: list, val_loss=None, **trainer_kwargs) -> None:
    """Fit a 2-in / 1-out linear LightningModule on 8 random samples (batch 4) with ``callbacks``, for the
    checkpoint and stop tests. ``val_loss(module, batch)`` is what it logs as `val/loss` (default: its training
    loss on the batch); ``trainer_kwargs`` (max_epochs, ...) go to the quiet CPU `lightning.Trainer`."""
    import lightning as L

    class Tiny(L.LightningModule):
        def __init__(self) -> None:
            super().__init__()
            self.layer = torch.nn.Linear(2, 1)

        def training_step(self, batch, _):
            return self.layer(batch[0]).pow(2).mean()

        def validation_step(self, batch, _):
            self.log("val/loss", val_loss(self, batch) if val_loss else self.layer(batch[0]).pow(2).mean())

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.01)

    data = torch.utils.data.DataLoader(torch.utils.data.TensorDataset(torch.randn(8, 2)), batch_size=4)
    trainer = L.Trainer(
        callbacks=callbacks, logger=False, enable_progress_bar=False, enable_model_summary=False,
        num_sanity_val_steps=0, accelerator="cpu", **trainer_kwargs,
    )  # fmt: skip
    trainer.fit(Tiny(), train_dataloaders=data, val_dataloaders=data)
