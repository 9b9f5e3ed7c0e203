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
from repro.figures import claims as C
from repro.figures.untrained import QuantityBaselines
from repro.stats import Interval
from repro.store import RunRecord
from repro.training.convergence import RULE_VERSION

PAPER = {(r, f): 50.0 for r in ("E1", "E2", "E3", "E4", "E5", "E6", "E9", "V1", "V2", "V3") for f in (0.1,)}
PAPER |= {("E3", 0.1): 90.1, ("E1", 0.1): 85.7, ("E2", 0.1): 84.0, ("V1", 0.1): 75.4, ("V2", 0.1): 77.9}
N_SEQ = 242
TRUTH = np.arange(N_SEQ) % 10 + 1  # counts 1-10
RANK = np.random.default_rng(0).permutation(N_SEQ)  # one difficulty order: rows' right sequences are nested
EPOCHS = np.arange(5, 305, 5)


def capture(acc: float, last_real: float | None = None, order_seed: int = 0, ids: str = "s") -> dict:
    """A capture whose padded-step prediction is right on the easiest ``acc`` share of the sequences, and whose
    step predictions are right (at every step) on the easiest ``last_real`` share; stored in a shuffled order."""
    right = RANK < round(acc * N_SEQ)
    right_steps = RANK < round((acc if last_real is None else last_real) * N_SEQ)
    labels = np.minimum(np.arange(11)[None, :], TRUTH[:, None])
    cap = {
        "ball_count": TRUTH,
        "sequence_length": TRUTH + 1,
        "final_pred": np.where(right, TRUTH, TRUTH % 10 + 1),
        "step_pred": np.where(right_steps[:, None], labels, labels + 1),
        "sample_id": np.array([f"{ids}{i:03d}" for i in range(N_SEQ)]),
    }
    order = np.random.default_rng(order_seed).permutation(N_SEQ)
    return {k: v[order] for k, v in cap.items()}


@dataclasses.dataclass
class CapturedRun(RunRecord):
    """A run whose captures are in memory (a store would download them)."""

    captures: dict = dataclasses.field(default_factory=dict, repr=False)

    def hidden_states(self, name: str) -> dict:
        return self.captures[name]


def run(row: str, seed: int, acc: float, mse: float = 0.017, status: str = "converged",
        last_real: float | None = None, base: float | None = 0.1, ids: str = "s",
        history: dict[str, np.ndarray] | None = None) -> RunRecord:  # fmt: skip
    frame = pd.DataFrame(index=pd.Index(EPOCHS, name="epoch"))
    for key, values in (history or {}).items():
        frame[key] = values
    caps = {"best": capture(acc, last_real, seed, ids)}
    if base is not None:
        caps["epoch_001"] = capture(base, None, seed + 100, ids)
    tags = {"convergence": status, "convergence_reason": "r", "convergence_rule": RULE_VERSION}
    return CapturedRun(f"{row}{seed}", row, 0.1, seed, catalogue_row(row).model_kind, best={ACC: acc, MSE: mse},
                       tags=tags, history=frame, artifacts=[f"hidden_states/{n}.npz" for n in caps],
                       captures=caps)  # fmt: skip


def rows(values: dict[str, float], spread: float = 0.01, **kw) -> list[RunRecord]:
    return [run(r, s, v + spread * (s - 1.5), **kw) for r, v in values.items() for s in (1, 2)]


def verdict(number: int, ev: C.Evidence, label: str | None = None, variant: str = "") -> C.Outcome:
    claim = next(c for c in C.claims(PAPER) if c.number == number and c.variant.startswith(variant))
    return C.evaluate(claim, ev, label if label is not None else claim.labels(ev)[0])


# --- the rules at their boundaries -----------------------------------------------------------------------
def iv(low: float, high: float) -> Interval:
    return Interval((low + high) / 2, low, high, 2.0, (3, 3), N_SEQ)


