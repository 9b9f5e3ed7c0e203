"""Where a counting model's per-step predictions go wrong, from plain arrays (no I/O).

A sequence of N balls has N + 1 real frames (step 0 before the first visit, then one per visit) padded to 11
steps by repeating its last frame. At real step t (1 <= t <= N) the running count is t; at a padded step it is
N. `step_profile` says, step by step, how often the prediction is the running count, below it (a visit read
as a repeat: the count did not advance) or above it (a repeat read as a visit). `first_miss` gives, per
sequence, the first real step whose prediction is wrong.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def _arrays(step_pred, ball_count, sequence_length) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pred = np.asarray(step_pred).astype(np.int64)
    count = np.asarray(ball_count).astype(np.int64)
    length = np.asarray(sequence_length).astype(np.int64)
    if pred.ndim != 2 or len(pred) != len(count) or len(count) != len(length):
        raise ValueError(
            f"step_pred must be [n, steps] with one ball_count and sequence_length per row; got "
            f"{pred.shape}, {count.shape}, {length.shape}"
        )
    if np.any(length != count + 1):
        raise ValueError("sequence_length must be ball_count + 1 (a step-0 frame, then one frame per visit)")
    return pred, count, length


def step_profile(step_pred, ball_count, sequence_length) -> pd.DataFrame:
    """One line per (phase, step): ``phase`` "real" for steps 1..N (label t) and "padded" for steps after the
    last real one (label N); ``n`` sequences scored there; ``correct``, ``below`` and ``above`` the shares of
    predictions equal to, under and over the label."""
    pred, count, _ = _arrays(step_pred, ball_count, sequence_length)
    steps = np.arange(pred.shape[1])[None, :]
    labels = np.minimum(steps, count[:, None])
    phases = {"real": (steps >= 1) & (steps <= count[:, None]), "padded": steps > count[:, None]}
    lines = []
    for phase, mask in phases.items():
        for t in range(1, pred.shape[1]):
            m = mask[:, t]
            if not m.any():
                continue
            p, y = pred[m, t], labels[m, t]
            lines.append(
                {
                    "phase": phase,
                    "step": t,
                    "n": int(m.sum()),
                    "correct": float(np.mean(p == y)),
                    "below": float(np.mean(p < y)),
                    "above": float(np.mean(p > y)),
                }
            )
    return pd.DataFrame(lines, columns=["phase", "step", "n", "correct", "below", "above"])


def first_miss(step_pred, ball_count, sequence_length) -> np.ndarray:
    """Per sequence, the first real step (1..N) whose prediction is not t; 0 where every real step is right."""
    pred, count, _ = _arrays(step_pred, ball_count, sequence_length)
    out = np.zeros(len(count), dtype=np.int64)
    for i, n in enumerate(count):
        wrong = np.flatnonzero(pred[i, 1 : n + 1] != np.arange(1, n + 1))
        out[i] = int(wrong[0]) + 1 if len(wrong) else 0
    return out


def by_count(step_pred, ball_count, sequence_length) -> pd.DataFrame:
    """One line per ball count N: ``n`` sequences, ``last_real`` the share right at step N, ``all_real`` the
    share of real steps right, ``first_miss_median`` the median first wrong real step among sequences with
    one (NaN when none has), ``never_wrong`` the share with every real step right."""
    pred, count, _ = _arrays(step_pred, ball_count, sequence_length)
    misses = first_miss(pred, count, count + 1)
    lines = []
    for n in np.unique(count):
        rows = np.flatnonzero(count == n)
        real = pred[rows, 1 : n + 1] == np.arange(1, n + 1)[None, :]
        wrong = misses[rows][misses[rows] > 0]
        lines.append(
            {
                "ball_count": int(n),
                "n": len(rows),
                "last_real": float(np.mean(pred[rows, n] == n)),
                "all_real": float(real.mean()) if real.size else float("nan"),
                "first_miss_median": float(np.median(wrong)) if len(wrong) else float("nan"),
                "never_wrong": float(np.mean(misses[rows] == 0)),
            }
        )
    return pd.DataFrame(lines)
