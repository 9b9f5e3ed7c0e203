"""Claims 7-9: the headline's representational numbers in bands around the paper's.

Each part is a band on one headline quantity (`kept.QuantityBaselines`). Claims 8 and 9 are
judged on the trained value at the true final step and on the step-matched one (padded step 10, where every
count has had the same number of steps, so the drift of the state with the step cannot pass for count), ω
on the trained value alone (its fit uses every step). The gate is E3's accuracy at the fraction read; the null
is the same rule on the headline's baseline (each run's earliest capture), on the parts it has values for.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

from repro import readings
from repro.reporting.claims.evidence import Evidence, pct
from repro.reporting.claims.rules import (
    BAND,
    CONTRADICTED,
    FRACTION,
    HEADLINE,
    HOLDS,
    OMEGA,
    OMEGA_BAND,
    OMEGA_PAPER,
    PAPER_PHASE,
    PHASE_R_BELOW,
    SLOPE_BAND,
    NotTestable,
    Null,
    Outcome,
    Part,
    judge,
)
from repro.tracking.reader import select

# (label, value getter -> (value, ok), how ours shows it)
HeadlineTest = tuple[str, Callable[[Callable[[str], float]], tuple[float, bool]], str]
RAW, STEP_MATCHED = ("trained",), ("trained", "step_matched")
KIND_LABEL = {"trained": "", "baseline": "", "step_matched": " (step-matched)"}


def _quantity(ev: Evidence, quantity: str) -> Any:
    if ev.headline is None:
        raise NotTestable(
            f"no headline numbers for condition {ev.condition} (`make figures CONDITIONS={ev.condition}`)"
        )
    if quantity not in ev.headline:
        raise NotTestable(f"no headline quantity {quantity!r}")
    return ev.headline[quantity]


def _value(ev: Evidence, kind: str) -> Callable[[str], float]:
    def get(quantity: str) -> float:
        value = getattr(_quantity(ev, quantity), kind)
        return math.nan if value is None else float(value)

    return get


def _part(ev: Evidence, test: HeadlineTest, kind: str, source: str | None = None) -> tuple[Part, str] | None:
    """(the part of ``test`` on ``kind``'s value, how ours shows it), labelled as ``kind`` (read from
    ``source``, ``kind`` itself by default); None where there is no value."""
    label, check, show = test
    value, ok = check(_value(ev, source or kind))
    if math.isnan(value):
        return None
    part = Part(HOLDS if ok else CONTRADICTED, f"{label}{KIND_LABEL[kind]}: {value:.2f}")
    return part, f"{show}{KIND_LABEL[kind]} {value:.2f}"


def _parts(ev: Evidence, tests: Sequence[HeadlineTest], kinds: Sequence[str]) -> tuple[list[Part], str]:
    """The parts of ``tests`` on each of ``kinds``; `NotTestable` for a missing value."""
    parts, shown = [], []
    for kind in kinds:
        for test in tests:
            got = _part(ev, test, kind)
            if got is None:
                raise NotTestable(f"{test[0]}{KIND_LABEL[kind]}: no value")
            parts.append(got[0])
            shown.append(got[1])
    return parts, "; ".join(shown)


def _null_parts(ev: Evidence, tests: Sequence[HeadlineTest], kinds: Sequence[str]) -> Null:
    """The earliest capture by the claim's rule on the parts it has values for: each trained part on the
    baseline value (the baseline has no step-matched values), set beside the same parts of ours (`Null.of`)."""
    parts, shown, of = [], [], []
    for i, (kind, test) in enumerate((k, t) for k in kinds for t in tests):
        got = _part(ev, test, kind, "baseline") if kind == "trained" else None
        if got is not None:
            parts.append(got[0])
            shown.append(got[1])
            of.append(i)
    if not parts:
        return Null("earliest capture", None, "no baseline values")
    return Null("earliest capture", parts, "; ".join(shown), of=of)


def headline_claim(
    ev: Evidence,
    tests: Sequence[HeadlineTest],
    kinds: Sequence[str] = RAW,
    need: str = "E3",
    fraction: float | None = None,
) -> Outcome:
    """Threshold parts on headline quantities; ``need``'s runs at ``fraction`` (None: the largest run) must
    have converged and be above their floor."""
    if fraction is None:
        fraction = max((r.fraction for r in select(ev.runs, need)), default=FRACTION)
    elif not select(ev.runs, need, fraction):
        raise NotTestable(f"{need} at {round(100 * fraction)} % data was not run")
    runs = ev.seeds(need, fraction)
    floor = ev.floor([need], readings.DEFAULT_READING, fraction)
    ours: list[str] = []

    def parts() -> list[Part]:
        got, text = _parts(ev, tests, kinds)
        ours.append(text)
        return got

    out = judge(parts, "-", floor, lambda: _null_parts(ev, tests, kinds), ev.still_learning(runs))
    return dataclasses.replace(out, ours=ours[0]) if ours else out


def band(quantity: str, paper: float, show: str, width: float = BAND, top: float = math.inf) -> HeadlineTest:
    lo, hi = paper - width, min(paper + width, top)
    return (f"{quantity} in [{lo:.2f}, {hi:.2f}] (paper {paper:g} ± {width:g})",
            lambda v: (x := v(quantity), lo <= x <= hi), show)  # fmt: skip


def log_beats_linear(prefix: str, show: str) -> HeadlineTest:
    return (f"{prefix}: log-fit R² > linear-fit R²",
            lambda v: (d := v(f"{prefix}: log-fit R²") - v(f"{prefix}: linear-fit R²"), d > 0), show)  # fmt: skip


UNITS = HEADLINE["number_selective_units"]
ADJACENT, RATIO, RSA = (
    HEADLINE["adjacent_distance_fit_r2"],
    HEADLINE["ratio_distance_fit_r2"],
    HEADLINE["rsa_rho_range"],
)


def selective_units(ev: Evidence) -> Outcome:
    return headline_claim(ev, [
        band("positive detector share", UNITS["positive_share"], "positive"),
        band("negative detector share", UNITS["negative_share"], "negative"),
        band("positive detectors: log-fit R²", UNITS["log_fit_r2_positive"], "pos log R²", top=1.0),
        band("negative detectors: log-fit R²", UNITS["log_fit_r2_negative"], "neg log R²", top=1.0),
        log_beats_linear("positive detectors", "pos log-lin R²"),
        log_beats_linear("negative detectors", "neg log-lin R²"),
    ])  # fmt: skip


def rsa_weber(ev: Evidence) -> Outcome:
    return headline_claim(ev, [
        band("RSA ρ, lowest condition", RSA[0], "ρ min"),
        band("RSA ρ, highest condition", RSA[1], "ρ max"),
        band("distance vs ratio: linear R²", RATIO["linear"], "ratio lin R²", top=1.0),
        band("distance vs ratio: Weber R²", RATIO["weber"], "Weber R²", top=1.0),
        band("adjacent distance: log-fit R²", ADJACENT["log"], "adj log R²"),
        log_beats_linear("adjacent distance", "adj log-lin R²"),
    ], STEP_MATCHED)  # fmt: skip


def jpca_methods(ev: Evidence) -> list[str]:
    """The jPCA methods the headline has phase-vs-count lines for (official first); ["official"] without any."""
    from repro.analysis import JPCA_VARIANTS

    have = [m for m in JPCA_VARIANTS if ev.headline and any(q.endswith(f", {m})") for q in ev.headline)]
    return have or ["official"]


def rotation(ev: Evidence, method: str = "official", fraction: float = FRACTION) -> Outcome:
    """Terminal phase vs count at one data fraction: r and slope against the paper's at that fraction."""
    pr, ps = PAPER_PHASE[fraction]
    at = f"{pct(fraction)}, {method}"
    lo, hi = ps * (1 - SLOPE_BAND), ps * (1 + SLOPE_BAND)
    return headline_claim(ev, [
        (f"phase vs count r ({at}) ≥ {pr - PHASE_R_BELOW:.2f} (paper {pr:g} - {PHASE_R_BELOW:g})",
         lambda v: (x := v(f"phase vs count r ({at})"), x >= pr - PHASE_R_BELOW), f"r {at}"),
        (f"phase slope ({at}) in [{lo:.1f}, {hi:.1f}] deg/count (paper {ps:g} ± {round(100 * SLOPE_BAND)} %)",
         lambda v: (x := v(f"phase slope deg/count ({at})"), lo <= x <= hi), f"slope {at}"),
    ], STEP_MATCHED, fraction=fraction)  # fmt: skip


def rotation_frequency(ev: Evidence, method: str = "official") -> Outcome:
    """ω of the headline (E3, every fraction run) in the paper's band."""
    lo, hi = OMEGA
    return headline_claim(ev, [
        (f"ω in [{lo:g}, {hi:g}] rad/step (paper {OMEGA_PAPER[0]:g}-{OMEGA_PAPER[1]:g} ± {OMEGA_BAND:g}), {method}",
         lambda v: (x := v(f"rotation frequency ω rad/step (E3, top layer, {method})"), lo <= x <= hi), "ω"),
    ])  # fmt: skip