def test_superiority_margin_and_equivalence_bounds_are_strict():
    assert C.superiority(iv(5.01, 12), "d", 5).outcome == C.HOLDS
    assert C.superiority(iv(5.0, 12), "d", 5).outcome == C.UNRESOLVED  # the bound must be exceeded
    assert C.superiority(iv(-1, 4.99), "d", 5).outcome == C.CONTRADICTED  # below the margin, though above 0
    assert "paper +14.7 outside" in C.superiority(iv(6, 12), "d", 5, 14.7).text
    assert "paper +10.0 inside" in C.superiority(iv(6, 12), "d", 5, 10.0).text
    assert C.equivalence(iv(-4.99, 4.99), "d").outcome == C.HOLDS
    assert C.equivalence(iv(-4.0, 5.0), "d").outcome == C.UNRESOLVED
    assert C.equivalence(iv(5.0, 9.0), "d").outcome == C.CONTRADICTED
    assert C.equivalence(iv(-9.0, -5.0), "d").outcome == C.CONTRADICTED
    assert C.sign_only(iv(-3, 5), "d").outcome == C.HOLDS  # estimate +1: the sign alone
    assert (
        "detectable at 80 % power: 10.7 points (3 vs 3 seeds, 242 sequences)"  # (t_.975,2 + t_.8,2) x 2
        in C.sign_only(iv(-3, 5), "d").text
    )


# --- claim 1: superiority by a margin, per reading ----------------------------------------------------------
def test_embodied_beats_vision_by_the_considerable_margin_or_not():
    clear = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    ev = C.Evidence("as_recorded", clear)
    for reading in ("last_real", "padded_final", "all_steps"):
        out = verdict(1, ev, reading)
        assert out.verdict == C.REPRODUCED, (reading, out.reason)
    assert "E3 - V1: +40.1" in out.reason and "paper +14.7 outside it" in out.reason
    assert "detectable at 80 % power" in out.reason and "2 vs 2 seeds, 242 sequences" in out.reason
    # 1 point better: above 0, but the considerable margin is not met and the upper bound is below it
    small = rows({"E3": 0.51, "V1": 0.50, "V2": 0.50})
    out = verdict(1, C.Evidence("c", small))
    assert out.verdict == C.NOT_REPRODUCED and out.reason.count("(contradicted)") == 2
    # 7 points: the interval straddles the margin
    mid = rows({"E3": 0.57, "V1": 0.50, "V2": 0.40})
    out = verdict(1, C.Evidence("c", mid))
    assert out.verdict == C.MIXED and "(unresolved)" in out.reason and "(holds)" in out.reason


def test_uninformative_when_the_near_untrained_baseline_meets_it_too():
    trained = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55}, base=0.1)
    out = verdict(1, C.Evidence("c", trained))
    assert out.verdict == C.REPRODUCED and out.baseline_meets is False
    # the earliest captures already differ by 40 points: the trained difference does not show learning
    e3 = [run("E3", s, 0.90, base=0.60) for s in (1, 2)]
    v = [run(r, s, 0.50, base=0.10) for r in ("V1", "V2") for s in (1, 2)]
    out = verdict(1, C.Evidence("c", e3 + v))
    assert out.verdict == C.UNINFORMATIVE and out.baseline_meets is True
    assert "baseline meets every part too" in out.reason
    # no earliest capture: nothing to compare against, the verdict stands
    bare = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55}, base=None)
    out = verdict(1, C.Evidence("c", bare))
    assert out.verdict == C.REPRODUCED and out.baseline_meets is None


