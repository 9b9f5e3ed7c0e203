"""Epoch metrics as exact per-sample means (the official embodied trainer averages per-batch means, which
over-weights the last short batch; docs/official_code.md §7.7).

Names follow the paper and the official history keys:

- `loss`, `count_loss`, `motor_loss`: per-sample means of the training objective and its parts;
- `count_accuracy`: argmax == label over every padded step (official `count_accuracy`);
- `final_accuracy`: the prediction at the final padded step vs ball_count (official
  `final_count_accuracy`; Table 1's "final_val_count_accuracy");
- `true_final_accuracy`: the prediction at the last real frame (step = ball_count) vs ball_count
  (official `true_final_count_accuracy`);
- `true_final_accuracy_5up`: the same on the sequences of `repro.readings.MANY_BALLS` (5) balls and up only, the
  reading whose step-only floor is 0 % (absent from an epoch without such a sequence);
- `acc_number_<n>`: final accuracy among sequences of n balls (Figure 2e, Figure 4c);
- `joint_mse`: next-step joint MSE (raw radians^2), and `joint_mse_x100` as printed in Table 1;
- `frame_accuracy` (single-image baseline): accuracy over every padded frame (official per-frame metric);
- `confusion`: rows = true ball count, columns = final prediction, classes 0..C-1.

The sums are torchmetrics metrics (`MeanMetric` in float64 for the per-sample and per-step means,
`MulticlassConfusionMatrix` for the final predictions); tests/test_metrics.py checks them against a
hand-written reference, number for number.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torchmetrics import MeanMetric
from torchmetrics.classification import MulticlassConfusionMatrix

from repro.readings import MANY_BALLS


def _mean() -> MeanMetric:
    metric = MeanMetric(nan_strategy="disable")  # a NaN loss must show as NaN, not be dropped
    metric.set_dtype(torch.float64)
    return metric


def _cpu(t: Tensor) -> Tensor:
    return t.detach().cpu()


class CountingMetrics:
    """Accumulates one epoch of one stage (train or val)."""

    def __init__(self, num_classes: int, max_count: int) -> None:
        self.num_classes = int(num_classes)
        self.max_count = int(max_count)
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._losses: dict[str, MeanMetric] = {}
        self._step, self._frame, self._true_final = _mean(), _mean(), _mean()
        self._true_final_many = _mean()
        self._confusion = MulticlassConfusionMatrix(self.num_classes, validate_args=False)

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
        frame_weight: Tensor | None = None,
    ) -> None:
        """All tensors are per sample (`[B]`), `step_pred`/`labels`/`frame_pred` per padded step `[B, L]`;
        `frame_weight` `[B, L]` weighs each step's frame in `frame_accuracy` (e.g. 0 at padded steps).

        `losses` maps a name (`loss`, `count_loss`, `motor_loss`, ..., and the gate's `gate_visual`,
        `gate_motor`) to its per-sample values, each averaged over the epoch; a `motor_loss` entry also gives
        `joint_mse` (the unweighted next-step MSE).
        """
        truth = _cpu(ball_count)
        self.n += int(truth.shape[0])
        for name, values in losses.items():
            self._losses.setdefault(name, _mean()).update(_cpu(values).double())
        if step_pred is not None and labels is not None:
            self._step.update((_cpu(step_pred) == _cpu(labels)).double())
        if frame_pred is not None:
            correct = (_cpu(frame_pred) == truth.unsqueeze(1)).double()
            weight = 1.0 if frame_weight is None else _cpu(frame_weight).double()
            self._frame.update(correct, weight)
        self._confusion.update(_cpu(final_pred).clamp(0, self.num_classes - 1), truth)
        right = (_cpu(true_final_pred) == truth).double()
        self._true_final.update(right)
        many = truth >= MANY_BALLS
        if bool(many.any()):
            self._true_final_many.update(right[many])

    @property
    def confusion(self) -> np.ndarray:
        """Rows = true ball count, columns = final prediction (int64 counts)."""
        if self.n == 0:
            return np.zeros((self.num_classes, self.num_classes), dtype=np.int64)
        return self._confusion.compute().numpy().astype(np.int64)

    def compute(self) -> dict[str, float]:
        if self.n == 0:
            return {}
        out = {name: float(metric.compute()) for name, metric in self._losses.items()}
        if "motor_loss" in out:
            out["joint_mse"] = out["motor_loss"]
            out["joint_mse_x100"] = 100.0 * out["motor_loss"]
        confusion = self.confusion
        out["final_accuracy"] = float(np.trace(confusion)) / self.n
        out["true_final_accuracy"] = float(self._true_final.compute())
        if self._true_final_many.update_count:
            out["true_final_accuracy_5up"] = float(self._true_final_many.compute())
        if self._step.update_count:
            out["count_accuracy"] = float(self._step.compute())
        if self._frame.update_count:
            out["frame_accuracy"] = float(self._frame.compute())
        for number in range(1, self.max_count + 1):
            total = int(confusion[number].sum()) if number < self.num_classes else 0
            if total:
                out[f"acc_number_{number}"] = float(confusion[number, number]) / total
        return out


def true_final_steps(sequence_length: Tensor) -> Tensor:
    """Step of each sequence's last real frame (the official "true final": first step whose label reaches
    the maximum; with labels 0..N that is step N = sequence_length - 1)."""
    return sequence_length - 1


def gather_steps(values: Tensor, steps: Tensor) -> Tensor:
    """`values [B, L, ...]` at one step per sequence -> `[B, ...]`."""
    return values[torch.arange(values.shape[0], device=values.device), steps]
