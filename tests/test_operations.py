"""Operating the package as a user does: stopping and resuming a grid with each signal, the console, the
wall-time estimate, the launcher's own parallelism, the last epoch always validated, `repro grid --cfg`."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from repro.experiments import row_order
from repro.tracking.client import open_store
from tests.conftest import write_fake_dataset

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_fake_dataset(tmp_path_factory.mktemp("ops") / "tiny", total=40)


def _grid_cmd(dataset: Path, *extra: str) -> list[str]:
    # long enough (200 epochs) that nothing finishes before the signal; no wall-time estimate (it trains the
    # slowest cell first; test_wall_time_estimate_times_the_slowest_cell times it)
    return [sys.executable, "-m", "repro.cli", "grid", "profile=smoke", f"dataset.out_dir={dataset}",
            "grid.rows=[E3]", "trainer.max_epochs=200", "tracking.system_metrics=false", "grid.estimate_steps=0",
            *extra]  # fmt: skip


def _runs(runs_dir: Path) -> list:
    if not (runs_dir / "mlflow.db").exists():
        return []
    client = open_store(f"sqlite:///{runs_dir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("repro-smoke")
    return client.search_runs([exp.experiment_id]) if exp else []


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _start(cmd: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(
        cmd, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True, cwd=REPO
    )


def _wait_for_checkpoints(runs_dir: Path, proc: subprocess.Popen, n: int, log: Path, timeout_s: float = 300):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if len(list((runs_dir / "checkpoints").glob("*/last.ckpt"))) >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the grid ended before it could be interrupted:\n{log.read_text()[-3000:]}")
        time.sleep(0.5)
    pytest.fail("no checkpoint written in time")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("sig", "target"),
    [("SIGINT", "group"), ("SIGTERM", "group"), ("SIGTERM", "driver"), ("SIGKILL", "driver")],
)
def test_stopped_grid_marks_runs_killed_leaves_no_workers_and_resumes(
    tmp_path: Path, tiny_data: Path, sig: str, target: str
):
    runs_dir = tmp_path / "runs"
    env = {**os.environ, "REPRO_RUNS_DIR": str(runs_dir)}
    log = tmp_path / "grid.log"
    proc = _start(_grid_cmd(tiny_data), env, log)
    _wait_for_checkpoints(runs_dir, proc, 2, log)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    signum = getattr(signal, sig)
    if target == "group":
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    proc.wait(timeout=180)
    deadline = time.time() + 60
    while time.time() < deadline and any(_alive(p) for p in workers):
        time.sleep(0.5)
    out = log.read_text()
    assert not [p for p in workers if _alive(p)], f"workers left running after {sig} to the {target}:\n{out}"
    if sig != "SIGKILL":  # the driver itself handled the signal: one line, no traceback, the shell's status
        assert proc.returncode == 128 + signum, out
        assert f"[grid] stopped by {sig}" in out and "Traceback" not in out, out
        assert "2 killed (checkpoints kept), 0 failed" in out, out
    runs = _runs(runs_dir)
    assert len(runs) == 2 and {r.info.status for r in runs} == {"KILLED"}, out
    assert not list((runs_dir / "checkpoints").glob("*.lock"))  # lock files removed
    assert len(list((runs_dir / "checkpoints").glob("*/last.ckpt"))) == 2  # checkpoints kept
    if sig == "SIGTERM" and target == "group":
        # the same command again resumes both runs into the same MLflow runs (stopped again once they have)
        log2 = tmp_path / "again.log"
        again = _start(_grid_cmd(tiny_data), env, log2)
        deadline = time.time() + 300
        while time.time() < deadline and log2.read_text().count("[train] resuming") < 2:
            assert again.poll() is None, log2.read_text()
            time.sleep(0.5)
        os.killpg(again.pid, signal.SIGTERM)
        again.wait(timeout=180)
        assert {r.info.run_id for r in _runs(runs_dir)} == {r.info.run_id for r in runs}
        assert log2.read_text().count("[train] resuming") == 2


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_last_epoch_is_validated_and_captured_and_library_lines_go_to_the_run_log(
    tmp_path, tiny_data, capfd, monkeypatch
):
    """3 epochs validated every 2: Lightning alone validates epoch 2 only; the last epoch (3) is validated too
    and captured (the epoch of last.pt). Lightning's tip and warnings and MLflow's INFO lines are in the run's
    log artifact, not on the console, where the [train] lines stay."""
    from mlflow.tracking import MlflowClient

    from repro.config import compose
    from repro.training.train import train

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    cfg = compose(
        "train",
        [
            "profile=smoke",
            f"dataset.out_dir={tiny_data}",
            "experiment=V1",
            "trainer.max_epochs=3",
            "trainer.check_val_every_n_epoch=2",
            "tracking.capture_epochs=[]",
            "tracking.system_metrics=true",
            "tracking.system_metrics_interval_s=1",
        ],  # fmt: skip
    )
    result = train(cfg)
    console = capfd.readouterr()
    client = MlflowClient(str(cfg.tracking.uri))
    steps = sorted(m.step for m in client.get_metric_history(result.run_id, "val/loss"))
    assert steps == [2, 3]
    captured = {a.path for a in client.list_artifacts(result.run_id, "hidden_states")}
    assert "hidden_states/epoch_003.npz" in captured
    assert "[train] V1-100pct-s2048 finished" in console.out
    noise = ("litlogger", "LeafSpec", "could not find the monitored key", "INFO mlflow", "GPU available")
    assert not [n for n in noise if n in console.out + console.err], console.out + console.err
    log = Path(client.download_artifacts(result.run_id, "logs/train.log", str(tmp_path / "dl"))).read_text()
    assert "litlogger" in log and "GPU available" in log and "mlflow.system_metrics" in log


def test_route_to_file_keeps_errors_on_the_console_and_restores_logging(tmp_path, capfd):
    import logging
    import warnings

    from repro.training.runlog import route_to_file

    mlflow_logger = logging.getLogger("mlflow")
    before = (list(mlflow_logger.handlers), mlflow_logger.propagate)
    with route_to_file(tmp_path / "x.log") as path:
        logging.getLogger("mlflow.store").info("store created")
        logging.getLogger("lightning.pytorch.callbacks").error("checkpoint broken")
        warnings.warn("a deprecation", DeprecationWarning, stacklevel=1)
    err = capfd.readouterr().err
    text = path.read_text()
    assert "store created" in text and "a deprecation" in text and "checkpoint broken" in text
    assert "checkpoint broken" in err and "store created" not in err and "a deprecation" not in err
    assert (list(mlflow_logger.handlers), mlflow_logger.propagate) == before


def test_slurm_array_parallelism_stays_the_launchers(monkeypatch):
    """The paper profile sets grid.parallel=1 (local processes); SLURM keeps array_parallelism from
    conf/hydra/launcher/slurm.yaml unless `parallel=N` is given for the grid."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from repro.config import conf_dir
    from repro.grid.launch import launcher_overrides

    def composed(*overrides: str):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
            return hydra_compose("train", ["profile=paper", *overrides], return_hydra_config=True)

    cfg = composed(*launcher_overrides("slurm", 1, parallel_given=False))
    assert cfg.grid.parallel == 1
    assert (
        cfg.hydra.launcher._target_.endswith("SlurmLauncher") and cfg.hydra.launcher.array_parallelism == 32
    )
    assert (
        composed(*launcher_overrides("slurm", 4, parallel_given=True)).hydra.launcher.array_parallelism == 4
    )
    assert composed(*launcher_overrides("local", 2, parallel_given=False)).hydra.launcher.n_jobs == 2
    GlobalHydra.instance().clear()


