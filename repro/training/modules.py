"""LightningModules: the embodied model and the two vision-only baselines, with their losses and metrics.

Optimisation follows the paper and the official trainer (Methods "Training"; docs/official_code.md §5): Adam, lr 1e-4,
weight decay 1e-5 (L2 inside Adam, not AdamW), a learning-rate schedule stepped once per epoch (`scheduler:`,
conf/scheduler/: constant by default, the official trainer's cosine annealing as an option), gradient clipping at norm 1.0 (set on the Trainer), batch 32.

Each validation epoch the module keeps what the figure stage needs (`capture`): both LSTM layers' hidden
states at every step, final predictions, and the visual-encoder features of every distinct frame; the
`HiddenStateCapture` callback decides which epochs are written to MLflow.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.utils import instantiate
from torch import Tensor, nn

from repro.kinds import KINDS, MODEL_KINDS
from repro.models import (
    embodied_losses,
    final_frame_index,
    load_imagenet_weights,
    refused_setting,
    sequence_pooling_losses,
    single_image_losses,
)
from repro.training.metrics import CountingMetrics, gather_steps, true_final_steps

MOTOR_INPUTS = ("raw", "zscore", "change")
ZERO_INPUTS = ("none", "joints", "all")  # `model.zero_inputs`: what the embodied model is given as zeros


class CountingModule(L.LightningModule):
    """Shared optimisation, metrics and capture. Subclasses implement `forward_batch`."""

    def __init__(
        self,
        model: dict[str, Any],
        optim: dict[str, Any],
        scheduler: dict[str, Any] | None,
        max_count: int,
        joint_dim: int,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.model_cfg = dict(model)
        self.optim_cfg = dict(optim)
        self.scheduler_cfg = dict(scheduler) if scheduler else None
        self.max_count = int(max_count)
        self.num_classes = self.max_count + 1  # counts 0..max_count (per-step labels start at 0)
        self.net = build_network(self.model_cfg, self.num_classes, joint_dim)
        if self.model_cfg.get(
            "pretrained"
        ):  # E7-E12, V3, V4: torchvision's `weights=` style, outside the model
            load_imagenet_weights(self.net, self.model_cfg.get("weights_path"))
        self.metrics = {s: CountingMetrics(self.num_classes, self.max_count) for s in ("train", "val")}
        self.epoch_metrics: dict[str, float] = {}
        self.capture: dict[str, list[np.ndarray]] = {}

    # --- to implement ------------------------------------------------------------------------------
    def forward_batch(self, batch: dict[str, Any], stage: str) -> Tensor:
        """Loss (scalar) of a batch; updates `self.metrics[stage]` and, in validation, `self.capture`."""
        raise NotImplementedError

    # --- Lightning hooks ---------------------------------------------------------------------------
    def training_step(self, batch: dict[str, Any], batch_idx: int) -> Tensor:
        return self.forward_batch(batch, "train")

    def validation_step(self, batch: dict[str, Any], batch_idx: int) -> None:
        self.forward_batch(batch, "val")

    def on_train_epoch_start(self) -> None:
        self.metrics["train"].reset()

    def on_validation_epoch_start(self) -> None:
        self.metrics["val"].reset()
        self.capture = {}

    def on_validation_epoch_end(self) -> None:
        if self.trainer.sanity_checking:
            return
        metrics = {f"val/{k}": v for k, v in self.metrics["val"].compute().items()}
        metrics.update({f"train/{k}": v for k, v in self.metrics["train"].compute().items()})
        metrics["lr"] = float(self.trainer.optimizers[0].param_groups[0]["lr"])
        self.epoch_metrics = metrics
        self.log("val/loss", metrics["val/loss"], prog_bar=True, logger=False)
        self.log("val/final_accuracy", metrics["val/final_accuracy"], prog_bar=True, logger=False)

    def configure_optimizers(self) -> dict[str, Any]:
        # `optim`: `_target_: torch.optim.Adam` with its arguments (conf/train.yaml); `scheduler`: a
        # `torch.optim.lr_scheduler` class with its arguments (conf/scheduler/), stepped once per epoch.
        opt = instantiate(self.optim_cfg, params=self.parameters(), _convert_="all")
        if self.scheduler_cfg is None:
            return {"optimizer": opt}
        sched = instantiate(self.scheduler_cfg, optimizer=opt, _convert_="all")
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "epoch"}}

    # --- helpers -----------------------------------------------------------------------------------
    def _keep(self, **arrays: Tensor) -> None:
        for name, value in arrays.items():
            self.capture.setdefault(name, []).append(value.detach().cpu().numpy())

    def _keep_batch(
        self,
        batch: dict[str, Any],
        final_pred: Tensor,
        visual_features: Tensor,
        frames_used: Tensor | None = None,
        **extra: Tensor,
    ) -> None:
        """Keep one validation batch: per sequence (ids, counts, predictions, `extra` such as hidden states)
        and per distinct frame (visual features with their sequence's ball count and their step label)."""
        offset = sum(len(x) for x in self.capture.get("sample_id", []))
        lengths = batch["sequence_length"]
        owner = torch.repeat_interleave(torch.arange(lengths.shape[0], device=lengths.device), lengths)
        step = torch.cat([torch.arange(int(n), device=lengths.device) for n in lengths])
        if frames_used is not None:
            owner, step = owner[frames_used], step[frames_used]
        self._keep(
            ball_count=batch["ball_count"],
            sequence_length=batch["sequence_length"],
            final_pred=final_pred,
            visual_features=visual_features.half(),
            visual_ball_count=batch["ball_count"][owner],
            visual_step=step,
            visual_sequence=owner + offset,
            **extra,
        )
        self.capture.setdefault("sample_id", []).append(np.array(batch["sample_id"]))


class EmbodiedModule(CountingModule):
    """Embodied model: count CE (every step, or the final step) + lambda * next-step joint MSE.

    `model.motor_input` is the form the joints enter in, as input and as the next-step target alike: ``raw``
    (the angles, official), ``zscore`` (each joint standardised with the training split's mean and standard
    deviation over its real frames: the authors' earlier pipeline) or ``change`` (the step-to-step difference,
    0 at step 0, divided by the training split's standard deviation of those differences). The statistics are
    taken from the DataModule when training starts, kept in the module's `motor_shift` and `motor_scale`
    buffers (so in every checkpoint and resumed run) and logged once as `motor/<stat>_<joint>` metrics.

    `model.zero_inputs` gives the model zeros instead of its joints (``joints``: a frames-only model, whose
    next-step target is then zero too) or instead of its joints and frames (``all``: a clock-only network of the
    same architecture, which can learn only the step number and the training prior: the null of the claims). A
    network that feeds its own joint predictions back in (E0) refuses it: its frames-only model is row E0-frames
    (`repro.overrides.refused_setting`). A network without a joint head (E0-count, E0-frames) gives no
    `motor_loss` and no joint MSE, and takes `model.joint_loss_weight` 0 only."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.motor_input = str(self.model_cfg.get("motor_input", "raw"))
        if self.motor_input not in MOTOR_INPUTS:
            raise ValueError(
                f"model.motor_input: must be one of {', '.join(MOTOR_INPUTS)}, not {self.motor_input!r}"
            )
        joint_dim = int(kwargs["joint_dim"])
        self.register_buffer("motor_shift", torch.zeros(joint_dim))
        self.register_buffer("motor_scale", torch.ones(joint_dim))
        self.register_buffer("motor_fitted", torch.tensor(self.motor_input == "raw"))
        self.zero_inputs = str(self.model_cfg.get("zero_inputs", "none"))
        if self.zero_inputs not in ZERO_INPUTS:
            raise ValueError(
                f"model.zero_inputs: must be one of {', '.join(ZERO_INPUTS)}, not {self.zero_inputs!r}"
            )
        refused = refused_setting(
            type(self.net), self.zero_inputs, float(self.model_cfg.get("joint_loss_weight", 0.0))
        )
        if refused is not None:  # E0 with zeroed joints; a lambda for a network without a joint head
            raise ValueError(": ".join(refused))

    def on_fit_start(self) -> None:
        if bool(self.motor_fitted):
            return
        datamodule = getattr(self.trainer, "datamodule", None)
        if datamodule is None or not hasattr(datamodule, "joint_statistics"):
            raise ValueError(
                f"model.motor_input={self.motor_input} needs a DataModule with joint_statistics()"
            )
        stats = datamodule.joint_statistics()
        if self.motor_input == "zscore":
            shift, scale = stats["mean"], stats["std"]
        else:
            shift, scale = np.zeros_like(stats["change_std"]), stats["change_std"]
        self.motor_shift.copy_(torch.as_tensor(shift, dtype=self.motor_shift.dtype))
        self.motor_scale.copy_(torch.as_tensor(np.maximum(scale, 1e-8), dtype=self.motor_scale.dtype))
        self.motor_fitted.fill_(True)

    def motor_features(self, joints: Tensor) -> Tensor:
        """``joints [B, L, J]`` in the form `model.motor_input` names (the class docstring)."""
        if self.motor_input == "raw":
            return joints
        if self.motor_input == "change":
            joints = torch.cat([joints[:, :1], joints], dim=1).diff(dim=1)
        return (joints - self.motor_shift.to(joints.dtype)) / self.motor_scale.to(joints.dtype)

    def on_train_epoch_start(self) -> None:
        super().on_train_epoch_start()
        if hasattr(self.net, "set_epoch"):  # E0's teacher-forcing schedule follows the epoch
            self.net.set_epoch(self.current_epoch)

    def on_validation_epoch_end(self) -> None:
        super().on_validation_epoch_end()
        if self.motor_input != "raw" and not self.trainer.sanity_checking and self.current_epoch == 0:
            for j, (shift, scale) in enumerate(
                zip(self.motor_shift.tolist(), self.motor_scale.tolist(), strict=True)
            ):
                self.epoch_metrics[f"motor/shift_{j}"] = shift
                self.epoch_metrics[f"motor/scale_{j}"] = scale

    def _forward_net(self, batch: dict[str, Any]) -> Any:
        """The network on the batch. A clock-only model (``zero_inputs=all``) sees one constant frame: the
        encoder, which has no dropout and no batch statistics, maps every frame of the batch to the same feature,
        so it encodes one and shares it (the gradient of the shared feature is the sum over its uses, as for F
        identical encodings). At 224 px this is what keeps the clock from paying for frames it cannot see."""
        frames, frame_index, joints = batch["frames"], batch["frame_index"], batch["joints"]
        encoder = getattr(self.net, "visual_encoder", None)
        if self.zero_inputs == "all" and encoder is not None and hasattr(self.net, "forward_features"):
            feature = encoder(frames[:1])  # [1, 256]: the one constant frame
            return self.net.forward_features(feature.expand(frames.shape[0], -1), frame_index, joints)
        return self.net(frames, frame_index, joints)

    def forward_batch(self, batch: dict[str, Any], stage: str) -> Tensor:
        if self.motor_input != "raw":
            batch = {**batch, "joints": self.motor_features(batch["joints"])}
        if (
            self.zero_inputs != "none"
        ):  # E3-frames (joints) and the clock-only E3-clock (all): constant inputs
            batch = {**batch, "joints": torch.zeros_like(batch["joints"])}
            if self.zero_inputs == "all":
                batch["frames"] = torch.zeros_like(batch["frames"])
        out = self._forward_net(batch)
        losses = embodied_losses(
            out,
            batch,
            joint_loss_weight=float(self.model_cfg["joint_loss_weight"]),
            count_loss_steps=self.model_cfg["count_loss_steps"],
        )
        step_pred = out.count_logits.argmax(-1)
        final_pred = step_pred[:, -1]
        self.metrics[stage].update(
            ball_count=batch["ball_count"],
            final_pred=final_pred,
            true_final_pred=gather_steps(step_pred, true_final_steps(batch["sequence_length"])),
            losses={**losses, **gate_means(out.gate_weights, batch["sequence_length"])},
            step_pred=step_pred,
            labels=batch["labels"],
        )
        if stage == "val":
            # Without the visual stream no frame was encoded: no frame's features (empty visual_* arrays).
            used = None if self.net.visual_stream else batch["frame_index"].new_zeros(0)
            self._keep_batch(
                batch,
                final_pred,
                out.visual_features,
                used,
                step_pred=step_pred,
                **{f"hidden_layer{i + 1}": h.half() for i, h in enumerate(out.hidden_states)},
            )
        return losses["loss"].mean()


def gate_means(gate_weights: Tensor | None, sequence_length: Tensor) -> dict[str, Tensor]:
    """Per sequence, the modality gate's mean weight of each stream over the real (unpadded) steps, logged as
    `gate_visual` and `gate_motor` (they sum to 1); nothing without the gate. The official trainer's gate can
    shut a stream (docs/findings.md "The recipe"): these show whether it did."""
    if gate_weights is None:
        return {}
    steps = torch.arange(gate_weights.shape[1], device=gate_weights.device)
    real = (steps[None, :] < sequence_length[:, None].to(gate_weights.device)).to(gate_weights.dtype)
    mean = (gate_weights * real[..., None]).sum(1) / real.sum(1, keepdim=True)  # [B, 2]
    return {"gate_visual": mean[:, 0].float(), "gate_motor": mean[:, 1].float()}


class SingleImageModule(CountingModule):
    """V1/V3. `frames_mode="final"` (paper): each sequence's final frame; `"all_padded"` (official): every
    padded frame is a sample with label ball_count; `"all_real"` (V0, the earlier pipeline): every real frame is
    a sample with label ball_count, the loss a mean over frames and `frame_accuracy` over real frames."""

    def forward_batch(self, batch: dict[str, Any], stage: str) -> Tensor:
        mode = self.model_cfg["frames_mode"]
        if mode == "final":
            # Only the final frames are used: encode just those (B images instead of F).
            final = final_frame_index(batch)
            feats = self.net.visual_encoder(batch["frames"][final])
            logits = self.net.head(feats)
            loss = nn.functional.cross_entropy(logits, batch["ball_count"], reduction="none")
            pred, frame_pred, used = logits.argmax(-1), None, final
        else:
            feats = self.net.visual_encoder(batch["frames"])
            res = single_image_losses(self.net.head(feats), batch, frames_mode=mode)
            loss, pred, frame_pred, used = res["loss"], res["final_pred"], res["frame_pred"], None
        weight = None
        if mode == "all_real":  # per frame: every real frame weighs one, as a sample of its own
            loss, weight = res["distinct_loss"], res["real_steps"]
        self.metrics[stage].update(
            ball_count=batch["ball_count"],
            final_pred=pred,
            true_final_pred=pred,
            losses={"loss": loss},
            frame_pred=frame_pred,
            frame_weight=weight,
        )
        if stage == "val":
            # every padded frame's prediction too, when there is one: the per-sequence score of the official
            # per-frame accuracy (repro.readings.sequence_scores)
            extra = {} if frame_pred is None else {"frame_pred": frame_pred}
            self._keep_batch(batch, pred, feats, used, **extra)
        return loss.mean()


class SequencePoolingModule(CountingModule):
    """V2/V4: encoder on every frame, features pooled over the sequence (mean by default), same head."""

    def forward_batch(self, batch: dict[str, Any], stage: str) -> Tensor:
        feats = self.net.visual_encoder(batch["frames"])
        logits = self.net.forward_features(feats, batch["frame_index"], batch["sequence_length"])
        loss = sequence_pooling_losses(logits, batch)
        pred = logits.argmax(-1)
        self.metrics[stage].update(
            ball_count=batch["ball_count"], final_pred=pred, true_final_pred=pred, losses={"loss": loss}
        )
        if stage == "val":
            self._keep_batch(batch, pred, feats)
        return loss.mean()


# Model settings that belong to the LightningModule (losses, frame choice, weight loading), not the network.
MODULE_SETTINGS = (
    "kind",
    "pretrained",
    "weights_path",
    "joint_loss_weight",
    "count_loss_steps",
    "frames_mode",
    "motor_input",
    "zero_inputs",
)
NETWORKS = {  # the network of each kind, for exported weights written before `model._target_` existed
    **{name: k.network for name, k in KINDS.items()},  # repro/kinds.py
}


def build_network(model: dict[str, Any], num_classes: int, joint_dim: int) -> nn.Module:
    """The network of a `model:` config: `hydra.utils.instantiate` of its `_target_` with the network's
    hyperparameters (every key but `MODULE_SETTINGS`), randomly initialised; no file is read."""
    if model.get("kind") not in NETWORKS:
        raise ValueError(f"unknown model kind {model.get('kind')!r}; choose one of {MODEL_KINDS}")
    target = model.get("_target_") or NETWORKS[model["kind"]]
    args = {k: v for k, v in model.items() if k not in MODULE_SETTINGS and not k.startswith("_")}
    if model["kind"] == "embodied":
        args["joint_dim"] = joint_dim
    return instantiate({"_target_": target, **args}, num_classes=num_classes, _convert_="all")


def build_module(kind: str, **kwargs: Any) -> CountingModule:
    classes = {
        "embodied": EmbodiedModule,
        "single_image": SingleImageModule,
        "sequence_pooling": SequencePoolingModule,
    }
    if kind not in classes:
        raise ValueError(f"unknown model kind {kind!r}; choose one of {MODEL_KINDS}")
    return classes[kind](**kwargs)
