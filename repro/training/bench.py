"""`repro bench` (`make bench`): training throughput of the package's step against a reference-style step.

Both run one epoch over the same cached training batches, in the same process, alternately:

- package: the LightningModule's training step through a Lightning `Trainer` (visual encoder once per
  distinct frame, each LSTM layer over the whole sequence in one call, per-sample losses), gradient
  clipping 1.0, Adam;
- reference: what the official trainer does (notes §2-§5): the padded [B, 11, 3, S, S] images through the
  encoder (B*11 frames), a per-step Python loop over the LSTM layers with length-1 inputs, the same heads and
  loss, clipping, Adam.

Same network weights layout, same data, same optimiser settings. Prints sequences/s of each (median of
`repeats` epochs) and the ratio, and writes them to `runs/bench/train_throughput.json`.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from repro.models import embodied_losses, padded_images, reference_embodied_forward
from repro.training.modules import build_module
from repro.training.train import build_datamodule


def _reference_epoch(module: Any, batches: list[dict[str, Any]], optim_cfg: dict[str, Any]) -> float:
    model = module.net.train()
    opt = module.configure_optimizers()["optimizer"]  # the run's optimiser, from `optim` (conf/train.yaml)
    t0 = time.perf_counter()
    for batch in batches:
        opt.zero_grad(set_to_none=True)
        out = reference_embodied_forward(model, padded_images(batch), batch["joints"])
        losses = embodied_losses(
            out,
            batch,
            joint_loss_weight=float(module.model_cfg["joint_loss_weight"]),  # the experiment's lambda
            count_loss_steps=module.model_cfg["count_loss_steps"],
        )
        loss = losses["loss"].mean()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
    return time.perf_counter() - t0


class _Batches(torch.utils.data.Dataset):
    """Pre-collated batches, served one per item, so both paths see identical data and no loader cost."""

    def __init__(self, batches: list[dict[str, Any]]) -> None:
        self.batches = batches

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> dict[str, Any]:
        return self.batches[i]


def _package_epoch(module: Any, batches: list[dict[str, Any]], cfg: DictConfig) -> float:
    loader = torch.utils.data.DataLoader(_Batches(batches), batch_size=None, shuffle=False)
    trainer = L.Trainer(
        max_epochs=1,
        accelerator="cpu",
        devices=1,
        precision=cfg.trainer.precision,
        gradient_clip_val=float(cfg.trainer.gradient_clip_val),
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        num_sanity_val_steps=0,
    )
    t0 = time.perf_counter()
    trainer.fit(module, train_dataloaders=loader)
    return time.perf_counter() - t0


def run_benchmark(cfg: DictConfig, repeats: int = 3, out_path: Path | None = None) -> dict[str, Any]:
    if cfg.model.kind != "embodied":
        raise ValueError(
            "the benchmark compares embodied training steps; use an embodied experiment (e.g. E3)"
        )
    L.seed_everything(int(cfg.seed), verbose=False)
    dm = build_datamodule(cfg)
    dm.setup("fit")
    batches = list(dm.train_dataloader())
    n_sequences = sum(len(b["ball_count"]) for b in batches)
    distinct = sum(int(b["frames"].shape[0]) for b in batches)
    padded = sum(int(b["frame_index"].numel()) for b in batches)
    module = build_module(
        "embodied",
        model=OmegaConf.to_container(cfg.model, resolve=True),
        optim=OmegaConf.to_container(cfg.optim, resolve=True),
        max_epochs=1,
        max_count=int(cfg.dataset.max_count),
    )
    optim_cfg = OmegaConf.to_container(cfg.optim, resolve=True)
    # one untimed epoch of each: allocation and kernel selection
    _package_epoch(module, batches[:2], cfg)
    _reference_epoch(module, batches[:2], optim_cfg)
    times: dict[str, list[float]] = {"package": [], "reference": []}
    for _ in range(repeats):
        times["package"].append(_package_epoch(module, batches, cfg))
        times["reference"].append(_reference_epoch(module, batches, optim_cfg))
    med = {k: statistics.median(v) for k, v in times.items()}
    result = {
        "image_size_px": int(cfg.data.image_size),
        "batch_size": int(cfg.data.batch_size),
        "train_split_fraction": float(cfg.data.fraction),
        "sequences_per_epoch": n_sequences,
        "distinct_frames_per_epoch": distinct,
        "padded_frames_per_epoch": padded,
        "repeats": repeats,
        "package_epoch_s": times["package"],
        "reference_epoch_s": times["reference"],
        "package_sequences_per_s": n_sequences / med["package"],
        "reference_sequences_per_s": n_sequences / med["reference"],
        "speedup": med["reference"] / med["package"],
        "torch_threads": torch.get_num_threads(),
        "precision": str(cfg.trainer.precision),
        "machine": f"{platform.processor() or platform.machine()}, {torch.get_num_threads()} threads",
    }
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(result, indent=2))
    return result


def report(result: dict[str, Any]) -> str:
    return "\n".join(
        [
            f"training throughput, one epoch of {result['sequences_per_epoch']} sequences at "
            f"{result['image_size_px']} px, batch {result['batch_size']}, {result['torch_threads']} CPU threads "
            f"(median of {result['repeats']} epochs, alternating):",
            f"  distinct frames per epoch {result['distinct_frames_per_epoch']}, padded {result['padded_frames_per_epoch']}",
            f"  package   {result['package_sequences_per_s']:8.1f} sequences/s  (epochs: "
            + ", ".join(f"{t:.2f}" for t in result["package_epoch_s"])
            + " s)",
            f"  reference {result['reference_sequences_per_s']:8.1f} sequences/s  (epochs: "
            + ", ".join(f"{t:.2f}" for t in result["reference_epoch_s"])
            + " s)",
            f"  speed-up  {result['speedup']:.2f}x",
        ]
    )
