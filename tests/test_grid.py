"""The Table 1 grid: concurrent writers on one SQLite store, kill-and-restart without duplicates, the
submitit launchers, profile choice, and the table built from the store alone."""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient
from scipy import stats

from repro.cli import resolve_profile
from repro.reporting.table1.compute import paper_table
from repro.reporting.table1.write import write_tables
from repro.tracking.client import Tracker, open_store
from repro.tracking.identity import RUN_KEY_TAG
from tests.conftest import write_fake_dataset

PAPER_CSV = Path(__file__).resolve().parents[1] / "repro" / "reference" / "paper_table1.csv"


def _writer(uri: str, artifact_root: str, worker: int, n_batches: int) -> int:
    tracker = Tracker(uri, artifact_root, "concurrency")
    run_id = tracker.create_run(
        f"key{worker}", f"writer{worker}", {"worker": str(worker)}, {"p": str(worker)}
    )
    for step in range(n_batches):
        tracker.log_metrics(run_id, {f"m{i}": float(worker * 1000 + step) for i in range(10)}, step=step)
        tracker.set_tags(run_id, {"last_step": str(step)})
    tracker.terminate(run_id, "FINISHED")
    return worker


def test_four_processes_writing_one_sqlite_store_lose_nothing(tmp_path: Path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    Tracker(uri, tmp_path / "art", "concurrency")  # the store and experiment exist before the writers start
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(4) as pool:
        done = pool.starmap(_writer, [(uri, str(tmp_path / "art"), w, 60) for w in range(4)])
    assert sorted(done) == [0, 1, 2, 3]
    client = MlflowClient(uri)
    runs = client.search_runs([client.get_experiment_by_name("concurrency").experiment_id])
    assert len(runs) == 4 and {r.info.status for r in runs} == {"FINISHED"}
    for run in runs:
        w = int(run.data.tags["worker"])
        for i in range(10):
            history = client.get_metric_history(run.info.run_id, f"m{i}")
            assert sorted(m.step for m in history) == list(range(60))
            assert {m.value for m in history} == {float(w * 1000 + s) for s in range(60)}


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    return write_fake_dataset(tmp_path / "tiny", total=40)


def _grid_cmd(dataset: Path, *extra: str) -> list[str]:
    # no wall-time estimate (it trains the slowest cell first; test_operations.py times it)
    return [sys.executable, "-m", "repro.cli", "grid", "profile=smoke", f"dataset.out_dir={dataset}",
            "tracking.system_metrics=false", "grid.estimate_steps=0", *extra]  # fmt: skip


def _runs(runs_dir: Path) -> list:
    client = open_store(f"sqlite:///{runs_dir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("repro-smoke")
    return client.search_runs([exp.experiment_id]) if exp else []


@pytest.mark.slow
def test_killed_grid_restarted_completes_without_duplicate_runs(tmp_path: Path, tiny: Path):
    runs_dir = tmp_path / "runs"
    env = {**os.environ, "REPRO_RUNS_DIR": str(runs_dir)}
    proc = subprocess.Popen(
        _grid_cmd(tiny), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 300
    while time.time() < deadline:
        statuses = [r.info.status for r in _runs(runs_dir)] if (runs_dir / "mlflow.db").exists() else []
        if "FINISHED" in statuses and len(statuses) < 4:
            break
        if proc.poll() is not None:
            pytest.fail("the grid finished before it could be interrupted")
        time.sleep(0.3)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    interrupted = _runs(runs_dir)
    assert 1 <= sum(r.info.status == "FINISHED" for r in interrupted) < 4
    done = subprocess.run(_grid_cmd(tiny), env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "4/4 done" in done.stdout
    final = _runs(runs_dir)
    keys = [r.data.tags[RUN_KEY_TAG] for r in final]
    assert len(final) == 4 and len(set(keys)) == 4  # one run per cell, no duplicates
    assert {r.info.status for r in final} == {"FINISHED"}
    assert {(r.data.tags["row"], r.data.tags["seed"]) for r in final} == {
        (row, seed) for row in ("E3", "V1") for seed in ("2048", "4096")
    }
    # finished runs of the first sweep were skipped, not trained again
    first_ids = {r.info.run_id for r in interrupted if r.info.status == "FINISHED"}
    assert first_ids <= {r.info.run_id for r in final}
    again = subprocess.run(_grid_cmd(tiny), env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "already finished" in again.stdout
    assert len(_runs(runs_dir)) == 4


@pytest.mark.slow
def test_submitit_local_launcher_runs_a_cell(tmp_path: Path, tiny: Path):
    """The SLURM path, as far as this machine allows: submitit's local executor through the same launcher plugin."""
    runs_dir = tmp_path / "runs"
    env = {**os.environ, "REPRO_RUNS_DIR": str(runs_dir)}
    out = subprocess.run(
        _grid_cmd(tiny, "launcher=submitit_local", "grid.rows=[V1]", "grid.seeds=[2048]"),
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    (run,) = _runs(runs_dir)
    assert run.info.status == "FINISHED" and run.data.tags["row"] == "V1"
    assert list((runs_dir / "hydra" / "sweep" / "smoke").glob("*/.submitit/*"))  # submitit's job folders


def test_slurm_launcher_config_composes_for_submitit():
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from repro.config import conf_dir

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = hydra_compose(
            "train", ["hydra/launcher=slurm", "hydra.launcher.partition=gpu"], return_hydra_config=True
        )
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert launcher.partition == "gpu" and launcher.gpus_per_node == 1 and launcher.timeout_min >= 60
    GlobalHydra.instance().clear()


def test_profile_auto_picks_paper_only_with_cuda(monkeypatch, capsys):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_profile(["profile=auto", "seed=1"]) == ["profile=cpu", "seed=1"]
    assert "profile=cpu" in capsys.readouterr().out
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_profile(["profile=auto"]) == ["profile=paper"]
    assert resolve_profile(["profile=smoke"]) == ["profile=smoke"]


def _fake_run(tracker: Tracker, row: str, fraction: float, seed: int, acc: float, mse: float | None) -> None:
    wall = "1800" if row.startswith("E") else "360"  # seconds of training
    tags = {"row": row, "fraction": str(fraction), "seed": str(seed), "train_wall_s": wall}
    params = {"trainer.max_epochs": "40", "data.image_size": "64", "trainer.precision": "32-true"}
    run_id = tracker.create_run(f"{row}{fraction}{seed}", f"{row}-{seed}", tags, params)
    metrics = {"best/val/final_accuracy": acc, "best/epoch": 7.0}
    if mse is not None:
        metrics["best/val/joint_mse_x100"] = mse
    tracker.log_metrics(run_id, metrics, step=7)
    tracker.terminate(run_id, "FINISHED")


def test_table_is_built_from_the_store_with_paper_values_and_reasons(tmp_path: Path):
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    e3 = [0.90, 0.85, 0.95]
    v1 = [0.60, 0.62, 0.58]
    for seed, a, b in zip((2048, 4096, 8192), e3, v1, strict=True):
        _fake_run(tracker, "E3", 0.1, seed, a, 1.5 + seed / 1e4)
        _fake_run(tracker, "V1", 0.1, seed, b, None)
    failed = tracker.create_run("e9", "E9-10pct-s2048", {"row": "E9", "fraction": "0.1", "seed": "2048"}, {})
    tracker.set_tags(failed, {"error": "PretrainedWeightsMissing: ImageNet AlexNet weights not found at /x"})
    tracker.terminate(failed, "FAILED")
    paths = write_tables(tracker, PAPER_CSV, tmp_path / "pf", "cpu", "paper")
    table = pd.read_csv(paths["csv"])
    cell = table[(table["row"] == "E3") & (table["fraction"] == 0.1)].iloc[0]
    assert cell["acc"] == pytest.approx(90.0) and cell["acc_std"] == pytest.approx(
        np.std([90, 85, 95], ddof=1)
    )
    assert cell["paper_acc"] == 90.1 and cell["acc_diff"] == pytest.approx(90.0 - 90.1)
    assert cell["mse"] == pytest.approx(np.mean([1.5 + s / 1e4 for s in (2048, 4096, 8192)]))
    e9 = table[(table["row"] == "E9") & (table["fraction"] == 0.1)].iloc[0]
    assert e9["note"] == "ImageNet weights missing" and e9["n_seeds"] == 0
    assert table[(table["row"] == "E3") & (table["fraction"] == 1.0)].iloc[0]["note"] == "not run"
    md = paths["md"].read_text()
    # these runs have no history to tell convergence from: never a plain number (tests/test_table_convergence.py)
    assert "90.0 (5.0)? | 90.1 (2.7) | -0.1" in md and "(ImageNet weights missing)" in md
    assert "Seeds 2048, 4096, 8192; 40 epochs; 64 px" in md
    # the training time under the table: 3 x 1800 s + 3 x 360 s, the failed E9 not counted
    assert "1.8 h summed over runs (10 %: 6 runs, 1.8 h)" in md and "Precision: 32-true (6)." in md
    runs = pd.read_csv(paths["runs_csv"])
    assert sorted(runs.loc[runs["status"] == "FINISHED", "train_wall_s"]) == [360.0] * 3 + [1800.0] * 3
    assert r"\begin{tabular}" in paths["tex"].read_text()
    comp = pd.read_csv(paths["comparisons_csv"])
    line = comp[(comp["a"] == "E3") & (comp["b"] == "V1") & (comp["metric"] == "accuracy %")].iloc[0]
    expected = stats.ttest_ind(np.array(e3) * 100, np.array(v1) * 100, equal_var=False)
    assert line["diff"] == pytest.approx(30.0) and line["p_value"] == pytest.approx(expected.pvalue)
    assert line["paper_diff"] == pytest.approx(90.1 - 75.4)
    assert line["ci_low"] <= 30.0 <= line["ci_high"] and line["hedges_g"] > 3


def test_paper_table_has_every_row_and_fraction():
    paper = paper_table(PAPER_CSV)
    assert len(paper) == 16 * 3
    e9 = paper[(paper["row"] == "E9") & (paper["fraction"] == 0.1)].iloc[0]
    assert e9["paper_acc"] == 96.8 and e9["paper_mse"] == 1.46 and e9["pretrain"] == 1


def _cell_run(tracker: Tracker, cell, status: str) -> None:
    """A run of `cell` in `status`, as a job leaves it, without training."""
    tags = {"row": cell.row, "fraction": str(cell.fraction), "seed": str(cell.seed), "train_wall_s": "1.0"}
    run_id = tracker.create_run(cell.key, cell.name, tags, {})
    if status == "FINISHED":
        tracker.log_metrics(run_id, {"best/val/final_accuracy": 0.5}, step=1)
    if status == "FAILED":
        tracker.set_tags(run_id, {"error": "ValueError: constructed"})
    if status != "RUNNING":
        tracker.terminate(run_id, status)


@pytest.mark.parametrize(
    ("before", "by_jobs", "code"),
    [
        # two cells failed or were killed before the sweep, the jobs fail one more and finish one
        (["KILLED", "FAILED", None, None], [None, None, "FAILED", "FINISHED"], 1),
        # every cell failed (the issue's `optim.lr=-1` grid, which now stops before the sweep)
        ([None] * 4, ["FAILED"] * 4, 1),
        ([None] * 4, ["KILLED", "FINISHED", "FINISHED", "FINISHED"], 1),
        (["FINISHED", None, None, None], [None, "FINISHED", "FINISHED", "FINISHED"], 0),
    ],
)
def test_grid_exit_status_and_status_lines_count_failed_and_killed_apart(
    tmp_path: Path, tiny: Path, monkeypatch, capsys, before, by_jobs, code
):
    """The driver end to end (`repro grid` through the CLI's main) with the jobs replaced by store writes."""
    from repro import cli
    from repro.config import compose
    from repro.grid import sweep
    from repro.grid.cells import grid_cells

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    over = [f"dataset.out_dir={tiny}", "tracking.system_metrics=false", "grid.estimate_steps=0"]
    cfg = compose("train", ["profile=smoke", *over])
    cells = grid_cells(cfg, over)
    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    for cell, status in zip(cells, before, strict=True):
        if status:
            _cell_run(tracker, cell, status)

    def jobs() -> None:
        for cell, status in zip(cells, by_jobs, strict=True):
            if status:
                _cell_run(tracker, cell, status)

    monkeypatch.setattr(sweep, "grid_job", jobs)
    assert cli.main(["grid", "profile=smoke", *over]) == code
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("[grid] ")]
    counts = [line for line in lines if " done, " in line]

    def line(statuses: list) -> str:
        n = {s: statuses.count(s) for s in ("FINISHED", "FAILED", "KILLED", None)}
        return f"[grid] {n['FINISHED']}/4 done, 0 running, {n['FAILED']} failed, {n['KILLED']} killed, {n[None]} left"

    assert counts[0].startswith(line(before)), lines  # the first status line, before the sweep
    after = [b or j for b, j in zip(before, by_jobs, strict=True)]
    assert counts[-1].startswith(line(after)), lines  # the summary
    incomplete = [x for x in lines if x.startswith("[grid] incomplete: ")]
    if code:
        n_failed, n_killed = after.count("FAILED"), after.count("KILLED")
        assert incomplete == [
            f"[grid] incomplete: {n_failed + n_killed} of 4 cells have no finished run ({n_failed} failed, "
            f"{n_killed} killed, 0 running, 0 not run); the reasons are in the [grid] lines above and in MLflow; "
            "run the same command again to resume or retry them"
        ]
    else:
        assert not incomplete


def test_grid_stopped_by_a_signal_counts_killed_apart(tmp_path: Path, tiny: Path):
    """SIGTERM to the driver while its (stand-in) jobs have left one cell KILLED and one FAILED: the one line
    counts them apart, and the status is 143. In a subprocess, as the driver forwards the signal to its children."""
    driver = tmp_path / "driver.py"
    driver.write_text(
        "import os, signal, sys, time\n"
        "from repro import cli\n"
        "from repro.config import compose\n"
        "from repro.grid import sweep\n"
        "from repro.grid.cells import grid_cells\n"
        "from repro.tracking.client import Tracker\n"
        "from tests.test_grid import _cell_run\n"
        "over = sys.argv[2:]\n"
        "cfg = compose('train', ['profile=smoke', *over])\n"
        "cells = grid_cells(cfg, over)\n"
        "tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))\n"
        "def jobs():\n"
        "    _cell_run(tracker, cells[0], 'KILLED')\n"
        "    _cell_run(tracker, cells[1], 'FAILED')\n"
        "    _cell_run(tracker, cells[2], 'FINISHED')\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(60)\n"
        "sweep.grid_job = jobs\n"
        "sys.exit(cli.main(sys.argv[1:]))\n"
    )
    over = [f"dataset.out_dir={tiny}", "tracking.system_metrics=false", "grid.estimate_steps=0"]
    env = {
        **os.environ,
        "REPRO_RUNS_DIR": str(tmp_path / "runs"),
        "PYTHONPATH": str(Path(__file__).parents[1]),
    }
    out = subprocess.run(
        [sys.executable, str(driver), "grid", "profile=smoke", *over],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 143, out.stdout[-2000:] + out.stderr[-2000:]
    assert (
        "[grid] stopped by SIGTERM: 1/4 done, 1 killed (checkpoints kept), 1 failed, 1 left; "
        "run the same command again to resume"
    ) in out.stdout
    assert "Traceback" not in out.stderr
