"""The figure stage: panel functions on small synthetic inputs, Table 2 bookkeeping, and (slow) every figure
regenerated end to end from real smoke runs in a temporary MLflow store."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from repro.analysis import JPCA, NumberSelectivity, fit_jpca, sequence_states  # noqa: E402
from repro.experiments import row as catalogue_row
from repro.figures import compute, fig2, fig5, plots  # noqa: E402
from repro.figures.style import PanelStatus, missing_panel, save_figure  # noqa: E402
from repro.reporting import table2  # noqa: E402
from repro.tracking.reader import RunRecord  # noqa: E402


def fake_run(
    row: str, fraction: float, seed: int, acc: float, epochs: int = 4, counts=(1, 2, 3)
) -> RunRecord:
    """A RunRecord without a store: a constant per-epoch accuracy and per-number accuracies."""
    history = pd.DataFrame(
        {
            "val/final_accuracy": [acc] * epochs,
            "val/true_final_accuracy": [acc] * epochs,
            **{f"val/acc_number_{n}": [n / 10] * epochs for n in counts},
        },
        index=pd.Index(range(1, epochs + 1), name="epoch"),
    )
    return RunRecord(
        run_id=f"{row}-{fraction}-{seed}",
        row=row,
        fraction=fraction,
        seed=seed,
        model_kind=catalogue_row(row).model_kind,
        profile="smoke",
        params={"trainer.max_epochs": str(epochs), "data.image_size": "64", "profile_name": "smoke"},
        best={
            "best/val/final_accuracy": acc,
            "best/val/true_final_accuracy": acc,
            "best/val/joint_mse_x100": 2.0,
        },
        history=history,
        artifacts=[],
    )


def texts(ax) -> list[str]:
    """The axes' texts, with missing_panel's line wrapping undone."""
    return [t.get_text().replace("\n", " ") for t in ax.texts]


def rotating_capture(n_per_count: int = 3, seed: int = 0) -> dict[str, np.ndarray]:
    """A fake capture whose states rotate by 0.6 rad per step in two units (plus noise), counts 1..10."""
    rng = np.random.default_rng(seed)
    counts = np.repeat(np.arange(1, 11), n_per_count)
    steps = np.arange(11)
    H = 0.05 * rng.standard_normal((counts.size, 11, 16))
    # the phase stops advancing after the last real frame (padded steps repeat it)
    phase = 0.6 * np.minimum(steps[None, :], counts[:, None])
    H[:, :, 0] += np.cos(phase)
    H[:, :, 1] += np.sin(phase)
    H[:, :, 2] += 0.1 * counts[:, None]  # a monotone "positive detector"
    return {
        "hidden_layer1": H.astype(np.float16),
        "hidden_layer2": H[:, :, ::-1].astype(np.float16),
        "ball_count": counts,
        "sequence_length": counts + 1,
        "epoch": np.int64(3),
    }


# --- panels -----------------------------------------------------------------------------------------
def test_missing_panel_says_why():
    fig, ax = plt.subplots()
    missing_panel(ax, "no finished E9 runs (pretrained rows need ImageNet weights)", title="E9")
    assert "no finished E9 runs (pretrained rows need ImageNet weights)" in texts(ax)
    assert ax.get_title() == "E9"
    plt.close(fig)


def test_phase_panel_draws_the_regression_with_the_given_slope():
    fig, ax = plt.subplots()
    counts = np.arange(1, 11)
    fig5.phase_panel(ax, counts, 30.6 * counts + 5.0, slope=30.6, intercept=5.0, r=0.974,
                     paper={"r": 0.974, "slope_deg_per_count": 30.6})  # fmt: skip
    (line,) = [ln for ln in ax.get_lines() if ln.get_label().startswith("r = ")]
    x, y = line.get_data()
    assert (y[1] - y[0]) / (x[1] - x[0]) == pytest.approx(30.6)
    assert y[0] == pytest.approx(5.0 + 30.6 * x[0])
    assert "30.6°/count" in line.get_label() and "r = 0.974" in line.get_label()
    assert "paper" in ax.get_title()
    plt.close(fig)


def test_accuracy_bars_show_seed_means_paper_ticks_and_absent_cells():
    runs = {"E3": [fake_run("E3", 0.1, 1, 0.5), fake_run("E3", 0.1, 2, 0.7)]}
    fig, ax = plt.subplots()
    plots.accuracy_bars(
        ax, runs, ["E3", "V1"], paper={("E3", 0.1): 90.1}, missing={"V1": "no finished V1 runs"}
    )
    heights = [p.get_height() for p in ax.patches if p.get_height() > 0]
    assert heights == [pytest.approx(60.0)]  # mean of 50 % and 70 %
    errbar = [c for c in ax.containers if getattr(c, "has_yerr", False)]
    assert errbar and errbar[0].has_yerr
    assert texts(ax).count("not run") == 5  # V1 at 3 fractions, E3 at 50 % and 100 %
    assert any(ln.get_ydata()[0] == pytest.approx(90.1) for ln in ax.get_lines())
    assert "no finished V1 runs" in [t.get_text() for t in ax.get_legend().get_texts()]
    plt.close(fig)


def test_learning_curves_mean_over_seeds():
    runs = {"E3": [fake_run("E3", 0.1, 1, 0.2), fake_run("E3", 0.1, 2, 0.4)]}
    fig, ax = plt.subplots()
    assert plots.learning_curves(ax, runs, ["E3", "V1"]) == ["E3"]
    np.testing.assert_allclose(ax.get_lines()[0].get_ydata(), 30.0)
    plt.close(fig)


def sparse_validation(run: RunRecord, every: int) -> RunRecord:
    """The run as `check_val_every_n_epoch: every` logs it: val/* only at multiples of `every`, train/* each epoch."""
    h = run.history.copy()
    h.loc[h.index % every != 0, :] = np.nan
    h["train/loss"] = 1.0
    return dataclasses.replace(run, history=h)


def test_curves_and_heatmaps_use_only_validated_epochs():
    runs = [sparse_validation(fake_run("E3", 0.1, s, 0.2 * s, epochs=20), 5) for s in (1, 2)]
    fig, ax = plt.subplots()
    assert plots.learning_curves(ax, {"E3": runs}, ["E3"]) == ["E3"]
    line = ax.get_lines()[0]
    assert list(line.get_xdata()) == [5, 10, 15, 20]  # a line through NaN gaps would draw nothing
    np.testing.assert_allclose(line.get_ydata(), 30.0)
    epochs, acc = compute.per_number_matrix(runs)
    assert list(epochs) == [5, 10, 15, 20] and not np.isnan(acc[:3]).any()
    plt.close(fig)


def test_per_number_matrix_averages_seeds_and_leaves_absent_counts_empty():
    epochs, acc = compute.per_number_matrix([fake_run("E3", 0.1, 1, 0.5), fake_run("E3", 0.1, 2, 0.5)])
    assert list(epochs) == [1, 2, 3, 4] and acc.shape == (10, 4)
    np.testing.assert_allclose(acc[:3], np.array([[0.1], [0.2], [0.3]]).repeat(4, 1))
    assert np.isnan(acc[3:]).all()
    fig, ax = plt.subplots()
    mesh = plots.per_number_heatmap(ax, epochs, acc, "E3")
    assert [t.get_text() for t in ax.get_yticklabels()][:2] == ["1", "2"]  # numerosity 1 on top
    drawn = mesh.get_array().reshape(acc.shape)  # the seaborn mesh holds the matrix, absent counts masked
    np.testing.assert_allclose(drawn[:3], acc[:3])
    assert np.ma.getmaskarray(drawn)[3:].all() and not np.ma.getmaskarray(drawn)[:3].any()
    plt.close(fig)


def test_per_number_curves_draw_the_seed_mean_of_each_count():
    runs = [fake_run("E3", 0.1, s, 0.5, counts=(1, 2)) for s in (1, 2)]
    runs[1].history["val/acc_number_2"] = 0.6  # seed means: count 1 -> 10 %, count 2 -> 40 %
    fig, ax = plt.subplots()
    assert fig2.per_number_curves(ax, runs, "embodied", "E3") == 2
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata())]
    assert [list(ln.get_xdata()) for ln in lines] == [[1, 2, 3, 4]] * 2
    np.testing.assert_allclose([ln.get_ydata() for ln in lines], [[10.0] * 4, [40.0] * 4])
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["1", "2"]
    plt.close(fig)


def test_sequence_states_true_final_and_padded_last_step():
    cap = rotating_capture()
    true_final = sequence_states(cap, "hidden_layer1", "true_final")
    padded = sequence_states(cap, "hidden_layer1", "padded_last")
    H = cap["hidden_layer1"].astype(float)
    np.testing.assert_array_equal(true_final, H[np.arange(H.shape[0]), cap["ball_count"]])
    np.testing.assert_array_equal(padded, H[:, -1])
    with pytest.raises(ValueError):
        sequence_states(cap, "hidden_layer1", "middle")


def test_example_units_spread_over_low_mid_high_preferred_counts():
    rng = np.random.default_rng(0)
    counts = np.repeat(np.arange(1, 11), 4)
    peaks = np.array([2, 5, 8] + [5] * 27)
    widths = np.array([0.7] * 3 + [4.0] * 27)  # the three sharply tuned units are the most selective
    X = np.exp(-((counts[:, None] - peaks[None, :]) ** 2) / (2 * widths**2))
    X = X + 0.01 * rng.standard_normal((40, 30))
    sel = NumberSelectivity().fit(X, counts)
    units = compute.example_units(sel)
    assert sorted(sel.preferred_count_[units]) == [2, 5, 8]


def test_dynamics_panels_draw_a_fitted_jpca():
    cap = rotating_capture()
    fit = fit_jpca(cap, "hidden_layer1", "churchland")
    assert isinstance(fit, JPCA) and fit.phase_slope_deg_per_count_ > 0
    fig, ax_dyn = plt.subplots(1, 3)
    ax3d = fig.add_subplot(2, 2, 4, projection="3d")
    fig5.dynamics_row([ax3d, *ax_dyn], fit, "")
    assert len(ax_dyn[0].get_lines()) >= 4 * 10  # solid, faint, end and start per count
    assert "slope" in ax_dyn[2].get_lines()[-1].get_label()
    plt.close(fig)
    fig, axes = plt.subplots(1, 4)
    fig5.dynamics_row(list(axes), None, "no finished E3 runs at 50%")
    assert all("no finished E3 runs at 50%" in " ".join(texts(a)) for a in axes)
    plt.close(fig)


def test_table2_numbers_beside_the_paper_and_not_run_cells(tmp_path):
    runs = [fake_run("E3", 0.1, 1, 0.5), fake_run("E3", 0.1, 2, 0.5)]
    entries = [(r, rotating_capture(seed=i)) for i, r in enumerate(runs)]
    per_run = table2.per_run_table(entries)
    assert len(per_run) == 4 and (per_run["note"] == "").all()
    table, paths = table2.write_table2(
        per_run, Path(table2.__file__).parents[1] / "reference" / "paper_table2.csv", tmp_path, "smoke",
        reasons={("E9", 0.1): "run failed: ImageNet weights missing"},
    )  # fmt: skip
    e3 = table[(table["row"] == "E3") & np.isclose(table["fraction"], 0.1)]
    assert (e3["n_seeds"] == 2).all() and e3["rsa_rho"].notna().all()
    assert e3["rsa_diff"].iloc[0] == pytest.approx(e3["rsa_rho"].iloc[0] - e3["paper_rsa"].iloc[0])
    assert {"r2_churchland", "quality_churchland", "r2_official", "quality_official"} <= set(table.columns)
    md = paths["table2.md"].read_text()
    assert "(not run)" in md and "(run failed: ImageNet weights missing)" in md
    assert md.count("| E3 |") == 6 and "L1 (top LSTM layer)" in md
    assert "not run" in paths["table2.tex"].read_text()


def test_save_figure_writes_png_and_pdf(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    paths = save_figure(fig, tmp_path, "x")
    assert paths["png"].read_bytes()[:4] == b"\x89PNG" and paths["pdf"].read_bytes()[:4] == b"%PDF"


def test_missing_reasons_name_failed_and_not_run_rows():
    from repro.figures.figure_map import missing_reasons
    from repro.figures.options import FigureOptions
    from repro.tracking.reader import Missing, StoreRuns

    found = StoreRuns(
        runs=[fake_run("E3", 0.1, 1, 0.5)],
        missing=[Missing("E9", 0.1, 2048, "FAILED", "ImageNet weights missing"),
                 Missing("E6", 0.1, 2048, "RUNNING", "running")],
        attempts=[],
    )  # fmt: skip
    rows, cells = missing_reasons(found)
    assert "E3" not in rows and cells[("E3", 0.5)] == "not run"
    assert rows["E9"] == "no finished E9 runs (failed: ImageNet weights missing)"
    assert rows["V3"] == "no finished V3 runs (not run)"  # what the table says; no guess about weights
    assert rows["E6"] == "no finished E6 runs (running)"
    assert cells[("E9", 0.1)] == "run failed: ImageNet weights missing"
    with pytest.raises(ValueError):
        FigureOptions(capture="middle")


def test_coverage_status():
    runs = {"E3": [fake_run("E3", 0.1, 1, 0.5)]}
    assert plots.coverage_status(["E3"], runs, {}) == PanelStatus("ok")
    st = plots.coverage_status(["E3", "E9"], runs, {"E9": "no finished E9 runs (x)"})
    assert st.status == "partial" and "E9: no finished E9 runs (x)" in st.message
    assert plots.coverage_status(["E9"], runs, {}, [0.1]).status == "missing"


# --- end to end ---------------------------------------------------------------------------------------
FIGURES = [
    "fig2",
    "fig2c_gradcam",
    "fig3",
    "fig4",
    "fig5_units",
    "fig5_geometry",
    "fig5_dynamics",
    "supp_setup",
    "supp_dataset",
    "supp_learning_curves",
    "supp_conditions",
    "supp_per_number_heatmaps",
    "supp_jpca_10pct_L1",
    "supp_jpca_10pct_L2",
]


@pytest.fixture(scope="module")
def smoke_figures(tmp_path_factory):
    """A tiny store (E3 x 2 seeds, E6 and V1 at 10 %, 3 epochs, 64 px) and the figure stage run on it."""
    from repro.config import compose
    from repro.figures.command import main
    from repro.training.train import train
    from tests.conftest import write_fake_dataset

    root = tmp_path_factory.mktemp("figures")
    dataset = write_fake_dataset(root / "fake", total=40)
    old = os.environ.get("REPRO_RUNS_DIR")
    os.environ["REPRO_RUNS_DIR"] = str(root / "runs")
    try:
        # the grid the figures read: E3, E6, V1 at 10 %, 3 epochs (E6 and V1 with one of its two seeds)
        grid = [f"dataset.out_dir={dataset}", "tracking.system_metrics=false", "trainer.max_epochs=3",
                "grid.rows=[E3,E6,V1]"]  # fmt: skip
        for row, seed in (("E3", 2048), ("E3", 4096), ("E6", 2048), ("V1", 2048)):
            train(compose("train", ["profile=smoke", *grid, f"experiment={row}", "data.fraction=0.1",
                                    f"seed={seed}"]))  # fmt: skip
        out = root / "paper_figures"
        rc = main(compose("train", ["profile=smoke", *grid, f"table.out_dir={out}"]), grid)
    finally:
        if old is None:
            os.environ.pop("REPRO_RUNS_DIR", None)
        else:
            os.environ["REPRO_RUNS_DIR"] = old
    return rc, out


@pytest.mark.slow
def test_every_figure_and_table_is_written_from_smoke_runs(smoke_figures):
    rc, out = smoke_figures
    assert rc == 0
    for name in FIGURES:
        for ext in ("png", "pdf"):
            path = out / f"{name}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path
        assert plt.imread(out / f"{name}.png").shape[0] > 200
    for name in ("table2.md", "table2.csv", "table2.tex", "table2_runs.csv", "headline.csv", "README.md"):
        assert (out / name).is_file(), name
    readme = (out / "README.md").read_text()
    for name in FIGURES:
        assert f"`{name}.png`" in readme
    assert "Headline numbers" in readme and "phase vs count r" in readme
    # the claims as verdicts: 3-epoch runs are still learning, so every verdict that can be reached is marked
    # provisional and names them; a claim whose rows were not run says so
    claims = pd.read_csv(out / "claims.csv")
    assert sorted(set(claims["claim"])) == list(range(1, 12)) and set(claims["condition"]) == {"as_recorded"}
    reached = claims[claims["verdict"] != "not testable here"]
    assert len(reached) and reached["provisional"].fillna("").str.contains("E3 10% s").all()
    shuffled = claims[(claims["claim"] == 3) & claims["variant"].isna()].iloc[0]  # claim 3: E3 vs E6
    assert (
        shuffled["verdict"] == "not testable here"
        and "E6 10%: 1 finished seed(s), 2 needed" in shuffled["reason_last_real"]
    )
    assert "`claims.md`" in readme and (out / "claims.md").is_file()
    # claim 10's Grad-CAM shares: every validation sequence of every E3 and V1 run, trained and untrained
    shares = pd.read_csv(out / "gradcam_shares_as_recorded.csv")
    assert shares.groupby(["row", "weights", "layer"])["seed"].nunique().to_dict() == {
        (r, w, layer): 2 if r == "E3" else 1 for r in ("E3", "V1") for w in ("trained", "untrained")
        for layer in ("conv1", "conv3", "conv5")}  # fmt: skip
    assert shares["share"].between(0, 1).all() and (shares["uniform"] > 0).all()


@pytest.mark.slow
def test_missing_rows_say_so_and_present_rows_are_drawn(smoke_figures):
    _, out = smoke_figures
    panels = json.loads((out / "manifest.json").read_text())["panels"]
    assert not [k for k, v in panels.items() if v["status"] == "failed"]
    # rows that were not run (pretrained E9 / V3 / E12, curricula E1 / E2 / E7 / E8) are named with a reason
    for key, rows in {"fig2a": ("E9", "V3"), "fig2c": ("E9", "V3"), "fig3b": ("E9", "E12"),
                      "fig4b": ("E1", "E7"), "fig4c": ("E2", "E8")}.items():  # fmt: skip
        assert panels[key]["status"] == "partial", key
        for row in rows:
            assert f"no finished {row} runs" in panels[key]["message"], (key, row)
    assert "no finished E9 runs (not run)" in panels["fig2a"]["message"]  # not in the grid, as the table says
    # what was run is drawn: E3 at 10 % feeds Fig. 5, Grad-CAM has the E3 and V1 rows
    for key in ("fig5a", "fig5b", "fig5c", "fig5e", "fig5f", "supp_learning_curves", "supp_jpca_10pct_L1"):
        assert panels[key]["status"] == "ok", (key, panels[key])
    assert "E3" not in panels["fig2c"]["message"] and "V1" not in panels["fig2c"]["message"]
    assert panels["fig5h"]["status"] == "partial" and "100%" in panels["fig5h"]["message"]
    assert panels["supp_dataset"]["status"] == "ok" and "frame cache" in panels["supp_dataset"]["message"]


@pytest.mark.slow
def test_table2_has_numbers_for_the_runs_made_and_not_run_elsewhere(smoke_figures):
    _, out = smoke_figures
    table = pd.read_csv(out / "table2.csv", keep_default_na=False, na_values=[""])
    for row, n_seeds in (("E3", 2), ("E6", 1)):
        sub = table[(table["row"] == row) & np.isclose(table["fraction"], 0.1)]
        assert len(sub) == 2 and (sub["n_seeds"] == n_seeds).all()
        for col in ("rsa_rho", "r2_official", "quality_official", "r2_churchland", "quality_churchland"):
            assert sub[col].map(math.isfinite).all(), (row, col)
    rest = table[~(table["row"].isin(["E3", "E6"]) & np.isclose(table["fraction"], 0.1))]
    assert (rest["n_seeds"] == 0).all() and rest["note"].str.contains("not run|failed").all()
    md = (out / "table2.md").read_text()
    assert "(not run)" in md and "| E3 | L1 (top LSTM layer) | no | no | 10% | 2 |" in md
    runs = pd.read_csv(out / "table2_runs.csv")
    assert sorted(set(runs["row"])) == ["E3", "E6"] and len(runs) == 6


@pytest.mark.slow
def test_an_empty_store_gives_every_file_with_missing_panels(tmp_path):
    from repro.figures.make import FigureOptions, make_figures
    from repro.tracking.client import Tracker, sqlite_uri

    tracker = Tracker(sqlite_uri(tmp_path / "mlflow.db"), tmp_path / "artifacts", "repro-empty")
    options = FigureOptions(render_setup=False)
    files = make_figures(tracker, tmp_path / "out", tmp_path / "cache", None, "smoke", options)
    for name in [n for n in FIGURES if not n.startswith("supp_jpca")] + ["supp_jpca_10pct_L1"]:
        assert files[f"{name}.png"].is_file() and files[f"{name}.pdf"].is_file()
    panels = json.loads(files["manifest.json"].read_text())["panels"]
    assert {v["status"] for v in panels.values()} == {"missing"}
    assert "no finished E3 runs (not run)" in panels["fig2a"]["message"]
    assert "not run" in files["table2.md"].read_text()


def test_capture_option_picks_first_last_or_best_states():
    from repro.figures.analyses import Captures
    from repro.figures.options import FigureOptions

    run = dataclasses.replace(
        fake_run("E3", 0.1, 1, 0.5),
        artifacts=[f"hidden_states/{n}.npz" for n in ("epoch_050", "epoch_005", "epoch_180", "best")],
    )
    assert Captures("first").name(run) == "epoch_005"  # the near-untrained baseline
    assert Captures("last").name(run) == "epoch_180"
    assert Captures("best").name(run) == "best"
    bare = dataclasses.replace(run, artifacts=["checkpoints/last.pt"])
    assert Captures("first").name(bare) is None and Captures("best").name(bare) is None
    with pytest.raises(ValueError, match="capture must be one of"):
        FigureOptions(capture="epoch_005")


def test_the_conditions_figure_draws_each_condition_of_each_cell_with_its_best_accuracy():
    from repro.figures.supplementary import conditions_figure

    by_condition = {
        "as_recorded": [fake_run("E3", 0.1, 2048, 0.50), fake_run("E3", 0.1, 4096, 0.60),
                        fake_run("V1", 0.1, 2048, 0.40)],
        "shuffled": [fake_run("E3", 0.1, 2048, 0.70), fake_run("E3", 0.1, 4096, 0.72)],
    }  # fmt: skip
    fig = conditions_figure(by_condition, "footer")
    panels = [ax for ax in fig.axes if ax.get_visible() and ax.get_title()]
    assert [ax.get_title().split("\n")[0] for ax in panels] == ["E3 10%", "V1 10%"]  # Table 1's order
    e3, v1 = panels
    assert [line.get_linestyle() for line in e3.get_lines()] == [
        "-",
        "--",
    ]  # as recorded solid, shuffled dashed
    assert np.allclose(e3.get_lines()[0].get_ydata(), 55.0) and np.allclose(
        e3.get_lines()[1].get_ydata(), 71.0
    )
    legend = [t.get_text() for t in e3.get_legend().get_texts()]
    assert legend[0].startswith("as_recorded: 55.0 (7.1) n=2") and legend[1].startswith(
        "shuffled: 71.0 (1.4) n=2"
    )
    assert [t.get_text().split(":")[0] for t in v1.get_legend().get_texts()] == [
        "as_recorded"
    ]  # one condition
    plt.close(fig)