def test_not_converged_unknown_convergence_few_seeds_or_other_sequences_are_not_testable(monkeypatch):
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    runs[1] = run("E3", 2, 0.92, status="not learned")
    out = verdict(1, C.Evidence("c", runs))
    assert out.verdict == C.NOT_TESTABLE and "E3 10% not converged (s2 not learned)" in out.reason
    # still learning when training ended: the verdict stands, marked provisional, as Table 1 marks the number
    runs[1] = run("E3", 2, 0.92, status="still learning")
    out = verdict(1, C.Evidence("c", runs))
    assert out.verdict != C.NOT_TESTABLE and out.provisional == "E3 10% s2"
    assert out.reason.startswith("† provisional: E3 10% s2 still learning when training ended")
    assert verdict(1, C.Evidence("c", rows({"E3": 0.90, "V1": 0.50, "V2": 0.55}))).provisional == ""
    out = verdict(1, C.Evidence("c", [r for r in runs if r.seed == 1]))
    assert out.verdict == C.NOT_TESTABLE and "1 finished seed(s), 2 needed" in out.reason
    other = rows({"E3": 0.90, "V2": 0.55}) + [run("V1", s, 0.5, ids="t") for s in (1, 2)]
    out = verdict(1, C.Evidence("c", other))
    assert out.verdict == C.NOT_TESTABLE and "different validation sets" in out.reason
    # a diagnosis that could not be made is not "converged", and says why
    from repro.training.convergence import Diagnosis

    monkeypatch.setattr(C, "run_convergence", lambda r: Diagnosis.of_error(OSError("no history")))
    out = verdict(1, C.Evidence("c", rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})))
    assert out.verdict == C.NOT_TESTABLE and "s1 diagnosis failed: OSError: no history" in out.reason


def test_a_capture_without_what_a_reading_needs_is_not_testable_not_an_error():
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    del runs[0].captures["best"]["sequence_length"]  # the last real frame cannot be found
    out = verdict(1, C.Evidence("c", runs), "last_real")
    assert (
        out.verdict == C.NOT_TESTABLE and "E3 10% s1: its best capture lacks 'sequence_length'" in out.reason
    )
    assert verdict(1, C.Evidence("c", runs), "padded_final").verdict == C.REPRODUCED


def test_sequences_are_aligned_by_sample_id_not_by_storage_order():
    # the same right sequences stored in different orders (seeded shuffles): a paired difference of exactly 0
    runs = [run("E3", s, 0.7, base=None) for s in (1, 2)] + [run("E6", s, 0.7, base=None) for s in (3, 4)]
    ev = C.Evidence("c", runs)
    from repro import stats

    d = stats.paired_difference(C.row_scores(ev, "E6", "last_real"), C.row_scores(ev, "E3", "last_real"))
    assert d.estimate == 0 and d.low == 0 and d.high == 0


# --- reading dependence -----------------------------------------------------------------------------------
def test_a_verdict_that_depends_on_the_reading_says_so(tmp_path):
    # E3 is right at its last real frame on 90 % of the sequences, at the padded step on 52 %
    e3 = [run("E3", s, 0.52 + 0.01 * s, last_real=0.90) for s in (1, 2)]
    v = rows({"V1": 0.50, "V2": 0.50})
    ev = C.Evidence("c", e3 + v)
    assert verdict(1, ev, "last_real").verdict == C.REPRODUCED
    assert verdict(1, ev, "padded_final").verdict == C.NOT_REPRODUCED
    paths = C.write_claims(tmp_path, {"c": e3 + v}, None, "c", PAPER)
    table = pd.read_csv(paths["claims.csv"])
    first = table[(table["claim"] == 1) & (table["condition"] == "c")].iloc[0]
    assert first["verdict"] == C.REPRODUCED and first["depends"] == "reading"
    assert (first["verdict_last_real"], first["verdict_padded_final"]) == (C.REPRODUCED, C.NOT_REPRODUCED)
    md = paths["claims.md"].read_text()
    block = md.split("## Claim 1:")[1].split("## Claim 2")[0]
    assert "The verdict depends on the reading." in block
    assert block.index("last real frame (default)") < block.index("padded step 10")
    assert "depends on the reading" in md.split("## Claim 1:")[0]  # in the summary table too
    # a verdict that is the same on every reading has no such line
    same = C.write_claims(tmp_path, {"c": rows({"E3": 0.9, "V1": 0.5, "V2": 0.5})}, None, "c", PAPER)
    assert "depends on the reading" not in same["claims.md"].read_text().split("## Claim 2")[0]


