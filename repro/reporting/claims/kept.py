"""What the figure stage keeps for the claims, read back here: each condition's headline numbers
(`headline_<condition>.csv`: per quantity ours, the near-untrained baseline and the step-matched value,
`repro.figures.untrained`) and claim 10's visited-ball shares (`gradcam_shares_<condition>.csv`,
`repro.figures.ball_attention.attention_table`). The files' columns, writer and reader are here, one definition
for the stage that writes them and the claims that judge them.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

KINDS = ("trained", "baseline", "step_matched")  # a headline quantity's three values (docs/analysis.md)
SHARE_COLUMNS = ["run_id", "row", "seed", "weights", "sample_id", "layer", "share", "uniform"]


# --- headline numbers ----------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class QuantityBaselines:
    """One headline quantity: the paper's value, ours (trained), the baseline and the step-matched value
    (seed means; NaN where there is none), and where it was measured."""

    quantity: str
    paper: Any
    trained: float
    baseline: float
    step_matched: float
    where: str = ""

    def meets(self, claim: Callable[[float], bool]) -> dict[str, bool | None]:
        """Whether each value meets ``claim`` (a predicate on one number, e.g. ``lambda r: r >= 0.66``):
        kind -> True / False, or None where the value is missing."""
        out: dict[str, bool | None] = {}
        for kind in KINDS:
            value = getattr(self, kind)
            out[kind] = None if value is None or math.isnan(value) else bool(claim(value))
        return out

    def baseline_meets(self, claim: Callable[[float], bool]) -> bool | None:
        """True when the near-untrained baseline already meets the claim (so the trained value alone cannot
        show that it was learned); None when there is no baseline value."""
        return self.meets(claim)["baseline"]


def baseline_values(headline: pd.DataFrame | str | Path) -> dict[str, QuantityBaselines]:
    """Quantity -> :class:`QuantityBaselines` from a headline table (the DataFrame, or `headline.csv`)."""
    frame = pd.read_csv(headline) if isinstance(headline, str | Path) else headline
    missing = {"quantity", "ours", "baseline", "step_matched"} - set(frame.columns)
    if missing:
        raise ValueError(
            f"headline table lacks the columns {sorted(missing)} (written before baselines existed?)"
        )

    def num(x: Any) -> float:
        try:
            return float(x)
        except (TypeError, ValueError):
            return math.nan

    return {
        str(r["quantity"]): QuantityBaselines(
            str(r["quantity"]), r.get("paper"), num(r["ours"]), num(r["baseline"]), num(r["step_matched"]),
            str(r.get("where", "")),
        )
        for _, r in frame.iterrows()
    }  # fmt: skip


def claim_check(
    headline: pd.DataFrame | str | Path, quantity: str, claim: Callable[[float], bool]
) -> dict[str, Any]:
    """Whether the trained value, the baseline and the step-matched value of ``quantity`` meet ``claim``:
    {"trained": bool | None, "baseline": ..., "step_matched": ..., "values": QuantityBaselines}.
    Raises KeyError naming the quantity when the headline has no such line."""
    values = baseline_values(headline)
    if quantity not in values:
        raise KeyError(f"no headline quantity {quantity!r}; known: {sorted(values)}")
    return {**values[quantity].meets(claim), "values": values[quantity]}


# --- visited-ball shares (claim 10) ------------------------------------------------------------
def write_shares(table: pd.DataFrame | str, path: Path) -> None:
    """Keep the table (or its reason, as one line with only ``reason`` set) for a later claims table."""
    frame = (
        table
        if isinstance(table, pd.DataFrame)
        else pd.DataFrame([{"reason": table}], columns=[*SHARE_COLUMNS, "reason"])
    )
    frame.to_csv(path, index=False)


def read_shares(path: Path) -> pd.DataFrame | str:
    """What `write_shares` wrote: the table, or the reason."""
    frame = pd.read_csv(path, dtype={"run_id": str, "sample_id": str})
    if "reason" in frame.columns and frame["reason"].notna().any():
        return str(frame["reason"].dropna().iloc[0])
    missing = set(SHARE_COLUMNS) - set(frame.columns)
    if missing:
        raise ValueError(f"{path}: no columns {sorted(missing)}")
    return frame