def test_grid_cfg_prints_the_composed_config_and_runs_nothing(tmp_path, capsys, monkeypatch):
    from repro.cli import main

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    assert main(["grid", "profile=smoke", "seed=7", "--cfg"]) == 0
    out = capsys.readouterr().out
    assert "profile_name: smoke" in out and "seed: 7" in out and "rows:" in out
    assert not (tmp_path / "runs" / "mlflow.db").exists()


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_wall_time_estimate_times_the_slowest_cell(tmp_path, tiny_data, monkeypatch):
    from repro.config import compose
    from repro.grid.cells import grid_cells
    from repro.grid.estimate import WallTimeEstimate, estimate_wall_time, slowest_cell

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    over = [f"dataset.out_dir={tiny_data}", "grid.fractions=[0.1,0.5]", "trainer.max_epochs=7",
            "trainer.check_val_every_n_epoch=3"]  # fmt: skip
    cells = grid_cells(compose("train", ["profile=smoke", *over]), over)
    slowest = slowest_cell(cells)
    assert (slowest.row, slowest.fraction) == ("E3", 0.5)  # the embodied row at the largest fraction
    est = estimate_wall_time(slowest, steps=2)
    assert est.train_step_s > 0 and est.val_pass_s > 0 and est.epoch_overhead_s > 0  # checkpoints cost time
    assert est.epochs == 7 and est.val_epochs == 3  # validated at epochs 3, 6 and the last one, 7
    assert est.checkpoint_epochs == 3  # checkpointed with validation (tracking.checkpoint_every_n_epochs)
    assert est.run_s == pytest.approx(
        7 * est.train_batches * est.train_step_s + 3 * est.epoch_overhead_s + 3 * est.val_pass_s
    )
    fake = WallTimeEstimate(slowest, 5, 0.5, 0.2, 0.0, 6, 180, 36)
    assert fake.run_s == pytest.approx(180 * 6 * 0.5 + 36 * 0.2)
    assert fake.total_s(runs=5, parallel=2) == pytest.approx(3 * fake.run_s)
    assert "9.1 min per run" in fake.line(5, 2) and "2 at a time: about 27.4 min" in fake.line(5, 2)
    with_overhead = WallTimeEstimate(slowest, 5, 0.5, 0.2, 0.25, 6, 180, 36)
    assert with_overhead.run_s == pytest.approx(fake.run_s + 180 * 0.25)
    every_5th = WallTimeEstimate(slowest, 5, 0.5, 0.2, 0.5, 6, 180, 36, checkpoint_epochs=36)
    assert every_5th.run_s == pytest.approx(fake.run_s + 36 * 0.5)
    assert "0.5 s (checkpoints) x 36 checkpointed epochs" in every_5th.line(5, 2)
    assert not list(Path(est.cell.cfg.tracking.checkpoint_dir).parent.glob(".estimate-*"))  # nothing left


