"""`claims.md` and `claims.csv`: every claim judged on every dataset condition, under each of its labels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from repro import readings
from repro.reporting.claims.catalogue import Claim, claims
from repro.reporting.claims.evidence import Evidence
from repro.reporting.claims.kept import baseline_values, read_shares, write_shares
from repro.reporting.claims.rules import (
    BELOW_FLOOR,
    FLOOR_MARGIN_PTS,
    NOT_TESTABLE,
    POWER,
    PROVISIONAL_MARK,
    BelowFloorError,
    NotTestable,
    Outcome,
)
from repro.tracking.reader import RunRecord

FIELDS = ("verdict", "ours", "reason", "floor", "above_floor", "null", "null_verdict")


def evaluate(claim: Claim, ev: Evidence, label: str = "") -> Outcome:
    """One claim on one condition under ``label`` (a reading, a jPCA method, or "")."""
    try:
        return claim.test(ev, label)
    except BelowFloorError as err:
        return Outcome(BELOW_FLOOR, str(err), "-")
    except NotTestable as err:
        return Outcome(NOT_TESTABLE, str(err), "-")


def claims_table(evidence: Sequence[Evidence], paper_acc: Mapping[tuple[str, float], float]) -> pd.DataFrame:
    """One line per claim and condition: its sentence and rule, ``verdict`` (the default reading's or the
    official method's), ``depends`` (what the verdict depends on, "" when nothing), ``provisional``, and per
    label (a reading or a jPCA method) ``<field>_<label>`` of every field of `FIELDS`."""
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
            depends = {"reading": "reading", "method": "jPCA method"}.get(claim.by, "")
            line |= {"provisional": first.provisional, "verdict": first.verdict,
                     "depends": depends if len({o.verdict for o in outs.values()}) > 1 else ""}  # fmt: skip
            for label, out in outs.items():
                s = f"_{label}" if label else ""
                line |= {f"{k}{s}": getattr(out, k) for k in FIELDS}
            lines.append(line)
    return pd.DataFrame(lines)


def _label_name(by: str, label: str) -> str:
    if by == "reading":
        name = readings.READINGS[label].label
        return f"{name} (default)" if label == readings.DEFAULT_READING else name
    return f"{label} jPCA" if label else ""


def floor_count(table: pd.DataFrame) -> str:
    """How many verdicts (claim lines x conditions, at the default reading or the official method) rest on
    models above their floor, and how many the floor or something else left untested."""
    n = len(table)
    below = int((table["verdict"] == BELOW_FLOOR).sum())
    untested = int((table["verdict"] == NOT_TESTABLE).sum())
    judged = n - below - untested
    return (
        f"**{judged} of {n} verdicts rest on models above their step-only floor** (by {FLOOR_MARGIN_PTS:g} "
        f"points at the reading judged: a claim is judged only there); {below} are not testable because a model "
        f"it needs is below its floor, and {untested} are not testable for another reason (runs, captures or "
        "headline numbers missing). Counted on each line's first verdict (the default reading, the official "
        "jPCA method)."
    )


def _cell(r: pd.Series) -> str:
    return (
        f"**{r['verdict']}**"
        + (f" {PROVISIONAL_MARK}" if r.get("provisional") else "")
        + (f" (depends on the {r['depends']})" if r["depends"] else "")
    )


def _present(value: Any) -> bool:
    return isinstance(value, str) and value not in ("", "-")


def render_claims(table: pd.DataFrame, conditions: Sequence[str], note: str = "") -> str:
    default = readings.READINGS[readings.DEFAULT_READING].label
    lines = [
        "# The paper's claims, as verdicts",
        "",
        floor_count(table),
        "",
        "Each claim quotes the paper's sentence, states its rule, and gets its verdict from that rule "
        '(`repro/reporting/claims/`, docs/figures.md "Claims"). A claim is judged only where every model it needs scores '
        f"at least {FLOOR_MARGIN_PTS:g} points above the step-only floor of the reading it is judged on (the "
        "accuracy of a predictor that knows only the step number and the prior over counts, "
        "`repro.data.ceilings.floors`; for a model that predicts once per sequence, the majority count); each "
        "section prints its models' accuracy beside that floor. Accuracy comparisons are read from each run's "
        "best capture: the per-validation-sequence scores, paired between rows, with a bootstrap over sequences "
        "and seeds (95 % intervals; the 90 % interval for an equivalence). Each carries a power note: the "
        f"smallest difference the design detects with {round(100 * POWER)} % power. Claims 1-4 are judged under "
        f"each reading at the best checkpoint ({default} first, the default); claims 5-6 on the default "
        "reading's validation curve and epoch captures; claim 9 under each jPCA method, one line per data fraction.",
        "",
        "Verdicts: **reproduced** = every part holds; **mixed** = some do; **not reproduced** = none does; "
        "**uninformative** = the verdict (whichever it is) is also that of the claim's cheap null: the same rule "
        "with the step-only predictor, or the clock-only network where the store has its runs, in place of "
        "the embodied rows (claims 1, 2, 4-6; claim 3: the frames-only E3 in place of E6 where it has runs), on "
        "the earliest captures (7-9, 11) or on untrained networks (10), set beside our verdict on the parts the "
        "null has values for; "
        f"**{BELOW_FLOOR}** = a model it needs is below its floor by the margin; **{NOT_TESTABLE}** = a part "
        "cannot be computed, fewer than 2 seeds, or a run it needs has not learned (a diagnosis that could not "
        f"be made counts as not converged). {PROVISIONAL_MARK} = provisional: a run it used was still learning "
        "when its training ended (the convergence rule, as Table 1's †); the verdict is about numbers that were "
        "still rising." + (f" {note}" if note else ""),
        "",
    ]
    head = ["#", "claim", *(f"verdict ({c})" for c in conditions)]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = list(dict.fromkeys(zip(table["claim"], table["variant"].fillna(""), strict=True)))
    for number, variant in keys:
        sub = table[(table["claim"] == number) & (table["variant"].fillna("") == variant)]
        by_c = {r["condition"]: r for _, r in sub.iterrows()}
        name = sub.iloc[0]["statement"] + (f" [{variant.split(':')[0]}]" if variant else "")
        cells = [str(number), name, *("-" if by_c.get(c) is None else _cell(by_c[c]) for c in conditions)]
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
            lines += ["", f"**{r['condition']}**: **{r['verdict']}**", ""]
            lines += _label_lines(r)
    return "\n".join(lines) + "\n"


def _label_lines(r: pd.Series) -> list[str]:
    labels = [k[len("verdict_") :] for k in r.index if k.startswith("verdict_") and isinstance(r[k], str)]
    by = "reading" if labels and labels[0] in readings.READINGS else "method" if labels else ""
    same = len({(r[f"verdict_{x}"], r[f"reason_{x}"]) for x in labels}) == 1 and r["verdict"] == NOT_TESTABLE
    out = []
    for label in (labels[:1] if same else labels) or [""]:
        s = f"_{label}" if label else ""
        head = f"{_label_name(by, label)}: " if label and not same else f"every {by}: " if same else ""
        ours = f" Ours: {r[f'ours{s}']}." if _present(r[f"ours{s}"]) else ""
        out.append(f"- {head}**{r[f'verdict{s}']}**.{ours} {r[f'reason{s}']}.")
        if _present(r[f"floor{s}"]):
            out.append(f"  Accuracy vs the step-only floor (points above it): {r[f'floor{s}']}.")
        if _present(r[f"null{s}"]):
            out.append(f"  Null, {r[f'null{s}']}.")
    if r["depends"]:
        out.append(f"- The verdict depends on the {r['depends']}.")
    return out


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
    ``attention``: the configured condition's visited-ball shares of claim 10
    (`repro.figures.ball_attention.attention_table`, or why there are none), kept the same way as
    `gradcam_shares_<condition>.csv` (`kept.write_shares`)."""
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
        write_shares(attention, out_dir / f"gradcam_shares_{configured}.csv")
    for c in runs_by_condition:
        path = out_dir / f"gradcam_shares_{c}.csv"
        if path.is_file():
            try:
                shares[c] = read_shares(path)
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
