"""The paper's claims as verdicts: `paper_figures/claims.md` and `claims.csv`, from the runs and the headline.

One line per claim of the paper (issue list; docs/figures.md "Claims"), with the paper's statement and number,
ours under each dataset condition (mean (std over seeds), n), the near-untrained baseline where it applies, and a
verdict from a stated rule, never written by hand:

- A claim is tested as one or more **parts**. A comparison part ("E3 > V1") takes the seed values of both arms,
  the difference of their means and a bootstrap 95 % interval of it (seeds resampled within each arm,
  `repro.grid.table.bootstrap_ci`): it *holds* when the difference has the expected sign and the interval
  excludes 0, is *contradicted* when it has the other sign and the interval excludes 0, and is *unresolved*
  otherwise. A threshold part ("RSA ρ ≥ 0.56") holds when the seed mean meets it.
- Verdict: `reproduced` when every part holds; `mixed` when some hold; `not reproduced` when none does (each
  part's outcome is the reason); `not testable here` when a part cannot be computed (a row not in the grid, fewer
  than 2 seeds, no capture) or a run it needs has not converged (`repro.training.convergence`: such a run is not
  a result).
- **Baseline**: where the claim is about a quantity that the near-untrained network (each run's earliest
  capture, `repro.figures.untrained`) also has, the same rule is applied to the baseline's value; a claim the
  baseline already meets is flagged (`baseline_meets`), and `reproduced` becomes `mixed` (the trained value alone
  cannot show that it was learned).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from repro.aggregate import seed_stats, seed_values
from repro.experiments import ACC, MSE
from repro.store import RunRecord, select
from repro.training.convergence import run_convergence

REPRODUCED, NOT_REPRODUCED, MIXED, NOT_TESTABLE = "reproduced", "not reproduced", "mixed", "not testable here"
HOLDS, CONTRADICTED, UNRESOLVED = "holds", "contradicted", "unresolved"
FRACTION = 0.1  # the comparisons of the paper's 10 % data claims
EQUIVALENCE_PTS = 5.0  # claim 3: "reaches the accuracy" = the interval of the difference lies above -5 points
CURVE = "val/final_accuracy"


class NotTestable(Exception):
    """A part cannot be computed here; the message is the reason."""


@dataclasses.dataclass(frozen=True)
class Part:
    outcome: str  # holds | contradicted | unresolved
    text: str  # what was compared and what came out


@dataclasses.dataclass
class Evidence:
    """What one dataset condition offers: its finished runs and its headline quantities (may be None)."""

    condition: str
    runs: Sequence[RunRecord]
    headline: Mapping[str, Any] | None = None  # quantity -> repro.figures.untrained.QuantityBaselines


@dataclasses.dataclass(frozen=True)
class Outcome:
    verdict: str
    reason: str
    ours: str
    baseline: str = "-"
    baseline_meets: bool | None = None


# --- parts -------------------------------------------------------------------------------------------
def _fmt(values: np.ndarray, digits: int = 1) -> str:
    return seed_stats(values).text(digits)


def converged_runs(runs: Sequence[RunRecord], row: str, fraction: float = FRACTION) -> list[RunRecord]:
    """The runs of (row, fraction); raises `NotTestable` when there are fewer than 2 or one has not
    converged."""
    at = select(runs, row, fraction)
    if len(at) < 2:
        raise NotTestable(f"{row} {round(100 * fraction)}%: {len(at)} finished seed(s), 2 needed")
    bad = []
    for r in at:
        d = run_convergence(r)
        if d is not None and not d.converged:
            bad.append(f"s{r.seed} {d.status}")
    if bad:
        raise NotTestable(f"{row} {round(100 * fraction)}% not converged ({', '.join(bad)})")
    return at


def converged_values(
    runs: Sequence[RunRecord], row: str, metric: str = ACC, scale: float = 100.0
) -> np.ndarray:
    """A claim's values of ``row``: its converged runs' (`converged_runs`), at least 2 of them."""
    values = seed_values(converged_runs(runs, row), metric, scale)
    if values.size < 2:
        raise NotTestable(f"{row}: {metric} logged by {values.size} seed(s)")
    return values


def compare(
    a: np.ndarray, b: np.ndarray, sign: int, label: str, digits: int = 1, margin: float = 0.0
) -> Part:
    """Part "a - b has the sign ``sign``" (beyond ``margin``: the difference is compared with -margin for
    sign +1 with a margin, an equivalence bound), from the bootstrap interval of the difference of means."""
    from repro.grid.table import bootstrap_ci

    diff = float(a.mean() - b.mean())
    lo, hi = bootstrap_ci(a, b)
    bound = -margin if margin else 0.0
    text = f"{label}: {diff:+.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"
    if (sign > 0 and lo > bound) or (sign < 0 and hi < -bound):
        return Part(HOLDS, text)
    if (sign > 0 and hi < bound) or (sign < 0 and lo > -bound):
        return Part(CONTRADICTED, text)
    return Part(UNRESOLVED, text)


def threshold(value: float, ok: Callable[[float], bool], label: str) -> Part:
    if value is None or math.isnan(value):
        raise NotTestable(f"{label}: no value")
    return Part(HOLDS if ok(value) else CONTRADICTED, label)


def combine(parts: Sequence[Part]) -> tuple[str, str]:
    held = sum(p.outcome == HOLDS for p in parts)
    verdict = REPRODUCED if held == len(parts) else MIXED if held else NOT_REPRODUCED
    return verdict, "; ".join(f"{p.text} ({p.outcome})" for p in parts)


def _headline(ev: Evidence, quantity: str) -> Any:
    if ev.headline is None:
        raise NotTestable(
            f"no headline numbers for condition {ev.condition} (`make figures CONDITIONS={ev.condition}`)"
        )
    if quantity not in ev.headline:
        raise NotTestable(f"no headline quantity {quantity!r}")
    return ev.headline[quantity]


def _hq(q: Any, kind: str = "trained") -> float:
    value = getattr(q, kind)
    return math.nan if value is None else float(value)


# --- the claims --------------------------------------------------------------------------------------
def claim_embodied_beats_vision(ev: Evidence) -> Outcome:
    e3, v1, v2 = (converged_values(ev.runs, r) for r in ("E3", "V1", "V2"))
    parts = [compare(e3, v1, +1, "E3 - V1 (points)"), compare(e3, v2, +1, "E3 - V2 (points)")]
    verdict, reason = combine(parts)
    ours = f"E3 {_fmt(e3)}; V1 {_fmt(v1)}; V2 {_fmt(v2)}"
    base, meets = "-", None
    if (
        ev.headline
        and "accuracy at 10 % data, E3 (%)" in ev.headline
        and "accuracy at 10 % data, V1 (%)" in ev.headline
    ):
        b3, b1 = (_hq(ev.headline[f"accuracy at 10 % data, {r} (%)"], "baseline") for r in ("E3", "V1"))
        if not (math.isnan(b3) or math.isnan(b1)):
            base, meets = f"E3 {b3:.1f}, V1 {b1:.1f}", b3 - b1 > 0
    return Outcome(verdict, reason, ours, base, meets)


def claim_pretraining(ev: Evidence) -> Outcome:
    try:
        e9, v3 = converged_values(ev.runs, "E9"), converged_values(ev.runs, "V3")
    except NotTestable as err:
        raise NotTestable(f"needs the pretrained rows (ImageNet AlexNet weights): {err}") from None
    e3, v1 = converged_values(ev.runs, "E3"), converged_values(ev.runs, "V1")
    parts = [compare(e9, e3, +1, "E9 - E3 (points)"), compare(v3, v1, -1, "V3 - V1 (points)")]
    verdict, reason = combine(parts)
    return Outcome(verdict, reason, f"E9 {_fmt(e9)}; E3 {_fmt(e3)}; V3 {_fmt(v3)}; V1 {_fmt(v1)}")


def claim_shuffled_joints(ev: Evidence) -> Outcome:
    a3, a6 = converged_values(ev.runs, "E3"), converged_values(ev.runs, "E6")
    m3, m6 = converged_values(ev.runs, "E3", MSE, 1.0), converged_values(ev.runs, "E6", MSE, 1.0)
    parts = [
        compare(a6, a3, +1, f"E6 - E3 accuracy (points; equivalence bound -{EQUIVALENCE_PTS:g})",
                margin=EQUIVALENCE_PTS),
        compare(m6, m3, +1, "E6 - E3 joint MSE (x10^2)", digits=2),
    ]  # fmt: skip
    verdict, reason = combine(parts)
    ours = f"acc E3 {_fmt(a3)}, E6 {_fmt(a6)}; MSE E3 {_fmt(m3, 2)}, E6 {_fmt(m6, 2)}"
    return Outcome(verdict, reason, ours)


def claim_curriculum(ev: Evidence, paper_acc: Mapping[tuple[str, float], float]) -> Outcome:
    rows = ("E3", "E1", "E2")  # random, easy-to-hard, hard-to-easy
    values = {r: converged_values(ev.runs, r) for r in rows}
    parts = []
    for a, b in (("E3", "E1"), ("E3", "E2"), ("E1", "E2")):
        paper = paper_acc[(a, FRACTION)] - paper_acc[(b, FRACTION)]
        parts.append(compare(values[a], values[b], 1 if paper > 0 else -1, f"{a} - {b} (paper {paper:+.1f})"))
    verdict, reason = combine(parts)
    return Outcome(verdict, reason, "; ".join(f"{r} {_fmt(v)}" for r, v in values.items()))


def rise_epochs(run: RunRecord, metric: str = CURVE) -> tuple[float, float, float]:
    """Epochs at which the validation accuracy first covers 10, 50 and 90 % of its rise from the first validated
    epoch to its maximum (NaN for a curve that does not rise)."""
    if metric not in run.history:
        raise NotTestable(f"{run.label}: no {metric} history")
    curve = run.history[metric].dropna()
    if len(curve) < 3:
        raise NotTestable(f"{run.label}: {len(curve)} validated epochs")
    first, top = float(curve.iloc[0]), float(curve.max())
    if top - first <= 0:
        return math.nan, math.nan, math.nan
    share = (curve - first) / (top - first)
    return tuple(float(share.index[np.argmax(share.to_numpy() >= q)]) for q in (0.1, 0.5, 0.9))  # type: ignore[return-value]


def claim_latent_period(ev: Evidence) -> Outcome:
    t = {r: np.array([rise_epochs(x) for x in converged_runs(ev.runs, r)]) for r in ("E3", "V1", "V2")}
    t50 = {r: v[:, 1] for r, v in t.items()}
    if any(np.isnan(v).any() for v in t50.values()):
        raise NotTestable(
            "a curve does not rise: " + ", ".join(r for r, v in t50.items() if np.isnan(v).any())
        )
    e_latent, e_rise = t["E3"][:, 0], t["E3"][:, 2] - t["E3"][:, 0]
    parts = [
        compare(t50["E3"], t50["V1"], +1, "E3 - V1 half-rise epoch", 0),
        compare(t50["E3"], t50["V2"], +1, "E3 - V2 half-rise epoch", 0),
        Part(HOLDS if (e_latent > e_rise).all() else CONTRADICTED,
             f"E3 latent period longer than its 10-90 % rise (epochs {', '.join(f'{a:.0f} vs {b:.0f}' for a, b in zip(e_latent, e_rise, strict=True))})"),
    ]  # fmt: skip
    verdict, reason = combine(parts)
    ours = "half-rise epoch " + "; ".join(f"{r} {_fmt(v, 0)}" for r, v in t50.items())
    return Outcome(verdict, reason, ours)


def acquisition_order(run: RunRecord, counts: Sequence[int]) -> float:
    """Spearman ρ of number vs the first validated epoch its accuracy reaches 50 % (never: last)."""
    epochs = []
    for n in counts:
        key = f"val/acc_number_{n}"
        if key not in run.history:
            raise NotTestable(f"{run.label}: no {key} history")
        curve = run.history[key].dropna()
        hit = curve[curve >= 0.5]
        epochs.append(float(hit.index[0]) if len(hit) else float(curve.index.max() + 1))
    return float(stats.spearmanr(counts, epochs).statistic)


def final_number_trend(run: RunRecord, counts: Sequence[int]) -> float:
    """Spearman ρ of number vs its accuracy at the last validated epoch."""
    acc = []
    for n in counts:
        curve = run.history.get(f"val/acc_number_{n}")
        if curve is None or curve.dropna().empty:
            raise NotTestable(f"{run.label}: no val/acc_number_{n} history")
        acc.append(float(curve.dropna().iloc[-1]))
    return float(stats.spearmanr(counts, acc).statistic)


def claim_per_number(ev: Evidence, counts: Sequence[int] = tuple(range(1, 11))) -> Outcome:
    e = np.array([acquisition_order(r, counts) for r in converged_runs(ev.runs, "E3")])
    v = np.array([final_number_trend(r, counts) for r in converged_runs(ev.runs, "V1")])
    parts = [
        threshold(float(np.nanmean(e)), lambda x: x >= 0.5, f"E3: number vs acquisition epoch ρ {np.nanmean(e):+.2f} (≥ 0.5: in sequence)"),
        threshold(float(np.nanmean(v)), lambda x: x <= -0.5, f"V1: number vs final accuracy ρ {np.nanmean(v):+.2f} (≤ -0.5: ANS-like fall)"),
    ]  # fmt: skip
    verdict, reason = combine(parts)
    return Outcome(verdict, reason, f"E3 ρ {_fmt(e, 2)}; V1 ρ {_fmt(v, 2)}")


def _headline_claim(ev: Evidence, tests: Sequence[tuple[str, Callable[[Callable[[str], float]], tuple[float, bool]], str]],
                    need: str = "E3") -> Outcome:  # fmt: skip
    """Threshold parts on headline quantities, applied to the trained values and to the baseline's."""
    converged_runs(ev.runs, need, max((r.fraction for r in select(ev.runs, need)), default=FRACTION))
    parts, base_ok, base_txt, ours = [], [], [], []
    for label, test, show in tests:

        def value(q: str, kind: str) -> float:
            return _hq(_headline(ev, q), kind)

        trained, ok = test(lambda q: value(q, "trained"))
        if math.isnan(trained):
            raise NotTestable(f"{label}: no value")
        parts.append(Part(HOLDS if ok else CONTRADICTED, f"{label}: {trained:.{2}f}"))
        ours.append(f"{show} {trained:.2f}")
        try:
            b, b_ok = test(lambda q: value(q, "baseline"))
        except NotTestable:
            b, b_ok = math.nan, False
        if not math.isnan(b):
            base_ok.append(b_ok)
            base_txt.append(f"{show} {b:.2f}")
    verdict, reason = combine(parts)
    meets = all(base_ok) if base_ok and len(base_ok) == len(parts) else (False if base_ok else None)
    return Outcome(verdict, reason, "; ".join(ours), "; ".join(base_txt) or "-", meets)


