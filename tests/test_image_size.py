"""repro.reporting.image_size: a profile's cells beside the same cells at another image size, paired."""

from __future__ import annotations

import numpy as np
import pytest

from repro import readings
from repro.reporting.image_size import image_size_table, seed_paired


class FakeRun:
    """A finished run: one accuracy for every (reading, selection), and a best capture of 4 sequences."""

    def __init__(self, acc: float, scores: list[float] | None = None) -> None:
        self.values = {
            readings.metric_name(r, s): acc for r in readings.READINGS for s in readings.SELECTIONS
        }
        self.scores = scores

    def readings(self) -> dict[str, float]:
        return self.values

    def last_capture(self) -> str | None:
        return None

    def sequence_scores(self, reading: str, capture: str = "best"):
        if self.scores is None or capture != "best":
            raise LookupError("no capture")
        return np.arange(len(self.scores)), np.asarray(self.scores, float)


def _line(md: str, row: str, selection: str) -> list[str]:
    label = readings.READINGS[readings.DEFAULT_READING].label
    for line in md.splitlines():
        cols = [c.strip() for c in line.strip("|").split("|")]
        if cols[:3] == [row, label, selection]:
            return cols
    raise AssertionError(f"no line for {row} {selection}")


def test_seed_paired_gives_the_mean_difference_and_a_t_interval():
    assert seed_paired([0.8, 0.9], [0.5, 0.6]) == "+30.0 [+30.0, +30.0] (2 seeds)"
    text = seed_paired([0.8, 0.9, 0.7], [0.5, 0.7, 0.6])
    d = np.array([30.0, 20.0, 10.0])
    half = 4.302653 * d.std(ddof=1) / np.sqrt(3)  # t(0.975, 2)
    assert text == f"+{d.mean():.1f} [{d.mean() - half:+.1f}, {d.mean() + half:+.1f}] (3 seeds)"
    assert seed_paired([0.8], [0.5]) == "+30.0 (1 seed)"


def test_rows_are_paired_by_seed_and_the_floor_is_counted_per_seed():
    small = {("E3", 2048): FakeRun(0.55, [1, 0, 0, 1]), ("E3", 4096): FakeRun(0.60, [1, 1, 0, 0])}
    large = {
        ("E3", 2048): FakeRun(0.80, [1, 1, 1, 1]),
        ("E3", 4096): FakeRun(0.70, [1, 1, 0, 1]),
        ("E3", 8192): FakeRun(0.90),  # no 64 px partner: in the mean, not in the paired difference
    }
    floors = {k: {r: 0.707 for r in readings.READINGS} for k in large}
    md = image_size_table(small, large, "64 px", "224 px", floors=floors)
    cols = _line(md, "E3", "best")
    assert cols[3] == "57.5 (3.5)" and cols[4] == "80.0 (10.0)" and cols[5] == "2 / 3"
    assert cols[6].startswith("+17.5 [") and cols[6].endswith("(2 seeds)")
    # over seeds and sequences: (4/4 - 2/4 + 3/4 - 2/4) / 2 = +37.5 points
    assert cols[7].startswith("+37.5 [") and cols[7].endswith("(2 seeds)")
    assert cols[8] == "2 of 3"  # 0.80 and 0.90 clear 0.707 + 0.05; 0.70 does not
    assert _line(md, "E3", "last")[7] == "-"  # no capture of the last checkpoint: no sequence pairing


def test_an_unknown_floor_clears_nothing():
    large = {("E3", 2048): FakeRun(0.95)}
    md = image_size_table({}, large, "64 px", "224 px", floors={("E3", 2048): {}})
    assert _line(md, "E3", "best")[8] == "0 of 1"
    assert _line(image_size_table({}, large, "64 px", "224 px"), "E3", "best")[8] == "-"


@pytest.mark.parametrize("selection", list(readings.SELECTIONS))
def test_every_selection_has_its_line(selection):
    md = image_size_table({("V1", 2048): FakeRun(0.5)}, {("V1", 2048): FakeRun(0.6)}, "64 px", "224 px")
    assert _line(md, "V1", selection)[6] == "+10.0 (1 seed)"
