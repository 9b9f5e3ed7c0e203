"""The paper's numbers shipped with the package: Table 1 and Table 2 as CSV, the headline numbers as JSON
(README.md here says where each comes from)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pandas as pd

REFERENCE_DIR = Path(__file__).resolve().parent
FRACTIONS = (0.1, 0.5, 1.0)  # the paper's training-data fractions
FRACTION_TAGS = ("10", "50", "100")  # how the CSV column names spell them (acc10_mean, rsa50, r2_100, ...)


def by_fraction(path: str | Path) -> Iterator[tuple[pd.Series, float, str]]:
    """(row of the wide CSV, fraction, its column tag) for every row and fraction: the long form of a table."""
    for _, row in pd.read_csv(path).iterrows():
        for fraction, tag in zip(FRACTIONS, FRACTION_TAGS, strict=True):
            yield row, fraction, tag


def headline() -> dict:
    """The numbers the paper states only in its text (`headline.json`)."""
    import json

    return json.loads((REFERENCE_DIR / "headline.json").read_text())


def table1(quantity: str) -> dict[tuple[str, float], float]:
    """(row, fraction) -> the paper's Table 1 seed mean of ``quantity`` ("acc": accuracy %, "mse": joint MSE
    x10^-2); cells the paper leaves empty are left out."""
    out = {}
    for row, fraction, tag in by_fraction(REFERENCE_DIR / "paper_table1.csv"):
        value = row[f"{quantity}{tag}_mean"]
        if not pd.isna(value):
            out[(str(row["model"]), fraction)] = float(value)
    return out
