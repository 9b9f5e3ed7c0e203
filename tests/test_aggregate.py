"""The one seed aggregation (`repro.aggregate`) and its single-seed rule, as the tables, figures and claims use it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from repro.aggregate import SeedStats, seed_stats, seed_values


def test_mean_and_sample_std_over_seeds_leaving_out_missing_values():
    s = seed_stats([90.0, None, 80.0, math.nan, 85.0])
    assert s.n == 3 and s.mean == pytest.approx(85.0) and s.std == pytest.approx(5.0)  # ddof = 1
    assert s.text(1) == "85.0 (5.0) n=3"


def test_a_single_seed_has_no_spread_and_no_seed_has_nothing():
    one = seed_stats([0.9])
    assert (one.mean, one.n) == (0.9, 1) and math.isnan(one.std)  # NaN, never 0.0
    assert one.text(2) == "0.90 n=1"
    none = seed_stats([])
    assert none.n == 0 and math.isnan(none.mean) and math.isnan(none.std) and none.text() == "-"


def test_seed_values_keeps_every_run_that_logged_the_metric():
    class Run:
        def __init__(self, best: dict[str, float]) -> None:
            self.best = best

    runs = [Run({"m": 0.5}), Run({}), Run({"m": 0.25})]
    assert np.array_equal(seed_values(runs, "m", 100.0), [50.0, 25.0])


def test_the_tables_figures_and_claims_share_it():
    from repro.figures import plots, untrained
    from repro.reporting import table2
    from repro.reporting.claims import evidence
    from repro.reporting.table1 import compute as table

    assert table.seed_stats is plots.seed_stats is table2.seed_stats is evidence.seed_stats is seed_stats
    assert plots.seed_values is evidence.seed_values is seed_values
    assert untrained._stats([1.0]) == (1.0, untrained._stats([1.0])[1], 1) and math.isnan(
        untrained._stats([1.0])[1]
    )
    assert evidence.fmt(np.array([1.0, 3.0])) == SeedStats(2.0, math.sqrt(2), 2).text(1) == "2.0 (1.4) n=2"
