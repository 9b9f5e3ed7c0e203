"""Epoch metrics as exact per-sample means (the official embodied trainer averages per-batch means, which
over-weights the last short batch; reference notes §7.7).

Names follow the paper and the official history keys:

- `loss`, `count_loss`, `motor_loss`: per-sample means of the training objective and its parts;
- `count_accuracy`: argmax == label over every padded step (official `count_accuracy`);
- `final_accuracy`: the prediction at the final padded step vs ball_count (official
  `final_count_accuracy`; Table 1's "final_val_count_accuracy");
- `true_final_accuracy`: the prediction at the last real frame (step = ball_count) vs ball_count
  (official `true_final_count_accuracy`);
- `acc_number_<n>`: final accuracy among sequences of n balls (Figure 2e, Figure 4c);
- `joint_mse`: next-step joint MSE (raw radians^2), and `joint_mse_x100` as printed in Table 1;
- `frame_accuracy` (single-image baseline): accuracy over every padded frame (official per-frame metric);
- `confusion`: rows = true ball count, columns = final prediction, classes 0..C-1.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


class CountingMetrics:
    """Accumulates one epoch of one stage (train or val)."""

    def __init__(self, num_classes: int, max_count: int) -> None:
        self.num_classes = int(num_classes)
        self.max_count = int(max_count)
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.sums: dict[str, float] = {}
        self.step_correct = 0
        self.step_total = 0
        self.frame_correct = 0
        self.frame_total = 0
        self.confusion = np.zeros((self.num_classes, self.num_classes), dtype=np.int64)
        self.true_final_correct = 0

    def update(
        self,
        *,
        ball_count: Tensor,
        final_pred: Tensor,
        true_final_pred: Tensor,
        losses: dict[str, Tensor],
        step_pred: Tensor | None = None,
        labels: Tensor | None = None,
        frame_pred: Tensor | None = None,
    ) -> None:
        """All tensors are per sample (`[B]`), `step_pred`/`labels`/`frame_pred` per padded step `[B, L]`.

        `losses` maps a name (`loss`, `count_loss`, `motor_loss`, ...) to its per-sample values; a
        `motor_loss` entry also gives `joint_mse` (the unweighted next-step MSE).
        """
        b = int(ball_count.shape[0])
        self.n += b
        for name, values in losses.items():
            self.sums[name] = self.sums.get(name, 0.0) + float(values.detach().double().sum())
        if step_pred is not None and labels is not None:
            self.step_correct += int((step_pred == labels).sum())
            self.step_total += int(labels.numel())
        if frame_pred is not None:
            self.frame_correct += int((frame_pred == ball_count.unsqueeze(1)).sum())
            self.frame_total += int(frame_pred.numel())
        truth = ball_count.detach().cpu().numpy()
        pred = final_pred.detach().cpu().numpy()
        np.add.at(self.confusion, (truth, np.clip(pred, 0, self.num_classes - 1)), 1)
        self.true_final_correct += int((true_final_pred == ball_count).sum())

    def compute(self) -> dict[str, float]:
        if self.n == 0:
            return {}
        out = {name: total / self.n for name, total in self.sums.items()}
        if "motor_loss" in out:
            out["joint_mse"] = out["motor_loss"]
            out["joint_mse_x100"] = 100.0 * out["motor_loss"]
        out["final_accuracy"] = float(np.trace(self.confusion)) / self.n
        out["true_final_accuracy"] = self.true_final_correct / self.n
        if self.step_total:
            out["count_accuracy"] = self.step_correct / self.step_total
        if self.frame_total:
            out["frame_accuracy"] = self.frame_correct / self.frame_total
        for number in range(1, self.max_count + 1):
            total = int(self.confusion[number].sum()) if number < self.num_classes else 0
            if total:
                out[f"acc_number_{number}"] = float(self.confusion[number, number]) / total
        return out


def true_final_steps(sequence_length: Tensor) -> Tensor:
    """Step of each sequence's last real frame (the official "true final": first step whose label reaches
    the maximum; with labels 0..N that is step N = sequence_length - 1)."""
    return sequence_length - 1


def gather_steps(values: Tensor, steps: Tensor) -> Tensor:
    """`values [B, L, ...]` at one step per sequence -> `[B, ...]`."""
    return values[torch.arange(values.shape[0], device=values.device), steps]
