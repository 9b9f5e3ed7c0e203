"""Table 1's comparisons carry an interval over validation sequences and seeds (repro/reporting/table1/comparisons.py)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from repro import stats
from repro.reporting.table1.comparisons import sequence_interval
from repro.tracking.reader import RunRecord

IDS = np.array([f"s{i:03d}" for i in range(60)])


@dataclasses.dataclass
class CapturedRun(RunRecord):
    """A finished run whose best capture is given (no store): single-image predictions per sequence."""

    correct: np.ndarray | None = None

    def hidden_state_names(self) -> list[str]:
        return ["best"] if self.correct is not None else []

    def hidden_states(self, name: str) -> dict[str, np.ndarray]:
        truth = np.arange(len(IDS)) % 10 + 1
        pred = np.where(self.correct.astype(bool), truth, 0)
        order = np.random.default_rng(len(self.run_id)).permutation(len(IDS))  # captures come in any order
        return {"sample_id": IDS[order], "ball_count": truth[order], "final_pred": pred[order]}


def _run(row: str, seed: int, correct: np.ndarray | None) -> CapturedRun:
    return CapturedRun(f"{row}{seed}", row, 0.1, seed, history=pd.DataFrame(), artifacts=[], correct=correct)


def test_the_interval_resamples_sequences_and_seeds_and_lines_runs_up_by_sample_id():
    rng = np.random.default_rng(0)
    a = [(rng.random(len(IDS)) < 0.8).astype(float) for _ in range(3)]
    b = [(rng.random(len(IDS)) < 0.5).astype(float) for _ in range(3)]
    runs = [_run("E3", s, x) for s, x in zip((1, 2, 3), a, strict=True)] + [
        _run("V1", s, x) for s, x in zip((1, 2, 3), b, strict=True)
    ]
    low, high = sequence_interval(runs, "E3", "V1", 0.1, "last_real")
    expected = stats.paired_difference(a, b)
    assert (low, high) == (expected.low, expected.high)
    assert low < 100 * (np.mean(a) - np.mean(b)) < high
    # a seeds-only interval of three seeds per side would be far narrower than the sequences' sampling error
    assert high - low > 10


def test_without_a_best_capture_there_is_no_sequence_interval():
    runs = [_run("E3", 1, np.ones(len(IDS))), _run("V1", 1, None)]
    assert sequence_interval(runs, "E3", "V1", 0.1, "last_real") is None
