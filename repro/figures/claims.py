"""The paper's claims as verdicts: `paper_figures/claims.md` and `claims.csv`, from the runs and the headline.

Every claim quotes the paper's own sentence (with its section), states its rule up front (a margin, a
non-inferiority or equivalence bound, a band around the paper's number) and is judged by that rule, never by
hand (docs/figures.md "Claims"):

- A claim is one or more **parts**. An accuracy comparison ("E3 - V1 > 5 points") is read from the runs' best
  captures: each run's per-validation-sequence scores under a reading (`repro.readings.sequence_scores`),
  aligned across runs by `sample_id`, and the paired bootstrap over sequences and seeds
  (`repro.stats.paired_difference`). Each comparison prints its interval and a power note: the smallest
  difference the design detects with 80 % power (`Interval.detectable`). A threshold part holds when the seed
  mean meets its bound.
- The accuracy claims (1-4) are judged under each reading (`repro.readings.READINGS`, the default first) at the
  best selection; the curve claims (5, 6) on the default reading's validation history; claim 9 under each jPCA
  method the headline has, one line per data fraction.
- Claim 10 reads the per-sequence share of Grad-CAM mass on the visited ball (`repro.figures.ball_attention`,
  simulated data only), claim 11 the visual encoder's number-line statistic of Fig. 2d (`compute.visual_pca`),
  each with its untrained comparison (untrained networks; the earliest captures).
- Verdict: `reproduced` (every part holds), `mixed` (some do), `not reproduced` (none does), `uninformative`
  (every part holds, and the near-untrained baseline, each run's earliest capture, meets every part too), `not
  testable here` (a part cannot be computed, fewer than 2 seeds, runs scored on different validation sets, or a
  run it needs has not converged: a diagnosis that could not be made counts as not converged).
"""

from __future__ import annotations

import contextvars
import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from repro import readings, stats
from repro.aggregate import seed_stats, seed_values
from repro.experiments import MSE
from repro.store import RunRecord, select
from repro.training.convergence import STILL_LEARNING, run_convergence

REPRODUCED, NOT_REPRODUCED, MIXED = "reproduced", "not reproduced", "mixed"
UNINFORMATIVE, NOT_TESTABLE = "uninformative", "not testable here"
HOLDS, CONTRADICTED, UNRESOLVED = "holds", "contradicted", "unresolved"
FRACTION = 0.1  # the comparisons of the paper's 10 % data claims
POWER = 0.8  # the power of the power note

# Claim 1: "considerably worse". 5 points is above the ~3-point standard error of one accuracy on 242 validation
# sequences, and well below the paper's own gaps (E3 - V1 14.7, E3 - V2 12.2 points).
CONSIDERABLE_PTS = 5.0
# Claim 3: "negligible effects": equivalence within +-5 points, two one-sided tests at 0.05 = the 90 % interval.
EQUIVALENCE_PTS = 5.0
EQUIVALENCE_LEVEL = 0.90
# Claim 5: the learning curves, smoothed by a centred moving mean over SMOOTH validations.
SMOOTH = 3
LATENT_ABOVE_FLOOR_PTS = 5.0  # "near chance" = at most the reading's step-only floor + 5 points
LATENT_MIN_EPOCHS = 20  # "approximately 20-50 epochs": at least 20
SHARP_WINDOW_EPOCHS = 30
SHARP_SHARE = 0.5  # "sharp": the largest 30-epoch gain is at least half of the whole gain
EARLY_SHARE = 0.2  # "within the first 20 epochs" of the paper's 250 ~ the first 20 % of the epochs
V_EARLY_OF_PLATEAU = 0.8  # V reaches 80 % of its plateau (the mean of the last 20 % of the epochs) early
V_LATE_GAIN_PTS = 5.0  # "subsequently plateaued": it gains less than 5 points after
# Claim 6: per-number accuracy.
ORDER_RHO = 0.5  # Spearman rho of number vs the first epoch at 50 % accuracy
PARTIAL = (0.2, 0.8)  # a (number, validation) cell strictly between these is "partial knowledge"
PARTIAL_BOUND = 0.25  # all-or-none: fewer than a quarter of the cells partial
V_EARLY_FLOOR = 0.10  # V's early accuracy on 9 and 10 above near-zero
# Claims 7-9: two-sided bands around the paper's numbers.
BAND = 0.10  # shares, rho and R^2: the paper's value +- 0.10
PHASE_R_BELOW = 0.075  # phase vs count r >= the paper's r - 0.075 (10 %: 0.873 -> 0.80)
SLOPE_BAND = 0.25  # phase slope within +-25 % of the paper's slope at that fraction
OMEGA = (0.5, 0.9)  # the paper's 0.6-0.8 rad/step +- 0.1
PAPER_PHASE = {1.0: (0.974, 30.6), 0.5: (0.975, 30.7), 0.1: (0.873, 22.2)}  # r, slope deg/count (Fig. 5k)
# Claim 10: the share of Grad-CAM mass on the visited ball (`repro.figures.ball_attention`), per layer of Fig. 2c.
# The paper gives no size ("focused" vs "broadly"): margin 0, the sign resolved by the 95 % interval.
ATTENTION_LAYERS = ("conv1", "conv3", "conv5")
ATTENTION_MARGIN_PTS = 0.0
# Claim 11: the shape of the class-mean curve in the visual encoder's PCA plane (`repro.analysis.curve_descriptors`).
# "a clear linear trajectory": end-to-end / path >= 0.9 (a circular arc of at most ~90 degrees)
LINEAR_INDEX = 0.9
U_INDEX = 2 / math.pi  # "U-shaped": <= a half circle's end-to-end / path (2 / pi = 0.64)
ORDINAL_RHO = 0.9  # "preserved ordinal structure [...] in a coherent sequence": |Spearman(count, PC1)| >= 0.9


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
    # claim 10's visited-ball shares (`repro.figures.ball_attention.COLUMNS`), or why there are none (None: not
    # computed for this condition)
    attention: pd.DataFrame | str | None = None
    _scores: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = dataclasses.field(
        default_factory=dict, repr=False
    )
    _captures: dict[tuple[str, str], dict[str, np.ndarray]] = dataclasses.field(
        default_factory=dict, repr=False
    )
    _curves: dict[tuple[str, str], dict[str, float]] = dataclasses.field(default_factory=dict, repr=False)

    def capture(self, run: RunRecord, name: str) -> dict[str, np.ndarray]:
        """The arrays of a run's capture that score it (read once; the hidden states are left out)."""
        key = (run.run_id, name)
        if key not in self._captures:
            if f"hidden_states/{name}.npz" not in run.artifacts:
                raise NotTestable(f"{run.label}: no {name} capture")
            cap = run.hidden_states(name)
            keep = ("ball_count", "sequence_length", "final_pred", "step_pred", "frame_pred", "sample_id")
            self._captures[key] = {k: np.asarray(cap[k]) for k in keep if k in cap}
        return self._captures[key]


@dataclasses.dataclass(frozen=True)
class Outcome:
    verdict: str
    reason: str
    ours: str
    baseline: str = "-"
    baseline_meets: bool | None = None
    provisional: str = ""  # runs it used that were still learning when training ended (`converged_runs`)


# --- runs, seeds and sequences -----------------------------------------------------------------------
def _fmt(values: np.ndarray, digits: int = 1) -> str:
    return seed_stats(values).text(digits)


# The runs that a claim's test used while they were still learning (`converged_runs`), collected per evaluation
# (`evaluate`): their verdict stands, marked provisional, as Table 1 marks their numbers.
_STILL_LEARNING: contextvars.ContextVar[list[str] | None] = contextvars.ContextVar(
    "still_learning", default=None
)
PROVISIONAL_MARK = "†"


