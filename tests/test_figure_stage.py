"""The figure stage's parts: the run -> panel map, the analysis cache (each fit once) and the selections."""

from __future__ import annotations

import numpy as np
import pytest

from repro.experiments import ROW_ORDER
from repro.figures import analyses, figure_map
from repro.figures.analyses import AnalysisCache
from repro.tracking.reader import RunRecord


class CapturedRun(RunRecord):
    """A run whose captures are arrays in memory (counts how often they are read)."""

    reads = 0

    def hidden_states(self, name: str) -> dict[str, np.ndarray]:
        CapturedRun.reads += 1
        rng = np.random.default_rng(0 if name == "epoch_001" else 1)
        counts = np.repeat(np.arange(1, 11), 3)
        phase = 0.6 * np.minimum(np.arange(11)[None, :], counts[:, None])
        H = 0.05 * rng.standard_normal((counts.size, 11, 8))
        H[:, :, 0] += np.cos(phase)
        H[:, :, 1] += np.sin(phase)
        return {"hidden_layer1": H, "hidden_layer2": H, "ball_count": counts, "sequence_length": counts + 1}


def run(seed: int = 1, fraction: float = 0.1, row: str = "E3") -> CapturedRun:
    names = ["hidden_states/epoch_001.npz", "hidden_states/epoch_009.npz", "hidden_states/best.npz"]
    return CapturedRun(f"{row}-{fraction}-{seed}", row, fraction, seed, "embodied", artifacts=names)


def test_each_fit_is_computed_once_per_run_capture_layer_step_and_method(monkeypatch):
    calls = []

    def fake(arrays, layer, step, method):
        calls.append((layer, step, method))
        return float(arrays[layer].sum())

    monkeypatch.setitem(analyses.ANALYSES, "fake", fake)
    cache, r = AnalysisCache("last"), run()
    first = cache.fit(r, "fake", "hidden_layer2", "true_final")
    assert cache.fit(r, "fake", "hidden_layer2", "true_final") == first
    assert len(calls) == 1 and cache.computed == 1
    cache.fit(r, "fake", "hidden_layer2", "padded_last")  # another step
    cache.fit(r, "fake", "hidden_layer1", "true_final")  # another layer
    other = cache.fit(r, "fake", "hidden_layer2", "true_final", capture="first")  # another capture
    assert len(calls) == 4 and cache.computed == 4 and other != first
    assert cache.fit(run(seed=2), "fake", "hidden_layer2", "true_final") is not None  # another run
    assert cache.computed == 5


def test_a_real_jpca_fit_is_reused_and_an_impossible_one_raises_each_time(monkeypatch):
    cache, r = AnalysisCache("last"), run()
    fit = cache.fit(r, "official", "hidden_layer2", "true_final")
    assert cache.fit(r, "official", "hidden_layer2", "true_final") is fit
    assert cache.computed == 1

    def fails(arrays, layer, step, method):
        raise ValueError("fewer than 3 counts")

    monkeypatch.setitem(analyses.ANALYSES, "fails", fails)
    for _ in range(2):
        with pytest.raises(ValueError, match="fewer than 3 counts"):
            cache.fit(r, "fails", "hidden_layer2", "true_final")
    assert cache.computed == 2
    bare = RunRecord("x", "E3", 0.1, 1, artifacts=[])
    assert cache.fit(bare, "official", "hidden_layer2", "true_final") is None
    with pytest.raises(KeyError, match="unknown analysis"):
        cache.fit(r, "no-such-method", "hidden_layer2", "true_final")


def test_the_panel_map_names_every_file_once_with_catalogue_rows():
    names = [s.name for s in figure_map.FIGURES]
    assert len(names) == len(set(names))
    keys = [k for s in figure_map.FIGURES for k in s.panels]
    assert len(keys) == len(set(keys))
    for spec in figure_map.FIGURES:
        assert set(spec.rows) <= set(ROW_ORDER) and spec.paper
    assert figure_map.family("supp_jpca_50pct_L2") == "supp_jpca"
    assert figure_map.SPECS["fig5_geometry"].rows == ("E3", "E6", "E9", "E12")


def test_selections_first_seed_and_the_example_run():
    runs = [run(4096, 0.1), run(2048, 0.5), run(1024, 0.5), run(7, 0.1, "V1")]
    assert figure_map.first_seed(runs, "E3", 0.1).seed == 4096
    assert figure_map.first_seed(runs, "E3", 1.0) is None
    assert (
        figure_map.example_run([r for r in runs if r.row == "E3"]).seed == 1024
    )  # largest fraction, first seed
    assert [r.row for r in figure_map.runs_for("fig2c_gradcam", runs)] == ["E3", "E3", "E3", "V1"]


def test_docs_list_every_figure_of_the_map():
    from pathlib import Path

    docs = (Path(__file__).resolve().parents[1] / "docs" / "figures.md").read_text()
    for spec in figure_map.FIGURES:
        assert f"`{spec.name}" in docs, spec.name


def test_docs_name_every_module_of_the_stage():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    docs = (root / "docs" / "figures.md").read_text()
    for module in sorted((root / "repro" / "figures").glob("*.py")):
        if module.name != "__init__.py":
            assert f"`{module.name}`" in docs, module.name


def test_layers_import_one_way():
    """The compute layer draws nothing (no matplotlib); the drawing modules read no store, network or cache."""
    import subprocess
    import sys

    probe = "import sys, repro.figures.compute, repro.figures.analyses;print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "repro" / "figures"
    readers = ("repro.figures.sources", "repro.figures.analyses", "repro.figures.builders", "load_runs",
               "repro.figures.make", "repro.figures.report")  # fmt: skip
    for name in ("style", "plots", "fig2", "fig3", "fig4", "fig5", "supplementary"):
        text = (folder / f"{name}.py").read_text()
        assert not [r for r in readers if r in text], name
    # the readers and the compute layer know nothing of the panels, their assembly or their drawing
    later = ("figure_map", "builders", "report", "plots", "fig2", "fig5", "supplementary")
    for name in ("sources", "compute", "analyses"):
        text = (folder / f"{name}.py").read_text()
        assert not [m for m in later if f"repro.figures.{m}" in text or f"import {m}" in text], name


def test_make_only_orchestrates():
    """make.py loops over the builders: no drawing module, no analysis and no store reader of its own."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "repro" / "figures" / "make.py").read_text()
    assert len(text.splitlines()) < 250
    for name in ("fig2", "fig3", "fig4", "fig5", "supplementary", "table2", "compute", "analyses", "claims"):
        assert f"repro.figures.{name}" not in text and f"import {name}" not in text, name
    assert "repro.reporting" not in text  # Table 2 and the claims: through the builders and the report
