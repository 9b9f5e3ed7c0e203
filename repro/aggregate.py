"""Seeds to one number: the one rule that Table 1, Table 2, the figures and the claims aggregate seeds by.

- The values of a cell are its runs' values, one per seed; a missing value (None, NaN) is left out.
- ``n`` is the number of values left; ``mean`` their mean; ``std`` their standard deviation with ddof = 1
  (the sample std the paper reports over its 3 seeds).
- A single seed: ``std`` is NaN, never 0.0. One seed says nothing about the spread: the tables print the mean
  without "(std)", the figures draw no error bar or band, and a test between seeds (Welch, Hedges' g, the
  bootstrap) is not computed.
- No seed: ``mean`` and ``std`` are NaN and ``n`` is 0 (the tables print "-").
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


@dataclasses.dataclass(frozen=True)
class SeedStats:
    mean: float
    std: float  # ddof = 1; NaN for fewer than 2 seeds
    n: int

    def text(self, digits: int = 1) -> str:
        """ "90.1 (2.7) n=3", "90.1 n=1" for a single seed, "-" for none."""
        if self.n == 0:
            return "-"
        sd = f" ({self.std:.{digits}f})" if not math.isnan(self.std) else ""
        return f"{self.mean:.{digits}f}{sd} n={self.n}"


def seed_stats(values: Iterable[float | None]) -> SeedStats:
    """Mean, std (ddof = 1) and n of one cell's seed values, by the rule above."""
    v = np.array([x for x in values if x is not None and not math.isnan(x)], dtype=float)
    if v.size == 0:
        return SeedStats(math.nan, math.nan, 0)
    return SeedStats(float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan, int(v.size))


def seed_values(runs: Sequence[Any], metric: str, scale: float = 1.0) -> np.ndarray:
    """One value per run (seed) of a `best/*` metric, scaled; runs that did not log it are left out."""
    return np.array([scale * r.best[metric] for r in runs if metric in r.best], dtype=float)
