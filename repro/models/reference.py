"""Naive, official-style computation on padded steps: the yardstick for the distinct-frame path.

The official code (docs/official_code.md §2-§3) runs AlexNet on all B*L padded images and calls the LSTM once per step with a
length-1 input, carrying (h, c). ``reference_*`` do exactly that with the SAME model's modules, so tests can
check that the distinct-frame forward gives the same loss and gradients, and ``benchmark`` can time both.

``main()`` prints the benchmark (``make bench``): ``python -c "from repro.models.reference import main; main()"``
(``python -m repro.models.reference`` works too, with a harmless runpy warning since the package imports it).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from repro.models.baselines import SequencePoolingClassifier, SingleImageClassifier, pool_steps
from repro.models.embodied import EmbodiedCountingModel, EmbodiedOutput
from repro.models.losses import embodied_losses

PADDED_LENGTH = 11


def padded_images(batch: dict[str, Tensor]) -> Tensor:
    """``[B, L, 3, S, S]``: each padded step's frame, gathered from the distinct ``frames`` by ``frame_index``."""
    return batch["frames"][batch["frame_index"]]


def reference_embodied_forward(
    model: EmbodiedCountingModel, images: Tensor, joints: Tensor
) -> EmbodiedOutput:
    """Official-style forward: encoder on all B*L padded images, then a Python loop over steps calling each
    LSTM layer with a length-1 input and its carried (h, c); heads per step. ``visual_features`` is
    ``[B*L, 256]`` (one row per padded step); ``[0, 256]`` without the visual stream (images not read)."""
    batch, steps = images.shape[:2]
    if model.visual_encoder is None:
        visual, visual_steps = joints.new_zeros((0, model.feature_dim)), None
    else:
        visual = model.visual_encoder(images.flatten(0, 1))
        visual_steps = visual.view(batch, steps, -1)
    layers = model.lstm.layers
    state: list[tuple[Tensor, Tensor] | None] = [None] * len(layers)  # None = zero (h, c)
    hidden: list[list[Tensor]] = [[] for _ in layers]
    logits, joint_pred, gates = [], [], []
    for t in range(steps):
        x, gate_weights = model.fuse(None if visual_steps is None else visual_steps[:, t], joints[:, t])
        x = x[None]  # [1, B, D]: a length-1, time-major sequence
        for index, layer in enumerate(layers):
            if index > 0:
                x = model.lstm.dropout(x)
            x, state[index] = layer(x, state[index])
            hidden[index].append(x[0])
        logits.append(model.count_head(x[0]))
        joint_pred.append(model.motor_head(x[0]))
        gates.append(gate_weights)
    return EmbodiedOutput(
        count_logits=torch.stack(logits, dim=1),
        joint_pred=torch.stack(joint_pred, dim=1),
        hidden_states=tuple(torch.stack(h, dim=1) for h in hidden),
        visual_features=visual,
        gate_weights=None if model.gate is None else torch.stack(gates, dim=1),
    )


def reference_sequence_pooling_forward(
    model: SequencePoolingClassifier, images: Tensor, sequence_length: Tensor
) -> Tensor:
    """Official-style forward: encoder on all B*L padded images (reshaped to B*L), pooled over time."""
    batch, steps = images.shape[:2]
    features = model.visual_encoder(images.flatten(0, 1)).view(batch, steps, -1)
    return model.head(pool_steps(features, sequence_length, model.pooling, model.pool_over))


def reference_single_image_frame_losses(
    model: SingleImageClassifier, images: Tensor, ball_count: Tensor
) -> Tensor:
    """Official single-image training: each of the B*L padded frames is a sample labelled ball_count.
    Returns the per-frame CE ``[B, L]``."""
    batch, steps = images.shape[:2]
    logits = model(images.flatten(0, 1))
    loss = F.cross_entropy(logits, ball_count.repeat_interleave(steps), reduction="none")
    return loss.view(batch, steps)


def zipf_ball_counts(batch_size: int, rng: np.random.Generator, max_count: int = 10) -> np.ndarray:
    """Ball counts 1..max_count drawn with p(n) ~ 1/n, the dataset's distribution (paper Supplementary)."""
    counts = np.arange(1, max_count + 1)
    p = 1.0 / counts
    return rng.choice(counts, size=batch_size, p=p / p.sum())


