"""The claims' verdict rules on constructed runs (per-sequence captures, histories) and headline numbers."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from repro.experiments import ACC, MSE
from repro.experiments import row as catalogue_row
from repro.reporting.claims import rules as R
from repro.reporting.claims.catalogue import claims
from repro.reporting.claims.curves import latent_period
from repro.reporting.claims.evidence import Evidence
from repro.reporting.claims.kept import QuantityBaselines
from repro.reporting.claims.report import evaluate, write_claims
from repro.stats import Interval
from repro.tracking.reader import RunRecord
from repro.training.convergence import RULE_VERSION

PAPER = {(r, f): 50.0 for r in ("E1", "E2", "E3", "E4", "E5", "E6", "E9", "V1", "V2", "V3") for f in (0.1,)}
PAPER |= {("E3", 0.1): 90.1, ("E1", 0.1): 85.7, ("E2", 0.1): 84.0, ("V1", 0.1): 75.4, ("V2", 0.1): 77.9}
# the paper's validation set: 242 sequences of 1-10 balls, as many as `val` holds of each count
TRUTH = np.repeat(np.arange(1, 11), [81, 42, 27, 21, 17, 14, 12, 11, 9, 8])
N_SEQ = len(TRUTH)
RANK = np.random.default_rng(0).permutation(N_SEQ)  # one difficulty order: rows' right sequences are nested
EPOCHS = np.arange(5, 305, 5)
# the step-only predictor on it: 70.7 % at the last real frame (1-4 right), 33.5 % (the majority count) at
# padded step 10 and for a model that predicts once per sequence, 50.4 % over all steps
FLOOR = {"last_real": 0.707, "padded_final": 0.335, "all_steps": 0.504}


def capture(acc: float, last_real: float | None = None, order_seed: int = 0, ids: str = "s",
            steps: bool = True) -> dict:  # fmt: skip
    """A capture whose padded-step prediction is right on the easiest ``acc`` share of the sequences, and whose
    step predictions (``steps``: a model that predicts at every step) are right at every step on the easiest
    ``last_real`` share; stored in a shuffled order."""
    right = RANK < round(acc * N_SEQ)
    right_steps = RANK < round((acc if last_real is None else last_real) * N_SEQ)
    labels = np.minimum(np.arange(11)[None, :], TRUTH[:, None])
    cap = {
        "ball_count": TRUTH,
        "sequence_length": TRUTH + 1,
        "final_pred": np.where(right, TRUTH, TRUTH % 10 + 1),
        "sample_id": np.array([f"{ids}{i:03d}" for i in range(N_SEQ)]),
    }
    if steps:
        cap["step_pred"] = np.where(right_steps[:, None], labels, labels + 1)
    order = np.random.default_rng(order_seed).permutation(N_SEQ)
    return {k: v[order] for k, v in cap.items()}


@dataclasses.dataclass
class CapturedRun(RunRecord):
    """A run whose captures are in memory (a store would download them)."""

    captures: dict = dataclasses.field(default_factory=dict, repr=False)

    def hidden_states(self, name: str) -> dict:
        return self.captures[name]


def kind(row: str) -> str:
    try:
        return catalogue_row(row).model_kind
    except KeyError:  # a row a test declares beside the catalogue: embodied
        return "embodied"


def run(row: str, seed: int, acc: float, mse: float = 0.017, status: str = "converged",
        last_real: float | None = None, base: float | None = 0.1, ids: str = "s",
        history: dict[str, np.ndarray] | None = None, captures: dict | None = None) -> RunRecord:  # fmt: skip
    frame = pd.DataFrame(index=pd.Index(EPOCHS, name="epoch"))
    for key, values in (history or {}).items():
        frame[key] = values
    steps = kind(row) == "embodied"
    caps = {"best": capture(acc, last_real, seed, ids, steps)}
    if base is not None:
        caps["epoch_001"] = capture(base, None, seed + 100, ids, steps)
    caps |= captures or {}
    tags = {"convergence": status, "convergence_reason": "r", "convergence_rule": RULE_VERSION}
    return CapturedRun(f"{row}{seed}", row, 0.1, seed, kind(row), best={ACC: acc, MSE: mse},
                       tags=tags, history=frame, artifacts=[f"hidden_states/{n}.npz" for n in caps],
                       captures=caps)  # fmt: skip


def rows(values: dict[str, float], spread: float = 0.01, **kw) -> list[RunRecord]:
    return [run(r, s, v + spread * (s - 1.5), **kw) for r, v in values.items() for s in (1, 2)]


def verdict(number: int, ev: Evidence, label: str | None = None, variant: str = "") -> R.Outcome:
    claim = next(c for c in claims(PAPER) if c.number == number and c.variant.startswith(variant))
    return evaluate(claim, ev, label if label is not None else claim.labels(ev)[0])


# --- the rules at their boundaries -----------------------------------------------------------------------
def iv(low: float, high: float) -> Interval:
    return Interval((low + high) / 2, low, high, 2.0, (3, 3), N_SEQ)


def test_superiority_margin_and_equivalence_bounds_are_strict():
    assert R.superiority(iv(5.01, 12), "d", 5).outcome == R.HOLDS
    assert R.superiority(iv(5.0, 12), "d", 5).outcome == R.UNRESOLVED  # the bound must be exceeded
    assert R.superiority(iv(-1, 4.99), "d", 5).outcome == R.CONTRADICTED  # below the margin, though above 0
    assert "paper +14.7 outside" in R.superiority(iv(6, 12), "d", 5, 14.7).text
    assert "paper +10.0 inside" in R.superiority(iv(6, 12), "d", 5, 10.0).text
    assert R.equivalence(iv(-4.99, 4.99), "d").outcome == R.HOLDS
    assert R.equivalence(iv(-4.0, 5.0), "d").outcome == R.UNRESOLVED
    assert R.equivalence(iv(5.0, 9.0), "d").outcome == R.CONTRADICTED
    assert R.equivalence(iv(-9.0, -5.0), "d").outcome == R.CONTRADICTED
    assert R.sign_only(iv(-3, 5), "d").outcome == R.HOLDS  # estimate +1: the sign alone
    assert (
        "detectable at 80 % power: 10.7 points (3 vs 3 seeds, 242 sequences)"  # (t_.975,2 + t_.8,2) x 2
        in R.sign_only(iv(-3, 5), "d").text
    )


# --- the floor ----------------------------------------------------------------------------------------------
def test_the_step_only_floor_of_each_reading_and_kind_of_model():
    ev = Evidence("c", rows({"E3": 0.90, "V1": 0.50}))
    for reading, floor in FLOOR.items():
        got = ev.floor(("E3", "V1"), reading)
        (_, e_acc, e_floor, _), (_, v_acc, v_floor, _) = got.models
        assert e_floor == pytest.approx(100 * floor, abs=0.05), reading
        assert v_floor == pytest.approx(100 * FLOOR["padded_final"], abs=0.05)  # one prediction: the majority
        assert (e_acc, v_acc) == pytest.approx((90.0, 50.0), abs=0.5) and not got.below()
    assert "E3 10% 90.1 % vs 70.7 % (+19.4)" in ev.floor(("E3",), "last_real").text()


def test_a_model_below_its_floor_is_not_testable_and_is_named():
    # E3 right at its last real frame on 73 % of the sequences: above the 70.7 % floor, by less than 5 points
    runs = rows({"E3": 0.73, "V1": 0.50, "V2": 0.50})
    out = verdict(1, Evidence("c", runs), "last_real")
    assert out.verdict == R.BELOW_FLOOR == "not testable: below the floor" and out.above_floor is False
    assert out.reason.startswith(
        "E3 10% (s1, s2) less than 5 points above the step-only floor of the last real frame"
    )
    assert "E3 10% 72.9 % vs 70.7 % (+2.3); V1 10% 50.0 % vs 33.5 % (+16.5)" in out.floor
    # at padded step 10 the floor is the majority count (33.5 %): the same runs are judged there
    out = verdict(1, Evidence("c", runs), "padded_final")
    assert out.verdict not in (R.BELOW_FLOOR, R.NOT_TESTABLE) and out.above_floor is True
    # the margin is the named constant: at floor + margin exactly, judged
    assert R.FLOOR_MARGIN_PTS == 5.0
    edge = rows({"E3": 0.76, "V1": 0.50, "V2": 0.50}, spread=0.0)
    assert verdict(1, Evidence("c", edge), "last_real").verdict != R.BELOW_FLOOR


# --- claim 1: superiority by a margin, per reading ----------------------------------------------------------
def test_embodied_beats_vision_by_the_considerable_margin_or_not():
    # V near the step-only floor of the last real frame: E3's lead is more than the step number gives
    clear = rows({"E3": 0.95, "V1": 0.70, "V2": 0.72})
    ev = Evidence("as_recorded", clear)
    for reading in ("last_real", "padded_final", "all_steps"):
        out = verdict(1, ev, reading)
        assert out.verdict == R.REPRODUCED, (reading, out.reason)
    assert "E3 - V1: +25.0 [+19.6, +30.8] points" in out.reason and "paper +14.7 outside it" in out.reason
    assert "detectable at 80 % power" in out.reason and "2 vs 2 seeds, 242 sequences" in out.reason
    # 7 points: the interval straddles the margin (at padded step 10, where the null does not beat V)
    mid = rows({"E3": 0.57, "V1": 0.50, "V2": 0.40})
    out = verdict(1, Evidence("c", mid), "padded_final")
    assert out.verdict == R.MIXED and "(unresolved)" in out.reason and "(holds)" in out.reason
    assert "step-only predictor in place of the embodied rows: **not reproduced**" in out.null


def test_uninformative_when_the_null_gets_the_same_verdict_whatever_it_is():
    # V1 at 50 %: the step-only predictor (70.7 % at the last real frame) beats it by the margin too
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    out = verdict(1, Evidence("c", runs), "last_real")
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED
    assert out.reason.startswith(
        "reproduced, the verdict of the step-only predictor in place of the embodied rows"
    )
    assert "E3 70.7; V1 50.0; V2 55.0" in out.null
    # at padded step 10 the step-only predictor is the majority count, 33.5 %: it does not beat V1
    out = verdict(1, Evidence("c", runs), "padded_final")
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_REPRODUCED
    # "not reproduced" that the null shares is uninformative too
    small = rows({"E3": 0.80, "V1": 0.79, "V2": 0.79})
    out = verdict(1, Evidence("c", small), "padded_final")
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.NOT_REPRODUCED
    assert out.reason.startswith("not reproduced, the verdict of") and out.reason.count("(contradicted)") == 2


def test_the_clock_only_network_is_the_null_where_the_store_has_its_runs():
    runs = rows({"E3": 0.95, "V1": 0.70, "V2": 0.72})
    assert verdict(1, Evidence("c", runs)).verdict == R.REPRODUCED
    # a clock network that counts as well as E3: E3's lead over V is the clock's
    clock = [run("E3-clock", s, 0.94) for s in (1, 2)]
    out = verdict(1, Evidence("c", runs + clock))
    assert out.verdict == R.UNINFORMATIVE
    assert (
        "clock-only network (E3-clock, 2 seed(s)) in place of the embodied rows: **reproduced**" in out.null
    )
    # the clock's own accuracy stands beside its floor, without gating the claim
    assert out.floor.endswith("beside them, not needed: E3-clock 10% 93.8 % vs 70.7 % (+23.1)")


def test_not_converged_unknown_convergence_few_seeds_or_other_sequences_are_not_testable(monkeypatch):
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    runs[1] = run("E3", 2, 0.92, status="not learned")
    out = verdict(1, Evidence("c", runs))
    # not learned: below its floor by the convergence rule, a verdict of its own
    assert out.verdict == R.BELOW_FLOOR and "E3 10% " in out.reason and "not learned: s2 (" in out.reason
    # still learning when training ended: the verdict stands, marked provisional, as Table 1 marks the number
    runs[1] = run("E3", 2, 0.92, status="still learning")
    out = verdict(1, Evidence("c", runs))
    assert out.verdict != R.NOT_TESTABLE and out.provisional == "E3 10% s2"
    assert out.reason.startswith("† provisional: E3 10% s2 still learning when training ended")
    assert verdict(1, Evidence("c", rows({"E3": 0.90, "V1": 0.50, "V2": 0.55}))).provisional == ""
    # below the floor, the runs it used are still named
    low = rows({"E3": 0.60, "V1": 0.50, "V2": 0.55})
    low[1] = run("E3", 2, 0.61, status="still learning")
    out = verdict(1, Evidence("c", low))
    assert out.verdict == R.BELOW_FLOOR and out.provisional == "E3 10% s2"
    out = verdict(1, Evidence("c", [r for r in runs if r.seed == 1]))
    assert out.verdict == R.NOT_TESTABLE and "1 finished seed(s), 2 needed" in out.reason
    other = rows({"E3": 0.90, "V2": 0.55}) + [run("V1", s, 0.5, ids="t") for s in (1, 2)]
    out = verdict(1, Evidence("c", other))
    assert out.verdict == R.NOT_TESTABLE and "different validation sets" in out.reason
    # a diagnosis that could not be made is not "converged", and says why
    from repro.reporting.claims import evidence
    from repro.training.convergence import Diagnosis

    monkeypatch.setattr(evidence, "run_convergence", lambda r: Diagnosis.of_error(OSError("no history")))
    out = verdict(1, Evidence("c", rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})))
    assert out.verdict == R.NOT_TESTABLE and "s1 diagnosis failed: OSError: no history" in out.reason


def test_a_capture_without_what_a_reading_needs_is_not_testable_not_an_error():
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    del runs[0].captures["best"]["sequence_length"]  # the last real frame cannot be found
    out = verdict(1, Evidence("c", runs), "last_real")
    assert (
        out.verdict == R.NOT_TESTABLE and "E3 10% s1: its best capture lacks 'sequence_length'" in out.reason
    )
    assert verdict(1, Evidence("c", runs), "padded_final").verdict == R.REPRODUCED


def test_sequences_are_aligned_by_sample_id_not_by_storage_order():
    # the same right sequences stored in different orders (seeded shuffles): a paired difference of exactly 0
    runs = [run("E3", s, 0.7, base=None) for s in (1, 2)] + [run("E6", s, 0.7, base=None) for s in (3, 4)]
    ev = Evidence("c", runs)
    from repro import stats

    d = stats.paired_difference(ev.row_scores("E6", "last_real"), ev.row_scores("E3", "last_real"))
    assert d.estimate == 0 and d.low == 0 and d.high == 0


# --- reading dependence -----------------------------------------------------------------------------------
def test_a_verdict_that_depends_on_the_reading_says_so(tmp_path):
    # E3 is right at its last real frame on 95 % of the sequences, at the padded step on 52 %
    e3 = [run("E3", s, 0.52 + 0.01 * s, last_real=0.95) for s in (1, 2)]
    v = rows({"V1": 0.70, "V2": 0.70})
    ev = Evidence("c", e3 + v)
    assert verdict(1, ev, "last_real").verdict == R.REPRODUCED
    assert verdict(1, ev, "padded_final").verdict == R.UNINFORMATIVE  # not reproduced, as the null
    paths = write_claims(tmp_path, {"c": e3 + v}, None, "c", PAPER)
    table = pd.read_csv(paths["claims.csv"])
    first = table[(table["claim"] == 1) & (table["condition"] == "c")].iloc[0]
    assert first["verdict"] == R.REPRODUCED and first["depends"] == "reading"
    assert (first["verdict_last_real"], first["verdict_padded_final"]) == (R.REPRODUCED, R.UNINFORMATIVE)
    assert first["null_verdict_padded_final"] == R.NOT_REPRODUCED
    md = paths["claims.md"].read_text()
    block = md.split("## Claim 1:")[1].split("## Claim 2")[0]
    assert "The verdict depends on the reading." in block
    body = block.split("**c**:")[1]  # the verdicts, after the rule (which names padded step 10 too)
    assert body.index("last real frame (default)") < body.index("padded step 10")
    assert "Accuracy vs the step-only floor (points above it): E3 10% 95.0 % vs 70.7 % (+24.4)" in block
    assert "depends on the reading" in md.split("## Claim 1:")[0]  # in the summary table too
    # a verdict that is the same on every reading has no such line
    same = write_claims(tmp_path, {"c": rows({"E3": 0.95, "V1": 0.70, "V2": 0.70})}, None, "c", PAPER)
    assert "depends on the reading" not in same["claims.md"].read_text().split("## Claim 2")[0]


# --- claim 3: equivalence of accuracy, MSE by seeds, beside the one-stream models -------------------------
# frames only (joints zeroed) well above its floor; joints only at its floor: the frames carry the count
STREAMS = [run("E3-frames", s, 0.80) for s in (1, 2)] + [run("E3-joints", s, 0.72) for s in (1, 2)]
E3_MSE = [run("E3", s, a, m) for s, a, m in ((1, 0.90, 1.70), (2, 0.91, 1.80))]
E6_MSE = [run("E6", s, a, m) for s, a, m in ((1, 0.88, 2.10), (2, 0.90, 2.20))]


def test_shuffled_joints_without_the_one_stream_models_is_judged_against_a_model_that_uses_no_joints():
    # no E3-frames runs: the null puts the step-only predictor in place of E3 and E6, which no shuffle can
    # hurt: an equivalence it meets by construction, so a verdict that rests on it is uninformative
    out = verdict(3, Evidence("c", E3_MSE + E6_MSE))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED, out.reason
    assert out.reason.startswith(
        "reproduced on the 1 of 2 parts it has values for, the verdict of the step-only predictor"
    )
    assert "E3 - E3-frames (the joints add): not measured (E3-frames 10%: no finished runs)" in out.ours
    # mixed (equivalent, but the MSE no worse) is uninformative too: the null shares the accuracy part
    same_mse = [run("E6", s, a, m) for s, a, m in ((1, 0.90, 1.60), (2, 0.91, 1.70))]
    out = verdict(3, Evidence("c", E3_MSE + same_mse))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED
    assert (
        out.reason.startswith("reproduced on the 1 of 2 parts")
        and "joint MSE" in out.reason.split("(holds)")[1]
    )
    # an E6 that loses 10 points: not what the null gets, judged
    low = [run("E6", s, a, m) for s, a, m in ((1, 0.80, 2.10), (2, 0.81, 2.20))]
    out = verdict(3, Evidence("c", E3_MSE + low))
    assert out.verdict == R.MIXED and "E6 - E3: -9.9" in out.reason.split("(contradicted)")[0]


def test_shuffled_joints_equivalence_and_mse_read_beside_what_each_stream_carries():
    # the joint MSE as logged (`best/val/joint_mse_x100`): already in the paper's x10^-2 (E3 1.70, E6 2.08)
    ev = Evidence("c", E3_MSE + E6_MSE + STREAMS)
    out = verdict(3, ev)
    # E6 equivalent to E3 and worse at the joints, while E3 without joints loses 10 points: the shuffled
    # joints keep what the joints add, which the frames-only null does not: judged, and reproduced
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_REPRODUCED, out.reason
    assert out.null.startswith("E3-frames in place of E6: **not reproduced**")
    assert "TOST at 0.05" in out.reason and "joint MSE" in out.reason and "seeds only" in out.reason
    assert "E6 - E3 joint MSE: +0.4 [" in out.reason  # in x10^-2, as the paper's 2.08 - 1.70
    assert "MSE x10^-2 E3 1.75" in out.ours and "E6 2.15" in out.ours and "E3-frames 80.2" in out.ours
    assert "E3 - E3-frames (the joints add): +10." in out.ours
    assert "E3 - E3-joints (the frames add): +18." in out.ours
    # the one-stream models stand beside their floor too, without gating the claim (E3-joints is below it)
    assert out.floor.endswith(
        "beside them, not needed: E3-frames 10% 80.2 % vs 70.7 % (+9.5); E3-joints 10% 71.9 % vs 70.7 % (+1.2)"
    )
    # the equivalence is judged on the 90 % interval (two one-sided tests at 0.05), not the 95 % one
    from repro import stats

    a, b = ev.row_scores("E6", "last_real"), ev.row_scores("E3", "last_real")
    i90, i95 = stats.paired_difference(a, b, level=0.90), stats.paired_difference(a, b)
    assert i90.text() != i95.text() and f"E6 - E3: {i90.text()} points" in out.reason
    # an E3 that counts as well without its joints: E6 = E3 is what a model with no joints gets: uninformative
    frames = [run("E3-frames", s, a) for s, a in ((1, 0.90), (2, 0.91))]
    out = verdict(3, Evidence("c", E3_MSE + E6_MSE + frames + STREAMS[2:]))
    assert out.verdict == R.UNINFORMATIVE and out.null.startswith("E3-frames in place of E6: **reproduced**")
    # a frames-only E3 that has not learned (below its floor) is still the null: E3 needs its joints
    unlearned = [run("E3-frames", s, 0.60, status="not learned") for s in (1, 2)]
    out = verdict(3, Evidence("c", E3_MSE + E6_MSE + unlearned))
    assert out.verdict == R.REPRODUCED and out.null.startswith("E3-frames in place of E6: **not reproduced**")
    assert "E3 - E3-frames (the joints add): +30." in out.ours and "E3-frames 59.9 [" in out.ours
    assert out.floor.endswith("beside them, not needed: E3-frames 10% 59.9 % vs 70.7 % (-10.7)")
    # E6 loses 10 points and E3-frames 10: the shuffle costs what removing the joints costs, as the null does
    low = [run("E6", s, a, m) for s, a, m in ((1, 0.80, 2.10), (2, 0.81, 2.20))]
    out = verdict(3, Evidence("c", E3_MSE + low + STREAMS))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.NOT_REPRODUCED
    # the official code's shuffle is its own labelled line, not testable without its runs
    out = verdict(3, Evidence("c", E3_MSE + E6_MSE + STREAMS), variant="E6-within")
    assert out.verdict == R.NOT_TESTABLE and "E6-within 10%: 0 finished seed(s)" in out.reason
    within = [dataclasses.replace(r, row="E6-within", run_id=f"w{r.seed}") for r in E6_MSE]
    out = verdict(3, Evidence("c", E3_MSE + within + STREAMS), variant="E6-within")
    assert out.verdict == R.REPRODUCED and out.null.startswith("E3-frames in place of E6-within")


# --- claim 4: two intervals and a sign -----------------------------------------------------------------------
def test_curriculum_e3_above_both_by_interval_and_e1_e2_by_sign_only():
    ok = rows({"E3": 0.90, "E1": 0.80, "E2": 0.79})  # E1 - E2 = 1 point: unresolvable, its sign counts
    out = verdict(4, Evidence("c", ok))
    assert out.verdict == R.REPRODUCED and "sign of the estimate only" in out.reason
    assert out.null_verdict == R.NOT_REPRODUCED  # every row embodied: the null's differences are 0
    flipped = rows({"E3": 0.80, "E1": 0.89, "E2": 0.90})
    out = verdict(4, Evidence("c", flipped))
    assert out.verdict == R.UNINFORMATIVE and out.reason.startswith("not reproduced, the verdict of")


def test_pretraining_without_pretrained_rows_says_why():
    out = verdict(2, Evidence("c", rows({"E3": 0.9, "V1": 0.5})))
    assert out.verdict == R.NOT_TESTABLE and "ImageNet" in out.reason


# --- claim 5: the curves ------------------------------------------------------------------------------------
def sig(mid: float, low: float, high: float, width: float = 3.0) -> np.ndarray:
    return low + (high - low) / (1 + np.exp(-(EPOCHS - mid) / width))


def curve_runs(e_curve: np.ndarray, v_curve: np.ndarray) -> list[RunRecord]:
    key = "val/true_final_accuracy"
    return [run("E3", s, 0.9, history={key: e_curve}) for s in (1, 2)] + [
        run("V1", s, 0.6, history={key: v_curve}) for s in (1, 2)
    ]


def test_latent_period_sharp_rise_and_early_vision_plateau():
    from repro.data.ceilings import floors

    majority = np.bincount(TRUTH).max() / N_SEQ
    # "chance" on the default reading (the last real frame) is the step-only floor: a network that knows only
    # the step number scores the counts its prior favours at their own step
    chance = floors(TRUTH, TRUTH)["last_real"]
    assert chance > majority
    late_sharp = sig(40, chance, 0.99)  # at the clock's level until epoch 30, then a sharp rise in ~20 epochs
    v_early = sig(10, majority, 0.65)
    out = verdict(5, Evidence("c", curve_runs(late_sharp, v_early)))
    assert out.verdict == R.REPRODUCED, out.reason
    assert (
        "E3 latent period" in out.reason and '20-50 needed, the paper\'s "approximately 20-50"' in out.reason
    )
    # the null's flat curve at the floor has no latent period: it is not testable, and cannot match
    assert out.null_verdict == R.NOT_TESTABLE and "never rises above the clock's level" in out.null
    # an embodied curve that rises from the start, slowly: no latent period, no sharp transition
    slow = chance + 0.06 + (0.99 - chance - 0.06) * EPOCHS / EPOCHS[-1]
    out = verdict(5, Evidence("c", curve_runs(slow, v_early)))
    assert out.verdict == R.MIXED and out.reason.count("(contradicted)") == 2
    # a latent period of 15 epochs is below the 20-epoch bound
    assert latent_period(pd.Series(sig(17.5, chance, 0.99, 1.0), EPOCHS), chance) == 15
    # a vision-only curve that keeps rising late
    v_late = sig(200, majority, 0.65, 20.0)
    out = verdict(5, Evidence("c", curve_runs(late_sharp, v_late)))
    assert out.verdict == R.MIXED and "V1 gains" in out.reason.split("(holds)")[-1]


def test_a_curve_that_never_leaves_the_floor_has_no_latent_period():
    from repro.data.ceilings import floors

    chance = floors(TRUTH, TRUTH)["last_real"]
    majority = np.bincount(TRUTH).max() / N_SEQ
    # a curve that only reaches the step-only floor + 2 points has not left its latent period: no length
    at_floor = sig(20, majority, chance + 0.02)
    assert latent_period(pd.Series(at_floor, EPOCHS), chance) is None
    out = verdict(5, Evidence("c", curve_runs(np.full(len(EPOCHS), chance), sig(10, majority, 0.65))))
    assert (
        out.verdict == R.NOT_TESTABLE
        and "E3 10% s1: its curve never rises above the clock's level" in out.reason
    )
    # a part that cannot be computed after the gate keeps the models' distance to the floor
    assert out.above_floor is True and "E3 10% 90.1 % vs 70.7 %" in out.floor
    # a best capture below the floor is not testable before any curve is read
    low = [run("E3", s, 0.72, history={"val/true_final_accuracy": sig(80, chance, 0.99)}) for s in (1, 2)]
    out = verdict(5, Evidence("c", low + curve_runs(sig(80, chance, 0.99), sig(10, majority, 0.65))[2:]))
    assert out.verdict == R.BELOW_FLOOR and "E3 10% 71.9 % vs 70.7 % (+1.2)" in out.floor


def test_latent_period_is_checked_against_the_clock_only_network():
    from repro.data.ceilings import floors

    chance = floors(TRUTH, TRUTH)["last_real"]
    majority = np.bincount(TRUTH).max() / N_SEQ
    late_sharp, key = sig(40, chance, 0.99), "val/true_final_accuracy"
    runs = curve_runs(late_sharp, sig(10, majority, 0.65))

    def clock(curve: np.ndarray) -> list[RunRecord]:
        return [run("E3-clock", s, 0.71, history={key: curve}) for s in (1, 2)]

    # a clock network stays at the floor: it has no latent period, and E3's is its own
    out = verdict(5, Evidence("c", runs + clock(np.full(len(EPOCHS), chance))))
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_TESTABLE
    assert "clock-only network (E3-clock, 2 seed(s))" in out.null and "never rises" in out.null
    # a clock network with E3's curve: the latent period and the rise need no inputs: uninformative
    out = verdict(5, Evidence("c", runs + clock(late_sharp)))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED


# --- claim 6: per-number accuracy at the last real frame ------------------------------------------------------
CAPTURE_EPOCHS = (5, 25, 50, 100, 150, 200, 250)


def number_capture(acc: dict[int, float], seed: int, steps: bool = True) -> dict:
    """A capture right on the easiest ``acc[n]`` share of the sequences of ``n`` balls: at the last real frame
    (every step) for a model with per-step predictions, whose padded step 10 is right everywhere."""
    right = np.zeros(N_SEQ, dtype=bool)
    for n, a in acc.items():
        at = np.flatnonzero(TRUTH == n)
        right[at[np.argsort(RANK[at])][: round(a * len(at))]] = True
    labels = np.minimum(np.arange(11)[None, :], TRUTH[:, None])
    cap = {"ball_count": TRUTH, "sequence_length": TRUTH + 1,
           "sample_id": np.array([f"s{i:03d}" for i in range(N_SEQ)])}  # fmt: skip
    if steps:
        cap |= {"final_pred": TRUTH, "step_pred": np.where(right[:, None], labels, labels + 1)}
    else:
        cap["final_pred"] = np.where(right, TRUTH, TRUTH % 10 + 1)
    order = np.random.default_rng(seed).permutation(N_SEQ)
    return {k: v[order] for k, v in cap.items()}


def per_number_runs(e, v) -> list[RunRecord]:
    """E3 and V1 runs whose epoch captures hold ``e(epoch)`` and ``v(epoch)``: number -> accuracy."""

    def caps(of, steps: bool, seed: int) -> dict:
        return {f"epoch_{t:03d}": number_capture(of(t), seed + t, steps) for t in CAPTURE_EPOCHS}

    return [run("E3", s, 0.9, base=None, captures=caps(e, True, s)) for s in (1, 2)] + [
        run("V1", s, 0.5, base=None, captures=caps(v, False, s)) for s in (1, 2)
    ]


CLOCK = {n: float(n <= 4) for n in range(1, 11)}  # the step-only predictor at the last real frame


def sequential(t: int) -> dict[int, float]:
    return CLOCK | {n: float(t >= 25 * (n - 4)) for n in range(5, 11)}  # 5 at epoch 25, ..., 10 at 150


def partial(t: int) -> dict[int, float]:
    return {n: 0.6 - 0.03 * n for n in range(1, 11)}  # 0.27-0.57 everywhere


def test_per_number_sequential_all_or_none_for_e_and_partial_for_v():
    out = verdict(6, Evidence("c", per_number_runs(sequential, partial)))
    assert out.verdict == R.REPRODUCED, out.reason
    assert "E3 number (5-10) vs first epoch at 50 %" in out.reason
    # gradual ramps beyond the clock: in sequence, but with partial knowledge everywhere: not all-or-none
    ramps = lambda t: CLOCK | {n: float(np.clip((t - 15 * (n - 4)) / 250, 0, 1)) for n in range(5, 11)}  # noqa: E731
    out = verdict(6, Evidence("c", per_number_runs(ramps, partial)))
    assert out.verdict == R.MIXED and "all-or-none" in out.reason.split("(contradicted)")[0]
    # V near zero on 9 and 10 early on
    v_zero = lambda t: partial(t) | {9: 0.0, 10: 0.0}  # noqa: E731
    out = verdict(6, Evidence("c", per_number_runs(sequential, v_zero)))
    assert out.verdict == R.MIXED and "V1 early accuracy on 9" in out.reason.split("(contradicted)")[0]


def test_per_number_reads_the_last_real_frame_and_a_clock_does_not_pass():
    # an E3 that knows 1-4 from the step alone (the clock) and nothing more: sequential and all-or-none on
    # 1-10 by construction, so the rule reads the numbers the clock gets wrong, and finds none acquired
    out = verdict(6, Evidence("c", per_number_runs(lambda t: CLOCK, partial)))
    assert out.verdict == R.NOT_TESTABLE and "E3 reaches 50 % on none of 5-10" in out.reason
    # the captures' padded step 10 is right on every sequence: read there, every number would be known at once
    runs = per_number_runs(sequential, partial)
    assert (runs[0].captures["epoch_005"]["final_pred"] == runs[0].captures["epoch_005"]["ball_count"]).all()
    out = verdict(6, Evidence("c", runs))
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_TESTABLE
    assert "E3 reaches 50 % on none of 5-10" in out.null


def clock_runs(of) -> list[RunRecord]:
    """Clock-only networks (E3-clock) whose epoch captures hold ``of(epoch)``: number -> accuracy."""
    return [run("E3-clock", s, 0.71, base=None,
                captures={f"epoch_{t:03d}": number_capture(of(t), s + t) for t in CAPTURE_EPOCHS})
            for s in (1, 2)]  # fmt: skip


def test_per_number_is_checked_against_the_clock_only_network():
    runs = per_number_runs(sequential, partial)
    # a clock network that knows 1-4 only, as it must: it acquires none of 5-10, so E3's order is its own
    out = verdict(6, Evidence("c", runs + clock_runs(lambda t: CLOCK)))
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_TESTABLE
    assert "clock-only network (E3-clock, 2 seed(s))" in out.null and "none of 5-10" in out.null
    # a clock network with E3's pattern (the rule would then be met without the inputs): uninformative
    out = verdict(6, Evidence("c", runs + clock_runs(sequential)))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED


# --- claims 7-9: bands around the paper's numbers ------------------------------------------------------------
def headline(values: dict[str, tuple[float, ...]]) -> dict[str, QuantityBaselines]:
    """quantity -> (trained, baseline[, step-matched]); the step-matched value is the trained one unless given."""
    return {
        q: QuantityBaselines(q, None, v[0], v[1], v[2] if len(v) > 2 else v[0]) for q, v in values.items()
    }


E3_RUNS = [run("E3", s, 0.9) for s in (1, 2)]
RSA = {"RSA ρ, lowest condition": (0.66, 0.20), "RSA ρ, highest condition": (0.76, 0.3),
       "distance vs ratio: linear R²": (0.85, 0.1), "distance vs ratio: Weber R²": (0.84, 0.1),
       "adjacent distance: log-fit R²": (0.45, 0.1), "adjacent distance: linear-fit R²": (0.25, 0.2)}  # fmt: skip


def test_rsa_claim_is_two_sided_and_uninformative_when_the_baseline_meets_it():
    out = verdict(8, Evidence("c", E3_RUNS, headline(RSA)))
    assert out.verdict == R.REPRODUCED and out.null_verdict == R.NOT_REPRODUCED
    too_high = RSA | {"RSA ρ, highest condition": (0.95, 0.3)}  # above 0.76 + 0.1: not the paper's number
    out = verdict(8, Evidence("c", E3_RUNS, headline(too_high)))
    assert out.verdict == R.MIXED and "RSA ρ, highest condition in [0.66, 0.86]" in out.reason
    free = {q: (t, t) for q, (t, _) in RSA.items()}
    out = verdict(8, Evidence("c", E3_RUNS, headline(free)))
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED
    # a baseline that is mixed as the trained model is: uninformative too
    both_high = too_high | {"RSA ρ, highest condition": (0.95, 0.95)}
    out = verdict(8, Evidence("c", E3_RUNS, headline({q: (v[0], v[0] if q != "RSA ρ, highest condition" else v[1])
                                                     for q, v in both_high.items()})))  # fmt: skip
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.MIXED


def test_rsa_and_phase_are_judged_step_matched_too():
    # at the true final step the RSA is in the band; step-matched (padded step 10) it is not: a step code
    step_code = RSA | {
        "RSA ρ, lowest condition": (0.66, 0.2, 0.30),
        "RSA ρ, highest condition": (0.76, 0.3, 0.40),
    }
    out = verdict(8, Evidence("c", E3_RUNS, headline(step_code)))
    assert out.verdict == R.MIXED
    assert (
        "RSA ρ, lowest condition in [0.56, 0.76] (paper 0.66 ± 0.1) (step-matched): 0.30 (contradicted)"
        in out.reason
    )
    head = headline(
        rotation("official", 0.85, 22.0, 0.7) | {"phase vs count r (10%, official)": (0.85, 0.1, 0.43)}
    )
    out = verdict(9, Evidence("c", E3_RUNS, head), variant="10 %")
    assert out.verdict == R.MIXED and "phase vs count r (10%, official) ≥ 0.80" in out.reason
    assert (
        "(step-matched): 0.43 (contradicted)" in out.reason
        and "r 10%, official (step-matched) 0.43" in out.ours
    )
    # a step code that the earliest capture has at the true final step too: ours on the parts the null has
    # values for (the true final step) is its verdict: uninformative, though the step-matched parts fail
    early = {q: (v[0], v[0], *v[2:]) for q, v in step_code.items()}
    out = verdict(8, Evidence("c", E3_RUNS, headline(early | {q: (t, t) for q, (t, _) in RSA.items()
                                                              if q not in step_code})))  # fmt: skip
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.REPRODUCED
    assert out.reason.startswith(
        "reproduced on the 6 of 12 parts it has values for, the verdict of the earliest"
    )
    assert "(step-matched): 0.30 (contradicted)" in out.reason
    missing = headline({q: (t, b, math.nan) for q, (t, b) in RSA.items()})
    out = verdict(8, Evidence("c", E3_RUNS, missing))
    assert out.verdict == R.NOT_TESTABLE and "(step-matched): no value" in out.reason


def test_headline_claims_are_gated_on_e3s_floor():
    low = [run("E3", s, 0.60) for s in (1, 2)]
    out = verdict(8, Evidence("c", low, headline(RSA)))
    assert out.verdict == R.BELOW_FLOOR and "E3 10% 59.9 % vs 70.7 % (-10.7)" in out.floor


def test_selective_units_bands():
    ok = {"positive detector share": (0.30, 0.0), "negative detector share": (0.25, 0.0),
          "positive detectors: log-fit R²": (0.92, 0.1), "negative detectors: log-fit R²": (0.85, 0.1),
          "positive detectors: linear-fit R²": (0.8, 0.2), "negative detectors: linear-fit R²": (0.7, 0.2)}  # fmt: skip
    assert verdict(7, Evidence("c", E3_RUNS, headline(ok))).verdict == R.REPRODUCED
    many = ok | {"positive detector share": (0.60, 0.0)}  # twice the paper's share
    assert verdict(7, Evidence("c", E3_RUNS, headline(many))).verdict == R.MIXED


def rotation(method: str, r: float, slope: float, omega: float) -> dict[str, tuple[float, float]]:
    return {f"phase vs count r (10%, {method})": (r, 0.1), f"phase slope deg/count (10%, {method})": (slope, 1.0),
            f"rotation frequency ω rad/step (E3, top layer, {method})": (omega, 4.0)}  # fmt: skip


def test_rotation_per_jpca_method_with_r_slope_and_omega(tmp_path):
    head = headline(rotation("official", 0.85, 22.0, 0.7) | rotation("churchland", 0.85, 16.0, 0.44))
    ev = Evidence("c", E3_RUNS, head)
    claim = next(c for c in claims(PAPER) if c.number == 9 and c.variant == "10 % data")
    assert claim.labels(ev) == ["official", "churchland"]
    assert evaluate(claim, ev, "official").verdict == R.REPRODUCED
    out = evaluate(claim, ev, "churchland")  # slope 16.0 below 22.2 - 25 %
    assert out.verdict == R.MIXED and "phase slope (10%, churchland) in [16.6, 27.8]" in out.reason
    omega = next(c for c in claims(PAPER) if c.number == 9 and c.variant == "ω")
    assert evaluate(omega, ev, "official").verdict == R.REPRODUCED
    out = evaluate(omega, ev, "churchland")  # 0.44 below [0.5, 0.9], and so is the baseline's 4.0
    assert out.verdict == R.UNINFORMATIVE and out.null_verdict == R.NOT_REPRODUCED
    low_r = headline(rotation("official", 0.79, 22.0, 0.7))  # below 0.873 - 0.075
    assert verdict(9, Evidence("c", E3_RUNS, low_r), variant="10 %").verdict == R.MIXED
    steep = headline(rotation("official", 0.9, 30.6, 0.7))  # the 100 % slope, not the 10 % one (22.2 +- 25 %)
    out = verdict(9, Evidence("c", E3_RUNS, steep), variant="10 %")
    assert out.verdict == R.MIXED and "phase slope (10%, official) in [16.6, 27.8]" in out.reason
    frame = pd.DataFrame([{"quantity": q.quantity, "ours": q.trained, "baseline": q.baseline,
                           "step_matched": q.step_matched} for q in head.values()])  # fmt: skip
    paths = write_claims(tmp_path, {"c": E3_RUNS}, frame, "c", PAPER)
    block = paths["claims.md"].read_text().split("## Claim 9 (10 % data)")[1].split("## Claim 9 (ω)")[0]
    assert "The verdict depends on the jPCA method." in block and "churchland jPCA: **mixed**" in block


def test_headline_claims_without_headline_numbers_say_how_to_get_them():
    out = verdict(9, Evidence("shuffled", E3_RUNS, None), variant="10 %")
    assert out.verdict == R.NOT_TESTABLE and "make figures CONDITIONS=shuffled" in out.reason
    assert verdict(10, Evidence("c", E3_RUNS)).verdict == R.NOT_TESTABLE


# --- the files -----------------------------------------------------------------------------------------------
def test_write_claims_one_line_per_claim_and_condition_and_a_quote_for_every_claim(tmp_path):
    runs = rows({"E3": 0.95, "V1": 0.70, "V2": 0.72})
    shuffled = rows({"E3": 0.50, "V1": 0.50, "V2": 0.55})
    head = pd.DataFrame([{"quantity": "RSA ρ, lowest condition", "paper": 0.66, "ours": 0.7, "ours_std": 0.0,
                          "n_seeds": 2, "baseline": 0.1, "step_matched": 0.6}])  # fmt: skip
    paths = write_claims(tmp_path, {"as_recorded": runs, "shuffled": shuffled}, head, "as_recorded", PAPER)
    table = pd.read_csv(paths["claims.csv"])
    n_claims = len(claims(PAPER))
    assert len(table) == 2 * n_claims and sorted(set(table["claim"])) == list(range(1, 12))
    for reading in ("last_real", "padded_final", "all_steps"):
        fields = ("verdict", "reason", "ours", "floor", "above_floor", "null", "null_verdict")
        assert {f"{f}_{reading}" for f in fields} <= set(table.columns)
    first = table[table["claim"] == 1].set_index("condition")
    assert first.loc["as_recorded", "verdict"] == R.REPRODUCED
    assert first.loc["shuffled", "verdict"] == R.BELOW_FLOOR
    assert (tmp_path / "headline_as_recorded.csv").is_file()
    md = paths["claims.md"].read_text()
    assert (
        "| # | claim | best (as_recorded) | last (as_recorded) | late (as_recorded) | max, optimistic (as_recorded) | "
        "best (shuffled) |" in md
    )
    blocks = md.split("\n## Claim ")[1:]
    assert len(blocks) == n_claims
    for claim, block in zip(claims(PAPER), blocks, strict=True):
        assert f'> "{claim.quote}" ({claim.section})' in block and f"Rule: {claim.rule}." in block
    assert (
        "**shuffled**: **not testable: below the floor**" in blocks[0]
        and "uninformative" in md.split("\n## ")[0]
    )
    # the header counts the verdicts that rest on models above their floor
    judged = int((~table["verdict"].isin([R.BELOW_FLOOR, R.NOT_TESTABLE])).sum())
    below = int((table["verdict"] == R.BELOW_FLOOR).sum())
    assert judged >= 1 and below >= 1
    assert (
        f"**{judged} of {2 * n_claims} verdicts rest on models above their step-only floor**"
        in md.split("\n## ")[0]
    )
    assert f"{below} are not testable because a model it needs is below its floor" in md
    # every section with a verdict reached or gated shows its models' distance to the floor
    judged_verdicts = (R.REPRODUCED, R.MIXED, R.NOT_REPRODUCED, R.UNINFORMATIVE, R.BELOW_FLOOR)
    reached = [b for b in blocks if any(f"**{v}**." in b for v in judged_verdicts)]
    assert len(reached) >= 2
    for block in reached:
        assert "Accuracy vs the step-only floor (points above it): E3 10% " in block, block[:80]


PAPER_TEX = Path(__file__).resolve().parents[1] / "../shared/paper/minimal_embodiment_number_concepts.tex"


@pytest.mark.skipif(not PAPER_TEX.is_file(), reason="the paper's source is not beside this clone")
def test_every_quote_is_the_papers_own_words():
    # the quotes are data in the package (it never reads the paper): each fragment must be verbatim in it
    text = " ".join(PAPER_TEX.read_text().split())
    for tex, plain in (("\\%", "%"), ("$", ""), ("--", "-"), ("\\rho", "ρ"), ("R^2", "R²"), ("^\\circ", "°"),
                       ("``", '"'), ("''", '"')):  # fmt: skip
        text = text.replace(tex, plain)
    for claim in claims(PAPER):
        for fragment in re.split(r"\s*\[[^\]]*\]\s*|; ", claim.quote):
            assert fragment.strip(" ,;") in text, (claim.number, fragment)
