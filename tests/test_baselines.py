"""Baselines beside the trained numbers (Table 2, headline, Fig. 5g/k): what a network that learned nothing gets,
and the step-matched state where drift with the step cannot pass for count."""

from __future__ import annotations

import json
import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from repro.analysis import JPCA_VARIANTS  # noqa: E402
from repro.figures import fig5, untrained  # noqa: E402
from repro.reference import REFERENCE_DIR  # noqa: E402
from repro.reporting import table2  # noqa: E402
from repro.reporting.claims import kept  # noqa: E402
from tests.test_figures import fake_run, rotating_capture  # noqa: E402

PAPER_CSV = REFERENCE_DIR / "paper_table2.csv"


def drift_capture(n_per_count: int = 4, seed: int = 0, epoch: int = 1) -> dict[str, np.ndarray]:
    """A network that learned nothing: its state depends on the step alone (a drift g(t) shared by every count,
    with the padded steps continuing it), never on the count. At the true final step (t = n) count and step
    coincide; at the padded step 10 every count is in the same state, up to noise."""
    rng = np.random.default_rng(seed)
    counts = np.repeat(np.arange(1, 11), n_per_count)
    steps = np.arange(11)
    units = 16
    direction = rng.normal(size=units)
    curve = rng.normal(size=units)
    g = np.tanh(0.25 * steps)[:, None] * direction + 0.3 * np.sin(0.4 * steps)[:, None] * curve
    H = g[None] + 0.05 * rng.standard_normal((counts.size, 11, units))
    return {
        "hidden_layer1": H.astype(np.float16),
        "hidden_layer2": H[:, :, ::-1].astype(np.float16),
        "ball_count": counts,
        "sequence_length": counts + 1,
        "epoch": np.int64(epoch),
    }


def test_step_matched_state_separates_drift_from_count():
    cap = drift_capture()
    at_final = table2.layer_dynamics(cap, "hidden_layer1", "true_final", n_permutations=0)
    at_padded = table2.layer_dynamics(cap, "hidden_layer1", "padded_last", n_permutations=0)
    assert at_final["rsa_rho"] > 0.8  # the drift orders the counts at their true final step
    assert abs(at_padded["rsa_rho"]) < 0.5  # after the same 10 steps nothing is left
    # the jPCA fits use all 11 steps: only the phase depends on the state step
    for method in JPCA_VARIANTS:
        assert at_final[f"r2_{method}"] == at_padded[f"r2_{method}"]
        assert at_final[f"quality_{method}"] == at_padded[f"quality_{method}"]
    assert set(table2.STEP_DEPENDENT) < set(table2.VALUE_COLUMNS)
    assert "r2_official" not in table2.STEP_DEPENDENT and "phase_r_churchland" in table2.STEP_DEPENDENT


