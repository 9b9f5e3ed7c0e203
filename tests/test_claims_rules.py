"""Rules that can fail both ways: each claim's rule on simulated records and curves on which it holds and on which
it fails. Claim 5's latent period within the paper's window (both bounds; its threshold a clock's level, not
chance); claim 1 naming the clock-against-V1 null; claims 2 and 4 holding and failing."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from repro.data.ceilings import floors
from repro.reporting.claims import rules as R
from repro.reporting.claims.catalogue import claims
from repro.reporting.claims.curves import latent_in_window, latent_period
from repro.reporting.claims.evidence import Evidence
from tests.test_claims import EPOCHS, N_SEQ, PAPER, TRUTH, curve_runs, rows, run, sig, verdict

CLOCK = floors(TRUTH, TRUTH)["last_real"]  # 70.7 %: the clock's level at the last real frame
MAJORITY = np.bincount(TRUTH).max() / N_SEQ


def step_curve(latent: int, index: np.ndarray = EPOCHS, high: float = 0.99) -> np.ndarray:
    """At the clock's level through epoch ``latent`` + 5, then at ``high``: after the centred 3-validation mean,
    the last validation at the clock's level + 5 points is epoch ``latent`` (validations every 5 epochs)."""
    return np.where(index <= latent + 5, CLOCK, high)


@pytest.mark.parametrize(("latent", "holds"), [(30, True), (20, True), (50, True), (5, False), (150, False)])
def test_claim_5_latent_period_holds_inside_the_papers_window_and_fails_outside_it(latent, holds):
    curve = step_curve(latent)
    assert (
        latent_period(pd.Series(curve, EPOCHS).rolling(3, center=True, min_periods=1).mean(), CLOCK) == latent
    )
    out = verdict(5, Evidence("c", curve_runs(curve, sig(10, MAJORITY, 0.65))))
    part = out.reason.split("E3 latent period")[1].split(";")[0:3]
    assert f"{latent} epochs" in part[0] and '20-50 needed, the paper\'s "approximately 20-50"' in "; ".join(
        part
    )
    if holds:
        assert out.verdict == R.REPRODUCED, out.reason
    else:  # the latent part alone fails: the sharp rise and the vision-only plateau hold
        assert out.verdict == R.MIXED and out.reason.count("(contradicted)") == 1, out.reason
        assert 'approximately 20-50") (contradicted)' in out.reason


def test_claim_5_window_at_the_real_recordings_latencies():
    # the earlier model's real curves first leave the clock's level at epoch 148 (10 %), 12 (50 %), 9 (100 %)
    assert not latent_in_window(148) and not latent_in_window(12) and not latent_in_window(9)
    assert latent_in_window(20) and latent_in_window(30) and latent_in_window(50)
    epochs = np.arange(1, 301)
    at = pd.Series(np.where(epochs <= 148, CLOCK, 0.95), epochs)
    assert latent_period(at, CLOCK) == 148 and not latent_in_window(latent_period(at, CLOCK))


def test_claim_5s_threshold_is_named_a_clock_not_chance():
    rule = next(c for c in claims(PAPER) if c.number == 5).rule
    assert "not chance but the reading's step-only floor" in rule and "clock-only null E3-clock" in rule
    assert "20-50 epochs" in rule and "both bounds" in rule
    out = verdict(5, Evidence("c", curve_runs(step_curve(30), sig(10, MAJORITY, 0.65))))
    assert "the clock's level" in out.reason and "chance" not in out.reason


def failed(out: R.Outcome) -> bool:
    """The rule's own verdict is "not reproduced" (shown as uninformative when the null's verdict is that too)."""
    return out.verdict == R.NOT_REPRODUCED or (
        out.verdict == R.UNINFORMATIVE and out.reason.startswith(f"{R.NOT_REPRODUCED}, the verdict of the")
    )


def clock_runs(acc: float) -> list:
    return [run("E3-clock", s, acc + 0.005 * s, last_real=acc + 0.005 * s) for s in (1, 2)]


def test_claim_1_names_the_clock_against_v1_null_and_cannot_be_reproduced_while_a_clock_beats_v1():
    rule = next(c for c in claims(PAPER) if c.number == 1).rule
    assert "clock-against-V1 null" in rule and "cannot come out reproduced" in rule
    # the twin today: the clock-only network ~15 points above V1 and V2: the null passes claim 1 as well
    twin = rows({"E3": 0.95, "V1": 0.53, "V2": 0.55}) + clock_runs(0.70)
    out = verdict(1, Evidence("c", twin), "last_real")
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED, out.reason
    assert "the clock-against-V1 null: the clock-only network (E3-clock) in place of E3" in out.reason
    assert (
        "a clock beats V1 by more than the 5-point margin, so claim 1 cannot come out reproduced"
        in out.reason
    )
    # V1 within the margin of the clock: the rule can hold
    near = rows({"E3": 0.95, "V1": 0.70, "V2": 0.72}) + clock_runs(0.70)
    out = verdict(1, Evidence("c", near), "last_real")
    assert out.verdict == R.REPRODUCED, out.reason
    assert "within the 5-point margin, a clock alone does not pass E3 - V1" in out.reason
    # and fail: E3 no better than V1 (the clock, 10 points below V1, fails too: the verdict is the null's as well)
    out = verdict(
        1, Evidence("c", rows({"E3": 0.80, "V1": 0.80, "V2": 0.80}) + clock_runs(0.70)), "last_real"
    )
    assert failed(out) and "clock-against-V1 null" in out.reason
    # without clock runs the null is the step-only predictor, named a clock
    out = verdict(1, Evidence("c", rows({"E3": 0.95, "V1": 0.53, "V2": 0.55})), "last_real")
    assert "the step-only predictor (a clock) in place of E3" in out.reason


def test_claim_2_pretraining_holds_and_fails():
    holds = rows({"E9": 0.95, "E3": 0.85, "V1": 0.70, "V3": 0.60})
    assert verdict(2, Evidence("c", holds), "last_real").verdict == R.REPRODUCED
    fails = rows({"E9": 0.80, "E3": 0.90, "V1": 0.60, "V3": 0.70})
    out = verdict(2, Evidence("c", fails), "last_real")
    assert failed(out) and out.reason.count("(contradicted)") == 2, out.reason


def test_claim_4_curriculum_holds_and_fails():
    holds = rows({"E3": 0.95, "E1": 0.85, "E2": 0.80})
    assert verdict(4, Evidence("c", holds), "last_real").verdict == R.REPRODUCED
    fails = rows({"E3": 0.80, "E1": 0.88, "E2": 0.92})
    out = verdict(4, Evidence("c", fails), "last_real")
    assert failed(out) and out.reason.count("(contradicted)") == 3, out.reason