def converged_runs(runs: Sequence[RunRecord], row: str, fraction: float = FRACTION) -> list[RunRecord]:
    """The runs of (row, fraction); raises `NotTestable` when there are fewer than 2 or one has not learned or
    cannot be diagnosed (a run whose convergence cannot be told is not a result). A run that is still learning
    when its training ended counts, as in Table 1, and makes the verdict provisional (`evaluate`)."""
    at = select(runs, row, fraction)
    if len(at) < 2:
        raise NotTestable(f"{row} {round(100 * fraction)}%: {len(at)} finished seed(s), 2 needed")
    bad, learning = [], []
    for r in at:
        d = run_convergence(r)  # a diagnosis that failed is not converged (`run_converged`), and says why
        if d.status == STILL_LEARNING and not d.failed:
            learning.append(f"{r.row} {round(100 * r.fraction)}% s{r.seed}")
        elif not d.converged:
            bad.append(f"s{r.seed} {d.status}" + (f": {d.reason}" if d.failed else ""))
    if bad:
        raise NotTestable(f"{row} {round(100 * fraction)}% not converged ({', '.join(bad)})")
    collected = _STILL_LEARNING.get()
    if collected is not None:
        collected.extend(x for x in learning if x not in collected)
    return at


def converged_values(
    runs: Sequence[RunRecord], row: str, metric: str = MSE, scale: float = 1.0
) -> np.ndarray:
    """A `best/*` metric of ``row``'s converged runs (`converged_runs`), at least 2 of them."""
    values = seed_values(converged_runs(runs, row), metric, scale)
    if values.size < 2:
        raise NotTestable(f"{row}: {metric} logged by {values.size} seed(s)")
    return values


def first_capture(run: RunRecord) -> str | None:
    """The run's earliest epoch capture (the near-untrained baseline, `repro.figures.untrained`)."""
    epochs = [n for n in run.hidden_state_names() if n.startswith("epoch_")]
    return min(epochs) if epochs else None


def run_scores(
    ev: Evidence, run: RunRecord, reading: str, capture: str = "best"
) -> tuple[np.ndarray, np.ndarray]:
    """(sample ids, per-sequence scores) of one run's capture under ``reading``, sorted by sample id."""
    key = (run.run_id, reading, capture)
    if key not in ev._scores:
        name = capture if capture == "best" else first_capture(run)
        if name is None:
            raise NotTestable(f"{run.label}: no earliest capture")
        cap = ev.capture(run, name)
        if "sample_id" not in cap:
            raise NotTestable(f"{run.label}: its {name} capture has no sample_id to align sequences by")
        try:
            ev._scores[key] = readings.aligned_scores(cap, reading)
        except KeyError as err:
            raise NotTestable(f"{run.label}: its {name} capture lacks {err}") from None
    return ev._scores[key]  # type: ignore[return-value]


def row_scores(ev: Evidence, row: str, reading: str, capture: str = "best") -> list[np.ndarray]:
    """Per converged seed of ``row`` at 10 %, its per-sequence scores under ``reading`` (aligned by sample id)."""
    return [run_scores(ev, r, reading, capture)[1] for r in _aligned(ev, [row], reading, capture)[row]]


def _aligned(ev: Evidence, rows: Sequence[str], reading: str, capture: str) -> dict[str, list[RunRecord]]:
    """The converged runs of ``rows``; raises `NotTestable` when they were scored on different validation sets."""
    at = {row: converged_runs(ev.runs, row) for row in rows}
    ref: tuple[str, np.ndarray] | None = None
    for runs in at.values():
        for r in runs:
            ids = run_scores(ev, r, reading, capture)[0]
            if ref is None:
                ref = (r.label, ids)
            elif len(ids) != len(ref[1]) or not np.array_equal(ids, ref[1]):
                raise NotTestable(f"{r.label} and {ref[0]} were scored on different validation sets")
    return at


def _power(iv: stats.Interval, unit: str = "points") -> str:
    sides = " vs ".join(str(s) for s in iv.seeds)
    over = f"{iv.sequences} sequences" if iv.sequences > 1 else "seeds only"
    return f"detectable at {round(100 * POWER)} % power: {iv.detectable(POWER):.1f} {unit} ({sides} seeds, {over})"


def superiority(
    iv: stats.Interval, label: str, margin: float = 0.0, paper: float | None = None, unit: str = "points"
) -> Part:
    """Part "a - b > margin": holds when the lower 95 % bound exceeds ``margin``, contradicted when the upper one
    is below it; with ``paper``, says whether the paper's difference lies inside the interval."""
    outcome = HOLDS if iv.low > margin else CONTRADICTED if iv.high < margin else UNRESOLVED
    text = f"{label}: {iv.text()} {unit} (> {margin:g} needed)"
    if paper is not None:
        inside = iv.low <= paper <= iv.high
        text += f"; paper {paper:+.1f} {'inside' if inside else 'outside'} it"
    return Part(outcome, f"{text}; {_power(iv, unit)}")


def equivalence(iv: stats.Interval, label: str, bound: float = EQUIVALENCE_PTS) -> Part:
    """Part "|a - b| < bound" (two one-sided tests at 0.05 = the 90 % interval inside +-bound); contradicted
    when the interval lies wholly outside the bounds."""
    if -bound < iv.low and iv.high < bound:
        outcome = HOLDS
    elif iv.low >= bound or iv.high <= -bound:
        outcome = CONTRADICTED
    else:
        outcome = UNRESOLVED
    text = f"{label}: {iv.text()} points (90 % interval inside ±{bound:g} needed, TOST at 0.05)"
    return Part(outcome, f"{text}; {_power(iv)}")


def sign_only(iv: stats.Interval, label: str) -> Part:
    """Part "a - b > 0" by the sign of the estimate alone (a gap the design cannot resolve)."""
    outcome = HOLDS if iv.estimate > 0 else CONTRADICTED if iv.estimate < 0 else UNRESOLVED
    return Part(outcome, f"{label}: {iv.text()} points (sign of the estimate only); {_power(iv)}")


def threshold(value: float, ok: bool, label: str) -> Part:
    if value is None or math.isnan(value):
        raise NotTestable(f"{label}: no value")
    return Part(HOLDS if ok else CONTRADICTED, label)


def combine(parts: Sequence[Part]) -> tuple[str, str]:
    held = sum(p.outcome == HOLDS for p in parts)
    verdict = REPRODUCED if held == len(parts) else MIXED if held else NOT_REPRODUCED
    return verdict, "; ".join(f"{p.text} ({p.outcome})" for p in parts)


def _mean_text(ev: Evidence, row: str, reading: str) -> str:
    iv = stats.mean_interval(row_scores(ev, row, reading))
    return f"{row} {iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}] n={iv.seeds[0]}"


# --- accuracy comparisons, per reading ---------------------------------------------------------------
Rule = Callable[[stats.Interval, str], Part]
Comparison = tuple[str, str, Rule] | tuple[str, str, Rule, float]  # a, b, rule[, interval level]


def _comparison_parts(
    ev: Evidence, reading: str, rows: Sequence[str], tests: Sequence[Comparison]
) -> tuple[list[Part], str, list[Part] | None]:
    """Accuracy comparisons of rows at 10 % under ``reading`` on the best captures, ours (each row's mean and
    interval), and the same rule on the earliest captures (the baseline; None where a run has none)."""

    def parts(capture: str) -> list[Part]:
        _aligned(ev, rows, reading, capture)
        out = []
        for a, b, rule, *level in tests:
            a_scores, b_scores = row_scores(ev, a, reading, capture), row_scores(ev, b, reading, capture)
            iv = stats.paired_difference(a_scores, b_scores, level=level[0] if level else stats.LEVEL)
            out.append(rule(iv, f"{a} - {b}"))
        return out

    trained = parts("best")
    ours = "; ".join(_mean_text(ev, r, reading) for r in rows)
    try:
        base: list[Part] | None = parts("first")
    except NotTestable:
        base = None
    return trained, ours, base


def _base_text(base: Sequence[Part]) -> str:
    return "; ".join(f"{p.text.split(' points')[0]} ({p.outcome})" for p in base)


