"""Vision-only baselines (paper Supplementary, "Baseline models"; docs/official_code.md §4).

Both use the same AlexNet encoder as the embodied model and the head Linear(256, 128)-ReLU-Dropout-Linear(128, C).
The encoder runs once per distinct frame of the batch.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor, nn

from repro.models.encoders import VisualEncoder

Pooling = Literal["mean", "max", "last"]
PoolOver = Literal["padded", "real"]


def classifier_head(in_dim: int, num_classes: int, dropout: float) -> nn.Sequential:
    """Paper eq. for y_hat: W2 ReLU(W1 v + b1) + b2, with the official Dropout(0.1) after the ReLU."""
    return nn.Sequential(nn.Linear(in_dim, 128), nn.ReLU(), nn.Dropout(dropout), nn.Linear(128, num_classes))


class SingleImageClassifier(nn.Module):
    """V1/V3: count from one image. ``forward(frames [F, 3, S, S]) -> logits [F, C]``, one row per frame;
    which frames are trained and scored is decided by ``losses.single_image_losses``."""

    def __init__(
        self,
        num_classes: int = 11,
        mlp_dropout: float = 0.1,
    ) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.visual_encoder = VisualEncoder()
        self.head = classifier_head(VisualEncoder.out_dim, num_classes, mlp_dropout)

    def forward(self, frames: Tensor) -> Tensor:
        return self.head(self.visual_encoder(frames))


def pool_steps(
    step_features: Tensor, sequence_length: Tensor, pooling: Pooling, pool_over: PoolOver
) -> Tensor:
    """Pool ``[B, L, D]`` per-step features over time -> ``[B, D]``.

    ``pool_over="padded"`` pools the L padded steps (official: the last frame counts L - N times in the mean);
    ``"real"`` pools only the first ``sequence_length`` steps (paper: v_bar = 1/T sum_t v_t over real frames).
    ``max`` is the same either way (padding repeats a real frame); ``last`` is step L-1 (padded) or
    step ``sequence_length - 1`` (real), the same frame.
    """
    batch, steps, _ = step_features.shape
    if pool_over == "padded":
        mask = None
    elif pool_over == "real":
        mask = torch.arange(steps, device=step_features.device)[None, :] < sequence_length[:, None]  # [B, L]
    else:
        raise ValueError(f"pool_over must be 'padded' or 'real', got {pool_over!r}")

    if pooling == "mean":
        if mask is None:
            return step_features.mean(dim=1)
        weights = mask.to(step_features.dtype)[..., None]
        return (step_features * weights).sum(dim=1) / weights.sum(dim=1)
    if pooling == "max":
        if mask is None:
            return step_features.amax(dim=1)
        return step_features.masked_fill(~mask[..., None], float("-inf")).amax(dim=1)
    if pooling == "last":
        if mask is None:
            return step_features[:, -1]
        return step_features[torch.arange(batch, device=step_features.device), sequence_length - 1]
    raise ValueError(f"pooling must be 'mean', 'max' or 'last', got {pooling!r}")


class SequencePoolingClassifier(nn.Module):
    """V2/V4: encoder on every frame, features pooled over time, same head.

    ``forward(frames [F, 3, S, S], frame_index [B, L], sequence_length [B]) -> logits [B, C]``.
    """

    def __init__(
        self,
        num_classes: int = 11,
        pooling: Pooling = "mean",
        pool_over: PoolOver = "padded",
        mlp_dropout: float = 0.1,
    ) -> None:
        super().__init__()
        if pooling not in ("mean", "max", "last"):
            raise ValueError(f"pooling must be 'mean', 'max' or 'last', got {pooling!r}")
        if pool_over not in ("padded", "real"):
            raise ValueError(f"pool_over must be 'padded' or 'real', got {pool_over!r}")
        self.num_classes = num_classes
        self.pooling: Pooling = pooling
        self.pool_over: PoolOver = pool_over
        self.visual_encoder = VisualEncoder()
        self.head = classifier_head(VisualEncoder.out_dim, num_classes, mlp_dropout)

    def forward_features(
        self, visual_features: Tensor, frame_index: Tensor, sequence_length: Tensor
    ) -> Tensor:
        """Everything after the encoder: ``visual_features [F, 256]`` -> logits ``[B, C]``."""
        pooled = pool_steps(visual_features[frame_index], sequence_length, self.pooling, self.pool_over)
        return self.head(pooled)

    def forward(self, frames: Tensor, frame_index: Tensor, sequence_length: Tensor) -> Tensor:
        return self.forward_features(self.visual_encoder(frames), frame_index, sequence_length)
