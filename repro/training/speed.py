"""CPU speed options of the training step, each measured in `make bench` (docs/training.md, "Benchmark").

- bf16 autocast (`trainer.precision=bf16-mixed`, Lightning's CPU autocast) where the CPU has native bf16
  (AMX or AVX512-BF16, read from /proc/cpuinfo at run time: `native_bf16`); `precision_for` gives fp32 elsewhere;
- channels_last: the visual encoder's weights and frames in NHWC (`to_channels_last`);
- torch.compile of the visual encoder (Inductor's C++ backend on the CPU; `compile_encoder`);
- thread layout: `torch.set_num_threads` per process (the grid's `threads_per_job` x `parallel`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

BF16_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags (empty where /proc/cpuinfo cannot be read)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def native_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> bool:
    """True where the CPU computes bf16 natively (AMX tiles or AVX512-BF16)."""
    return bool(cpu_flags(cpuinfo) & set(BF16_FLAGS))


def precision_for(setting: str, accelerator: str = "cpu", cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """Lightning's precision for a setting: "auto-bf16" is bf16-mixed on a CPU with native bf16 and 32-true
    elsewhere (on a CPU without it, bf16 is emulated and slower); any other setting is returned as is."""
    if setting != "auto-bf16":
        return setting
    on_cpu = accelerator == "cpu" or (accelerator == "auto" and not torch.cuda.is_available())
    return "bf16-mixed" if on_cpu and native_bf16(cpuinfo) else "32-true"


def trainer_precision(trainer: Any) -> str:
    """Lightning's precision for a run config's `trainer` section (a mapping or DictConfig): `precision_for`
    of its `precision` on its `accelerator` (default cpu)."""
    return precision_for(str(trainer.get("precision", "32-true")), str(trainer.get("accelerator", "cpu")))


def to_channels_last(module: torch.nn.Module) -> torch.nn.Module:
    """The network's 4-d weights in NHWC; its encoder's input is converted on the way in."""
    net = module.net if hasattr(module, "net") else module
    encoder = net.visual_encoder
    encoder.to(memory_format=torch.channels_last)
    if not getattr(encoder, "_channels_last_hook", False):
        encoder.register_forward_pre_hook(
            lambda _m, args: (args[0].contiguous(memory_format=torch.channels_last), *args[1:])
        )
        encoder._channels_last_hook = True
    return module


def compile_encoder(module: torch.nn.Module, **kwargs: Any) -> torch.nn.Module:
    """torch.compile of the visual encoder's forward (dynamic shapes: the number of distinct frames varies per
    batch). The parameters and the state dict keep their names, so checkpoints are unchanged."""
    net = module.net if hasattr(module, "net") else module
    encoder = net.visual_encoder
    encoder.forward = torch.compile(encoder.forward, dynamic=True, **kwargs)
    return module


def apply_options(module: torch.nn.Module, trainer_cfg: Any) -> torch.nn.Module:
    """The config's speed options (`trainer.channels_last`, `trainer.compile`) applied to a module with a
    visual encoder; modules without one (the embodied model with `visual_stream=false`) are returned as they are."""
    net = module.net if hasattr(module, "net") else module
    if getattr(net, "visual_encoder", None) is None:
        return module
    if bool(trainer_cfg.get("channels_last", False)):
        to_channels_last(module)
    if bool(trainer_cfg.get("compile", False)):
        compile_encoder(module)
    return module
