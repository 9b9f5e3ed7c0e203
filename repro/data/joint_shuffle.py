"""Breaking the visual-motor correspondence (paper, "Motor signals function as structural priors").

Two readings exist (docs/official_code.md §2, §7.2):

- `across_batch` (the paper's text and Figure 3a): "within each training batch, joint position labels were
  randomly permuted across samples, leaving visual inputs and count labels unchanged". Each sequence gets
  another sequence's whole joint trajectory, so the motor stream keeps its temporal structure but no longer
  matches the frames. A derangement is used, so no sequence keeps its own joints.
- `within_sequence` (the official code): the 11 padded joint vectors of each sequence are permuted in time,
  independently per sequence, so the motor stream loses its temporal order.

Both shuffle the joints that are fed to the motor encoder AND the next-step targets of the motor head
(the official code does the same; the paper's "motor labels" are permuted). Training batches only.
"""

from __future__ import annotations

import torch

MODES = ("across_batch", "within_sequence")


def derangement(n: int, generator: torch.Generator) -> torch.Tensor:
    """A uniformly random permutation of range(n) with no fixed point (n >= 2)."""
    if n < 2:
        raise ValueError(f"a derangement needs at least 2 elements, got {n}")
    while True:
        perm = torch.randperm(n, generator=generator)
        if not bool((perm == torch.arange(n)).any()):
            return perm


def shuffle_across_batch(joints: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """`joints [B, L, J]` -> the joint sequences permuted across the batch. A batch of one is returned as is."""
    if joints.shape[0] < 2:
        return joints
    return joints[derangement(joints.shape[0], generator).to(joints.device)]


def shuffle_within_sequence(joints: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """`joints [B, L, J]` -> each sequence's L steps (padding included, as the official code) permuted."""
    b, length, _ = joints.shape
    order = torch.stack([torch.randperm(length, generator=generator) for _ in range(b)]).to(joints.device)
    return torch.gather(joints, 1, order.unsqueeze(-1).expand_as(joints))


def shuffle_joints(joints: torch.Tensor, mode: str, generator: torch.Generator) -> torch.Tensor:
    if mode == "across_batch":
        return shuffle_across_batch(joints, generator)
    if mode == "within_sequence":
        return shuffle_within_sequence(joints, generator)
    raise ValueError(f"unknown joint_shuffle_mode {mode!r}; choose one of {MODES}")