# --- claim 3: equivalence of accuracy, MSE by seeds -------------------------------------------------------
def test_shuffled_joints_equivalence_and_mse_and_the_within_sequence_variant():
    # the joint MSE as logged (`best/val/joint_mse_x100`): already in the paper's x10^-2 (E3 1.70, E6 2.08)
    e3 = [run("E3", s, a, m) for s, a, m in ((1, 0.90, 1.70), (2, 0.91, 1.80))]
    e6 = [run("E6", s, a, m) for s, a, m in ((1, 0.88, 2.10), (2, 0.90, 2.20))]
    out = verdict(3, C.Evidence("c", e3 + e6))
    assert out.verdict == C.REPRODUCED, out.reason
    assert "TOST at 0.05" in out.reason and "joint MSE" in out.reason and "seeds only" in out.reason
    assert "E6 - E3 joint MSE: +0.4 [" in out.reason  # in x10^-2, as the paper's 2.08 - 1.70
    assert "MSE x10^-2 E3 1.75" in out.ours and "E6 2.15" in out.ours
    # the equivalence is judged on the 90 % interval (two one-sided tests at 0.05), not the 95 % one
    from repro import stats

    ev = C.Evidence("c", e3 + e6)
    a, b = C.row_scores(ev, "E6", "last_real"), C.row_scores(ev, "E3", "last_real")
    i90, i95 = stats.paired_difference(a, b, level=0.90), stats.paired_difference(a, b)
    assert i90.text() != i95.text() and f"E6 - E3: {i90.text()} points" in out.reason
    assert (
        out.baseline_meets is False
    )  # the earliest capture has no MSE: it never makes claim 3 uninformative
    low = [run("E6", s, a, m) for s, a, m in ((1, 0.70, 2.10), (2, 0.71, 2.20))]
    out = verdict(3, C.Evidence("c", e3 + low))
    assert out.verdict == C.MIXED and "E6 - E3: -20.0" in out.reason.split("(contradicted)")[0]
    same_mse = [run("E6", s, a, m) for s, a, m in ((1, 0.90, 1.60), (2, 0.91, 1.70))]
    out = verdict(3, C.Evidence("c", e3 + same_mse))
    assert out.verdict == C.MIXED and "joint MSE" in out.reason.split("(holds)")[1]
    # the official code's shuffle is its own labelled line, not testable without its runs
    out = verdict(3, C.Evidence("c", e3 + e6), variant="E6-within")
    assert out.verdict == C.NOT_TESTABLE and "E6-within 10%: 0 finished seed(s)" in out.reason
    within = [dataclasses.replace(r, row="E6-within", run_id=f"w{r.seed}") for r in e6]
    assert verdict(3, C.Evidence("c", e3 + within), variant="E6-within").verdict == C.REPRODUCED


# --- claim 4: two intervals and a sign -----------------------------------------------------------------------
def test_curriculum_e3_above_both_by_interval_and_e1_e2_by_sign_only():
    ok = rows({"E3": 0.90, "E1": 0.80, "E2": 0.79})  # E1 - E2 = 1 point: unresolvable, its sign counts
    out = verdict(4, C.Evidence("c", ok))
    assert out.verdict == C.REPRODUCED and "sign of the estimate only" in out.reason
    flipped = rows({"E3": 0.70, "E1": 0.79, "E2": 0.80})
    assert verdict(4, C.Evidence("c", flipped)).verdict == C.NOT_REPRODUCED


