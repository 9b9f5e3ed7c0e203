"""Epoch metrics against values computed by hand on a constructed example."""

from __future__ import annotations

import pytest
import torch

from repro.training.metrics import CountingMetrics, gather_steps, true_final_steps


def test_metrics_are_per_sample_means_over_batches_of_unequal_size():
    m = CountingMetrics(num_classes=4, max_count=3)
    # batch 1: three sequences (counts 1, 2, 3), L = 4 padded steps
    labels1 = torch.tensor([[0, 1, 1, 1], [0, 1, 2, 2], [0, 1, 2, 3]])
    step1 = torch.tensor([[0, 1, 1, 2], [0, 1, 2, 2], [0, 0, 2, 3]])
    m.update(
        ball_count=torch.tensor([1, 2, 3]),
        final_pred=step1[:, -1],
        true_final_pred=gather_steps(step1, true_final_steps(torch.tensor([2, 3, 4]))),
        losses={"loss": torch.tensor([1.0, 2.0, 3.0]), "motor_loss": torch.tensor([0.1, 0.2, 0.3])},
        step_pred=step1,
        labels=labels1,
    )
    # batch 2: one sequence (count 2), a wrong final prediction
    labels2 = torch.tensor([[0, 1, 2, 2]])
    step2 = torch.tensor([[0, 1, 2, 1]])
    m.update(
        ball_count=torch.tensor([2]),
        final_pred=step2[:, -1],
        true_final_pred=gather_steps(step2, torch.tensor([2])),
        losses={"loss": torch.tensor([10.0]), "motor_loss": torch.tensor([1.0])},
        step_pred=step2,
        labels=labels2,
    )
    out = m.compute()
    assert out["loss"] == pytest.approx(
        (1 + 2 + 3 + 10) / 4
    )  # per sample, not mean of batch means (4.0 vs 6.0)
    assert out["joint_mse"] == pytest.approx((0.1 + 0.2 + 0.3 + 1.0) / 4)
    assert out["joint_mse_x100"] == pytest.approx(100 * out["joint_mse"])
    # final step: seq1 predicts 2 (wrong), seq2 2 (right), seq3 3 (right), seq4 1 (wrong)
    assert out["final_accuracy"] == pytest.approx(2 / 4)
    # true final (last real frame): seq1 step1 -> 1 right, seq2 step2 -> 2 right, seq3 step3 -> 3 right, seq4 step2 -> 2 right
    assert out["true_final_accuracy"] == pytest.approx(4 / 4)
    # every step: 11 of 12 right in batch 1 (seq1 last step, seq3 step1 wrong -> 10/12), 3 of 4 in batch 2
    assert out["count_accuracy"] == pytest.approx((10 + 3) / 16)
    assert (
        out["acc_number_1"] == 0.0
        and out["acc_number_2"] == pytest.approx(0.5)
        and out["acc_number_3"] == 1.0
    )
    assert m.confusion[1, 2] == 1 and m.confusion[2, 1] == 1 and m.confusion.sum() == 4
    m.reset()
    assert m.compute() == {}


def test_the_last_real_frame_on_five_balls_and_up_scores_only_those_sequences():
    m = CountingMetrics(num_classes=11, max_count=10)
    m.update(
        ball_count=torch.tensor([1, 5, 6, 7]),
        final_pred=torch.tensor([1, 5, 1, 7]),
        true_final_pred=torch.tensor([1, 5, 1, 1]),  # right on 1 and 5, wrong on 6 and 7
        losses={"loss": torch.ones(4)},
    )
    m.update(
        ball_count=torch.tensor([2, 9]),
        final_pred=torch.tensor([2, 9]),
        true_final_pred=torch.tensor([1, 9]),
        losses={"loss": torch.ones(2)},
    )
    out = m.compute()
    assert out["true_final_accuracy"] == pytest.approx(3 / 6)
    assert out["true_final_accuracy_5up"] == pytest.approx(2 / 4)  # 5 and 9 of 5, 6, 7, 9
    few = CountingMetrics(num_classes=11, max_count=10)
    few.update(ball_count=torch.tensor([1, 4]), final_pred=torch.tensor([1, 4]),
               true_final_pred=torch.tensor([1, 4]), losses={"loss": torch.ones(2)})  # fmt: skip
    assert "true_final_accuracy_5up" not in few.compute()  # no such sequence: not a 0


