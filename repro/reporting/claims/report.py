"""`claims.md` and `claims.csv`: every claim judged on every dataset condition, under each of its labels, at
each checkpoint selection (`repro.readings.SELECTIONS`: one verdict per selection, the max flagged optimistic
with its measured excess per row family beside it)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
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
from repro.reporting.table1.render import FAMILIES, row_family, selection_label
from repro.tracking.reader import RunRecord, select

FIELDS = ("verdict", "ours", "reason", "floor", "above_floor", "null", "null_verdict")
OTHER_SELECTIONS = tuple(s for s in readings.SELECTIONS if s != readings.DEFAULT_SELECTION)
BEST_CAPTURE_ONLY = (
    "best capture only"  # the verdict at a selection a claim is not judged at (`every_selection`)
)


def evaluate(claim: Claim, ev: Evidence, label: str = "", selection: str | None = None) -> Outcome:
    """One claim on one condition under ``label`` (a reading, a jPCA method, or "") at ``selection`` (None: the
    evidence's own)."""
    if selection is not None and selection != ev.selection:
        ev = ev.at_selection(selection)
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
            # one verdict per selection, on the claim's first label (the default reading, the official method)
            line[f"verdict@{readings.DEFAULT_SELECTION}"] = first.verdict
            for sel in OTHER_SELECTIONS:
                if not claim.every_selection:
                    line[f"verdict@{sel}"] = BEST_CAPTURE_ONLY
                    continue
                out = evaluate(claim, ev, next(iter(outs)), sel)
                line |= {f"{k}@{sel}": getattr(out, k) for k in FIELDS}
            # where a verdict is reached (or gated) at two selections and differs; "not testable here" is no verdict
            judged = {line[f"verdict@{s}"] for s in readings.SELECTIONS} - {BEST_CAPTURE_ONLY, NOT_TESTABLE}
            line["depends_selection"] = "selection" if len(judged) > 1 else ""
            lines.append(line)
    return pd.DataFrame(lines)


def family_excess(evidence: Sequence[Evidence], fraction: float = 0.1) -> pd.DataFrame:
    """Per condition and row family (`repro.reporting.table1.render.row_family`), the max's measured excess over
    the lowest-loss validation at the default reading: the mean over the family's rows of their seed means of
    (max - best), in points, from each finished run's validation history; and the rows pooled."""
    out = []
    for ev in evidence:
        line: dict[str, Any] = {"condition": ev.condition}
        for fam in FAMILIES:
            per_row = {}
            for row in dict.fromkeys(r.row for r in ev.runs if row_family(r.row) == fam):
                diffs = [
                    r.reading(readings.DEFAULT_READING, "max") - r.reading(readings.DEFAULT_READING, "best")
                    for r in select(ev.runs, row, fraction)
                ]
                diffs = [d for d in diffs if np.isfinite(d)]
                if diffs:
                    per_row[row] = 100 * float(np.mean(diffs))
            line[fam] = float(np.mean(list(per_row.values()))) if per_row else float("nan")
            line[f"{fam}_rows"] = ", ".join(per_row)
        out.append(line)
    return pd.DataFrame(out)


def _label_name(by: str, label: str) -> str:
    if by == "reading":
        name = readings.READINGS[label].label
        return f"{name} (default)" if label == readings.DEFAULT_READING else name
    return f"{label} jPCA" if label else ""


def floor_count(table: pd.DataFrame) -> str:
    """How many verdicts (claim lines x conditions, at the default reading or the official method) rest on
    models above their floor, and how many the floor or something else left untested: at the lowest-loss
    validation first, then per selection."""
    n = len(table)
    below = int((table["verdict"] == BELOW_FLOOR).sum())
    untested = int((table["verdict"] == NOT_TESTABLE).sum())
    judged = n - below - untested
    lines = [
        f"**{judged} of {n} verdicts rest on models above their step-only floor** (by {FLOOR_MARGIN_PTS:g} "
        f"points at the reading judged: a claim is judged only there); {below} are not testable because a model "
        f"it needs is below its floor, and {untested} are not testable for another reason (runs, captures or "
        "headline numbers missing). Counted on each line's first verdict (the default reading, the official "
        "jPCA method) at the lowest-loss validation.",
        "",
        "Verdicts per selection (each line's first verdict):",
        "",
    ]
    for sel in readings.SELECTIONS:
        col = f"verdict@{sel}"
        got = table[col] if col in table else table["verdict"]
        got = got[got != BEST_CAPTURE_ONLY]
        counts = got.value_counts()
        parts = ", ".join(f"{int(counts[v])} {v}" for v in counts.index)
        skipped = n - len(got)
        rest = f"; {skipped} lines judged on the best capture only" if skipped else ""
        above = len(got) - int((got == BELOW_FLOOR).sum()) - int((got == NOT_TESTABLE).sum())
        lines.append(
            f"- {selection_label(sel)} (`{sel}`): {above} of {len(got)} rest on models above their floor; "
            f"{parts or 'none'}{rest}."
        )
    return "\n".join(lines)


def selection_note(evidence: Sequence[Evidence]) -> str:
    """The selections, how each is read, and the max's measured excess per family and condition."""
    ex = family_excess(evidence)
    parts = []
    for _, e in ex.iterrows():
        fams = "; ".join(
            f"{fam} {e[fam]:+.1f} ({e[f'{fam}_rows']})" for fam in FAMILIES if not np.isnan(e[fam])
        )
        gap = e["embodied"] - e["vision-only"]
        inflation = (
            f", a max-selected embodied - vision-only gap inflated by {gap:+.1f}" if np.isfinite(gap) else ""
        )
        parts.append(f"{e['condition']}: {fams or 'no run with a history'}{inflation}")
    return (
        "Every claim gets one verdict per checkpoint selection (`repro.readings.SELECTIONS`): the lowest-loss "
        "validation (`best`, the kept checkpoint, the default), the last epoch (`last`), the mean of the last "
        "20 % of the validations (`late`, robust: no single epoch), and the max over validations (`max`, "
        "optimistic: it selects on the reported set, and flatters a volatile curve more than a steady one). At "
        "`best` accuracies are read per validation sequence from each run's best capture; at the other "
        "selections, whose epochs have no capture, from each run's validation history, one value per run, so "
        "their intervals resample the seeds only. Claims 7-11 are judged at `best` only: their measures are "
        "made on the best capture's hidden states. The max's measured excess over the lowest loss at the "
        f"last real frame, 10 % data, mean over each family's rows (points): {'; '.join(parts) or '-'}."
    )


def _cell(r: pd.Series) -> str:
    return (
        f"**{r['verdict']}**"
        + (f" {PROVISIONAL_MARK}" if r.get("provisional") else "")
        + (f" (depends on the {r['depends']})" if r["depends"] else "")
    )


def _present(value: Any) -> bool:
    return isinstance(value, str) and value not in ("", "-")


def render_claims(
    table: pd.DataFrame, conditions: Sequence[str], note: str = "", evidence: Sequence[Evidence] | None = None
) -> str:
    default = readings.READINGS[readings.DEFAULT_READING].label
    lines = [
        "# The paper's claims, as verdicts",
        "",
        floor_count(table),
        "",
        "Each claim quotes the paper's sentence, states its rule, and gets its verdict from that rule "
        '(`repro/reporting/claims/`, docs/figures.md "Claims"). The floor gate, as the code applies it, is two '
        "checks: (1) every model a claim needs has a seed mean at least "
        f"{FLOOR_MARGIN_PTS:g} points above the step-only floor of the reading it is judged on, read at the "
        "selection it is judged at (the floor: the accuracy of a predictor that knows only the step number and "
        "the prior over counts, `repro.data.ceilings.floors`; for a model that predicts once per sequence, the "
        'majority count); (2) no run it needs is "not learned" by the convergence rule, a diagnosis made once '
        "per run at the last real frame over its whole validation history (its best accuracy there not above "
        "that floor by the rule's margin): this one gates every reading and every selection alike, since a "
        "model that cannot beat a clock at the last real frame has not learned to count; a run still learning "
        "passes it and makes the verdict provisional. Each section prints its models' accuracy beside the "
        "floor. Accuracy comparisons are read from each run's "
        "best capture: the per-validation-sequence scores, paired between rows, with a bootstrap over sequences "
        "and seeds (95 % intervals; the 90 % interval for an equivalence). Each carries a power note: the "
        f"smallest difference the design detects with {round(100 * POWER)} % power. Claims 1-4 are judged under "
        f"each reading at the best checkpoint ({default} first, the default); claims 5-6 on the default "
        "reading's validation curve and epoch captures; claim 9 under each jPCA method, one line per data fraction.",
        "",
        selection_note(evidence) if evidence is not None else "",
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
    head = ["#", "claim", *(f"{_short(s)} ({c})" for c in conditions for s in readings.SELECTIONS)]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    keys = list(dict.fromkeys(zip(table["claim"], table["variant"].fillna(""), strict=True)))
    for number, variant in keys:
        sub = table[(table["claim"] == number) & (table["variant"].fillna("") == variant)]
        by_c = {r["condition"]: r for _, r in sub.iterrows()}
        name = sub.iloc[0]["statement"] + (f" [{variant.split(':')[0]}]" if variant else "")
        cells = [str(number), name]
        for c in conditions:
            for sel in readings.SELECTIONS:
                r = by_c.get(c)
                if r is None:
                    cells.append("-")
                elif sel == readings.DEFAULT_SELECTION:
                    cells.append(_cell(r))
                else:
                    v = r.get(f"verdict@{sel}")
                    cells.append(
                        "-" if not isinstance(v, str) else v if v == BEST_CAPTURE_ONLY else f"**{v}**"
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
            lines += ["", f"**{r['condition']}**: **{r['verdict']}**", ""]
            lines += _label_lines(r)
            lines += _selection_lines(r)
    return "\n".join(lines) + "\n"


def _short(selection: str) -> str:
    return f"{selection}, optimistic" if selection in readings.OPTIMISTIC else selection


def _selection_lines(r: pd.Series) -> list[str]:
    """A claim line's verdict at each selection other than the lowest loss, with its reason and floor."""
    out = []
    for sel in OTHER_SELECTIONS:
        v = r.get(f"verdict@{sel}")
        if not isinstance(v, str) or v == BEST_CAPTURE_ONLY:
            continue
        ours = f" Ours: {r[f'ours@{sel}']}." if _present(r.get(f"ours@{sel}")) else ""
        out.append(f"- at the {selection_label(sel)} (`{sel}`): **{v}**.{ours} {r[f'reason@{sel}']}.")
        if _present(r.get(f"floor@{sel}")):
            out.append(f"  Accuracy vs the step-only floor (points above it): {r[f'floor@{sel}']}.")
        if _present(r.get(f"null@{sel}")):
            out.append(f"  Null, {r[f'null@{sel}']}.")
    if r.get("depends_selection"):
        out.append("- The verdict depends on the checkpoint selection.")
    return out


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
    paths["claims.md"].write_text(render_claims(table, order, evidence=evidence))
    if headline is not None:
        paths[f"headline_{configured}.csv"] = out_dir / f"headline_{configured}.csv"
    if attention is not None:
        paths[f"gradcam_shares_{configured}.csv"] = out_dir / f"gradcam_shares_{configured}.csv"
    return paths