def test_pretraining_without_pretrained_rows_says_why():
    out = verdict(2, C.Evidence("c", rows({"E3": 0.9, "V1": 0.5})))
    assert out.verdict == C.NOT_TESTABLE and "ImageNet" in out.reason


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
    late_sharp = sig(80, chance, 0.99)  # at chance until ~epoch 70, then a sharp rise in ~20 epochs
    v_early = sig(10, majority, 0.65)
    out = verdict(5, C.Evidence("c", curve_runs(late_sharp, v_early)))
    assert out.verdict == C.REPRODUCED, out.reason
    assert "E3 latent period" in out.reason and "≥ 20 needed, paper 20-50" in out.reason
    # an embodied curve that rises from the start, slowly: no latent period, no sharp transition
    slow = chance + 0.06 + (0.99 - chance - 0.06) * EPOCHS / EPOCHS[-1]
    out = verdict(5, C.Evidence("c", curve_runs(slow, v_early)))
    assert out.verdict == C.MIXED and out.reason.count("(contradicted)") == 2
    # a curve that never rises has no sharp transition (contradicted, not "not testable")
    flat = np.full(len(EPOCHS), chance)
    out = verdict(5, C.Evidence("c", curve_runs(flat, v_early)))
    assert out.verdict == C.MIXED
    assert "gain 0.00 of its whole gain (seeds 0.00, 0.00; ≥ 0.5 needed) (contradicted)" in out.reason
    # a latent period of 15 epochs is below the 20-epoch bound
    assert C.latent_period(pd.Series(sig(17.5, chance, 0.99, 1.0), EPOCHS), chance) == 15
    # a curve that only reaches the step-only floor has not left its latent period
    at_floor = sig(20, majority, chance + 0.02)
    assert C.latent_period(pd.Series(at_floor, EPOCHS), chance) == EPOCHS[-1]
    # a vision-only curve that keeps rising late
    v_late = sig(200, majority, 0.65, 20.0)
    out = verdict(5, C.Evidence("c", curve_runs(late_sharp, v_late)))
    assert out.verdict == C.MIXED and "V1 gains" in out.reason.split("(holds)")[-1]


# --- claim 6: per-number accuracy ---------------------------------------------------------------------------
def per_number_runs(e: dict[int, np.ndarray], v: dict[int, np.ndarray]) -> list[RunRecord]:
    return [run("E3", s, 0.9, history={f"val/acc_number_{n}": x for n, x in e.items()}) for s in (1, 2)] + [
        run("V1", s, 0.5, history={f"val/acc_number_{n}": x for n, x in v.items()}) for s in (1, 2)
    ]


def test_per_number_sequential_all_or_none_for_e_and_partial_for_v():
    seq = {
        n: (EPOCHS >= 20 * n).astype(float) for n in range(1, 11)
    }  # number n learned at epoch 20 n, at once
    partial = {n: np.full(len(EPOCHS), 0.6 - 0.03 * n) for n in range(1, 11)}  # 0.27-0.57 everywhere
    out = verdict(6, C.Evidence("c", per_number_runs(seq, partial)))
    assert out.verdict == C.REPRODUCED, out.reason
    # gradual ramps: in sequence, but with partial knowledge everywhere: not all-or-none, no contrast with V
    ramps = {n: np.clip((EPOCHS - 15 * n) / 250, 0, 1) for n in range(1, 11)}
    out = verdict(6, C.Evidence("c", per_number_runs(ramps, partial)))
    assert out.verdict == C.MIXED and "all-or-none" in out.reason.split("(contradicted)")[0]
    # V near zero on 9 and 10 early on
    v_zero = partial | {9: np.zeros(len(EPOCHS)), 10: np.zeros(len(EPOCHS))}
    out = verdict(6, C.Evidence("c", per_number_runs(seq, v_zero)))
    assert out.verdict == C.MIXED and "V1 early accuracy on 9" in out.reason.split("(contradicted)")[0]


# --- claims 7-9: bands around the paper's numbers ------------------------------------------------------------
def headline(values: dict[str, tuple[float, float]]) -> dict[str, QuantityBaselines]:
    return {q: QuantityBaselines(q, None, t, b, math.nan) for q, (t, b) in values.items()}