def _chromium() -> str | None:
    import shutil

    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


@pytest.mark.slow
def test_mlflow_ui_runs_page_lists_the_runs_in_a_real_browser(tmp_path, tiny_data, monkeypatch):
    """`repro mlflow-ui` prints the experiment's runs page; headless Chromium renders it and the run names are in
    the DOM. The screenshot is kept in runs/test-artifacts/ (or $REPRO_TEST_ARTIFACTS)."""
    import socket

    from repro.config import compose
    from repro.training.train import train

    browser = _chromium()
    if browser is None:
        pytest.skip("Chromium not found (Debian: apt-get install -y chromium; .ci/run installs it)")
    runs_dir = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs_dir))
    cfg = compose(
        "train",
        [
            "profile=smoke",
            f"dataset.out_dir={tiny_data}",
            "experiment=V1",
            "trainer.max_epochs=1",
            "tracking.system_metrics=false",
        ],  # fmt: skip
    )
    run_name = f"V1-100pct-s{cfg.seed}"
    assert train(cfg).status == "finished"
    # an embodied run's joint error beside it, constructed (V1 has no joints; a column shows only a logged metric)
    from repro.tracking.client import Tracker

    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    e3 = tracker.create_run(
        "e3-constructed", "E3-constructed", {"row": "E3", "fraction": "1.0", "seed": "1"}, {}
    )
    tracker.log_metrics(
        e3,
        {"best/val/final_accuracy": 0.5, "best/val/true_final_accuracy": 0.6, "best/val/joint_mse_x100": 1.5},
        step=1,
    )
    tracker.terminate(e3, "FINISHED")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "ui.log"
    server = _start(
        [sys.executable, "-m", "repro.cli", "mlflow-ui", "profile=smoke", f"tracking.ui_port={port}"],
        {**os.environ, "REPRO_RUNS_DIR": str(runs_dir)},
        log,
    )
    try:
        deadline = time.time() + 180
        url = None
        while time.time() < deadline:
            assert server.poll() is None, log.read_text()
            text = log.read_text()
            if url is None and "[mlflow-ui] http://" in text:
                url = text.split("[mlflow-ui] ", 1)[1].split()[0]
            if url:
                try:
                    with socket.create_connection(("127.0.0.1", port), timeout=1):
                        break
                except OSError:
                    pass
            time.sleep(0.5)
        else:
            pytest.fail(f"the MLflow UI did not come up:\n{log.read_text()}")
        assert f"127.0.0.1:{port}/#/experiments/" in url and "/runs" in url
        headless = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                    "--window-size=1600,900", "--virtual-time-budget=20000"]  # fmt: skip
        dom = subprocess.run(
            [*headless, "--dump-dom", url], capture_output=True, text=True, timeout=180
        ).stdout
        assert run_name in dom, dom[-2000:]
        # the shared view of `repro.cli.runs_view_state`: the model-training side of the UI, its runs table with
        # Table 1's metric columns shown and sorted by accuracy; a metric it does not select is not a column
        assert "viewing a shared view" in dom and "share key" not in dom, dom[-2000:]
        assert "Model registry" in dom and "Judges" not in dom  # the model-training sidebar, not GenAI's
        assert "best/val/true_final_accuracy" in dom and "best/val/joint_mse_x100" in dom
        assert "train/loss" not in dom  # logged by the trained run, not selected
        artifacts = Path(os.environ.get("REPRO_TEST_ARTIFACTS", REPO / "runs" / "test-artifacts"))
        artifacts.mkdir(parents=True, exist_ok=True)
        shot = artifacts / "mlflow_ui_runs_page.png"
        subprocess.run([*headless, f"--screenshot={shot}", url], capture_output=True, timeout=180)
        assert shot.is_file() and shot.stat().st_size > 10_000
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=60)


