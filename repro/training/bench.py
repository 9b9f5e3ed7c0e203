"""`repro bench` (`make bench`): the training step against its compute floor and a reference-style step,
and the CPU speed options side by side (`repro.training.speed`).

On the same cached training batches (the first `bench_batches` of the training split), in one process,
alternately, each timed as the median of `repeats` passes (the machine is shared: ratios within one run are what
count, not absolute times):

- floor: the network's forward and backward pass alone on batches already in memory (no optimiser, no
  metrics, no Lightning, no data loading, logging or validation);
- package: the LightningModule's training step through a Lightning `Trainer` (visual encoder once per
  distinct frame, each LSTM layer over the whole sequence in one call, per-sample losses, metrics), gradient
  clipping 1.0, the run's optimiser; printed as a ratio of the floor, with a profile of where the rest goes;
- reference: what the official trainer does (docs/official_code.md §2-§5): the padded [B, 11, 3, S, S] images through the
  encoder (B*11 frames), a per-step Python loop over the LSTM layers with length-1 inputs, the same heads and
  loss, clipping, the optimiser; the package's speed-up over it must stay >= `SPEEDUP_BOUND` (2.5x; the
  report says whether it does, the command does not fail on it);
- the options, each alone on top of the package step (and on the floor): bf16 autocast (on CPUs with native
  bf16), channels_last, torch.compile of the encoder, and 1 vs all threads.

Prints the table and writes it to `runs/bench/train_throughput.json`.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import statistics
import time
from collections.abc import Callable
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from repro.models import embodied_losses, padded_images, reference_embodied_forward
from repro.tracking import settings
from repro.training import speed
from repro.training.build import datamodule_from_config, module_from_config, trainer_from_config
from repro.training.callbacks import checkpoint_interval

# The package's training step against the reference-style step (the official trainer's): the least speed-up
SPEEDUP_BOUND = 2.5


@dataclasses.dataclass(frozen=True)
class Variant:
    name: str
    bf16: bool = False
    channels_last: bool = False
    compile: bool = False
    threads: int | None = None  # None: the process's default


def variants(threads: int) -> list[Variant]:
    out = [Variant("fp32"), Variant("channels_last", channels_last=True)]
    if settings.native_bf16():
        out.append(Variant("bf16 autocast", bf16=True))
        out.append(Variant("bf16 + channels_last", bf16=True, channels_last=True))
    out.append(Variant("torch.compile (encoder)", compile=True))
    if threads > 1:
        out.append(Variant("1 thread", threads=1))
    return out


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


def _trainer(cfg: DictConfig, precision: str) -> L.Trainer:
    """The run config's Trainer (`repro.training.build.trainer_from_config`) for one epoch of the given batches on
    the CPU in ``precision``: no validation, no checkpoints, no progress bar."""
    return trainer_from_config(
        cfg,
        max_epochs=1,
        accelerator="cpu",
        devices=1,
        precision=precision,
        enable_checkpointing=False,
        enable_progress_bar=False,
        limit_val_batches=0,
    )


def _precision(cfg: DictConfig) -> str:
    """The precision the run config trains in on this machine (`auto-bf16` resolved by the CPU's flags)."""
    return settings.precision_for(str(cfg.trainer.precision), "cpu")


def _package_epoch(module: Any, batches: list[dict[str, Any]], cfg: DictConfig, precision: str = "") -> float:
    loader = torch.utils.data.DataLoader(_Batches(batches), batch_size=None, shuffle=False)
    trainer = _trainer(cfg, precision or _precision(cfg))
    t0 = time.perf_counter()
    trainer.fit(module, train_dataloaders=loader)
    return time.perf_counter() - t0


def _floor_loss(module: Any, batch: dict[str, Any]) -> torch.Tensor:
    out = module.net(batch["frames"], batch["frame_index"], batch["joints"])
    return embodied_losses(
        out, batch, joint_loss_weight=float(module.model_cfg["joint_loss_weight"]),
        count_loss_steps=module.model_cfg["count_loss_steps"],
    )["loss"].mean()  # fmt: skip


def _floor_epoch(module: Any, batches: list[dict[str, Any]], bf16: bool = False) -> float:
    """Forward and backward alone: the compute floor of the step."""
    module.net.train()
    cast = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else nullcontext()
    t0 = time.perf_counter()
    for batch in batches:
        with cast:
            loss = _floor_loss(module, batch)
        loss.backward()
        module.net.zero_grad(set_to_none=True)
    return time.perf_counter() - t0


def _module(cfg: DictConfig, variant: Variant | None = None) -> Any:
    L.seed_everything(int(cfg.seed), verbose=False)
    module = module_from_config(
        cfg
    )  # the run's module; its speed options are the variant's, not the config's
    if variant is not None and variant.channels_last:
        speed.to_channels_last(module)
    if variant is not None and variant.compile:
        speed.compile_encoder(module)
    return module


def _median(fn: Callable[[], float], repeats: int) -> tuple[float, list[float]]:
    times = [fn() for _ in range(repeats)]
    return statistics.median(times), times


def profile_step(
    module: Any, batches: list[dict[str, Any]], cfg: DictConfig, top: int = 10
) -> dict[str, Any]:
    """Where the package step's time goes: torch's profiler over the batches through Lightning; the ops with
    the most self CPU time, and the share of the wall time spent in profiled ops."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        wall = _package_epoch(module, batches, cfg)
    events = prof.key_averages()
    total_ops_s = sum(e.self_cpu_time_total for e in events) / 1e6
    rows = sorted(events, key=lambda e: e.self_cpu_time_total, reverse=True)[:top]
    return {
        "wall_s": wall,
        "ops_s": total_ops_s,
        "top": [{"op": e.key, "self_s": e.self_cpu_time_total / 1e6, "calls": e.count} for e in rows],
    }


def run_benchmark(
    cfg: DictConfig,
    repeats: int = 3,
    out_path: Path | None = None,
    n_batches: int = 8,
    options: bool = True,
    paired: int = 0,
) -> dict[str, Any]:
    if cfg.model.kind != "embodied":
        raise ValueError(
            "the benchmark compares embodied training steps; use an embodied experiment (e.g. E3)"
        )
    if not cfg.model.get("visual_stream", True):  # its options (channels_last, compile) act on the encoder
        raise ValueError(
            "the benchmark times the visual encoder's options; model.visual_stream=false has none"
        )
    L.seed_everything(int(cfg.seed), verbose=False)
    dm = datamodule_from_config(cfg)
    dm.setup("fit")
    n_train = len(dm.train_dataloader())  # the run config's training batches per epoch
    batches = list(dm.train_dataloader())[: max(1, int(n_batches))]
    n_sequences = sum(len(b["ball_count"]) for b in batches)
    distinct = sum(int(b["frames"].shape[0]) for b in batches)
    padded = sum(int(b["frame_index"].numel()) for b in batches)
    threads = torch.get_num_threads()
    module = _module(cfg)
    optim_cfg = OmegaConf.to_container(cfg.optim, resolve=True)
    # The package step and its floor in the precision the run config trains in (the cpu profile: auto-bf16);
    # the reference-style step as the official trainer runs it, in fp32.
    precision = _precision(cfg)
    bf16 = precision.startswith("bf16")
    # one untimed pass of each: allocation and kernel selection
    _package_epoch(module, batches[:2], cfg)
    _reference_epoch(module, batches[:2], optim_cfg)
    _floor_epoch(module, batches[:2], bf16)
    times: dict[str, list[float]] = {"package": [], "reference": [], "floor": []}
    for _ in range(repeats):  # alternately, so that load from other processes falls on all three alike
        times["package"].append(_package_epoch(module, batches, cfg))
        times["reference"].append(_reference_epoch(module, batches, optim_cfg))
        times["floor"].append(_floor_epoch(module, batches, bf16))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"[bench] floor {med['floor']:.2f} s, package {med['package']:.2f} s ({precision}), reference "
          f"{med['reference']:.2f} s (32-true; medians of {repeats})", flush=True)  # fmt: skip
    result: dict[str, Any] = {
        "image_size_px": int(cfg.data.image_size),
        "batch_size": int(cfg.data.batch_size),
        "train_split_fraction": float(cfg.data.fraction),
        "batches": len(batches),
        "sequences_per_epoch": n_sequences,
        "distinct_frames_per_epoch": distinct,
        "padded_frames_per_epoch": padded,
        "repeats": repeats,
        "package_epoch_s": times["package"],
        "reference_epoch_s": times["reference"],
        "floor_epoch_s": times["floor"],
        "package_sequences_per_s": n_sequences / med["package"],
        "reference_sequences_per_s": n_sequences / med["reference"],
        "floor_sequences_per_s": n_sequences / med["floor"],
        "speedup": med["reference"] / med["package"],
        "speedup_bound": SPEEDUP_BOUND,
        "step_over_floor": med["package"] / med["floor"],
        "torch_threads": threads,
        "native_bf16": settings.native_bf16(),
        "precision_setting": str(cfg.trainer.precision),
        "precision": precision,
        "machine": f"{platform.processor() or platform.machine()}, {threads} threads",
        "profile": profile_step(module, batches, cfg),
        "options": [],
    }
    result["epoch"] = epoch_costs(module, batches, cfg, med["package"] / len(batches), n_train, repeats)
    if options:
        result["options"] = measure_options(cfg, batches, repeats, threads)
    if paired:  # on a loaded machine: each option against fp32 in pairs, the fp32 control beside them
        result["paired_floor"] = paired_floor_ratios(cfg, batches, pairs=paired)
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(json.dumps(result, indent=2))
    return result


def epoch_costs(
    module: Any, batches: list[dict[str, Any]], cfg: DictConfig, step_s: float, n_train: int, repeats: int = 3
) -> dict[str, Any]:
    """What an epoch of the run config costs besides its steps: writing the Lightning checkpoint (the model, the
    optimiser state, the callbacks' state: what a run writes as `last.ckpt` and `best.ckpt`), median of
    ``repeats`` writes, against the epoch's training steps, at the run config's checkpoint interval."""
    import tempfile

    trainer = _trainer(cfg, _precision(cfg))
    loader = torch.utils.data.DataLoader(_Batches(batches[:1]), batch_size=None, shuffle=False)
    trainer.fit(module, train_dataloaders=loader)  # a trainer holding the module and its optimiser's state
    times, size = [], 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "last.ckpt"
        for _ in range(repeats):
            t0 = time.perf_counter()
            trainer.save_checkpoint(path)
            times.append(time.perf_counter() - t0)
            size = path.stat().st_size
    every = checkpoint_interval(cfg.tracking)
    write = statistics.median(times)
    return {
        "checkpoint_write_s": write, "checkpoint_mb": size / 1e6, "train_batches": n_train,
        "steps_s": n_train * step_s, "checkpoint_every_n_epochs": every, "checkpoint_s_per_epoch": write / every,
    }  # fmt: skip


def measure_options(
    cfg: DictConfig, batches: list[dict[str, Any]], repeats: int, threads: int
) -> list[dict[str, Any]]:
    """Each option alone: package step and floor, median of ``repeats``, alternating with the fp32 package
    step in the same pass so that each ratio is against a baseline measured under the same load."""
    base = _module(cfg)
    _package_epoch(base, batches[:2], cfg, "32-true")
    out = []
    for v in variants(threads):
        module = _module(cfg, v)
        precision = "bf16-mixed" if v.bf16 else "32-true"
        t_compile = time.perf_counter()
        if v.threads:
            torch.set_num_threads(v.threads)
        try:
            _package_epoch(module, batches[:2], cfg, precision)  # warm-up (and compilation)
            warm_s = time.perf_counter() - t_compile
            pkg, fp32, floor = [], [], []
            for _ in range(repeats):
                pkg.append(_package_epoch(module, batches, cfg, precision))
                floor.append(_floor_epoch(module, batches, v.bf16))
                if v.threads:
                    torch.set_num_threads(threads)
                fp32.append(_package_epoch(base, batches, cfg, "32-true"))
                if v.threads:
                    torch.set_num_threads(v.threads)
        finally:
            torch.set_num_threads(threads)
        print(f"[bench] {v.name}: x{statistics.median(f / p for f, p in zip(fp32, pkg, strict=True)):.2f} vs fp32 "
              f"(package {', '.join(f'{t:.2f}' for t in pkg)} s; fp32 {', '.join(f'{t:.2f}' for t in fp32)} s; "
              f"floor {', '.join(f'{t:.2f}' for t in floor)} s)", flush=True)  # fmt: skip
        out.append({
            "option": v.name, "package_s": pkg, "floor_s": floor, "fp32_package_s": fp32,
            "speedup_vs_fp32": statistics.median(f / p for f, p in zip(fp32, pkg, strict=True)),
            "step_over_floor": statistics.median(pkg) / statistics.median(floor), "warmup_s": warm_s,
        })  # fmt: skip
    return out


def paired_floor_ratios(
    cfg: DictConfig, batches: list[dict[str, Any]], pairs: int = 12
) -> dict[str, dict[str, float]]:
    """Each option's forward + backward on one batch against fp32's, in pairs (fp32, option, fp32, option, ...),
    so that load from other processes falls on both sides of every ratio; the median and the spread of the
    per-pair ratios (fp32 time / option time: > 1 is faster). An fp32-vs-fp32 pair is the noise control."""
    batch = batches[0]
    fp32 = _module(cfg)
    out: dict[str, dict[str, float]] = {}
    options = [Variant("fp32 (control)"), Variant("channels_last", channels_last=True)]
    if settings.native_bf16():
        options += [
            Variant("bf16 autocast", bf16=True),
            Variant("bf16 + channels_last", bf16=True, channels_last=True),
        ]
    for v in options:
        module = _module(cfg, v)
        _floor_epoch(module, [batch], v.bf16)
        _floor_epoch(fp32, [batch])
        ratios = []
        for _ in range(pairs):
            a = _floor_epoch(fp32, [batch])
            b = _floor_epoch(module, [batch], v.bf16)
            ratios.append(a / b)
        q = statistics.quantiles(ratios, n=4)
        out[v.name] = {"median": statistics.median(ratios), "q1": q[0], "q3": q[2], "pairs": pairs}
        print(f"[bench] paired floor, {v.name}: x{out[v.name]['median']:.2f} (quartiles {q[0]:.2f}-{q[2]:.2f}, "
              f"{pairs} pairs)", flush=True)  # fmt: skip
    return out


def loss_curve(
    cfg: DictConfig, variant: Variant, steps: int = 100, n_batches: int | None = None
) -> list[float]:
    """The training loss of the first ``steps`` optimiser steps of the package step with ``variant`` (same seed,
    same batches in the same order, cycling): what `tests/test_speed.py` compares between options."""
    dm = datamodule_from_config(cfg)
    dm.setup("fit")
    L.seed_everything(int(cfg.seed), verbose=False)
    batches = list(dm.train_dataloader())[: n_batches or None]
    module = _module(cfg, variant)
    losses: list[float] = []

    class Record(L.Callback):
        def on_train_batch_end(self, trainer: Any, pl_module: Any, outputs: Any, batch: Any, i: int) -> None:
            losses.append(float(outputs["loss"]))

    order = [batches[i % len(batches)] for i in range(steps)]
    loader = torch.utils.data.DataLoader(_Batches(order), batch_size=None, shuffle=False)
    trainer = _trainer(cfg, "bf16-mixed" if variant.bf16 else "32-true")
    trainer.callbacks.append(Record())
    L.seed_everything(int(cfg.seed), verbose=False)
    trainer.fit(module, train_dataloaders=loader)
    return losses


def meets_speedup_bound(result: dict[str, Any]) -> bool:
    """Whether a benchmark's package step is at least `SPEEDUP_BOUND` times as fast as the reference-style step."""
    return float(result["speedup"]) >= SPEEDUP_BOUND


def speedup_verdict(result: dict[str, Any]) -> str:
    held = "holds" if meets_speedup_bound(result) else "BELOW the bound"
    return f"must stay >= {SPEEDUP_BOUND}x: {held}"


def report(result: dict[str, Any]) -> str:
    med = {k: statistics.median(result[f"{k}_epoch_s"]) for k in ("package", "reference", "floor")}
    lines = [
        f"training step, {result['batches']} batches ({result['sequences_per_epoch']} sequences) at "
        f"{result['image_size_px']} px, batch {result['batch_size']}, {result['torch_threads']} CPU threads, "
        f"native bf16: {'yes' if result['native_bf16'] else 'no'} (median of {result['repeats']} passes, "
        "alternating; the machine may be shared: compare ratios, not times):",
        f"  distinct frames {result['distinct_frames_per_epoch']}, padded {result['padded_frames_per_epoch']}",
        f"  floor     {result['floor_sequences_per_s']:8.1f} sequences/s  {med['floor']:.2f} s  (forward + backward "
        "alone, tensors in memory)",
        f"  package   {result['package_sequences_per_s']:8.1f} sequences/s  {med['package']:.2f} s  = "
        f"{result['step_over_floor']:.2f}x the floor (both {result.get('precision', '32-true')}, the run "
        f"config's precision: {result.get('precision_setting', result.get('precision', '32-true'))})",
        f"  reference {result['reference_sequences_per_s']:8.1f} sequences/s  {med['reference']:.2f} s  (the "
        "official trainer's step, 32-true)",
        f"  speed-up over the reference-style step: {result['speedup']:.2f}x ({speedup_verdict(result)})",
    ]
    prof = result.get("profile")
    if prof:
        lines.append(
            f"  profile of the package step ({prof['wall_s']:.2f} s wall, {prof['ops_s']:.2f} s in torch ops; the "
            "rest is Python: Lightning's loop, hooks, metrics): top ops by self time"
        )
        lines += [f"    {t['self_s']:7.3f} s  {t['calls']:6d}x  {t['op']}" for t in prof["top"]]
    ep = result.get("epoch")
    if ep:
        lines.append(
            f"  per epoch at the run config's {ep['train_batches']} training batches: steps {ep['steps_s']:.2f} s; "
            f"a checkpoint ({ep['checkpoint_mb']:.0f} MB) takes {ep['checkpoint_write_s']:.2f} s to write, every "
            f"{ep['checkpoint_every_n_epochs']} epoch(s) (tracking.checkpoint_every_n_epochs): "
            f"{ep['checkpoint_s_per_epoch']:.2f} s per epoch"
        )
    if result.get("paired_floor"):
        lines.append(
            "  the floor of each option against fp32's, in pairs on one batch (fp32 time / option time, > 1 is "
            "faster; the fp32 control is the noise):"
        )
        for name, r in result["paired_floor"].items():
            lines.append(
                f"    {name:<26} x{r['median']:.2f} (quartiles {r['q1']:.2f}-{r['q3']:.2f}, {r['pairs']} pairs)"
            )
    if result.get("options"):
        lines.append(
            "  options, each alone (package step; speed-up against fp32 measured in the same passes):"
        )
        for o in result["options"]:
            lines.append(
                f"    {o['option']:<26} {statistics.median(o['package_s']):6.2f} s  x{o['speedup_vs_fp32']:.2f} vs fp32, "
                f"{o['step_over_floor']:.2f}x its floor  (warm-up {o['warmup_s']:.1f} s)"
            )
    return "\n".join(lines)
