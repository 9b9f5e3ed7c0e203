"""Claims 10 and 11: where the visual encoder looks (Grad-CAM on the visited ball) and its number line.

Claim 10 reads the per-sequence share of Grad-CAM mass on the visited ball (`repro.figures.ball_attention`,
simulated data only), its null the same rule on untrained networks of the same configurations; claim 11 the
visual encoder's number-line statistic of Fig. 2d (`repro.analysis.visual_pca`), its null the earliest captures. Both
are gated on the rows' accuracy at the default reading.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from repro import readings, stats
from repro.reporting.claims.accuracy import pretrained_rows
from repro.reporting.claims.evidence import Evidence, first_capture, fmt
from repro.reporting.claims.rules import (
    ATTENTION_LAYERS,
    ATTENTION_MARGIN_PTS,
    LINEAR_INDEX,
    ORDINAL_RHO,
    U_INDEX,
    NotTestable,
    Outcome,
    Part,
    judge,
    null,
    short,
    superiority,
    threshold,
)
from repro.tracking.reader import RunRecord

DEFAULT = readings.DEFAULT_READING


# --- claim 10 ----------------------------------------------------------------------------------------------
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
    for run in ev.seeds(row):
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
    assert ids is not None  # seeds returns at least 2 runs
    return ids, seeds


def _attention_parts(ev: Evidence, weights: str) -> tuple[list[Part], str]:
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
    return parts, "; ".join(ours)


def ball_attention(ev: Evidence) -> Outcome:
    runs = [*ev.seeds("E3"), *ev.seeds("V1")]
    floor = ev.floor(("E3", "V1"), DEFAULT)
    ours: list[str] = []

    def parts() -> list[Part]:
        got, text = _attention_parts(ev, "trained")
        ours.append(text)
        return got

    def nulls():
        def untrained() -> tuple[list[Part], str]:
            got, _ = _attention_parts(ev, "untrained")
            return got, short(got)

        return null("untrained networks", untrained)

    out = judge(parts, "-", floor, nulls, ev.still_learning(runs))
    return dataclasses.replace(out, ours=ours[0]) if ours else out


# --- claim 11 ----------------------------------------------------------------------------------------------
def curve_shape(ev: Evidence, run: RunRecord, capture: str = "best") -> dict[str, float]:
    """Ordinality ρ and linearity index of the class-mean curve in the PCA plane of ``run``'s encoder features
    at the final real frames (`repro.analysis.visual_pca`, Fig. 2d) of its best or earliest ("first") capture."""
    from repro.analysis import visual_pca

    def shape() -> dict[str, float]:
        name = capture if capture == "best" else first_capture(run)
        if name is None or f"hidden_states/{name}.npz" not in run.artifacts:
            raise NotTestable(f"{run.label}: no {capture} capture")
        try:
            pca, _ = visual_pca(run.hidden_states(name), "final")
        except (KeyError, ValueError) as err:
            raise NotTestable(f"{run.label}: no visual PCA of its {name} capture ({err})") from None
        return {"rho": float(pca.ordinality_rho_), "lin": float(pca.linearity_index_)}

    return ev._once(("curve", run.run_id, capture), shape)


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
    ours = "; ".join(f"{row} ρ {fmt(rho[row], 2)}, linearity {fmt(lin[row], 2)}" for row in runs)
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


def random_init_rows(ev: Evidence) -> dict[str, list[RunRecord]]:
    return {row: ev.seeds(row) for row in ("E3", "V1")}


def number_line(
    rows: Callable[[Evidence], Mapping[str, Sequence[RunRecord]]],
) -> Callable[[Evidence], Outcome]:
    def test(ev: Evidence) -> Outcome:
        runs = rows(ev)
        floor = ev.floor(list(runs), DEFAULT)
        ours: list[str] = []

        def parts() -> list[Part]:
            got, text = _curve_parts(ev, runs, "best")
            ours.append(text)
            return got

        out = judge(
            parts,
            "-",
            floor,
            lambda: null("earliest capture", lambda: _curve_parts(ev, runs, "first")),
            ev.still_learning([r for rs in runs.values() for r in rs]),
        )
        return dataclasses.replace(out, ours=ours[0]) if ours else out

    return test