def claim_selective_units(ev: Evidence) -> Outcome:
    return _headline_claim(ev, [
        ("selective share (positive + negative) ≥ 0.2",
         lambda v: (s := v("positive detector share") + v("negative detector share"), s >= 0.2), "selective"),
        ("positive detectors: log-fit R² > linear-fit R²",
         lambda v: (d := v("positive detectors: log-fit R²") - v("positive detectors: linear-fit R²"), d > 0), "pos log-lin R²"),
        ("negative detectors: log-fit R² > linear-fit R²",
         lambda v: (d := v("negative detectors: log-fit R²") - v("negative detectors: linear-fit R²"), d > 0), "neg log-lin R²"),
    ])  # fmt: skip


def claim_rsa_weber(ev: Evidence) -> Outcome:
    return _headline_claim(ev, [
        ("RSA ρ, lowest condition ≥ 0.56 (paper 0.66 - 0.1)", lambda v: (x := v("RSA ρ, lowest condition"), x >= 0.56), "ρ min"),
        ("distance vs ratio: Weber R² ≥ 0.74 (paper 0.84 - 0.1)", lambda v: (x := v("distance vs ratio: Weber R²"), x >= 0.74), "Weber R²"),
        ("adjacent distance: log-fit R² > linear-fit R²",
         lambda v: (d := v("adjacent distance: log-fit R²") - v("adjacent distance: linear-fit R²"), d > 0), "adj log-lin R²"),
    ])  # fmt: skip


