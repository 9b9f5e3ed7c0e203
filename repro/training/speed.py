"""CPU speed options of the training step, each measured in `make bench` (docs/training.md, "Benchmark").

- bf16 autocast (`trainer.precision=bf16-mixed`, Lightning's CPU autocast) where the CPU has native bf16
  (AMX or AVX512-BF16, read from /proc/cpuinfo at run time: `repro.tracking.settings.native_bf16`, which a run's
  key holds too); `repro.tracking.settings.precision_for` gives fp32 elsewhere;
- channels_last: the visual encoder's weights and frames in NHWC (`to_channels_last`);
- torch.compile of the visual encoder (Inductor's C++ backend on the CPU; `compile_encoder`);
- thread layout: `torch.set_num_threads` per process (the grid's `threads_per_job` x `parallel`).
"""

from __future__ import annotations

from typing import Any

import torch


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