# --- the process utilities (repro.process) ---------------------------------------------------------
def test_signal_interrupt_raises_once_records_the_signal_and_restores_the_handlers():
    from repro.process import SignalInterrupt

    before = signal.getsignal(signal.SIGTERM)
    seen = []
    with pytest.raises(KeyboardInterrupt, match="SIGTERM"):
        with SignalInterrupt(on_signal=lambda s, first: seen.append((s, first))) as stop:
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(5)
            finally:  # the clean-up after the first signal is not interrupted by a second one
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.1)
    assert stop.signum == signal.SIGTERM and stop.exit_code == 143
    assert seen == [(signal.SIGTERM, True), (signal.SIGINT, False)]
    assert signal.getsignal(signal.SIGTERM) is before
    with SignalInterrupt(interrupt=lambda: False) as idle:  # recorded, not raised (an idle grid job)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.1)
    assert idle.signum == signal.SIGINT


def test_watch_parent_stops_a_worker_whose_parent_was_killed(tmp_path):
    """A parent starts a worker that watches it, and is killed with SIGKILL: the worker's `on_gone` runs."""
    marker = tmp_path / "gone"
    worker = (
        "import os, sys, time\n"
        "from pathlib import Path\n"
        "from repro.process import watch_parent\n"
        f"watch_parent(lambda: (Path({str(marker)!r}).write_text('x'), os._exit(3)), every_s=0.1)\n"
        "print(os.getpid(), flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = (
        "import subprocess, sys, time\n"
        f"subprocess.Popen([sys.executable, '-c', {worker!r}])\n"
        "time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True, cwd=REPO)
    pid = int(proc.stdout.readline())
    proc.kill()
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and _alive(pid):
        time.sleep(0.1)
    assert marker.read_text() == "x" and not _alive(pid)


# --- bad overrides: one line naming the key -----------------------------------------------------------
@pytest.mark.parametrize(
    ("command", "line"),
    [
        (["train", "optim.lr=-1"], "repro: error: optim.lr: must be a positive number, not -1"),
        (["grid", "optim.lr=-1", "grid.estimate_steps=0"], "repro: error: optim.lr: must be a positive number, not -1"),
        (["train", "data.fraction=0.3"], "repro: error: data.fraction: 0.3 has no split; choose one of [0.1, 0.5, 1.0]"),
        (["train", "nokey=1"], "repro: error: nokey: no such setting (prefix it with + to add a new key)"),
        (["train", "seed=[1"], "repro: error: seed=[1: not a valid override (no viable alternative at input '[1')"),
        (["train", "experiment=E99"], "repro: error: experiment=E99: no such option; choose one of "
         + ", ".join(sorted(row_order()))),  # every row of the catalogue, as Hydra sorts them
        (["table", "table.selection=bogus"], "repro: error: table.selection: unknown selection 'bogus'; choose one "
         "of best, last, late, max"),
        (["table", "table.reading=final"], "repro: error: table.reading: unknown reading 'final'; choose one of "
         "last_real, padded_final, all_steps"),
        (["grid", "launcher=x"], "repro: error: launcher: 'x' is not a launcher; choose one of local, slurm, "
         "submitit_local"),
        # E0 reads its own joint predictions back in: zeroed joints would not make it frames only (E0-frames does)
        (["train", "experiment=E0", "model.zero_inputs=joints"], "repro: error: model.zero_inputs: "
         "EarlierEmbodiedModel feeds its own joint predictions back in (closed loop), so zeroed joints do not make "
         "it frames only; the frames-only model is experiment=E0-frames"),
        # the default model (embodied) has the key, V1's single-image model has not: the grid says so
        (["grid", "model.hidden_size=64"], "repro: error: model.hidden_size: not a setting of row V1 "
         "(experiment=V1), whose model is single_image; the grid applies each override to every row: leave the "
         "row out (grid.rows=[...]) or train it alone (repro train experiment=V1 ...)"),
    ],
)  # fmt: skip
def test_bad_override_is_one_line_naming_the_key_and_exit_status_2(
    tmp_path, monkeypatch, capsys, command, line
):
    from repro.cli import main

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    assert main([command[0], "profile=smoke", *command[1:]]) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [line]
    assert "Traceback" not in captured.out + captured.err
    assert not list((tmp_path / "runs").glob("checkpoints/*"))  # nothing was trained


def test_bad_override_in_a_subprocess_prints_no_traceback(tmp_path):
    env = {**os.environ, "REPRO_RUNS_DIR": str(tmp_path / "runs")}
    out = subprocess.run(
        [sys.executable, "-m", "repro.cli", "train", "profile=smoke", "model.hidden_size=-1"],
        env=env, capture_output=True, text=True, timeout=300, cwd=REPO,
    )  # fmt: skip
    assert out.returncode == 2 and out.stderr.strip().splitlines() == [
        "repro: error: model.hidden_size: must be a positive integer, not -1"
    ], out.stderr


# --- progress bars ------------------------------------------------------------------------------------
def test_progress_bars_write_a_few_lines_when_not_on_a_terminal(capsys):
    from repro.progress import lightning_progress_bar, progress_bar

    assert not lightning_progress_bar(True)  # pytest's captured stderr is not a terminal
    items = list(progress_bar(range(1000), desc="cache 64px", unit="frame"))
    bar = progress_bar(total=7, desc="simulate", unit="seq")
    for _ in range(7):
        bar.update()
    bar.close()
    assert items == list(range(1000))
    err = capsys.readouterr().err
    assert "\r" not in err
    lines = err.splitlines()
    cache = [x for x in lines if x.startswith("cache 64px: ")]
    assert len(cache) == 10  # every 10 %, then the last line
    assert cache[0].startswith("cache 64px: 100/1000 frame (10 %)")
    assert cache[-1].startswith("cache 64px: done, 1000/1000 frame (100 %)")
    simulate = [x for x in lines if x.startswith("simulate: ")]
    assert len(simulate) == 7 and simulate[-1].startswith("simulate: done, 7/7 seq")
    assert list(progress_bar(range(3), desc="quiet", disable=True)) == [0, 1, 2]
    assert "quiet" not in capsys.readouterr().err