def claim_rotation(ev: Evidence, method: str = "official") -> Outcome:
    fractions = sorted({r.fraction for r in select(ev.runs, "E3")})
    tests = [
        (f"phase vs count r ({round(100 * f)}%, {method}) ≥ 0.5",
         lambda v, f=f: (x := v(f"phase vs count r ({round(100 * f)}%, {method})"), x >= 0.5), f"r {round(100 * f)}%")
        for f in fractions
    ]  # fmt: skip
    tests.append((f"ω in [0.5, 0.9] rad/step (paper 0.6-0.8), {method}",
                  lambda v: (x := v(f"rotation frequency ω rad/step (E3, top layer, {method})"), 0.5 <= x <= 0.9), "ω"))  # fmt: skip
    return _headline_claim(ev, tests)


def _not_testable(reason: str) -> Callable[[Evidence], Outcome]:
    def test(ev: Evidence) -> Outcome:
        raise NotTestable(reason)

    return test


@dataclasses.dataclass(frozen=True)
class Claim:
    number: int
    statement: str
    paper: str
    test: Callable[[Evidence], Outcome]


def claims(paper_acc: Mapping[tuple[str, float], float]) -> list[Claim]:
    """The paper's claims (issue list), each with its test."""
    p = paper_acc
    return [
        Claim(1, "Embodied beats vision-only at 10 % data (E3 vs V1, V2)",
              f"E3 {p[('E3', 0.1)]}, V1 {p[('V1', 0.1)]}, V2 {p[('V2', 0.1)]} %", claim_embodied_beats_vision),
        Claim(2, "Pretraining helps embodied models and hurts vision-only ones",
              f"E9 {p[('E9', 0.1)]} vs E3 {p[('E3', 0.1)]}; V3 {p[('V3', 0.1)]} vs V1 {p[('V1', 0.1)]} %", claim_pretraining),
        Claim(3, "Shuffled joints reach the accuracy of intact joints, with a higher joint MSE (E6 vs E3)",
              f"E6 {p[('E6', 0.1)]} vs E3 {p[('E3', 0.1)]} %", claim_shuffled_joints),
        Claim(4, "Curriculum order: random vs easy-to-hard vs hard-to-easy (E3, E1, E2)",
              f"E3 {p[('E3', 0.1)]}, E1 {p[('E1', 0.1)]}, E2 {p[('E2', 0.1)]} %", lambda ev: claim_curriculum(ev, p)),
        Claim(5, "A latent period then a sharp rise for embodied models; vision-only models rise early and plateau",
              "Fig. 2b / supplementary learning curves", claim_latent_period),
        Claim(6, "Per-number accuracy is acquired in sequence for E and is ANS-like for V", "Fig. 4", claim_per_number),
        Claim(7, "Number-selective units with logarithmic tuning (detector shares, fits)",
              "28 % positive, 27 % negative; log-fit R² 0.90 / 0.89", claim_selective_units),
        Claim(8, "RSA ρ 0.66-0.76, and Weber-like distance-vs-ratio fits",
              "ρ 0.66-0.76; ratio R² linear 0.85, Weber 0.84; adjacent log 0.45 > linear 0.25", claim_rsa_weber),
        Claim(9, "Rotational jPCA dynamics: phase vs count r and slope, and ω",
              "r 0.974 / 0.975 / 0.873 (100 / 50 / 10 %); ω 0.6-0.8 rad/step", claim_rotation),
        Claim(10, "Grad-CAM on the balls for E, on the background for V", "Fig. 2c",
              _not_testable("no quantitative Grad-CAM measure (the share of attribution on the balls) is "
                            "computed; fig2c_gradcam shows the maps")),
        Claim(11, "Number-line PCA for E, a U shape for V", "Fig. 2d",
              _not_testable("no statistic of the PCA trajectory's shape is computed; fig2 panel d shows it")),
    ]  # fmt: skip


