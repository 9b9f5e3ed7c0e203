"""Exported network weights: `best.pt` / `last.pt` artifacts that the figure stage loads.

Each file is a plain dict of tensors and primitive values, loaded with `torch.load(weights_only=True)`:
`{"kind", "model", "max_count", "joint_dim", "epoch", "state_dict"}` where `state_dict` is the network's
(`EmbodiedCountingModel`, `SingleImageClassifier` or `SequencePoolingClassifier`), and for an embodied run
whose joints are standardised (`model.motor_input` zscore | change) `motor_shift` and `motor_scale`, the
statistics the module applies to the joints before the network sees them.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import torch
from torch import nn

from repro.diskfull import writing


def export_from_checkpoint(ckpt_path: Path, out_path: Path, kind: str) -> dict[str, Any]:
    """Strip a Lightning checkpoint down to the network weights and what rebuilds the network."""
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    hp = ckpt["hyper_parameters"]
    state = {k.removeprefix("net."): v for k, v in ckpt["state_dict"].items() if k.startswith("net.")}
    payload = {
        "kind": kind,
        "model": dict(hp["model"]),
        "max_count": int(hp.get("max_count", 10)),
        "joint_dim": int(hp.get("joint_dim", 2)),
        "epoch": int(ckpt["epoch"]) + 1,
        "state_dict": state,
    }
    for name in ("motor_shift", "motor_scale"):  # EmbodiedModule's buffers, outside the network
        if name in ckpt["state_dict"] and hp["model"].get("motor_input", "raw") != "raw":
            payload[name] = ckpt["state_dict"][name]
    buffer = (
        io.BytesIO()
    )  # serialised first: a full disk is then an OSError of the write, not torch's RuntimeError
    torch.save(payload, buffer)
    with writing(out_path, out_path):
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_bytes(buffer.getvalue())
    return payload


def load_network(path: str | Path) -> tuple[nn.Module, dict[str, Any]]:
    """Rebuild the network of an exported weights file; returns (network in eval mode, payload). The network
    is built from its config (`repro.training.modules.build_network`, which reads no weight files) and gets the
    file's weights."""
    from repro.training.modules import build_network

    payload = torch.load(Path(path), map_location="cpu", weights_only=True)
    model_cfg = {"kind": payload["kind"], **dict(payload["model"])}
    net = build_network(model_cfg, int(payload["max_count"]) + 1, int(payload["joint_dim"]))
    net.load_state_dict(payload["state_dict"], strict=True)
    return net.eval(), payload
