"""The claims at each checkpoint selection: one verdict per selection, read from each run's validation history
away from the best capture; the header counts them per selection and states the floor gate as the code applies
it; the max's excess per row family is printed beside it."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from repro import readings
from repro.reporting.claims import rules as R
from repro.reporting.claims.evidence import Evidence
from repro.reporting.claims.report import BEST_CAPTURE_ONLY, family_excess, write_claims
from tests.test_claims import EPOCHS, PAPER, run, verdict

N = len(EPOCHS)  # 60 validations: `late` reads the last 12


def _loss(best_at: int) -> np.ndarray:
    loss = np.linspace(1.0, 1.2, N)
    loss[best_at] = 0.1
    return loss


def e3_curve(last: float) -> np.ndarray:
    """E3 rises to 0.90 and holds, peaks at 0.96 once, and ends at ``last``."""
    curve = np.linspace(0.5, 0.90, N)
    curve[-12:] = 0.90
    curve[30] = 0.96
    curve[-1] = last
    return curve


def runs(last: float = 0.72) -> list:
    """E3 right on 95 % at its best capture; in its history, 0.72 at the last epoch (below its 70.7 % floor +
    5), a late mean of (11 x 0.90 + 0.72) / 12 = 0.885 and a max of 0.96. V1 and V2 flat at 0.70."""
    out = []
    for s in (1, 2):
        e = {"val/loss": _loss(10), "val/true_final_accuracy": e3_curve(last) + 0.002 * s}
        out.append(run("E3", s, 0.95, history=e))
        for row in ("V1", "V2"):
            v = {"val/loss": _loss(10), "val/final_accuracy": np.full(N, 0.70 + 0.002 * s)}
            out.append(run(row, s, 0.70 + 0.002 * s, history=v))
    return out


def test_history_values_at_each_selection():
    ev = Evidence("c", runs())
    e3 = ev.seeds("E3")[0]
    assert ev.run_scores(e3, "last_real")[1].size == 242  # best: per sequence, on the best capture
    for selection, value in (("last", 0.722), ("late", 0.887), ("max", 0.962)):
        ids, scores = ev.at_selection(selection).run_scores(e3, "last_real")
        assert ids.size == 1 and scores[0] == pytest.approx(value, abs=1e-3), selection
    # the step-only floor is the same at every selection: its mean on the run's validation sequences
    assert ev.at_selection("late").step_only_scores(e3, "last_real")[0] == pytest.approx(0.707, abs=1e-3)


@pytest.mark.parametrize(
    ("selection", "expected"),
    [("best", R.REPRODUCED), ("last", R.BELOW_FLOOR), ("late", R.REPRODUCED), ("max", R.REPRODUCED)],
)
def test_claim_1_gets_one_verdict_per_selection(selection, expected):
    out = verdict(1, Evidence("c", runs()).at_selection(selection), "last_real")
    assert out.verdict == expected, out.reason
    if selection == "last":
        assert "floor of the last real frame reading at the last epoch" in out.reason
        assert "E3 10% 72.3 % vs 70.7 %" in out.floor
    if selection in ("late", "max"):
        assert "seeds only" in out.reason  # one value per run: the interval resamples the seeds


def test_an_unknown_selection_is_refused():
    with pytest.raises(ValueError, match="unknown selection 'bogus'"):
        Evidence("c", runs()).at_selection("bogus")


def test_claims_md_has_a_verdict_per_selection_counted_in_the_header_with_the_gate_as_applied(tmp_path):
    paths = write_claims(tmp_path, {"c": runs()}, None, "c", PAPER)
    table = pd.read_csv(paths["claims.csv"], keep_default_na=False).set_index("claim")
    one = table.loc[1]
    assert one["verdict@best"] == one["verdict"] == R.REPRODUCED
    assert (one["verdict@last"], one["verdict@late"], one["verdict@max"]) == (
        R.BELOW_FLOOR, R.REPRODUCED, R.REPRODUCED,
    )  # fmt: skip
    assert one["depends_selection"] == "selection"
    seven = table.loc[7]
    assert {seven[f"verdict@{s}"] for s in ("last", "late", "max")} == {BEST_CAPTURE_ONLY}
    md = paths["claims.md"].read_text()
    head = md.split("\n## ")[0]
    n = len(table)
    for sel in readings.SELECTIONS:
        assert f"(`{sel}`): " in head
    judged_max = int((~table["verdict@max"].isin([R.BELOW_FLOOR, R.NOT_TESTABLE, BEST_CAPTURE_ONLY])).sum())
    per_sel = int((table["verdict@max"] != BEST_CAPTURE_ONLY).sum())
    assert (
        f"max over validations (optimistic) (`max`): {judged_max} of {per_sel} rest on models above" in head
    )
    assert f"{n - per_sel} lines judged on the best capture only" in head
    # the gate, as applied: the row mean at the selection and the reading, and the convergence diagnosis at the
    # last real frame, which gates every reading and selection alike
    assert "diagnosis made once per run at the last real frame" in head
    assert "gates every reading and every selection alike" in head
    # the max's measured excess per family, beside it
    assert "The max's measured excess over the lowest loss" in head
    assert (
        "c: embodied +1.3 (E3); vision-only +0.0 (V1, V2), a max-selected embodied - vision-only gap" in head
    )
    block = md.split("## Claim 1:")[1].split("## Claim 2")[0]
    assert "- at the last epoch (`last`): **not testable: below the floor**." in block
    assert "- at the max over validations (optimistic) (`max`): **reproduced**." in block
    assert "The verdict depends on the checkpoint selection." in block
    assert "| 1 | Embodied beats vision-only" in md and "| **not testable: below the floor** |" in md


def test_the_max_excess_per_family_from_the_histories():
    got = family_excess([Evidence("c", runs())]).set_index("condition").loc["c"]
    # E3: max 0.96 (+0.002 s) in its history vs 0.95 at its lowest-loss validation (its logged best metrics)
    assert got["embodied"] == pytest.approx(100 * (0.963 - 0.95), abs=0.01) and got["embodied_rows"] == "E3"
    assert got["vision-only"] == pytest.approx(0.0, abs=1e-6) and got["vision-only_rows"] == "V1, V2"
