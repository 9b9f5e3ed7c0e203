"""The claims' verdict rules on constructed runs and headline numbers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from repro.experiments import ACC, MSE
from repro.experiments import row as catalogue_row
from repro.figures import claims as C
from repro.figures.untrained import QuantityBaselines
from repro.store import RunRecord
from repro.training.convergence import RULE_VERSION

PAPER = {(r, f): 50.0 for r in ("E1", "E2", "E3", "E4", "E5", "E6", "E9", "V1", "V2", "V3") for f in (0.1,)}
PAPER |= {("E3", 0.1): 90.1, ("E1", 0.1): 80.0, ("E2", 0.1): 70.0}


def run(row: str, seed: int, acc: float, mse: float = 1.0, status: str = "converged",
        curve: np.ndarray | None = None, per_number: dict[int, np.ndarray] | None = None,
        fraction: float = 0.1) -> RunRecord:  # fmt: skip
    epochs = np.arange(5, 185, 5)
    frame = pd.DataFrame(index=pd.Index(epochs, name="epoch"))
    frame["val/final_accuracy"] = curve if curve is not None else np.full(len(epochs), acc)
    for n, values in (per_number or {}).items():
        frame[f"val/acc_number_{n}"] = values
    return RunRecord(f"{row}{seed}", row, fraction, seed, catalogue_row(row).model_kind,
                     best={ACC: acc, MSE: mse}, tags={"convergence": status, "convergence_reason": "r", "convergence_rule": RULE_VERSION},
                     history=frame, artifacts=[])  # fmt: skip


def rows(values: dict[str, tuple[float, float]], **kw) -> list[RunRecord]:
    return [run(r, s, v, **kw) for r, pair in values.items() for s, v in zip((1, 2), pair, strict=True)]


def verdict(number: int, ev: C.Evidence) -> C.Outcome:
    claim = next(c for c in C.claims(PAPER) if c.number == number)
    return C.evaluate(claim, ev)


def test_embodied_beats_vision_reproduced_mixed_and_not():
    clear = rows({"E3": (0.90, 0.92), "V1": (0.50, 0.52), "V2": (0.55, 0.57)})
    assert verdict(1, C.Evidence("as_recorded", clear)).verdict == C.REPRODUCED
    one = rows({"E3": (0.90, 0.92), "V1": (0.50, 0.52), "V2": (0.95, 0.97)})
    out = verdict(1, C.Evidence("as_recorded", one))
    assert (
        out.verdict == C.MIXED and "E3 - V2 (points): -5.0" in out.reason and "(contradicted)" in out.reason
    )
    worse = rows({"E3": (0.40, 0.42), "V1": (0.50, 0.52), "V2": (0.55, 0.57)})
    assert verdict(1, C.Evidence("as_recorded", worse)).verdict == C.NOT_REPRODUCED
    overlap = rows({"E3": (0.50, 0.90), "V1": (0.60, 0.62), "V2": (0.10, 0.12)})  # E3-V1 interval spans 0
    out = verdict(1, C.Evidence("as_recorded", overlap))
    assert out.verdict == C.MIXED and "(unresolved)" in out.reason


def test_a_cell_not_converged_or_with_one_seed_is_not_testable():
    runs = rows({"E3": (0.90, 0.92), "V1": (0.50, 0.52), "V2": (0.55, 0.57)})
    runs[1] = run("E3", 2, 0.92, status="still learning")
    out = verdict(1, C.Evidence("as_recorded", runs))
    assert out.verdict == C.NOT_TESTABLE and "E3 10% not converged (s2 still learning)" in out.reason
    out = verdict(1, C.Evidence("as_recorded", [r for r in runs if r.seed == 1]))
    assert out.verdict == C.NOT_TESTABLE and "1 finished seed(s), 2 needed" in out.reason


def test_pretraining_without_pretrained_rows_says_why():
    out = verdict(2, C.Evidence("as_recorded", rows({"E3": (0.9, 0.9), "V1": (0.5, 0.5)})))
    assert out.verdict == C.NOT_TESTABLE and "ImageNet" in out.reason


def test_shuffled_joints_equivalent_accuracy_and_higher_mse():
    runs = [run("E3", s, a, m) for s, a, m in ((1, 0.90, 1.0), (2, 0.92, 1.1))]
    runs += [run("E6", s, a, m) for s, a, m in ((1, 0.89, 2.0), (2, 0.91, 2.2))]
    assert verdict(3, C.Evidence("c", runs)).verdict == C.REPRODUCED
    low = runs[:2] + [run("E6", s, a, m) for s, a, m in ((1, 0.60, 2.0), (2, 0.62, 2.2))]
    out = verdict(3, C.Evidence("c", low))
    assert out.verdict == C.MIXED and "accuracy" in out.reason.split("(contradicted)")[0]


def test_curriculum_follows_the_papers_signs():
    ok = rows({"E3": (0.90, 0.91), "E1": (0.80, 0.81), "E2": (0.70, 0.71)})  # paper: E3 > E1 > E2
    assert verdict(4, C.Evidence("c", ok)).verdict == C.REPRODUCED
    flipped = rows({"E3": (0.70, 0.71), "E1": (0.80, 0.81), "E2": (0.90, 0.91)})
    assert verdict(4, C.Evidence("c", flipped)).verdict == C.NOT_REPRODUCED


def test_latent_period_from_the_learning_curves():
    e = np.arange(5, 185, 5, dtype=float)

    def sig(mid, width=5.0):
        return 0.3 + 0.6 / (1 + np.exp(-(e - mid) / width))

    late = [run("E3", s, 0.9, curve=sig(100 + s)) for s in (1, 2)]
    early = [run(r, s, 0.6, curve=sig(15 + s)) for r in ("V1", "V2") for s in (1, 2)]
    assert verdict(5, C.Evidence("c", late + early)).verdict == C.REPRODUCED
    e3_early = [run("E3", s, 0.9, curve=sig(10 + s, 20)) for s in (1, 2)]
    v_late = [run(r, s, 0.6, curve=sig(120 + s)) for r in ("V1", "V2") for s in (1, 2)]
    assert verdict(5, C.Evidence("c", e3_early + v_late)).verdict == C.NOT_REPRODUCED


def test_per_number_in_sequence_for_e_and_ans_like_for_v():
    e = np.arange(5, 185, 5, dtype=float)
    seq = {n: (e >= 10 * n).astype(float) for n in range(1, 11)}  # number n learned at epoch 10 n
    ans = {n: np.full(len(e), 1.0 - 0.08 * n) for n in range(1, 11)}
    runs = [run("E3", s, 0.9, per_number=seq) for s in (1, 2)] + [
        run("V1", s, 0.5, per_number=ans) for s in (1, 2)
    ]
    assert verdict(6, C.Evidence("c", runs)).verdict == C.REPRODUCED
    reverse = {n: (e >= 10 * (11 - n)).astype(float) for n in range(1, 11)}
    runs = [run("E3", s, 0.9, per_number=reverse) for s in (1, 2)] + runs[2:]
    assert verdict(6, C.Evidence("c", runs)).verdict == C.MIXED


def headline(values: dict[str, tuple[float, float]]) -> dict[str, QuantityBaselines]:
    return {q: QuantityBaselines(q, None, t, b, math.nan) for q, (t, b) in values.items()}


E3_RUNS = [run("E3", s, 0.9) for s in (1, 2)]


def test_rsa_claim_and_a_baseline_that_already_meets_it_is_flagged():
    learned = headline({"RSA ρ, lowest condition": (0.70, 0.20), "distance vs ratio: Weber R²": (0.80, 0.1),
                        "adjacent distance: log-fit R²": (0.5, 0.1), "adjacent distance: linear-fit R²": (0.3, 0.2)})  # fmt: skip
    out = verdict(8, C.Evidence("c", E3_RUNS, learned))
    assert out.verdict == C.REPRODUCED and out.baseline_meets is False
    free = headline({"RSA ρ, lowest condition": (0.70, 0.69), "distance vs ratio: Weber R²": (0.80, 0.79),
                     "adjacent distance: log-fit R²": (0.5, 0.5), "adjacent distance: linear-fit R²": (0.3, 0.3)})  # fmt: skip
    out = verdict(8, C.Evidence("c", E3_RUNS, free))
    assert out.verdict == C.MIXED and out.baseline_meets is True and "baseline already meets" in out.reason
    low = headline({"RSA ρ, lowest condition": (0.30, 0.2), "distance vs ratio: Weber R²": (0.80, 0.1),
                    "adjacent distance: log-fit R²": (0.5, 0.1), "adjacent distance: linear-fit R²": (0.3, 0.2)})  # fmt: skip
    assert verdict(8, C.Evidence("c", E3_RUNS, low)).verdict == C.MIXED


def test_headline_claims_without_headline_numbers_say_how_to_get_them():
    out = verdict(9, C.Evidence("shuffled", E3_RUNS, None))
    assert out.verdict == C.NOT_TESTABLE and "make figures CONDITIONS=shuffled" in out.reason
    assert verdict(10, C.Evidence("c", E3_RUNS)).verdict == C.NOT_TESTABLE


def test_write_claims_has_one_row_per_claim_and_a_column_set_per_condition(tmp_path):
    runs = rows({"E3": (0.90, 0.92), "V1": (0.50, 0.52), "V2": (0.55, 0.57)})
    shuffled = rows({"E3": (0.50, 0.52), "V1": (0.50, 0.52), "V2": (0.55, 0.57)})
    head = pd.DataFrame([{"quantity": "RSA ρ, lowest condition", "paper": 0.66, "ours": 0.7, "ours_std": 0.0,
                          "n_seeds": 2, "baseline": 0.1, "step_matched": 0.6}])  # fmt: skip
    paths = C.write_claims(tmp_path, {"as_recorded": runs, "shuffled": shuffled}, head, "as_recorded", PAPER)
    table = pd.read_csv(paths["claims.csv"])
    assert list(table["claim"]) == list(range(1, 12))
    first = table.iloc[0]
    assert first["verdict_as_recorded"] == C.REPRODUCED and first["verdict_shuffled"] == C.NOT_REPRODUCED
    assert (tmp_path / "headline_as_recorded.csv").is_file()
    md = paths["claims.md"].read_text()
    assert "| ours (as_recorded) | verdict (as_recorded) |" in md and "verdict (shuffled)" in md
    assert "- 2 (as_recorded): not testable here" in md