E3_RUNS = [run("E3", s, 0.9) for s in (1, 2)]
RSA = {"RSA ρ, lowest condition": (0.66, 0.20), "RSA ρ, highest condition": (0.76, 0.3),
       "distance vs ratio: linear R²": (0.85, 0.1), "distance vs ratio: Weber R²": (0.84, 0.1),
       "adjacent distance: log-fit R²": (0.45, 0.1), "adjacent distance: linear-fit R²": (0.25, 0.2)}  # fmt: skip


def test_rsa_claim_is_two_sided_and_uninformative_when_the_baseline_meets_it():
    out = verdict(8, C.Evidence("c", E3_RUNS, headline(RSA)))
    assert out.verdict == C.REPRODUCED and out.baseline_meets is False
    too_high = RSA | {"RSA ρ, highest condition": (0.95, 0.3)}  # above 0.76 + 0.1: not the paper's number
    out = verdict(8, C.Evidence("c", E3_RUNS, headline(too_high)))
    assert out.verdict == C.MIXED and "RSA ρ, highest condition in [0.66, 0.86]" in out.reason
    free = {q: (t, t) for q, (t, _) in RSA.items()}
    out = verdict(8, C.Evidence("c", E3_RUNS, headline(free)))
    assert out.verdict == C.UNINFORMATIVE and out.baseline_meets is True


def test_selective_units_bands():
    ok = {"positive detector share": (0.30, 0.0), "negative detector share": (0.25, 0.0),
          "positive detectors: log-fit R²": (0.92, 0.1), "negative detectors: log-fit R²": (0.85, 0.1),
          "positive detectors: linear-fit R²": (0.8, 0.2), "negative detectors: linear-fit R²": (0.7, 0.2)}  # fmt: skip
    assert verdict(7, C.Evidence("c", E3_RUNS, headline(ok))).verdict == C.REPRODUCED
    many = ok | {"positive detector share": (0.60, 0.0)}  # twice the paper's share
    assert verdict(7, C.Evidence("c", E3_RUNS, headline(many))).verdict == C.MIXED


def rotation(method: str, r: float, slope: float, omega: float) -> dict[str, tuple[float, float]]:
    return {f"phase vs count r (10%, {method})": (r, 0.1), f"phase slope deg/count (10%, {method})": (slope, 1.0),
            f"rotation frequency ω rad/step (E3, top layer, {method})": (omega, 4.0)}  # fmt: skip


def test_rotation_per_jpca_method_with_r_slope_and_omega(tmp_path):
    head = headline(rotation("official", 0.85, 22.0, 0.7) | rotation("churchland", 0.85, 16.0, 0.44))
    ev = C.Evidence("c", E3_RUNS, head)
    claim = next(c for c in C.claims(PAPER) if c.number == 9 and c.variant == "10 % data")
    assert claim.labels(ev) == ["official", "churchland"]
    assert C.evaluate(claim, ev, "official").verdict == C.REPRODUCED
    out = C.evaluate(claim, ev, "churchland")  # slope 16.0 below 22.2 - 25 %
    assert out.verdict == C.MIXED and "phase slope (10%, churchland) in [16.6, 27.8]" in out.reason
    omega = next(c for c in C.claims(PAPER) if c.number == 9 and c.variant == "ω")
    assert C.evaluate(omega, ev, "official").verdict == C.REPRODUCED
    assert C.evaluate(omega, ev, "churchland").verdict == C.NOT_REPRODUCED  # 0.44 below [0.5, 0.9]
    low_r = headline(rotation("official", 0.79, 22.0, 0.7))  # below 0.873 - 0.075
    assert verdict(9, C.Evidence("c", E3_RUNS, low_r), variant="10 %").verdict == C.MIXED
    steep = headline(rotation("official", 0.9, 30.6, 0.7))  # the 100 % slope, not the 10 % one (22.2 +- 25 %)
    out = verdict(9, C.Evidence("c", E3_RUNS, steep), variant="10 %")
    assert out.verdict == C.MIXED and "phase slope (10%, official) in [16.6, 27.8]" in out.reason
    frame = pd.DataFrame([{"quantity": q.quantity, "ours": q.trained, "baseline": q.baseline,
                           "step_matched": q.step_matched} for q in head.values()])  # fmt: skip
    paths = C.write_claims(tmp_path, {"c": E3_RUNS}, frame, "c", PAPER)
    block = paths["claims.md"].read_text().split("## Claim 9 (10 % data)")[1].split("## Claim 9 (ω)")[0]
    assert "The verdict depends on the jPCA method." in block and "churchland jPCA: **mixed**" in block


