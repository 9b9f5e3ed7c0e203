"""The verdict rules: thresholds, parts and how parts, the floor and the null make a verdict.

A claim is one or more **parts** (`Part`: holds, contradicted or unresolved). `judge` turns them into an
`Outcome`:

- **below the floor**: a model the claim needs scores less than `FLOOR_MARGIN_PTS` above the step-only floor
  of the reading it is judged on (`repro.data.ceilings.floors`), its seed mean read at the selection judged
  (`Floor`), or a run it needs has "not learned" by the convergence rule (`BelowFloorError`), a diagnosis made
  once per run at the last real frame over its whole history, which gates every reading and selection alike:
  the verdict is `BELOW_FLOOR`, naming them;
- else `reproduced` (every part holds), `mixed` (some do) or `not reproduced` (none does);
- **uninformative** when that verdict is the verdict of the claim's cheap null (`Null`: the same rule on a
  clock-only network, the step-only predictor, the earliest capture or untrained networks), whatever it is. A
  claim whose null has no value for some of its parts (claim 3's joint MSE, the step-matched parts of claims 8
  and 9) is judged there on the parts the null has (`Null.of`): its verdict on those parts against the null's.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from repro import reference, stats

REPRODUCED, NOT_REPRODUCED, MIXED = "reproduced", "not reproduced", "mixed"
UNINFORMATIVE, NOT_TESTABLE = "uninformative", "not testable here"
BELOW_FLOOR = "not testable: below the floor"
HOLDS, CONTRADICTED, UNRESOLVED = "holds", "contradicted", "unresolved"
PROVISIONAL_MARK = "†"
FRACTION = 0.1  # the comparisons of the paper's 10 % data claims
POWER = 0.8  # the power of the power note

# A model has learned the reading it is judged on when its seed mean is this far above the step-only floor:
# the ~3-point standard error of one accuracy on 242 validation sequences, with room to spare.
FLOOR_MARGIN_PTS = 5.0

# Claim 1: "considerably worse". 5 points is above the ~3-point standard error of one accuracy on 242 validation
# sequences, and well below the paper's own gaps (E3 - V1 14.7, E3 - V2 12.2 points).
CONSIDERABLE_PTS = 5.0
# Claim 3: "negligible effects": equivalence within +-5 points, two one-sided tests at 0.05 = the 90 % interval.
EQUIVALENCE_PTS = 5.0
EQUIVALENCE_LEVEL = 0.90
# Claim 5: the learning curves, smoothed by a centred moving mean over SMOOTH validations.
SMOOTH = 3
# "near chance": at most the clock's level + 5 points. The level is the reading's step-only floor, what a network
# that knows only the step number scores (the clock-only null, E3-clock, reaches it: 70.7 % at the last real frame
# on the paper's split), not chance: a clock gets the counts 1-4 right at their own step.
LATENT_ABOVE_FLOOR_PTS = 5.0
# "performance remained near chance for approximately 20-50 epochs" (Results; Fig. 2b, Fig. 3d): the paper's
# window, both bounds, so that a latency of 5 epochs and one of 148 both fail.
LATENT_MIN_EPOCHS = 20
LATENT_MAX_EPOCHS = 50
SHARP_WINDOW_EPOCHS = 30
SHARP_SHARE = 0.5  # "sharp": the largest 30-epoch gain is at least half of the whole gain
EARLY_SHARE = 0.2  # "within the first 20 epochs" of the paper's 250 ~ the first 20 % of the epochs
V_EARLY_OF_PLATEAU = 0.8  # V reaches 80 % of its plateau (the mean of the last 20 % of the epochs) early
V_LATE_GAIN_PTS = 5.0  # "subsequently plateaued": it gains less than 5 points after
# Claim 6: per-number accuracy.
ORDER_RHO = 0.5  # Spearman rho of number vs the first epoch at 50 % accuracy
PARTIAL = (0.2, 0.8)  # a (number, capture) cell strictly between these is "partial knowledge"
PARTIAL_BOUND = 0.25  # all-or-none: fewer than a quarter of the cells partial
V_EARLY_FLOOR = 0.10  # V's early accuracy on 9 and 10 above near-zero
# Claims 7-9: two-sided bands around the paper's numbers (`repro/reference/headline.json`).
BAND = 0.10  # shares, rho and R^2: the paper's value +- 0.10
PHASE_R_BELOW = 0.075  # phase vs count r >= the paper's r - 0.075 (10 %: 0.873 -> 0.80)
SLOPE_BAND = 0.25  # phase slope within +-25 % of the paper's slope at that fraction
OMEGA_BAND = 0.1  # the paper's rotation frequency range +- 0.1 rad/step
# Claim 10: the share of Grad-CAM mass on the visited ball (`repro.figures.ball_attention`), per layer of Fig. 2c.
# The paper gives no size ("focused" vs "broadly"): margin 0, the sign resolved by the 95 % interval.
ATTENTION_LAYERS = ("conv1", "conv3", "conv5")
ATTENTION_MARGIN_PTS = 0.0
# Claim 11: the shape of the class-mean curve in the visual encoder's PCA plane (`repro.analysis.curve_descriptors`).
LINEAR_INDEX = (
    0.9  # "a clear linear trajectory": end-to-end / path >= 0.9 (a circular arc of at most ~90 degrees)
)
U_INDEX = 2 / math.pi  # "U-shaped": <= a half circle's end-to-end / path (2 / pi = 0.64)
ORDINAL_RHO = 0.9  # "preserved ordinal structure [...] in a coherent sequence": |Spearman(count, PC1)| >= 0.9

# The paper's numbers: Table 1 (accuracy %, joint MSE x10^-2) and those of its text.
PAPER_MSE = reference.table1("mse")
HEADLINE = reference.headline()
PAPER_PHASE = {
    float(f): (v["r"], v["slope_deg_per_count"]) for f, v in HEADLINE["phase_vs_count"].items()
}  # fraction -> (r, slope deg/count), Fig. 5k
OMEGA_PAPER = tuple(HEADLINE["rotation_frequency_rad_per_step"])
OMEGA = (OMEGA_PAPER[0] - OMEGA_BAND, OMEGA_PAPER[1] + OMEGA_BAND)


class NotTestable(Exception):
    """A part cannot be computed here; the message is the reason."""


class BelowFloorError(NotTestable):
    """A run the claim needs has not learned: the convergence rule's "not learned", its best accuracy no more
    than its margin above the step-only floor (`repro.training.convergence`). The verdict is `BELOW_FLOOR`."""


@dataclasses.dataclass(frozen=True)
class Part:
    outcome: str  # holds | contradicted | unresolved
    text: str  # what was compared and what came out


@dataclasses.dataclass(frozen=True)
class Floor:
    """The models a claim needs, each as (name, accuracy %, step-only floor %, its runs) under ``reading``;
    ``shown``: models printed beside them in the same form that the claim reads but does not need."""

    reading: str
    models: tuple[tuple[str, float, float, str], ...]
    shown: tuple[tuple[str, float, float, str], ...] = ()
    at: str = (
        ""  # the selection the accuracies are read at, as a suffix (" at the last epoch"), "" at the best
    )

    def below(self) -> list[str]:
        """The models less than `FLOOR_MARGIN_PTS` above their floor, each with its runs."""
        return [f"{m} ({runs})" for m, acc, floor, runs in self.models if acc - floor < FLOOR_MARGIN_PTS]

    def text(self) -> str:
        def one(m: str, acc: float, floor: float) -> str:
            return f"{m} {acc:.1f} % vs {floor:.1f} % ({acc - floor:+.1f})"

        needed = "; ".join(one(*m[:3]) for m in self.models)
        shown = "; ".join(one(*m[:3]) for m in self.shown)
        return needed + (f"; beside them, not needed: {shown}" if shown else "")


@dataclasses.dataclass(frozen=True)
class Null:
    """A cheap null judged by the claim's rule: its name, its parts (None: they cannot be computed, ``text``
    says why) and what it scored."""

    name: str
    parts: Sequence[Part] | None
    text: str = ""
    of: Sequence[int] | None = None  # the claim's parts the null's stand for, by index (None: all, in order)

    @property
    def verdict(self) -> str:
        return NOT_TESTABLE if self.parts is None else combine(self.parts)[0]


def null(name: str, parts: Callable[[], tuple[Sequence[Part], str]]) -> Null:
    """The null ``name`` from ``parts()`` -> (parts, what it scored); a part it cannot be judged on makes it
    not testable."""
    try:
        got, text = parts()
    except NotTestable as err:
        return Null(name, None, str(err))
    return Null(name, got, text)


@dataclasses.dataclass(frozen=True)
class Outcome:
    verdict: str
    reason: str
    ours: str
    floor: str = "-"  # the models' accuracy beside their step-only floor (`Floor.text`)
    above_floor: bool | None = None  # every model above its floor by the margin (None: not measured)
    null: str = "-"  # the null, its verdict and what it scored
    null_verdict: str = ""
    provisional: str = ""  # runs it used that were still learning when training ended


def combine(parts: Sequence[Part]) -> tuple[str, str]:
    held = sum(p.outcome == HOLDS for p in parts)
    verdict = REPRODUCED if held == len(parts) else MIXED if held else NOT_REPRODUCED
    return verdict, "; ".join(f"{p.text} ({p.outcome})" for p in parts)


def judge(
    parts: Callable[[], Sequence[Part]],
    ours: str,
    floor: Floor | None,
    nulls: Callable[[], Null] | None = None,
    provisional: Sequence[str] = (),
) -> Outcome:
    """The verdict of ``parts()`` under the floor gate and against the null (module docstring). ``parts`` and
    ``nulls`` are called only when every model is above its floor; a part that cannot be computed makes the
    verdict `NOT_TESTABLE`, with the floor still shown."""
    mark = ""
    if provisional:
        mark = (
            f"{PROVISIONAL_MARK} provisional: {', '.join(provisional)} still learning when training ended "
            '(docs/training.md "Convergence"); '
        )
    base = dict(ours=ours, provisional=", ".join(provisional))
    if floor is not None:
        base |= dict(floor=floor.text(), above_floor=not floor.below())
        if floor.below():
            return Outcome(
                BELOW_FLOOR,
                f"{mark}{', '.join(floor.below())} less than {FLOOR_MARGIN_PTS:g} points above the step-only "
                f"floor of the {floor.reading} reading{floor.at}: not judged",
                **base,
            )
    try:
        got = list(parts())
        verdict, reason = combine(got)
    except BelowFloorError as err:
        return Outcome(BELOW_FLOOR, mark + str(err), **base)
    except NotTestable as err:
        return Outcome(NOT_TESTABLE, mark + str(err), **base)
    if nulls is None:
        return Outcome(verdict, mark + reason, **base)
    try:
        n = nulls()
    except NotTestable as err:
        n = Null("cheap null", None, str(err))
    said = f"{n.name}: **{n.verdict}**" + (f"; {n.text}" if n.text else "")
    shared, on = verdict, ""
    if n.of is not None and len(n.of) < len(got):
        shared = combine([got[i] for i in n.of])[0]
        on = f" on the {len(n.of)} of {len(got)} parts it has values for"
    if n.verdict == shared:
        return Outcome(
            UNINFORMATIVE,
            f"{mark}{shared}{on}, the verdict of the {n.name} too; {reason}",
            null=said,
            null_verdict=n.verdict,
            **base,
        )
    return Outcome(verdict, mark + reason, null=said, null_verdict=n.verdict, **base)


# --- parts ------------------------------------------------------------------------------------------------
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


def short(parts: Sequence[Part]) -> str:
    """Each part's comparison and outcome, without its power note (how a null's parts are shown)."""
    return "; ".join(f"{p.text.split('; detectable')[0]} ({p.outcome})" for p in parts)