def evaluate(claim: Claim, ev: Evidence) -> Outcome:
    try:
        out = claim.test(ev)
    except NotTestable as err:
        return Outcome(NOT_TESTABLE, str(err), "-")
    if out.baseline_meets and out.verdict == REPRODUCED:
        return dataclasses.replace(
            out, verdict=MIXED, reason=f"the near-untrained baseline already meets it; {out.reason}"
        )
    return out


def claims_table(evidence: Sequence[Evidence], paper_acc: Mapping[tuple[str, float], float]) -> pd.DataFrame:
    """One line per claim; per condition c: ours_<c>, verdict_<c>, reason_<c>, baseline_<c>, baseline_meets_<c>."""
    lines = []
    for claim in claims(paper_acc):
        line: dict[str, Any] = {"claim": claim.number, "statement": claim.statement, "paper": claim.paper}
        for ev in evidence:
            out = evaluate(claim, ev)
            c = ev.condition
            line |= {f"ours_{c}": out.ours, f"verdict_{c}": out.verdict, f"reason_{c}": out.reason,
                     f"baseline_{c}": out.baseline, f"baseline_meets_{c}": out.baseline_meets}  # fmt: skip
        lines.append(line)
    return pd.DataFrame(lines)


def render_claims(table: pd.DataFrame, conditions: Sequence[str], note: str = "") -> str:
    lines = [
        "# The paper's claims, as verdicts",
        "",
        'Each verdict comes from a stated rule (`repro/figures/claims.py`, docs/figures.md "Claims"): a comparison '
        "holds when the difference of seed means has the paper's sign and its bootstrap 95 % interval excludes 0; "
        "reproduced = every part holds, mixed = some do, not reproduced = none does; not testable here = a part "
        "cannot be computed or a run it needs has not converged. Baseline: the same rule on each run's earliest "
        "capture; ⚑ = the near-untrained baseline already meets the claim (so reproduced becomes mixed)."
        + (f" {note}" if note else ""),
        "",
    ]
    head = ["#", "claim", "paper"]
    for c in conditions:
        head += [f"ours ({c})", f"verdict ({c})", f"baseline ({c})"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for _, r in table.iterrows():
        cells = [str(r["claim"]), r["statement"], r["paper"]]
        for c in conditions:
            flag = " ⚑" if r.get(f"baseline_meets_{c}") is True else ""
            cells += [r[f"ours_{c}"], f"**{r[f'verdict_{c}']}**{flag}", r[f"baseline_{c}"]]
        lines.append("| " + " | ".join(str(x).replace("|", "/") for x in cells) + " |")
    lines += ["", "## Reasons", ""]
    for _, r in table.iterrows():
        for c in conditions:
            lines.append(f"- {r['claim']} ({c}): {r[f'verdict_{c}']}: {r[f'reason_{c}']}")
    return "\n".join(lines) + "\n"


def write_claims(
    out_dir: Path,
    runs_by_condition: Mapping[str, Sequence[RunRecord]],
    headline: pd.DataFrame | None,
    configured: str,
    paper_acc: Mapping[tuple[str, float], float],
) -> dict[str, Path]:
    """claims.md / claims.csv in ``out_dir``. ``headline``: the configured condition's headline numbers (also
    saved as `headline_<condition>.csv`, so that a later `make figures` of another condition finds them); the
    other conditions' headline numbers are read from their `headline_<condition>.csv` where present."""
    from repro.figures.untrained import baseline_values

    out_dir = Path(out_dir)
    heads: dict[str, Any] = {}
    if headline is not None:
        headline.to_csv(out_dir / f"headline_{configured}.csv", index=False)
    for c in runs_by_condition:
        path = out_dir / f"headline_{c}.csv"
        if path.is_file():
            try:
                heads[c] = baseline_values(path)
            except ValueError:
                heads[c] = None
    order = [configured, *sorted(c for c in runs_by_condition if c != configured)]
    evidence = [Evidence(c, runs_by_condition.get(c, []), heads.get(c)) for c in order]
    table = claims_table(evidence, paper_acc)
    paths = {"claims.md": out_dir / "claims.md", "claims.csv": out_dir / "claims.csv"}
    table.to_csv(paths["claims.csv"], index=False)
    paths["claims.md"].write_text(render_claims(table, order))
    if headline is not None:
        paths[f"headline_{configured}.csv"] = out_dir / f"headline_{configured}.csv"
    return paths