def test_headline_claims_without_headline_numbers_say_how_to_get_them():
    out = verdict(9, C.Evidence("shuffled", E3_RUNS, None), variant="10 %")
    assert out.verdict == C.NOT_TESTABLE and "make figures CONDITIONS=shuffled" in out.reason
    assert verdict(10, C.Evidence("c", E3_RUNS)).verdict == C.NOT_TESTABLE


# --- the files -----------------------------------------------------------------------------------------------
def test_write_claims_one_line_per_claim_and_condition_and_a_quote_for_every_claim(tmp_path):
    runs = rows({"E3": 0.90, "V1": 0.50, "V2": 0.55})
    shuffled = rows({"E3": 0.50, "V1": 0.50, "V2": 0.55})
    head = pd.DataFrame([{"quantity": "RSA ρ, lowest condition", "paper": 0.66, "ours": 0.7, "ours_std": 0.0,
                          "n_seeds": 2, "baseline": 0.1, "step_matched": 0.6}])  # fmt: skip
    paths = C.write_claims(tmp_path, {"as_recorded": runs, "shuffled": shuffled}, head, "as_recorded", PAPER)
    table = pd.read_csv(paths["claims.csv"])
    n_claims = len(C.claims(PAPER))
    assert len(table) == 2 * n_claims and sorted(set(table["claim"])) == list(range(1, 12))
    for reading in ("last_real", "padded_final", "all_steps"):
        assert {f"verdict_{reading}", f"reason_{reading}", f"ours_{reading}"} <= set(table.columns)
    first = table[table["claim"] == 1].set_index("condition")
    assert first.loc["as_recorded", "verdict"] == C.REPRODUCED
    assert first.loc["shuffled", "verdict"] == C.NOT_REPRODUCED
    assert (tmp_path / "headline_as_recorded.csv").is_file()
    md = paths["claims.md"].read_text()
    assert "| # | claim | verdict (as_recorded) | verdict (shuffled) |" in md
    blocks = md.split("\n## Claim ")[1:]
    assert len(blocks) == n_claims
    for claim, block in zip(C.claims(PAPER), blocks, strict=True):
        assert f'> "{claim.quote}" ({claim.section})' in block and f"Rule: {claim.rule}." in block
    assert "**shuffled**: **not reproduced**" in blocks[0] and "uninformative" in md.split("\n## ")[0]


PAPER_TEX = Path(__file__).resolve().parents[1] / "../shared/paper/minimal_embodiment_number_concepts.tex"


@pytest.mark.skipif(not PAPER_TEX.is_file(), reason="the paper's source is not beside this clone")
def test_every_quote_is_the_papers_own_words():
    # the quotes are data in the package (it never reads the paper): each fragment must be verbatim in it
    text = " ".join(PAPER_TEX.read_text().split())
    for tex, plain in (("\\%", "%"), ("$", ""), ("--", "-"), ("\\rho", "ρ"), ("R^2", "R²"), ("^\\circ", "°"),
                       ("``", '"'), ("''", '"')):  # fmt: skip
        text = text.replace(tex, plain)
    for claim in C.claims(PAPER):
        for fragment in re.split(r"\s*\[[^\]]*\]\s*|; ", claim.quote):
            assert fragment.strip(" ,;") in text, (claim.number, fragment)