def test_frame_accuracy_counts_every_padded_frame():
    m = CountingMetrics(num_classes=3, max_count=2)
    m.update(
        ball_count=torch.tensor([1, 2]),
        final_pred=torch.tensor([1, 2]),
        true_final_pred=torch.tensor([1, 2]),
        losses={"loss": torch.tensor([0.5, 0.5])},
        frame_pred=torch.tensor([[0, 1, 1], [2, 2, 2]]),
    )
    out = m.compute()
    assert out["frame_accuracy"] == pytest.approx(5 / 6) and out["final_accuracy"] == 1.0
    assert "count_accuracy" not in out and "joint_mse" not in out


class _ReferenceMetrics:
    """The hand-written accumulation the torchmetrics version replaced (float64 sums, integer counts)."""

    def __init__(self, num_classes: int, max_count: int) -> None:
        import numpy as np

        self.np, self.num_classes, self.max_count = np, num_classes, max_count
        self.n, self.sums, self.step = 0, {}, [0, 0]
        self.frame, self.true_final, self.true_final_many = [0, 0], 0, [0, 0]
        self.confusion = np.zeros((num_classes, num_classes), dtype=np.int64)

    def update(self, *, ball_count, final_pred, true_final_pred, losses, step_pred, labels, frame_pred):
        self.n += int(ball_count.shape[0])
        for name, values in losses.items():
            self.sums[name] = self.sums.get(name, 0.0) + float(values.double().sum())
        self.step = [self.step[0] + int((step_pred == labels).sum()), self.step[1] + labels.numel()]
        self.frame = [
            self.frame[0] + int((frame_pred == ball_count.unsqueeze(1)).sum()),
            self.frame[1] + frame_pred.numel(),
        ]
        pred = final_pred.numpy().clip(0, self.num_classes - 1)
        self.np.add.at(self.confusion, (ball_count.numpy(), pred), 1)
        self.true_final += int((true_final_pred == ball_count).sum())
        many = ball_count >= 5
        self.true_final_many[0] += int((true_final_pred == ball_count)[many].sum())
        self.true_final_many[1] += int(many.sum())

    def compute(self):
        out = {name: total / self.n for name, total in self.sums.items()}
        out["joint_mse"], out["joint_mse_x100"] = out["motor_loss"], 100.0 * out["motor_loss"]
        out["final_accuracy"] = float(self.np.trace(self.confusion)) / self.n
        out["true_final_accuracy"] = self.true_final / self.n
        if self.true_final_many[1]:
            out["true_final_accuracy_5up"] = self.true_final_many[0] / self.true_final_many[1]
        out["count_accuracy"], out["frame_accuracy"] = (
            self.step[0] / self.step[1],
            self.frame[0] / self.frame[1],
        )
        for number in range(1, self.max_count + 1):
            total = int(self.confusion[number].sum())
            if total:
                out[f"acc_number_{number}"] = float(self.confusion[number, number]) / total
        return out


def test_torchmetrics_accumulation_gives_the_same_numbers_as_the_hand_written_one():
    gen = torch.Generator().manual_seed(0)
    ours, ref = CountingMetrics(11, 10), _ReferenceMetrics(11, 10)
    for batch in (32, 32, 7):  # a short last batch
        count = torch.randint(1, 11, (batch,), generator=gen)
        labels = torch.minimum(torch.arange(11).expand(batch, 11), count[:, None])
        step = torch.where(
            torch.rand(batch, 11, generator=gen) < 0.7,
            labels,
            torch.randint(0, 12, (batch, 11), generator=gen),
        )
        args = {
            "ball_count": count,
            "final_pred": step[:, -1],
            "true_final_pred": gather_steps(step, count),
            "losses": {
                "loss": torch.rand(batch, generator=gen) * 3,
                "motor_loss": torch.rand(batch, generator=gen),
            },
            "step_pred": step,
            "labels": labels,
            "frame_pred": step,
        }
        ours.update(**args)
        ref.update(**args)
    assert ours.compute() == ref.compute()  # equal, not approximately
    assert (ours.confusion == ref.confusion).all() and ours.confusion.sum() == 71
