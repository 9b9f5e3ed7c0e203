"""The paper's claims: each with its sentence (verbatim, with its section), its rule stated up front, the paper's
numbers and its test. The quotes are data here; the package never reads the paper."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping

from repro import readings
from repro.reporting.claims import accuracy, curves, headline, maps
from repro.reporting.claims.evidence import FRAMES_ROW, JOINTS_ROW, Evidence
from repro.reporting.claims.rules import (
    ATTENTION_MARGIN_PTS,
    BAND,
    CONSIDERABLE_PTS,
    EARLY_SHARE,
    EQUIVALENCE_PTS,
    FLOOR_MARGIN_PTS,
    FRACTION,
    LATENT_ABOVE_FLOOR_PTS,
    LATENT_MAX_EPOCHS,
    LATENT_MIN_EPOCHS,
    LINEAR_INDEX,
    OMEGA,
    OMEGA_BAND,
    OMEGA_PAPER,
    ORDER_RHO,
    ORDINAL_RHO,
    PAPER_MSE,
    PAPER_PHASE,
    PARTIAL,
    PARTIAL_BOUND,
    PHASE_R_BELOW,
    SHARP_SHARE,
    SHARP_WINDOW_EPOCHS,
    SLOPE_BAND,
    SMOOTH,
    U_INDEX,
    V_EARLY_FLOOR,
    V_EARLY_OF_PLATEAU,
    V_LATE_GAIN_PTS,
    Outcome,
)

Test = Callable[[Evidence, str], Outcome]  # (evidence, label: a reading, a jPCA method or "")


@dataclasses.dataclass(frozen=True)
class Claim:
    number: int
    statement: str
    quote: str  # the paper's sentence, verbatim
    section: str  # where the paper says it
    rule: str  # the rule, up front
    paper: str
    test: Test
    by: str = ""  # "reading" | "method" | "": what the claim is judged under, each apart
    variant: str = ""  # a catalogue variant, or the data fraction, the claim line is evaluated on (labelled)
    # judged at every checkpoint selection (`readings.SELECTIONS`); False: its measures are made on the best
    # capture's hidden states (the figure stage's headline, Grad-CAM and PCA), which no other selection has
    every_selection: bool = True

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
            return headline.jpca_methods(ev)
        return [""]


RESULTS_1 = 'Results, "Embodied learning enhances counting performance and data efficiency"'
RESULTS_2 = 'Results, "Motor signals function as structural priors rather than information sources"'
RESULTS_3 = 'Results, "Learning trajectory mirrors human numerical development"'
RESULTS_4 = 'Results, "Biologically plausible representations and dynamics emerge spontaneously"'
NULL_RULE = (
    "a verdict that the step-only predictor (or the clock-only network, where the store has its runs) in "
    "place of every embodied row gets too is uninformative"
)


def _no_label(test: Callable[[Evidence], Outcome]) -> Test:
    return lambda ev, label: test(ev)  # noqa: ARG005 - a claim judged once has no label


def claims(paper_acc: Mapping[tuple[str, float], float]) -> list[Claim]:
    """The paper's claims, each with its sentence, its rule and its test."""
    p = {k[0]: v for k, v in paper_acc.items() if math.isclose(k[1], FRACTION)}
    mse = {r: PAPER_MSE.get((r, FRACTION)) for r in ("E3", "E6")}
    gate = f"every row {FLOOR_MARGIN_PTS:g} points above its step-only floor at the reading"
    shuffled_rule = (
        f"{gate}; equivalence: the 90 % interval of E6 - E3 accuracy inside ±{EQUIVALENCE_PTS:g} points (two "
        "one-sided tests at 0.05); and E6 - E3 joint MSE > 0 (lower 95 % bound; the MSE has no per-sequence "
        f"values: bootstrap over seeds only); read beside what each stream carries, E3 - {FRAMES_ROW} (frames "
        f"only: what the joints add) and E3 - {JOINTS_ROW} (joints only: what the frames add), where they have "
        f"runs; null, judged on the accuracy alone (it has no joint MSE): {FRAMES_ROW} in place of E6 where it "
        "has finished runs, converged or not (a model without joints cannot be hurt by shuffling them: when it "
        "matches E3 too, E3 does not use its joints), else the clock-only network (where the store has its "
        "runs) or the step-only predictor in place of E3 and E6; a verdict the null gets too is uninformative"
    )
    shuffled = dict(
        number=3, statement="Shuffled joints: same accuracy, worse motor prediction (E6 vs E3)",
        quote="Shuffling motor labels had negligible effects on counting accuracy but consistently impaired "
        "motor prediction performance",
        section=RESULTS_2, paper=f"E6 {p.get('E6')} vs E3 {p.get('E3')} %; MSE {mse['E6']} vs {mse['E3']} x10^-2",
        by="reading",
    )  # fmt: skip
    rotation = "Rotational jPCA dynamics: terminal phase vs count"
    phase_quote = ("we extracted the terminal phase angle for each numerosity and found a strong linear relationship "
                   "between phase and count value [...] (r = 0.974), with a slope of 30.6° per count [...] at 10% "
                   "data (r = 0.873, slope = 22.2°/count)")  # fmt: skip
    number_line_rule = (
        "the curve through the class means (numbers 1-10 in order) of the visual encoder's features at each "
        "validation sequence's final real frame, in their PCA plane (Fig. 2d; `repro.analysis.curve_descriptors`): "
        "ordinality ρ = |Spearman(count, PC1)|, linearity index = end-to-end distance / path length (1: a straight "
        f"line; a half circle, a U, {U_INDEX:.2f}); seed means of each run's best capture; {gate.replace('the reading', 'the last real frame')}; "
        "null: each run's earliest capture"
    )  # fmt: skip
    units = headline.UNITS
    return [
        Claim(
            number=1, statement="Embodied beats vision-only at 10 % data (E3 vs V1, V2)",
            quote="The vision-only baseline performed considerably worse under the same conditions", section=RESULTS_1,
            rule=f"{gate}; superiority by a margin: the lower 95 % bound of E3 - V1 and of E3 - V2 above "
            f"{CONSIDERABLE_PTS:g} points (\"considerably\": above the ~3-point standard error of one accuracy on 242 "
            "sequences, well below the paper's 12-15); contradicted when the upper bound is below it; and whether "
            f"the paper's difference lies inside our interval; {NULL_RULE}. The clock-against-V1 null: the "
            "clock-only network (E3-clock, constant inputs: it counts only the steps) in place of E3 beats V1 by "
            "about 15 points on the twin at the last real frame (67.8 vs 52.6 %, 10 %, lowest-loss validation; not at "
            "padded step 10, where a clock holds only the majority count), above the margin, so the null's verdict "
            "is reproduced and claim 1 cannot come out reproduced there (at best uninformative) while a clock beats "
            f"V1 by more than {CONSIDERABLE_PTS:g} points; each verdict states the clock's lead over V1",
            paper=f"E3 {p.get('E3')}, V1 {p.get('V1')}, V2 {p.get('V2')} %",
            test=lambda ev, reading: accuracy.embodied_beats_vision(ev, reading, paper_acc), by="reading",
        ),
        Claim(
            number=2, statement="Pretraining helps embodied models and hurts vision-only ones (E9 vs E3, V3 vs V1)",
            quote="ImageNet initialization enhanced embodied model performance while substantially impairing "
            "vision-only models", section=RESULTS_1,
            rule=f"{gate}; E9 - E3 > 0 and V1 - V3 > 0 (lower 95 % bounds); {NULL_RULE}",
            paper=f"E9 {p.get('E9')} vs E3 {p.get('E3')}; V3 {p.get('V3')} vs V1 {p.get('V1')} %",
            test=accuracy.pretraining, by="reading",
        ),
        Claim(**shuffled, rule=shuffled_rule, test=accuracy.shuffled("E6")),
        Claim(**shuffled, rule=shuffled_rule.replace("E6", "E6-within"), test=accuracy.shuffled("E6-within"),
              variant="E6-within: joints shuffled within the sequence, as the official code did"),
        Claim(
            number=4, statement="Curriculum order: random > easy-to-hard > hard-to-easy (E3, E1, E2)",
            quote="Random curriculum yielded the best results across most conditions, followed by easy-to-hard, "
            "with hard-to-easy performing worst", section=RESULTS_3,
            rule=f"{gate}; E3 - E1 > 0 and E3 - E2 > 0 (lower 95 % bounds); E1 - E2 > 0 by the sign of the estimate "
            "only (the paper's own 1.7-point gap, with a seed SD of about 3, cannot be resolved with its 3 seeds); "
            f"{NULL_RULE}",
            paper=f"E3 {p.get('E3')}, E1 {p.get('E1')}, E2 {p.get('E2')} %", test=accuracy.curriculum, by="reading",
        ),
        Claim(
            number=5, statement="A latent period, then a sharp rise, for E; an early rise and a plateau for V",
            quote="performance remained near chance for approximately 20-50 epochs before undergoing a sharp "
            "transition to rapid improvement; [the vision-only model] reaching approximately 60% accuracy "
            "within the first 20 epochs, but subsequently plateaued", section=RESULTS_1,
            rule=f"E3 and V1 {FLOOR_MARGIN_PTS:g} points above their step-only floor at the last real frame (best "
            f"checkpoint); on the default reading's validation curve, smoothed by a centred mean over {SMOOTH} "
            f"validations: E3's latent period (epochs at ≤ a clock's level, + {LATENT_ABOVE_FLOOR_PTS:g} points: "
            "not chance but the reading's step-only floor, the accuracy of a network that knows only the step "
            "number, which the clock-only null E3-clock reaches) within the paper's window, "
            f"{LATENT_MIN_EPOCHS}-{LATENT_MAX_EPOCHS} epochs (\"approximately 20-50\": both bounds, so that a "
            "latency far longer, or far shorter, fails), not testable for a curve that never rises above it; "
            "sharp: its largest "
            f"{SHARP_WINDOW_EPOCHS}-epoch gain ≥ {round(100 * SHARP_SHARE)} % of its whole gain; V1 reaches ≥ "
            f"{round(100 * V_EARLY_OF_PLATEAU)} % of its plateau (the mean of the last {round(100 * EARLY_SHARE)} % "
            f"of the epochs) in the first {round(100 * EARLY_SHARE)} % of the epochs (the paper's 20 of 250 epochs, "
            f"rounded up), and gains < {V_LATE_GAIN_PTS:g} points after; seed means; "
            f"{NULL_RULE.replace('every embodied row', 'E3')} (a flat curve at the floor)",
            paper="Fig. 2b: latent 20-50 epochs; V ~60 % by epoch 20", test=_no_label(curves.latent_period_claim),
        ),
        Claim(
            number=6, statement="Per-number accuracy: all-or-none, in sequence, for E; partial across the range for V",
            quote="Embodied models exhibited a strictly sequential acquisition pattern [...] numbers that had not yet "
            "been \"learned\" showed near-zero accuracy [...] all-or-none; [vision-only models] showed partial "
            "accuracy across the entire numerical range from early in training, with approximate discrimination "
            "of all quantities including 9 and 10", section=RESULTS_3,
            rule=f"E3 and V1 {FLOOR_MARGIN_PTS:g} points above their step-only floor at the last real frame; "
            "per-number accuracy at the last real frame of each epoch capture; on the numbers the step-only "
            "predictor gets wrong there (5-10 on the paper's split: a clock gets 1-4 right by construction): E3: "
            f"Spearman ρ(number, first epoch at 50 %) ≥ {ORDER_RHO:g}, not testable when none reaches 50 %; share "
            f"of (number, capture) cells with {PARTIAL[0]:g} < accuracy < {PARTIAL[1]:g} below {PARTIAL_BOUND:g}; "
            f"E3's share of partial cells below V1's; V1: mean accuracy on 9 and on 10 over the first "
            f"{round(100 * EARLY_SHARE)} % of the epochs > {V_EARLY_FLOOR:g}; seed means; "
            f"{NULL_RULE.replace('every embodied row', 'E3')}",
            paper="Fig. 4", test=_no_label(curves.per_number_claim),
        ),
        Claim(
            number=7, statement="Number-selective units with logarithmic tuning",
            quote="we identified two classes of numerosity detectors [...] positive detectors [...] (144 units, "
            "28.1%), and negative detectors [...] (140 units, 27.3%) [...] both detector populations exhibited "
            "logarithmic scaling with numerosity", section=RESULTS_4,
            rule=f"E3 (the largest fraction run) {FLOOR_MARGIN_PTS:g} points above its step-only floor at the last "
            f"real frame; two-sided bands: each detector share within the paper's ± {BAND:g}, each log-fit R² within "
            f"the paper's ± {BAND:g} (capped at 1); log-fit R² > linear-fit R² for both; null: the earliest capture",
            paper=f"{100 * units['positive_share']:.1f} % positive, {100 * units['negative_share']:.1f} % negative; "
            f"log-fit R² {units['log_fit_r2_positive']:.2f} / {units['log_fit_r2_negative']:.2f}",
            test=_no_label(headline.selective_units), every_selection=False,
        ),
        Claim(
            number=8, statement="RSA ρ 0.66-0.76, and Weber-like distance fits",
            quote="we observed significant positive correlations between neural distance and numerical distance "
            "(Spearman ρ = 0.66-0.76 [...]); Logarithmic fits (R² = 0.45) outperformed linear fits (R² = 0.25)",
            section=RESULTS_4,
            rule=f"E3 (the largest fraction run) {FLOOR_MARGIN_PTS:g} points above its step-only floor at the last "
            f"real frame; two-sided bands of ± {BAND:g}: lowest RSA ρ around {headline.RSA[0]:g}, highest around "
            f"{headline.RSA[1]:g}, ratio linear R² around {headline.RATIO['linear']:g} and Weber R² around "
            f"{headline.RATIO['weber']:g}, adjacent log-fit R² around {headline.ADJACENT['log']:g}; adjacent log-fit "
            "R² > linear-fit R²; each on the states at the true final step and step-matched (padded step 10); "
            "null: the earliest capture, set beside our verdict on the parts it has values for (the true final "
            "step: it has no step-matched values)",
            paper=f"ρ {headline.RSA[0]:g}-{headline.RSA[1]:g}; ratio R² linear {headline.RATIO['linear']:g}, Weber "
            f"{headline.RATIO['weber']:g}; adjacent log {headline.ADJACENT['log']:g} > linear {headline.ADJACENT['linear']:g}",
            test=_no_label(headline.rsa_weber), every_selection=False,
        ),
        *(Claim(
            number=9, statement=rotation, quote=phase_quote, section=RESULTS_4,
            rule=f"E3 at {pct} data {FLOOR_MARGIN_PTS:g} points above its step-only floor at the last real frame, "
            f"converged; r ≥ the paper's r at {pct} data - {PHASE_R_BELOW:g} (≥ {pr - PHASE_R_BELOW:.2f}), slope "
            f"within ± {round(100 * SLOPE_BAND)} % of the paper's at that fraction ([{ps * (1 - SLOPE_BAND):.1f}, "
            f"{ps * (1 + SLOPE_BAND):.1f}] deg/count); each at the true final step and step-matched (padded step "
            "10); under each jPCA method in the headline; null: the earliest capture, set beside our verdict on "
            "the parts it has values for (the true final step)",
            paper=f"r {pr:g}, slope {ps:g} deg/count at {pct} data",
            test=lambda ev, method, f=f: headline.rotation(ev, method, f), by="method", variant=f"{pct} data",
            every_selection=False,
        ) for f, (pr, ps) in sorted(PAPER_PHASE.items(), reverse=True) for pct in [f"{round(100 * f)} %"]),
        Claim(
            number=9, statement="Rotational jPCA dynamics: the rotation frequency ω",
            quote="trajectories for different numerosities followed similar rotational paths through neural "
            "state space but terminated at different phases", section=RESULTS_4,
            rule=f"E3 (the largest fraction run) {FLOOR_MARGIN_PTS:g} points above its step-only floor at the last "
            f"real frame; ω in [{OMEGA[0]:g}, {OMEGA[1]:g}] rad/step (the paper's {OMEGA_PAPER[0]:g}-"
            f"{OMEGA_PAPER[1]:g} ± {OMEGA_BAND:g}; E3, the headline's mean over every fraction run; its fit uses "
            "every step: no step-matched value); under each jPCA method in the headline; null: the earliest capture",
            paper=f"ω {OMEGA_PAPER[0]:g}-{OMEGA_PAPER[1]:g} rad/step (repro/reference/headline.json)",
            test=headline.rotation_frequency, by="method", variant="ω", every_selection=False,
        ),
        Claim(
            number=10, statement="Grad-CAM on the balls for E, on the background for V",
            quote="Embodied models maintain focused attention on target objects across all conditions, while "
            "vision-only models, particularly with pretraining, allocate attention broadly to background regions",
            section="Fig. 2c caption",
            rule=f"E3 and V1 {FLOOR_MARGIN_PTS:g} points above their step-only floor at the last real frame; at the "
            "final real frame of every validation sequence, the share of each Grad-CAM map's mass on the ball the "
            "arm visits there (`compute.visited_ball_share`), at conv1, conv3 and conv5; per layer: focused: E3's "
            f"share - the share a uniform map puts on the ball > {ATTENTION_MARGIN_PTS:g} points, and E3 - V1 share "
            f"> {ATTENTION_MARGIN_PTS:g} points (lower 95 % bounds, bootstrap over sequences and seeds; the paper "
            "gives no size). A measure the paper could not compute: it needs each frame's ball position, which only "
            "the simulation records (the real data has none). Null: the same rule on untrained networks of the "
            "same configurations",
            paper="Fig. 2c shows the maps only: no share was measured", test=_no_label(maps.ball_attention),
            every_selection=False,
        ),
        Claim(
            number=11, statement="Number-line PCA for E, a U shape for V",
            quote="The non-pretrained embodied model exhibited a radial organization that, while less strictly "
            "linear, nonetheless preserved ordinal structure with numbers arranged in a coherent sequence; "
            "both vision-only models, regardless of pretraining, produced U-shaped representational geometries",
            section=RESULTS_1,
            rule=f"{number_line_rule}; E3: ordinality ρ ≥ {ORDINAL_RHO:g} (\"preserved ordinal structure\"; \"less "
            f"strictly linear\": no bound on its linearity); V1: linearity index ≤ {U_INDEX:.2f}; E3 - V1 linearity "
            "index > 0 (lower 95 % bound, bootstrap over seeds only: one curve per run)",
            paper="Fig. 2d: E3 radial but ordinal, V1 U-shaped", test=_no_label(maps.number_line(maps.random_init_rows)),
            variant="E3, V1: random init", every_selection=False,
        ),
        Claim(
            number=11, statement="Number-line PCA for E, a U shape for V",
            quote="The pretrained embodied model developed representations in which numerical magnitudes were "
            "arranged along a clear linear trajectory; both vision-only models, regardless of pretraining, "
            "produced U-shaped representational geometries", section=RESULTS_1,
            rule=f"{number_line_rule}; E9: linearity index ≥ {LINEAR_INDEX:g} (\"a clear linear trajectory\": a "
            f"circular arc of at most about 90°); V3: linearity index ≤ {U_INDEX:.2f}; E9 - V3 linearity index > 0 "
            "(lower 95 % bound, bootstrap over seeds only)",
            paper="Fig. 2d: E9 a linear number line, V3 U-shaped",
            test=_no_label(maps.number_line(maps.pretrained_number_line_rows)), variant="E9, V3: ImageNet pretrained",
            every_selection=False,
        ),
    ]  # fmt: skip