def test_table2_has_baseline_and_step_matched_columns(tmp_path):
    runs = [fake_run("E3", 0.1, 1, 0.5), fake_run("E3", 0.1, 2, 0.5)]
    trained = [(r, rotating_capture(seed=i)) for i, r in enumerate(runs)]
    first = [(runs[0], drift_capture(seed=0)), (runs[1], drift_capture(seed=1))]
    per_run = table2.per_run_table(trained, n_permutations=0)
    extra = table2.baseline_tables(trained, first, "true_final")
    table, paths = table2.write_table2(per_run, PAPER_CSV, tmp_path, "smoke", baselines=extra)
    e3 = table[(table["row"] == "E3") & (table["layer"] == "L1") & np.isclose(table["fraction"], 0.1)].iloc[0]
    base = extra["baseline"][extra["baseline"]["layer"] == "L1"]
    step = extra["step_matched"][extra["step_matched"]["layer"] == "L1"]
    for col in ("rsa_rho", "r2_official", "quality_churchland", "phase_r_midpoint"):
        assert e3[f"{col}_baseline"] == pytest.approx(base[col].mean())
    assert e3["rsa_rho_step_matched"] == pytest.approx(step["rsa_rho"].mean())
    assert e3["phase_r_official_step_matched"] == pytest.approx(step["phase_r_official"].mean())
    assert "r2_official_step_matched" not in table.columns  # not step-dependent: no duplicate column
    assert e3["baseline_epochs"] == "1" and e3["baseline_n_seeds"] == 2
    # the step-matched lines are the trained captures at the padded step
    np.testing.assert_allclose(
        step["rsa_rho"], table2.per_run_table(trained, "padded_last", 0).query("layer == 'L1'")["rsa_rho"]
    )
    md = paths["table2.md"].read_text()
    head = next(line for line in md.splitlines() if line.startswith("| Model |"))
    assert head.count("baseline") == 3 and "step-matched" in head
    row = next(
        line for line in md.splitlines() if line.startswith("| E3 | L1 (top LSTM layer) | no | no | 10%")
    )
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[7] == f"{e3['rsa_rho_baseline']:.2f}" and cells[8] == f"{e3['rsa_rho_step_matched']:.2f}"
    assert "epoch 1: a near-untrained network" in md
    # the jPCA-methods table: every method, trained / baseline (/ step-matched for the phase)
    for method in JPCA_VARIANTS:
        assert f"R² ({method})" in md and f"phase r ({method})" in md
    methods_row = next(line for line in md.splitlines() if line.startswith("| E3, L1, 10% |"))
    expected = f"{e3['phase_r_churchland']:.2f} / {e3['phase_r_churchland_baseline']:.2f} / "
    assert expected + f"{e3['phase_r_churchland_step_matched']:.2f}" in methods_row
    for kind in ("baseline", "step_matched"):
        assert paths[f"table2_runs_{kind}.csv"].is_file()


def test_conditions_panel_draws_the_baseline_in_grey():
    table = pd.DataFrame([{"row": "E3", "layer": "L1", "fraction": 0.1, "n_seeds": 2, "rsa_rho": 0.8,
                           "rsa_rho_std": 0.02, "paper_rsa": 0.7, "rsa_rho_baseline": 0.75}])  # fmt: skip
    fig, ax = plt.subplots()
    fig5.conditions_panel(ax, table, "rsa_rho", "paper_rsa", "RSA")
    grey = [ln for ln in ax.get_lines() if ln.get_color() == fig5.BASELINE_GREY]
    assert len(grey) == 1 and grey[0].get_ydata()[0] == pytest.approx(0.75)
    assert "baseline (first capture)" in [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)


def test_phase_panel_draws_the_baseline_fit_in_grey():
    counts = np.arange(1, 11)
    base = fig5.PhaseFit(counts, 5.0 * counts - 40.0, slope=5.0, intercept=-40.0, r=0.5)
    fig, ax = plt.subplots()
    fig5.phase_panel(ax, counts, 30.0 * counts + 10.0, 30.0, 10.0, 0.99, baseline=base)
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("baseline")]
    x, y = line.get_data()
    assert line.get_color() == fig5.BASELINE_GREY
    assert (y[1] - y[0]) / (x[1] - x[0]) == pytest.approx(5.0)  # the baseline's own slope
    assert y[0] == pytest.approx(10.0 + 30.0 * x[0])  # shifted to start where the trained line does
    points = [
        c
        for c in ax.collections
        if np.allclose(c.get_facecolor()[0][:3], matplotlib.colors.to_rgb(fig5.BASELINE_GREY))
    ]
    assert len(points) == 1  # the baseline's phases, shifted by the same constant
    np.testing.assert_allclose(points[0].get_offsets()[:, 1], 5.0 * counts - 40.0 + (40.0 - (-35.0)))
    assert "r = 0.500" in line.get_label()
    plt.close(fig)


