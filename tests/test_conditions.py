"""The dataset condition as a grid factor: `make reproduce-table1 CONDITIONS=...` passes it to every step, and
a cell under another condition reads that condition's dataset and gets its own run key."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from repro.config import compose
from repro.tracking.identity import run_key, run_tags

ROOT = Path(__file__).resolve().parents[1]
CELL = ["profile=cpu", "experiment=E3", "data.fraction=0.1", "seed=2048"]


def test_make_reproduce_table1_passes_the_condition_to_every_step():
    out = subprocess.run(
        ["make", "-n", "reproduce-table1", "CONDITIONS=shuffled", "PROFILE=cpu"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout  # fmt: skip
    steps = [line for line in out.splitlines() if line.startswith(".venv/bin/repro ")]
    assert [s.split()[1] for s in steps] == ["simulate", "check-data", "grid", "table"]
    assert all(s.rstrip().endswith("dataset.conditions=shuffled") for s in steps)
    default = subprocess.run(
        ["make", "-n", "reproduce-table1"], cwd=ROOT, capture_output=True, text=True
    ).stdout
    assert "grid profile=" in default and "dataset.conditions=as_recorded" in default


def test_a_cell_under_another_condition_reads_its_dataset_and_has_its_own_key():
    as_recorded = compose("train", CELL)
    shuffled = compose("train", [*CELL, "dataset.conditions=shuffled"])
    assert Path(str(as_recorded.data.root)).parent.name == "sim-as_recorded"
    assert Path(str(shuffled.data.root)).parent.name == "sim-shuffled"
    a, b = (OmegaConf.to_container(c, resolve=True) for c in (as_recorded, shuffled))
    # even on byte-identical data the condition alone separates the runs
    assert run_key(a, "manifest:x") != run_key(b, "manifest:x")
    assert run_tags(b, "manifest:x")["condition"] == "shuffled"


def test_an_unknown_condition_name_is_refused_not_taken_for_fixed(tmp_path):
    from repro.data.format import CONDITIONS
    from repro.data.generate.config import SimulateConfig
    from repro.data.generate.plan import plan_jobs

    with pytest.raises(ValueError, match="dataset.conditions='sunny' is not a known condition; known: "):
        SimulateConfig(out_dir=tmp_path, conditions="sunny")
    cfg = SimulateConfig(out_dir=tmp_path, conditions="fixed")
    object.__setattr__(cfg, "conditions", "fixd")  # past the config's check: plan_jobs has no fallback rule
    with pytest.raises(
        ValueError,
        match=f"dataset.conditions='fixd' is not a known condition; known: {', '.join(CONDITIONS)}",
    ):
        plan_jobs(cfg)