def synthetic_batch(
    ball_counts: Sequence[int],
    image_size: int = 64,
    joint_dim: int = 2,
    padded_length: int = PADDED_LENGTH,
    seed: int = 0,
) -> dict[str, Tensor]:
    """A random batch in the DataModule's format (distinct frames + padded indices), for tests and benchmarks."""
    rng = np.random.default_rng(seed)
    ball_count = np.asarray(ball_counts, dtype=np.int64)
    length = ball_count + 1
    if length.max() > padded_length:
        raise ValueError(f"ball_count + 1 must be <= padded_length={padded_length}")
    starts = np.concatenate([[0], np.cumsum(length)[:-1]])
    steps = np.minimum(np.arange(padded_length)[None, :], (length - 1)[:, None])  # padding repeats the last
    frame_index = starts[:, None] + steps
    frames = rng.integers(0, 256, size=(int(length.sum()), 3, image_size, image_size), dtype=np.uint8)
    real_joints = rng.normal(0.0, 0.5, size=(len(ball_count), padded_length, joint_dim)).astype(np.float32)
    joints = np.take_along_axis(real_joints, steps[..., None], axis=1)
    return {
        "frames": torch.from_numpy(frames),
        "frame_index": torch.from_numpy(frame_index),
        "joints": torch.from_numpy(joints),
        "labels": torch.from_numpy(steps.astype(np.int64)),  # count so far: 0, 1, ..., N, N, ...
        "ball_count": torch.from_numpy(ball_count),
        "sequence_length": torch.from_numpy(length),
    }


def _elapsed(fn: Callable[[], None], synchronize: Callable[[], None]) -> tuple[float, float]:
    """(wall seconds, CPU seconds of this process) of one call."""
    synchronize()
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    synchronize()
    return time.perf_counter() - wall, time.process_time() - cpu


def benchmark(
    image_sizes: Sequence[int] = (64, 96),
    batch_size: int = 32,
    repeats: int = 5,
    device: str = "cpu",
    seed: int = 0,
    warmup: int = 2,
) -> list[dict[str, float]]:
    """Forward + loss + backward of ``EmbodiedCountingModel`` (train mode): distinct-frame path vs the
    reference path, timed alternately in one process; median of ``repeats`` after ``warmup`` untimed calls."""
    torch.manual_seed(seed)
    model = EmbodiedCountingModel().to(device).train()
    counts = zipf_ball_counts(batch_size, np.random.default_rng(seed))
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    results = []
    for size in image_sizes:
        batch = {k: v.to(device) for k, v in synthetic_batch(counts, image_size=size, seed=seed).items()}

        def distinct(batch: dict[str, Tensor] = batch) -> None:
            model.zero_grad(set_to_none=True)
            out = model(batch["frames"], batch["frame_index"], batch["joints"])
            embodied_losses(out, batch)["loss"].mean().backward()

        def reference(batch: dict[str, Tensor] = batch) -> None:
            model.zero_grad(set_to_none=True)
            out = reference_embodied_forward(model, padded_images(batch), batch["joints"])
            embodied_losses(out, batch)["loss"].mean().backward()

        for _ in range(warmup):  # first calls at a new shape pay for allocation and kernel selection
            distinct(), reference()
        wall: dict[str, list[float]] = {"distinct": [], "reference": []}
        cpu: dict[str, list[float]] = {"distinct": [], "reference": []}
        for _ in range(repeats):
            for name, fn in (("distinct", distinct), ("reference", reference)):
                w, c = _elapsed(fn, sync)
                wall[name].append(w)
                cpu[name].append(c)
        d, r = statistics.median(wall["distinct"]), statistics.median(wall["reference"])
        d_cpu, r_cpu = statistics.median(cpu["distinct"]), statistics.median(cpu["reference"])
        results.append(
            {
                "image_size_px": size,
                "batch_size": batch_size,
                "distinct_frames": int(batch["frames"].shape[0]),
                "padded_frames": batch_size * PADDED_LENGTH,
                "distinct_s": d,
                "reference_s": r,
                "speedup": r / d,
                # CPU time of this process: less disturbed than wall time by other load on a shared machine
                "distinct_cpu_s": d_cpu,
                "reference_cpu_s": r_cpu,
                "speedup_cpu": r_cpu / d_cpu,
            }
        )
    return results


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description="Distinct-frame vs padded reference forward+backward timing."
    )
    parser.add_argument("--image-sizes", type=int, nargs="+", default=[64, 96])
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's)")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    print(f"device={args.device} torch_threads={torch.get_num_threads()}")
    for row in benchmark(args.image_sizes, args.batch_size, args.repeats, args.device, warmup=args.warmup):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