def test_headline_rows_give_trained_baseline_and_step_matched_values():
    runs = [fake_run("E3", 0.1, 1, 0.5), fake_run("E3", 0.1, 2, 0.5)]
    trained = {r.run_id: rotating_capture(seed=i) for i, r in enumerate(runs)}
    first = {r.run_id: drift_capture(seed=i) for i, r in enumerate(runs)}
    entries = [(r, trained[r.run_id]) for r in runs]
    per_run = table2.per_run_table(entries, n_permutations=0)
    extra = table2.baseline_tables(entries, [(r, first[r.run_id]) for r in runs])
    table = table2.table2(per_run, table2.paper_table2(PAPER_CSV), baselines=extra)
    rows = untrained.HeadlineRows()
    paper = json.loads((REFERENCE_DIR / "headline.json").read_text())
    capture_of = {"trained": lambda r: trained[r.run_id], "baseline": lambda r: first[r.run_id]}
    untrained.representational_rows(
        rows,
        table,
        {"trained": per_run, **extra},
        runs,
        capture_of,
        "true_final",
        paper,
        JPCA_VARIANTS,
    )
    head = rows.frame().set_index("quantity")
    # detector shares: the baseline is the first captures' analysis, the step-matched the trained at step 10
    shares = [untrained.unit_geometry_values(first[r.run_id], "true_final")["positive"] for r in runs]
    assert head.loc["positive detector share", "baseline"] == pytest.approx(np.mean(shares))
    padded = [untrained.unit_geometry_values(trained[r.run_id], "padded_last")["ratio_weber"] for r in runs]
    assert head.loc["distance vs ratio: Weber R²", "step_matched"] == pytest.approx(np.mean(padded))
    assert head.loc["RSA ρ, highest condition", "baseline_n"] == 2
    assert head.loc["RSA ρ, highest condition", "baseline"] == pytest.approx(
        table.loc[table["n_seeds"] > 0, "rsa_rho_baseline"].max()
    )
    for method in JPCA_VARIANTS:
        line = head.loc[f"phase vs count r (10%, {method})"]
        l1 = extra["step_matched"].query("layer == 'L1'")
        assert line["step_matched"] == pytest.approx(l1[f"phase_r_{method}"].mean())
        assert not math.isnan(line["baseline"]) and line["n_seeds"] == 2
        omega = head.loc[f"rotation frequency ω rad/step (E3, top layer, {method})"]
        assert math.isnan(omega["step_matched"]) and not math.isnan(omega["baseline"])
    assert math.isnan(head.loc["phase vs count r (100%, official)", "baseline"])  # no run at 100 %


def test_claim_check_says_whether_the_baseline_already_meets_a_claim(tmp_path):
    frame = pd.DataFrame([
        {"quantity": "RSA ρ, lowest condition", "paper": 0.66, "ours": 0.77, "baseline": 0.72,
         "step_matched": 0.80, "where": "E3"},
        {"quantity": "phase vs count r (10%, churchland)", "paper": 0.873, "ours": 0.2, "baseline": 0.9,
         "step_matched": math.nan, "where": "E3"},
    ])  # fmt: skip
    frame.to_csv(tmp_path / "headline.csv", index=False)
    check = kept.claim_check(tmp_path / "headline.csv", "RSA ρ, lowest condition", lambda v: v >= 0.66)
    assert check["trained"] and check["baseline"] and check["step_matched"]
    assert check["values"].baseline == pytest.approx(0.72)
    values = kept.baseline_values(frame)
    phase = values["phase vs count r (10%, churchland)"]
    assert phase.baseline_meets(lambda r: r >= 0.873) is True
    assert phase.meets(lambda r: r >= 0.873) == {"trained": False, "baseline": True, "step_matched": None}
    with pytest.raises(KeyError, match="no headline quantity"):
        kept.claim_check(frame, "accuracy", lambda v: v > 0)
    with pytest.raises(ValueError, match="lacks the columns"):
        kept.baseline_values(frame.drop(columns=["baseline"]))


def test_first_capture_accuracy_reads_the_history_at_the_capture_epoch():
    run = fake_run("E3", 0.1, 1, 0.5, epochs=4)
    run.history.loc[2, "val/final_accuracy"] = 0.335
    assert untrained.first_capture_accuracy(run, {"epoch": np.int64(2)}, "val/final_accuracy") == 0.335
    assert math.isnan(untrained.first_capture_accuracy(run, None, "val/final_accuracy"))
    assert math.isnan(untrained.first_capture_accuracy(run, {"epoch": np.int64(9)}, "val/final_accuracy"))