def _comparisons(ev: Evidence, reading: str, rows: Sequence[str], tests: Sequence[Comparison]) -> Outcome:
    parts, ours, base = _comparison_parts(ev, reading, rows, tests)
    verdict, reason = combine(parts)
    if base is None:
        return Outcome(verdict, reason, ours)
    return Outcome(verdict, reason, ours, _base_text(base), all(p.outcome == HOLDS for p in base))


def claim_embodied_beats_vision(
    ev: Evidence, reading: str, paper_acc: Mapping[tuple[str, float], float]
) -> Outcome:
    p = {r: paper_acc[(r, FRACTION)] for r in ("E3", "V1", "V2")}
    return _comparisons(ev, reading, ("E3", "V1", "V2"), [
        ("E3", "V1", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V1"])),
        ("E3", "V2", lambda iv, lab: superiority(iv, lab, CONSIDERABLE_PTS, p["E3"] - p["V2"])),
    ])  # fmt: skip


def pretrained_rows(ev: Evidence, rows: Sequence[str] = ("E9", "V3")) -> dict[str, list[RunRecord]]:
    """The converged runs of the pretrained ``rows``; `NotTestable` saying what they need when there are none."""
    try:
        return {row: converged_runs(ev.runs, row) for row in rows}
    except NotTestable as err:
        raise NotTestable(f"needs the pretrained rows (ImageNet AlexNet weights): {err}") from None


def claim_pretraining(ev: Evidence, reading: str, paper_acc: Mapping[tuple[str, float], float]) -> Outcome:
    pretrained_rows(ev)
    return _comparisons(ev, reading, ("E9", "E3", "V1", "V3"), [
        ("E9", "E3", lambda iv, lab: superiority(iv, lab)), ("V1", "V3", lambda iv, lab: superiority(iv, lab)),
    ])  # fmt: skip


def _shuffled(row: str) -> Callable[[Evidence, str], Outcome]:
    def test(ev: Evidence, reading: str) -> Outcome:
        parts, ours, base = _comparison_parts(
            ev, reading, ("E3", row), [(row, "E3", equivalence, EQUIVALENCE_LEVEL)]
        )
        # The joint MSE as a fraction of 1 (`best/val/joint_mse_x100` / 100), as the interval takes accuracies:
        # it reports 100x, i.e. the paper's x10^-2.
        m3, m6 = (converged_values(ev.runs, r, scale=0.01) for r in ("E3", row))
        # The joint MSE is one number per run (no per-sequence values): the bootstrap is over seeds only.
        iv = stats.paired_difference([np.array([x]) for x in m6], [np.array([x]) for x in m3])
        parts.append(superiority(iv, f"{row} - E3 joint MSE", unit="x10^-2"))
        verdict, reason = combine(parts)
        ours += f"; MSE x10^-2 E3 {_fmt(100 * m3, 2)}, {row} {_fmt(100 * m6, 2)}"
        if base is None:
            return Outcome(verdict, reason, ours)
        # the earliest capture has no joint MSE: the baseline can meet the accuracy part only, never the claim
        return Outcome(verdict, reason, ours, _base_text(base) + "; joint MSE: none", False)

    return test


def claim_curriculum(ev: Evidence, reading: str, paper_acc: Mapping[tuple[str, float], float]) -> Outcome:
    return _comparisons(ev, reading, ("E3", "E1", "E2"), [
        ("E3", "E1", lambda iv, lab: superiority(iv, lab)), ("E3", "E2", lambda iv, lab: superiority(iv, lab)),
        ("E1", "E2", sign_only),
    ])  # fmt: skip


# --- the learning curves (claims 5, 6) ---------------------------------------------------------------
def smoothed_curve(run: RunRecord) -> pd.Series:
    """The default reading's validation accuracy (`readings.history_key`), a centred moving mean over
    `SMOOTH` validations."""
    key = readings.history_key(run.history, readings.DEFAULT_READING)
    if key is None:
        raise NotTestable(f"{run.label}: no validation accuracy history")
    curve = run.history[key].dropna().sort_index()
    if len(curve) < 3:
        raise NotTestable(f"{run.label}: {len(curve)} validated epochs")
    return curve.rolling(SMOOTH, center=True, min_periods=1).mean()


def chance_rate(ev: Evidence, run: RunRecord) -> float:
    """ "Chance" on the default reading: what a network that knows only the step number and the prior over counts
    scores (`repro.data.ceilings.floors`: the majority class at padded step 10, 70.7 % at the last real frame
    on the paper's split), with the validation counts of the run's best capture as the prior (the splits share
    their distribution)."""
    from repro.data.ceilings import floors

    counts = ev.capture(run, "best")["ball_count"].astype(np.int64)
    return floors(counts, counts)[readings.DEFAULT_READING]


def latent_period(curve: pd.Series, chance: float) -> float:
    """The last validated epoch at or below chance + `LATENT_ABOVE_FLOOR_PTS` before the curve first rises
    above it (0 when the first validation is already above)."""
    above = curve.to_numpy() > chance + LATENT_ABOVE_FLOOR_PTS / 100
    if not above.any():
        return float(curve.index[-1])
    first = int(np.argmax(above))
    return float(curve.index[first - 1]) if first > 0 else 0.0


def sharp_share(curve: pd.Series) -> float:
    """The largest gain over any `SHARP_WINDOW_EPOCHS`-epoch window, as a share of the whole gain (the maximum
    minus the first validation); 0 for a curve that does not rise (no transition at all)."""
    v, e = curve.to_numpy(), curve.index.to_numpy(dtype=float)
    total = v.max() - v[0]
    if total <= 0:
        return 0.0
    best = max(
        v[j] - v[i] for i in range(len(v)) for j in range(i, len(v)) if e[j] - e[i] <= SHARP_WINDOW_EPOCHS
    )
    return float(best / total)


def early_plateau(curve: pd.Series) -> tuple[float, float]:
    """(the share of its plateau a curve reaches in the first `EARLY_SHARE` of the epochs, the points it gains
    after): plateau = the mean of the last `EARLY_SHARE` of the epochs."""
    last = float(curve.index[-1])
    early = curve[curve.index <= EARLY_SHARE * last]
    late = curve[curve.index >= (1 - EARLY_SHARE) * last]
    if early.empty:
        raise NotTestable(f"no validation in the first {round(100 * EARLY_SHARE)} % of the epochs")
    plateau = float(late.mean())
    return float(early.max() / plateau) if plateau > 0 else math.nan, 100 * (plateau - float(early.iloc[-1]))


def _seed_list(values: Sequence[float], digits: int = 0) -> str:
    return ", ".join(f"{v:.{digits}f}" for v in values)


def claim_latent_period(ev: Evidence) -> Outcome:
    e_runs, v_runs = converged_runs(ev.runs, "E3"), converged_runs(ev.runs, "V1")
    latent = np.array([latent_period(smoothed_curve(r), chance_rate(ev, r)) for r in e_runs])
    sharp = np.array([sharp_share(smoothed_curve(r)) for r in e_runs])
    v = np.array([early_plateau(smoothed_curve(r)) for r in v_runs])
    parts = [
        threshold(latent.mean(), latent.mean() >= LATENT_MIN_EPOCHS,
                  f"E3 latent period (smoothed accuracy ≤ the step-only floor + {LATENT_ABOVE_FLOOR_PTS:g} points) "
                  f"{latent.mean():.0f} epochs (seeds {_seed_list(latent)}; ≥ {LATENT_MIN_EPOCHS} needed, paper 20-50)"),
        threshold(sharp.mean(), bool(sharp.mean() >= SHARP_SHARE),
                  f"E3 largest {SHARP_WINDOW_EPOCHS}-epoch gain {sharp.mean():.2f} of its whole gain "
                  f"(seeds {_seed_list(sharp, 2)}; ≥ {SHARP_SHARE:g} needed)"),
        threshold(v[:, 0].mean(), bool(v[:, 0].mean() >= V_EARLY_OF_PLATEAU),
                  f"V1 reaches {v[:, 0].mean():.2f} of its plateau in the first {round(100 * EARLY_SHARE)} % "
                  f"of the epochs (≥ {V_EARLY_OF_PLATEAU:g} needed)"),
        threshold(v[:, 1].mean(), bool(v[:, 1].mean() < V_LATE_GAIN_PTS),
                  f"V1 gains {v[:, 1].mean():+.1f} points after (< {V_LATE_GAIN_PTS:g} needed)"),
    ]  # fmt: skip
    verdict, reason = combine(parts)
    ours = (
        f"E3 latent {_fmt(latent, 0)} epochs, sharp share {_fmt(sharp, 2)}; V1 early share {_fmt(v[:, 0], 2)}"
    )
    return Outcome(verdict, reason, ours)


def _per_number(run: RunRecord, counts: Sequence[int]) -> pd.DataFrame:
    keys = [f"val/acc_number_{n}" for n in counts]
    missing = [k for k in keys if k not in run.history]
    if missing:
        raise NotTestable(f"{run.label}: no {missing[0]} history")
    frame = run.history[keys].dropna(how="all").sort_index()
    frame.columns = list(counts)
    return frame


def acquisition_order(run: RunRecord, counts: Sequence[int]) -> float:
    """Spearman ρ of number vs the first validated epoch its accuracy reaches 50 % (never: after the last)."""
    frame = _per_number(run, counts)
    epochs = []
    for n in counts:
        hit = frame[n][frame[n] >= 0.5]
        epochs.append(float(hit.index[0]) if len(hit) else float(frame.index.max() + 1))
    return float(sps.spearmanr(counts, epochs).statistic)


def partial_share(run: RunRecord, counts: Sequence[int]) -> float:
    """The share of (number, validation) cells with an accuracy strictly inside `PARTIAL`."""
    v = _per_number(run, counts).to_numpy(dtype=float)
    v = v[~np.isnan(v)]
    return float(((v > PARTIAL[0]) & (v < PARTIAL[1])).mean())


def early_accuracy(run: RunRecord, n: int) -> float:
    """The mean accuracy on number ``n`` over the validations in the first `EARLY_SHARE` of the epochs."""
    frame = _per_number(run, [n])[n].dropna()
    early = frame[frame.index <= EARLY_SHARE * float(frame.index.max())]
    return float(early.mean()) if len(early) else math.nan


def claim_per_number(ev: Evidence, counts: Sequence[int] = tuple(range(1, 11))) -> Outcome:
    e_runs, v_runs = converged_runs(ev.runs, "E3"), converged_runs(ev.runs, "V1")
    order = np.array([acquisition_order(r, counts) for r in e_runs])
    e_partial = np.array([partial_share(r, counts) for r in e_runs])
    v_partial = np.array([partial_share(r, counts) for r in v_runs])
    v_early = {n: np.array([early_accuracy(r, n) for r in v_runs]) for n in (9, 10)}
    lo, hi = PARTIAL
    parts = [
        threshold(np.nanmean(order), bool(np.nanmean(order) >= ORDER_RHO),
                  f"E3 number vs first epoch at 50 % ρ {np.nanmean(order):+.2f} (≥ {ORDER_RHO:g} needed)"),
        threshold(e_partial.mean(), bool(e_partial.mean() < PARTIAL_BOUND),
                  f"E3 share of partial cells ({lo:g} < accuracy < {hi:g}) {e_partial.mean():.2f} (< {PARTIAL_BOUND:g} needed: all-or-none)"),
        *(threshold(v.mean(), bool(v.mean() > V_EARLY_FLOOR),
                    f"V1 early accuracy on {n} (first {round(100 * EARLY_SHARE)} % of the epochs) {v.mean():.2f} (> {V_EARLY_FLOOR:g} needed)")
          for n, v in v_early.items()),
        threshold(e_partial.mean() - v_partial.mean(), bool(e_partial.mean() < v_partial.mean()),
                  f"E3 partial share {e_partial.mean():.2f} below V1's {v_partial.mean():.2f}"),
    ]  # fmt: skip
    verdict, reason = combine(parts)
    ours = f"E3 ρ {_fmt(order, 2)}, partial {_fmt(e_partial, 2)}; V1 partial {_fmt(v_partial, 2)}"
    return Outcome(verdict, reason, ours)


# --- headline claims (7-9) ---------------------------------------------------------------------------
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


HeadlineTest = tuple[str, Callable[[Callable[[str], float]], tuple[float, bool]], str]


def _headline_claim(
    ev: Evidence, tests: Sequence[HeadlineTest], need: str = "E3", fraction: float | None = None
) -> Outcome:
    """Threshold parts on headline quantities, applied to the trained values and to the baseline's; ``need``'s
    runs at ``fraction`` (None: the largest run) must have converged."""
    if fraction is None:
        fraction = max((r.fraction for r in select(ev.runs, need)), default=FRACTION)
    elif not select(ev.runs, need, fraction):
        raise NotTestable(f"{need} at {round(100 * fraction)} % data was not run")
    converged_runs(ev.runs, need, fraction)
    parts, base_ok, base_txt, ours = [], [], [], []
    for label, test, show in tests:
        trained, ok = test(lambda q: _hq(_headline(ev, q), "trained"))
        if math.isnan(trained):
            raise NotTestable(f"{label}: no value")
        parts.append(Part(HOLDS if ok else CONTRADICTED, f"{label}: {trained:.2f}"))
        ours.append(f"{show} {trained:.2f}")
        b, b_ok = test(lambda q: _hq(_headline(ev, q), "baseline"))
        if not math.isnan(b):
            base_ok.append(b_ok)
            base_txt.append(f"{show} {b:.2f}")
    verdict, reason = combine(parts)
    meets = all(base_ok) if base_ok and len(base_ok) == len(parts) else (False if base_ok else None)
    return Outcome(verdict, reason, "; ".join(ours), "; ".join(base_txt) or "-", meets)


def _band(quantity: str, paper: float, show: str, width: float = BAND, top: float = math.inf) -> HeadlineTest:
    lo, hi = paper - width, min(paper + width, top)
    return (f"{quantity} in [{lo:.2f}, {hi:.2f}] (paper {paper:g} ± {width:g})",
            lambda v: (x := v(quantity), lo <= x <= hi), show)  # fmt: skip


def _log_beats_linear(prefix: str, show: str) -> HeadlineTest:
    return (f"{prefix}: log-fit R² > linear-fit R²",
            lambda v: (d := v(f"{prefix}: log-fit R²") - v(f"{prefix}: linear-fit R²"), d > 0), show)  # fmt: skip


def claim_selective_units(ev: Evidence) -> Outcome:
    return _headline_claim(ev, [
        _band("positive detector share", 0.281, "positive"),
        _band("negative detector share", 0.273, "negative"),
        _band("positive detectors: log-fit R²", 0.90, "pos log R²", top=1.0),
        _band("negative detectors: log-fit R²", 0.89, "neg log R²", top=1.0),
        _log_beats_linear("positive detectors", "pos log-lin R²"),
        _log_beats_linear("negative detectors", "neg log-lin R²"),
    ])  # fmt: skip


def claim_rsa_weber(ev: Evidence) -> Outcome:
    return _headline_claim(ev, [
        _band("RSA ρ, lowest condition", 0.66, "ρ min"),
        _band("RSA ρ, highest condition", 0.76, "ρ max"),
        _band("distance vs ratio: linear R²", 0.85, "ratio lin R²", top=1.0),
        _band("distance vs ratio: Weber R²", 0.84, "Weber R²", top=1.0),
        _band("adjacent distance: log-fit R²", 0.45, "adj log R²"),
        _log_beats_linear("adjacent distance", "adj log-lin R²"),
    ])  # fmt: skip


def jpca_methods(ev: Evidence) -> list[str]:
    """The jPCA methods the headline has phase-vs-count lines for (official first); ["official"] without any."""
    from repro.figures.compute import JPCA_VARIANTS

    have = [m for m in JPCA_VARIANTS if ev.headline and any(q.endswith(f", {m})") for q in ev.headline)]
    return have or ["official"]


def claim_rotation(ev: Evidence, method: str = "official", fraction: float = FRACTION) -> Outcome:
    """Terminal phase vs count at one data fraction: r and slope against the paper's at that fraction."""
    pr, ps = PAPER_PHASE[fraction]
    at = f"{round(100 * fraction)}%, {method}"
    lo, hi = ps * (1 - SLOPE_BAND), ps * (1 + SLOPE_BAND)
    return _headline_claim(ev, [
        (f"phase vs count r ({at}) ≥ {pr - PHASE_R_BELOW:.2f} (paper {pr:g} - {PHASE_R_BELOW:g})",
         lambda v: (x := v(f"phase vs count r ({at})"), x >= pr - PHASE_R_BELOW), f"r {at}"),
        (f"phase slope ({at}) in [{lo:.1f}, {hi:.1f}] deg/count (paper {ps:g} ± {round(100 * SLOPE_BAND)} %)",
         lambda v: (x := v(f"phase slope deg/count ({at})"), lo <= x <= hi), f"slope {at}"),
    ], fraction=fraction)  # fmt: skip


def claim_rotation_frequency(ev: Evidence, method: str = "official") -> Outcome:
    """ω of the headline (E3, every fraction run) in the paper's band."""
    return _headline_claim(ev, [
        (f"ω in [{OMEGA[0]:g}, {OMEGA[1]:g}] rad/step (paper 0.6-0.8 ± 0.1), {method}",
         lambda v: (x := v(f"rotation frequency ω rad/step (E3, top layer, {method})"), OMEGA[0] <= x <= OMEGA[1]), "ω"),
    ])  # fmt: skip


# --- Grad-CAM on the visited ball (claim 10) ------------------------------------------------------------
def attention_scores(ev: Evidence, row: str, weights: str, layer: str) -> tuple[np.ndarray, list[np.ndarray]]:
    """(sample ids, per converged seed of ``row`` at 10 %: [share, uniform] per sequence, sorted by sample id)
    of ``weights`` ("trained" | "untrained") at ``layer``; `NotTestable` without them."""
    table = ev.attention
    if table is None:
        raise NotTestable(
            f"no Grad-CAM shares for condition {ev.condition} (`make figures CONDITIONS={ev.condition}` computes "
            "them from the runs' networks and the validation frames)"
        )
    if isinstance(table, str):
        raise NotTestable(table)
    ids: np.ndarray | None = None
    seeds = []
    for run in converged_runs(ev.runs, row):
        sub = table[
            (table["run_id"] == run.run_id) & (table["weights"] == weights) & (table["layer"] == layer)
        ]
        if sub.empty:
            raise NotTestable(f"{run.label}: no {weights} Grad-CAM shares at {layer}")
        sub = sub.sort_values("sample_id", kind="stable")
        got = sub["sample_id"].astype(str).to_numpy()
        if ids is None:
            ids = got
        elif len(got) != len(ids) or not np.array_equal(got, ids):
            raise NotTestable(f"{run.label}'s Grad-CAM shares are on other validation sequences")
        seeds.append(sub[["share", "uniform"]].to_numpy(dtype=float).T)
    assert ids is not None  # converged_runs returns at least 2 runs
    return ids, seeds


def _attention_parts(ev: Evidence, weights: str) -> tuple[list[Part], list[str]]:
    parts, ours = [], []
    for layer in ATTENTION_LAYERS:
        e_ids, e = attention_scores(ev, "E3", weights, layer)
        v_ids, v = attention_scores(ev, "V1", weights, layer)
        if not np.array_equal(e_ids, v_ids):
            raise NotTestable("E3's and V1's Grad-CAM shares are on different validation sequences")
        focus = stats.mean_interval([s[0] - s[1] for s in e])
        parts.append(superiority(focus, f"E3 share - uniform share at {layer}", ATTENTION_MARGIN_PTS))
        diff = stats.paired_difference([s[0] for s in e], [s[0] for s in v])
        parts.append(superiority(diff, f"E3 - V1 share at {layer}", ATTENTION_MARGIN_PTS))
        share = {k: stats.mean_interval([s[0] for s in x]) for k, x in (("E3", e), ("V1", v))}
        uniform = 100 * float(np.mean([s[1] for s in e]))
        ours.append(f"{layer}: " + ", ".join(f"{k} {iv.estimate:.1f} [{iv.low:.1f}, {iv.high:.1f}] %"
                                             for k, iv in share.items()) + f", uniform {uniform:.1f} %")  # fmt: skip
    return parts, ours


def claim_ball_attention(ev: Evidence) -> Outcome:
    parts, ours = _attention_parts(ev, "trained")
    verdict, reason = combine(parts)
    try:
        base, _ = _attention_parts(ev, "untrained")
    except NotTestable:
        return Outcome(verdict, reason, "; ".join(ours))
    text = "; ".join(f"{p.text.split(' points')[0]} ({p.outcome})" for p in base)
    return Outcome(
        verdict, reason, "; ".join(ours), f"untrained networks: {text}", all(p.outcome == HOLDS for p in base)
    )


# --- the visual encoder's number line (claim 11) ---------------------------------------------------------
def curve_shape(ev: Evidence, run: RunRecord, capture: str = "best") -> dict[str, float]:
    """Ordinality ρ and linearity index of the class-mean curve in the PCA plane of ``run``'s encoder features
    at the final real frames (`compute.visual_pca`, Fig. 2d) of its best or earliest ("first") capture."""
    from repro.figures.compute import visual_pca

    key = (run.run_id, capture)
    if key not in ev._curves:
        name = capture if capture == "best" else first_capture(run)
        if name is None or f"hidden_states/{name}.npz" not in run.artifacts:
            raise NotTestable(f"{run.label}: no {capture} capture")
        try:
            pca, _ = visual_pca(run.hidden_states(name), "final")
        except (KeyError, ValueError) as err:
            raise NotTestable(f"{run.label}: no visual PCA of its {name} capture ({err})") from None
        ev._curves[key] = {"rho": float(pca.ordinality_rho_), "lin": float(pca.linearity_index_)}
    return ev._curves[key]


def _curve_parts(
    ev: Evidence, runs: Mapping[str, Sequence[RunRecord]], capture: str
) -> tuple[list[Part], str]:
    """Claim 11's parts on whichever rows ``runs`` holds: E3 ordinal, E9 linear, V1 and V3 U-shaped, E - V
    linearity (bootstrap over seeds only: one curve per run)."""
    shape = {row: [curve_shape(ev, r, capture) for r in rs] for row, rs in runs.items()}
    rho = {row: np.array([c["rho"] for c in cs]) for row, cs in shape.items()}
    lin = {row: np.array([c["lin"] for c in cs]) for row, cs in shape.items()}
    parts = []
    for row in runs:
        r, li = rho[row].mean(), lin[row].mean()
        if row == "E3":
            parts.append(
                threshold(r, bool(r >= ORDINAL_RHO), f"E3 ordinality ρ {r:.2f} (≥ {ORDINAL_RHO:g} needed)")
            )
        elif row == "E9":
            parts.append(
                threshold(
                    li, bool(li >= LINEAR_INDEX), f"E9 linearity index {li:.2f} (≥ {LINEAR_INDEX:g} needed)"
                )
            )
        else:
            parts.append(
                threshold(
                    li,
                    bool(li <= U_INDEX),
                    f"{row} linearity index {li:.2f} (≤ {U_INDEX:.2f} needed: U-shaped)",
                )
            )
    e, v = [row for row in runs if row.startswith("E")], [row for row in runs if row.startswith("V")]
    for a, b in zip(e, v, strict=True):
        iv = stats.paired_difference([np.array([x]) for x in lin[a]], [np.array([x]) for x in lin[b]])
        parts.append(superiority(iv, f"{a} - {b} linearity index", unit="x10^-2"))
    ours = "; ".join(f"{row} ρ {_fmt(rho[row], 2)}, linearity {_fmt(lin[row], 2)}" for row in runs)
    return parts, ours


def pretrained_number_line_rows(ev: Evidence) -> dict[str, list[RunRecord]]:
    """E9 and V3 (`pretrained_rows`), saying how to supply the weights when they are missing."""
    try:
        return pretrained_rows(ev)
    except NotTestable as err:
        from repro.models.encoders import ALEXNET_WEIGHTS

        raise NotTestable(
            f"{err}; to run them, copy torchvision's {ALEXNET_WEIGHTS.url} to the torch hub cache "
            "($TORCH_HOME/hub/checkpoints) or set model.weights_path=<file> (docs/models.md), then train E9 and V3"
        ) from None


def _number_line(
    rows: Callable[[Evidence], Mapping[str, Sequence[RunRecord]]],
) -> Callable[[Evidence], Outcome]:
    def test(ev: Evidence) -> Outcome:
        runs = rows(ev)
        parts, ours = _curve_parts(ev, runs, "best")
        verdict, reason = combine(parts)
        try:
            base, base_ours = _curve_parts(ev, runs, "first")
        except NotTestable:
            return Outcome(verdict, reason, ours)
        return Outcome(verdict, reason, ours, base_ours, all(p.outcome == HOLDS for p in base))

    return test


# --- the claims --------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Claim:
    number: int
    statement: str
    quote: str  # the paper's sentence, verbatim
    section: str  # where the paper says it
    rule: str  # the rule, up front
    paper: str
    test: Callable[
        ..., Outcome
    ]  # (ev) or (ev, reading, paper_acc) with by="reading", (ev, method) with "method"
    by: str = ""  # "reading" | "method" | "": what the claim is judged under, each apart
    variant: str = ""  # a catalogue variant the claim is evaluated on (labelled)

    @property
    def key(self) -> str:
        return f"{self.number}" + (f" ({self.variant})" if self.variant else "")

    def labels(self, ev: Evidence) -> list[str]:
        if self.by == "reading":
            return [
                readings.DEFAULT_READING,
                *(r for r in readings.READINGS if r != readings.DEFAULT_READING),
            ]
        if self.by == "method":
            return jpca_methods(ev)
        return [""]


RESULTS_1 = 'Results, "Embodied learning enhances counting performance and data efficiency"'
RESULTS_2 = 'Results, "Motor signals function as structural priors rather than information sources"'
RESULTS_3 = 'Results, "Learning trajectory mirrors human numerical development"'
RESULTS_4 = 'Results, "Biologically plausible representations and dynamics emerge spontaneously"'


def claims(paper_acc: Mapping[tuple[str, float], float]) -> list[Claim]:
    """The paper's claims, each with its sentence, its rule and its test."""
    p = {k[0]: v for k, v in paper_acc.items() if math.isclose(k[1], FRACTION)}
    shuffled_rule = (
        f"equivalence: the 90 % interval of E6 - E3 accuracy inside ±{EQUIVALENCE_PTS:g} points (two one-sided "
        "tests at 0.05); and E6 - E3 joint MSE > 0 (lower 95 % bound; the MSE has no per-sequence values: "
        "bootstrap over seeds only)"
    )
    shuffled = dict(
        statement="Shuffled joints: same accuracy, worse motor prediction (E6 vs E3)",
        quote="Shuffling motor labels had negligible effects on counting accuracy but consistently impaired "
        "motor prediction performance",
        section=RESULTS_2, paper=f"E6 {p.get('E6')} vs E3 {p.get('E3')} %; MSE 2.08 vs 1.70 x10^-2", by="reading",
    )  # fmt: skip
    rotation = "Rotational jPCA dynamics: terminal phase vs count"
    phase_quote = ("we extracted the terminal phase angle for each numerosity and found a strong linear relationship "
                   "between phase and count value [...] (r = 0.974), with a slope of 30.6° per count [...] at 10% "
                   "data (r = 0.873, slope = 22.2°/count)")  # fmt: skip
    number_line_rule = (
        "the curve through the class means (numbers 1-10 in order) of the visual encoder's features at each "
        "validation sequence's final real frame, in their PCA plane (Fig. 2d; `repro.analysis.curve_descriptors`): "
        "ordinality ρ = |Spearman(count, PC1)|, linearity index = end-to-end distance / path length (1: a straight "
        f"line; a half circle, a U, {U_INDEX:.2f}); seed means of each run's best capture; baseline: each run's "
        "earliest capture"
    )
    return [
        Claim(1, "Embodied beats vision-only at 10 % data (E3 vs V1, V2)",
              "The vision-only baseline performed considerably worse under the same conditions", RESULTS_1,
              f"superiority by a margin: the lower 95 % bound of E3 - V1 and of E3 - V2 above {CONSIDERABLE_PTS:g} "
              f"points (\"considerably\": above the ~3-point standard error of one accuracy on 242 sequences, well "
              "below the paper's 12-15); contradicted when the upper bound is below it; and whether the paper's "
              "difference lies inside our interval",
              f"E3 {p.get('E3')}, V1 {p.get('V1')}, V2 {p.get('V2')} %",
              lambda ev, reading: claim_embodied_beats_vision(ev, reading, paper_acc), "reading"),
        Claim(2, "Pretraining helps embodied models and hurts vision-only ones (E9 vs E3, V3 vs V1)",
              "ImageNet initialization enhanced embodied model performance while substantially impairing "
              "vision-only models", RESULTS_1,
              "E9 - E3 > 0 and V1 - V3 > 0 (lower 95 % bounds)",
              f"E9 {p.get('E9')} vs E3 {p.get('E3')}; V3 {p.get('V3')} vs V1 {p.get('V1')} %",
              lambda ev, reading: claim_pretraining(ev, reading, paper_acc), "reading"),
        Claim(3, **shuffled, rule=shuffled_rule,
              test=_shuffled("E6")),
        Claim(3, **shuffled, rule=shuffled_rule.replace("E6", "E6-within"),
              test=_shuffled("E6-within"),
              variant="E6-within: joints shuffled within the sequence, as the official code did"),
        Claim(4, "Curriculum order: random > easy-to-hard > hard-to-easy (E3, E1, E2)",
              "Random curriculum yielded the best results across most conditions, followed by easy-to-hard, "
              "with hard-to-easy performing worst", RESULTS_3,
              "E3 - E1 > 0 and E3 - E2 > 0 (lower 95 % bounds); E1 - E2 > 0 by the sign of the estimate only (the "
              "paper's own 1.7-point gap, with a seed SD of about 3, cannot be resolved with its 3 seeds)",
              f"E3 {p.get('E3')}, E1 {p.get('E1')}, E2 {p.get('E2')} %",
              lambda ev, reading: claim_curriculum(ev, reading, paper_acc), "reading"),
        Claim(5, "A latent period, then a sharp rise, for E; an early rise and a plateau for V",
              "performance remained near chance for approximately 20-50 epochs before undergoing a sharp "
              "transition to rapid improvement; [the vision-only model] reaching approximately 60% accuracy "
              "within the first 20 epochs, but subsequently plateaued", RESULTS_1,
              f"on the default reading's validation curve, smoothed by a centred mean over {SMOOTH} validations: "
              f"E3's latent period (epochs at ≤ the reading's step-only floor, the accuracy of a network that knows "
              f"only the step number, + {LATENT_ABOVE_FLOOR_PTS:g} points) ≥ "
              f"{LATENT_MIN_EPOCHS} epochs; sharp: its largest {SHARP_WINDOW_EPOCHS}-epoch gain ≥ "
              f"{round(100 * SHARP_SHARE)} % of its whole gain; V1 reaches ≥ {round(100 * V_EARLY_OF_PLATEAU)} % of "
              f"its plateau (the mean of the last {round(100 * EARLY_SHARE)} % of the epochs) in the first "
              f"{round(100 * EARLY_SHARE)} % of the epochs (the paper's 20 of 250 epochs, rounded up), and gains "
              f"< {V_LATE_GAIN_PTS:g} points after; seed means",
              "Fig. 2b: latent 20-50 epochs; V ~60 % by epoch 20", claim_latent_period),
        Claim(6, "Per-number accuracy: all-or-none, in sequence, for E; partial across the range for V",
              "Embodied models exhibited a strictly sequential acquisition pattern [...] numbers that had not yet "
              "been \"learned\" showed near-zero accuracy [...] all-or-none; [vision-only models] showed partial "
              "accuracy across the entire numerical range from early in training, with approximate discrimination "
              "of all quantities including 9 and 10", RESULTS_3,
              f"E3: Spearman ρ(number, first epoch at 50 %) ≥ {ORDER_RHO:g}; share of (number, validation) cells "
              f"with {PARTIAL[0]:g} < accuracy < {PARTIAL[1]:g} below {PARTIAL_BOUND:g}; V1: mean accuracy on 9 and "
              f"on 10 over the first {round(100 * EARLY_SHARE)} % of the epochs > {V_EARLY_FLOOR:g}; E3's share "
              "of partial cells below V1's; seed means",
              "Fig. 4", claim_per_number),
        Claim(7, "Number-selective units with logarithmic tuning",
              "we identified two classes of numerosity detectors [...] positive detectors [...] (144 units, "
              "28.1%), and negative detectors [...] (140 units, 27.3%) [...] both detector populations exhibited "
              "logarithmic scaling with numerosity", RESULTS_4,
              f"two-sided bands: each detector share within the paper's ± {BAND:g}, each log-fit R² within the "
              f"paper's ± {BAND:g} (capped at 1); log-fit R² > linear-fit R² for both",
              "28.1 % positive, 27.3 % negative; log-fit R² 0.90 / 0.89", claim_selective_units),
        Claim(8, "RSA ρ 0.66-0.76, and Weber-like distance fits",
              "we observed significant positive correlations between neural distance and numerical distance "
              "(Spearman ρ = 0.66-0.76 [...]); Logarithmic fits (R² = 0.45) outperformed linear fits (R² = 0.25)", RESULTS_4,
              f"two-sided bands of ± {BAND:g}: lowest RSA ρ around 0.66, highest around 0.76, ratio linear R² "
              "around 0.85 and Weber R² around 0.84, adjacent log-fit R² around 0.45; adjacent log-fit R² > "
              "linear-fit R²",
              "ρ 0.66-0.76; ratio R² linear 0.85, Weber 0.84; adjacent log 0.45 > linear 0.25", claim_rsa_weber),
        *(Claim(9, rotation, phase_quote, RESULTS_4,
                f"r ≥ the paper's r at {pct} data - {PHASE_R_BELOW:g} (≥ {pr - PHASE_R_BELOW:.2f}), slope within ± "
                f"{round(100 * SLOPE_BAND)} % of the paper's at that fraction ([{ps * (1 - SLOPE_BAND):.1f}, "
                f"{ps * (1 + SLOPE_BAND):.1f}] deg/count); E3's runs at {pct} data, converged; under each jPCA "
                "method in the headline",
                f"r {pr:g}, slope {ps:g} deg/count at {pct} data",
                lambda ev, method, f=f: claim_rotation(ev, method, f), "method", f"{pct} data")
          for f, (pr, ps) in PAPER_PHASE.items() for pct in [f"{round(100 * f)} %"]),
        Claim(9, "Rotational jPCA dynamics: the rotation frequency ω", "trajectories for different numerosities followed similar rotational paths through neural "
              "state space but terminated at different phases", RESULTS_4,
              f"ω in [{OMEGA[0]:g}, {OMEGA[1]:g}] rad/step (the paper's 0.6-0.8 ± 0.1; E3, the headline's mean over "
              "every fraction run); under each jPCA method in the headline",
              "ω 0.6-0.8 rad/step (repro/reference/headline.json)", claim_rotation_frequency, "method", "ω"),
        Claim(10, "Grad-CAM on the balls for E, on the background for V",
              "Embodied models maintain focused attention on target objects across all conditions, while "
              "vision-only models, particularly with pretraining, allocate attention broadly to background regions",
              "Fig. 2c caption",
              "at the final real frame of every validation sequence, the share of each Grad-CAM map's mass on the "
              "ball the arm visits there (`compute.visited_ball_share`), at conv1, conv3 and conv5; per layer: "
              f"focused: E3's share - the share a uniform map puts on the ball > {ATTENTION_MARGIN_PTS:g} points, "
              f"and E3 - V1 share > {ATTENTION_MARGIN_PTS:g} points (lower 95 % bounds, bootstrap over sequences "
              "and seeds; the paper gives no size). A measure the paper could not compute: it needs each frame's "
              "ball position, which only the simulation records (the real data has none). Baseline: the same "
              "rule on untrained networks of the same configurations",
              "Fig. 2c shows the maps only: no share was measured", claim_ball_attention),
        Claim(11, "Number-line PCA for E, a U shape for V",
              "The non-pretrained embodied model exhibited a radial organization that, while less strictly "
              "linear, nonetheless preserved ordinal structure with numbers arranged in a coherent sequence; "
              "both vision-only models, regardless of pretraining, produced U-shaped representational geometries",
              RESULTS_1, number_line_rule + "; E3: ordinality ρ ≥ "
              f"{ORDINAL_RHO:g} (\"preserved ordinal structure\"; \"less strictly linear\": no bound on its "
              f"linearity); V1: linearity index ≤ {U_INDEX:.2f}; E3 - V1 linearity index > 0 (lower 95 % bound, "
              "bootstrap over seeds only: one curve per run)",
              "Fig. 2d: E3 radial but ordinal, V1 U-shaped", _number_line(lambda ev: {
                  "E3": converged_runs(ev.runs, "E3"), "V1": converged_runs(ev.runs, "V1")}),
              variant="E3, V1: random init"),
        Claim(11, "Number-line PCA for E, a U shape for V",
              "The pretrained embodied model developed representations in which numerical magnitudes were "
              "arranged along a clear linear trajectory; both vision-only models, regardless of pretraining, "
              "produced U-shaped representational geometries", RESULTS_1,
              number_line_rule + f"; E9: linearity index ≥ {LINEAR_INDEX:g} (\"a clear linear trajectory\": a "
              f"circular arc of at most about 90°); V3: linearity index ≤ {U_INDEX:.2f}; E9 - V3 linearity index "
              "> 0 (lower 95 % bound, bootstrap over seeds only)",
              "Fig. 2d: E9 a linear number line, V3 U-shaped", _number_line(pretrained_number_line_rows),
              variant="E9, V3: ImageNet pretrained"),
    ]  # fmt: skip


def evaluate(claim: Claim, ev: Evidence, label: str = "") -> Outcome:
    """One claim on one condition under ``label`` (a reading, a jPCA method, or "")."""
    token = _STILL_LEARNING.set([])
    try:
        out = claim.test(ev, label) if claim.by else claim.test(ev)
    except NotTestable as err:
        return Outcome(NOT_TESTABLE, str(err), "-")
    finally:
        learning = _STILL_LEARNING.get() or []
        _STILL_LEARNING.reset(token)
    if learning:
        out = dataclasses.replace(
            out,
            provisional=", ".join(learning),
            reason=f"{PROVISIONAL_MARK} provisional: {', '.join(learning)} still learning when training ended "
            f'(docs/training.md "Convergence"); {out.reason}',
        )
    if out.baseline_meets and out.verdict == REPRODUCED:
        return dataclasses.replace(
            out,
            verdict=UNINFORMATIVE,
            reason=f"the near-untrained baseline meets every part too; {out.reason}",
        )
    return out


def claims_table(evidence: Sequence[Evidence], paper_acc: Mapping[tuple[str, float], float]) -> pd.DataFrame:
    """One line per claim and condition: its sentence and rule, ``verdict`` (the default reading's or the
    official method's), ``depends`` (what the verdict depends on, "" when nothing), and per label (a reading or
    a jPCA method) ``verdict_<label>``, ``ours_<label>``, ``reason_<label>``, ``baseline_<label>``."""
    lines = []
    for claim in claims(paper_acc):
        for ev in evidence:
            line: dict[str, Any] = {
                "claim": claim.number, "variant": claim.variant, "condition": ev.condition,
                "statement": claim.statement, "quote": claim.quote, "section": claim.section,
                "rule": claim.rule, "paper": claim.paper,
            }  # fmt: skip
            outs = {label: evaluate(claim, ev, label) for label in claim.labels(ev)}
            first = next(iter(outs.values()))
            verdicts = {o.verdict for o in outs.values()}
            line |= {"provisional": first.provisional, "verdict": first.verdict, "depends": {"reading": "reading", "method": "jPCA method"}.get(claim.by, "")
                     if len(verdicts) > 1 else ""}  # fmt: skip
            for label, out in outs.items():
                s = f"_{label}" if label else ""
                line |= {f"verdict{s}": out.verdict, f"ours{s}": out.ours, f"reason{s}": out.reason,
                         f"baseline{s}": out.baseline, f"baseline_meets{s}": out.baseline_meets}  # fmt: skip
            lines.append(line)
    return pd.DataFrame(lines)


def _label_name(claim_by: str, label: str) -> str:
    if claim_by == "reading":
        name = readings.READINGS[label].label
        return f"{name} (default)" if label == readings.DEFAULT_READING else name
    return f"{label} jPCA" if label else ""


def render_claims(table: pd.DataFrame, conditions: Sequence[str], note: str = "") -> str:
    default = readings.READINGS[readings.DEFAULT_READING].label
    lines = [
        "# The paper's claims, as verdicts",
        "",
        "Each claim quotes the paper's sentence, states its rule, and gets its verdict from that rule "
        '(`repro/figures/claims.py`, docs/figures.md "Claims"). Accuracy comparisons are read from each run\'s '
        "best capture: the per-validation-sequence scores, paired between rows, with a bootstrap over sequences "
        "and seeds (95 % intervals; the 90 % interval for an equivalence). Each carries a power note: the "
        f"smallest difference the design detects with {round(100 * POWER)} % power. Claims 1-4 are judged under "
        f"each reading at the best checkpoint ({default} first, the default); claims 5-6 on the default "
        "reading's validation curve; claim 9 under each jPCA method, one line per data fraction.",
        "",
        "Verdicts: **reproduced** = every part holds; **mixed** = some do; **not reproduced** = none does; "
        "**uninformative** = every part holds and the near-untrained baseline (each run's earliest capture) "
        "meets every part too; **not testable here** = a part cannot be computed, fewer than 2 seeds, or a run "
        "it needs has not learned (a diagnosis that could not be made counts as not converged). "
        f"{PROVISIONAL_MARK} = provisional: a run it used was still learning when its training ended (the "
        "convergence rule, as Table 1's †); the verdict is about numbers that were still rising."
        + (f" {note}" if note else ""),
        "",
    ]
    head = ["#", "claim", *(f"verdict ({c})" for c in conditions)]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = list(dict.fromkeys(zip(table["claim"], table["variant"].fillna(""), strict=True)))
    for number, variant in keys:
        sub = table[(table["claim"] == number) & (table["variant"].fillna("") == variant)]
        by_c = {r["condition"]: r for _, r in sub.iterrows()}
        first = sub.iloc[0]
        name = first["statement"] + (f" [{variant.split(':')[0]}]" if variant else "")
        cells = [str(number), name]
        for c in conditions:
            r = by_c.get(c)
            cells.append(
                "-"
                if r is None
                else f"**{r['verdict']}**"
                + (f" {PROVISIONAL_MARK}" if r.get("provisional") else "")
                + (f" (depends on the {r['depends']})" if r["depends"] else "")
            )
        lines.append("| " + " | ".join(cells).replace("\n", " ") + " |")
    for number, variant in keys:
        sub = table[(table["claim"] == number) & (table["variant"].fillna("") == variant)]
        first = sub.iloc[0]
        lines += [
            "",
            f"## Claim {number}" + (f" ({variant})" if variant else "") + f": {first['statement']}",
            "",
        ]
        lines += [f"> \"{first['quote']}\" ({first['section']})", "", f"Paper: {first['paper']}.", "",
                  f"Rule: {first['rule']}."]  # fmt: skip
        for _, r in sub.iterrows():
            labels = [
                k[len("verdict_") :] for k in r.index if k.startswith("verdict_") and isinstance(r[k], str)
            ]
            lines += ["", f"**{r['condition']}**: **{r['verdict']}**", ""]
            by = "reading" if labels and labels[0] in readings.READINGS else "method" if labels else ""
            same = (
                len({(r[f"verdict_{x}"], r[f"reason_{x}"]) for x in labels}) == 1
                and r["verdict"] == NOT_TESTABLE
            )
            for label in (labels[:1] if same else labels) or [""]:
                s = f"_{label}" if label else ""
                head = (
                    f"{_label_name(by, label)}: " if label and not same else f"every {by}: " if same else ""
                )
                ours = f" Ours: {r[f'ours{s}']}." if r[f"ours{s}"] != "-" else ""
                lines.append(f"- {head}**{r[f'verdict{s}']}**.{ours} {r[f'reason{s}']}.")
                if r[f"baseline{s}"] not in ("-", None) and not (isinstance(r[f"baseline{s}"], float)):
                    lines.append(f"  Baseline (earliest capture): {r[f'baseline{s}']}.")
            if r["depends"]:
                lines.append(f"- The verdict depends on the {r['depends']}.")
    return "\n".join(lines) + "\n"


def write_claims(
    out_dir: Path,
    runs_by_condition: Mapping[str, Sequence[RunRecord]],
    headline: pd.DataFrame | None,
    configured: str,
    paper_acc: Mapping[tuple[str, float], float],
    attention: pd.DataFrame | str | None = None,
) -> dict[str, Path]:
    """claims.md / claims.csv in ``out_dir``. ``headline``: the configured condition's headline numbers (also
    saved as `headline_<condition>.csv`, so that a later `make figures` of another condition finds them); the
    other conditions' headline numbers are read from their `headline_<condition>.csv` where present.
    ``attention``: the configured condition's visited-ball shares of claim 10 (`ball_attention.attention_table`,
    or why there are none), kept the same way as `gradcam_shares_<condition>.csv`."""
    from repro.figures import ball_attention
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
    shares: dict[str, pd.DataFrame | str] = {}
    if attention is not None:
        ball_attention.write_table(attention, out_dir / f"gradcam_shares_{configured}.csv")
    for c in runs_by_condition:
        path = out_dir / f"gradcam_shares_{c}.csv"
        if path.is_file():
            try:
                shares[c] = ball_attention.read_table(path)
            except ValueError as err:
                shares[c] = str(err)
    order = [configured, *sorted(c for c in runs_by_condition if c != configured)]
    evidence = [Evidence(c, runs_by_condition.get(c, []), heads.get(c), shares.get(c)) for c in order]
    table = claims_table(evidence, paper_acc)
    paths = {"claims.md": out_dir / "claims.md", "claims.csv": out_dir / "claims.csv"}
    table.to_csv(paths["claims.csv"], index=False)
    paths["claims.md"].write_text(render_claims(table, order))
    if headline is not None:
        paths[f"headline_{configured}.csv"] = out_dir / f"headline_{configured}.csv"
    if attention is not None:
        paths[f"gradcam_shares_{configured}.csv"] = out_dir / f"gradcam_shares_{configured}.csv"
    return paths
