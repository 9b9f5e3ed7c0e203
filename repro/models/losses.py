"""Per-sample losses for the three models (paper Methods "Training"; docs/official_code.md §5).

Every function returns per-sample vectors (reduction left to the caller), so that batch and epoch values can
be exact per-sample means. Since every sequence has the same padded length L, the mean of the per-sequence
values over a batch equals the official batch mean over B*L steps (or B*L frames).
"""

from __future__ import annotations

from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor

from repro.models.embodied import EmbodiedOutput

CountLossSteps = Literal["all", "final"]
FramesMode = Literal["final", "all_padded", "all_real"]


def embodied_losses(
    out: EmbodiedOutput,
    batch: dict[str, Tensor],
    joint_loss_weight: float = 0.3,
    count_loss_steps: CountLossSteps = "all",
) -> dict[str, Tensor]:
    """``count_loss``, ``motor_loss`` and ``loss = count_loss + w * motor_loss``, each ``[B]``.

    count_loss: ``"all"`` = CE at every padded step vs the per-step labels, averaged over the L steps
    (official trainer); ``"final"`` = CE at the final padded step only (paper eq. for L_count).
    motor_loss: MSE of ``joint_pred[:, :-1]`` vs ``joints[:, 1:]`` (next-step prediction), averaged over the
    (L-1)*J elements, padded steps included (official; the paper writes it per step over T). A network without
    a joint head (``joint_pred`` None) gives no ``motor_loss``, and its ``joint_loss_weight`` must be 0.
    """
    logits, labels = out.count_logits, batch["labels"]
    if count_loss_steps == "all":
        per_step = F.cross_entropy(logits.flatten(0, 1), labels.flatten(), reduction="none")
        count_loss = per_step.view(labels.shape).mean(dim=1)
    elif count_loss_steps == "final":
        count_loss = F.cross_entropy(logits[:, -1], labels[:, -1], reduction="none")
    else:
        raise ValueError(f"count_loss_steps must be 'all' or 'final', got {count_loss_steps!r}")

    if out.joint_pred is None:  # no joint head (E0-count, E0-frames): the count loss alone, no motor_loss
        if joint_loss_weight != 0:
            raise ValueError(
                f"model.joint_loss_weight: the network has no joint head, so it must be 0, not {joint_loss_weight}"
            )
        return {"count_loss": count_loss, "loss": count_loss}
    joints = batch["joints"].to(out.joint_pred.dtype)
    motor_loss = (out.joint_pred[:, :-1] - joints[:, 1:]).square().mean(dim=(1, 2))
    return {
        "count_loss": count_loss,
        "motor_loss": motor_loss,
        "loss": count_loss + joint_loss_weight * motor_loss,
    }


def final_frame_index(batch: dict[str, Tensor]) -> Tensor:
    """``[B]`` index into ``frames`` of each sequence's last real frame (step ``sequence_length - 1``)."""
    frame_index, length = batch["frame_index"], batch["sequence_length"]
    return frame_index[torch.arange(frame_index.shape[0], device=frame_index.device), length - 1]


def single_image_losses(
    logits: Tensor, batch: dict[str, Tensor], frames_mode: FramesMode = "final"
) -> dict[str, Tensor]:
    """Losses of ``SingleImageClassifier`` from its per-distinct-frame ``logits [F, C]``; label = ball_count.

    Returns
      ``loss [B]``: ``"final"`` = CE of each sequence's final real frame (paper: "the final image");
        ``"all_padded"`` = mean over the L padded steps of the per-frame CE (official: every padded frame is a
        sample, so the last frame counts L-N times); the batch mean of this equals the official CE over B*L
        frames, without running the encoder on duplicates;
        ``"all_real"`` = mean over the sequence's real frames (the earlier pipeline's V0: every real frame is a
        sample; its frame-weighted batch loss is the mean of ``distinct_loss``).
      ``distinct_loss [F]``: CE of each distinct frame; ``real_steps [B, L]``: 1 at real steps, 0 at padded ones.
      ``frame_loss [B, L]``: CE of each padded step's frame.
      ``final_logits [B, C]``, ``final_pred [B]``: "the" prediction per sequence (final real frame).
      ``frame_pred [B, L]``: prediction per padded step (official per-frame accuracy = mean of
        ``frame_pred == ball_count[:, None]``).
    """
    frame_index, ball_count = batch["frame_index"], batch["ball_count"]
    if frames_mode not in ("final", "all_padded", "all_real"):
        raise ValueError(f"frames_mode must be 'final', 'all_padded' or 'all_real', got {frames_mode!r}")
    # Each distinct frame belongs to one sequence, so it has one label: CE once per frame, then gather.
    # A frame no step refers to (none in DataModule batches) gets ignore_index, i.e. loss 0.
    frame_label = torch.full((logits.shape[0],), -100, dtype=ball_count.dtype, device=ball_count.device)
    frame_label[frame_index.flatten()] = ball_count.repeat_interleave(frame_index.shape[1])
    distinct_loss = F.cross_entropy(logits, frame_label, reduction="none")  # [F]
    frame_loss = distinct_loss[frame_index]  # [B, L]

    final = final_frame_index(batch)
    final_logits = logits[final]
    real = _real_steps(batch)  # [B, L]
    if frames_mode == "final":
        loss = distinct_loss[final]
    elif frames_mode == "all_padded":
        loss = frame_loss.mean(dim=1)
    else:
        loss = (frame_loss * real).sum(dim=1) / real.sum(dim=1)
    return {
        "loss": loss,
        "distinct_loss": distinct_loss,
        "frame_loss": frame_loss,
        "real_steps": real,
        "final_logits": final_logits,
        "final_pred": final_logits.argmax(dim=-1),
        "frame_pred": logits.argmax(dim=-1)[frame_index],
    }


def _real_steps(batch: dict[str, Tensor]) -> Tensor:
    """``[B, L]`` float mask of each sequence's real (unpadded) steps."""
    steps = torch.arange(batch["frame_index"].shape[1], device=batch["frame_index"].device)
    return (steps[None, :] < batch["sequence_length"][:, None]).float()


def sequence_pooling_losses(logits: Tensor, batch: dict[str, Tensor]) -> Tensor:
    """Per-sequence CE ``[B]`` of ``SequencePoolingClassifier`` logits ``[B, C]`` vs ``ball_count``."""
    return F.cross_entropy(logits, batch["ball_count"], reduction="none")
