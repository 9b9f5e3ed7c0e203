"""End-to-end training on a small fake dataset: tracking, best/last checkpoints, hidden states, failure
status, skipping, overfitting, determinism and resume after a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from mlflow.tracking import MlflowClient

from repro.config import compose
from repro.tracking.identity import RUN_KEY_TAG
from repro.training.train import train
from repro.training.weights import load_network
from tests.conftest import tiny_lightning_fit, write_fake_dataset

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_fake_dataset(tmp_path_factory.mktemp("data") / "fake", total=40)


def _cfg(env: pytest.MonkeyPatch, runs: Path, dataset: Path, *overrides: str):
    """The smoke profile on ``dataset`` with the store in ``runs``: ``env`` points REPRO_RUNS_DIR there, read when
    the config's paths resolve (while it trains), and restores it when its test or fixture ends."""
    env.setenv("REPRO_RUNS_DIR", str(runs))
    return compose(
        "train", ["profile=smoke", f"dataset.out_dir={dataset}", "tracking.system_metrics=false", *overrides]
    )


def _client(runs: Path) -> MlflowClient:
    return MlflowClient(f"sqlite:///{runs / 'mlflow.db'}")


def _history(client: MlflowClient, run_id: str, key: str) -> dict[int, float]:
    return {m.step: m.value for m in client.get_metric_history(run_id, key)}


@pytest.fixture(scope="module")
def smoke_runs(tmp_path_factory, dataset):
    runs = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as env:
        results = {
            row: train(_cfg(env, runs, dataset, f"experiment={row}", "trainer.max_epochs=3"))
            for row in ("E3", "V1")
        }
    return runs, results


def test_runs_are_tracked_with_metrics_artifacts_and_tags(smoke_runs, tmp_path):
    runs, results = smoke_runs
    client = _client(runs)
    for row, result in results.items():
        run = client.get_run(result.run_id)
        assert run.info.status == "FINISHED" and run.data.tags["row"] == row
        assert run.data.tags[RUN_KEY_TAG] == result.run_key and run.data.tags["git_sha"]
        assert "pkg.torch" in run.data.tags and run.data.tags["dataset_fingerprint"].startswith(
            ("manifest:", "content:")
        )
        assert sorted(_history(client, result.run_id, "val/final_accuracy")) == [1, 2, 3]
        assert "val/acc_number_1" in run.data.metrics and "best/val/final_accuracy" in run.data.metrics
        arts = {a.path for a in client.list_artifacts(result.run_id, "checkpoints")}
        assert arts == {"checkpoints/best.pt", "checkpoints/last.pt"}
    assert "val/joint_mse_x100" in client.get_run(results["E3"].run_id).data.metrics
    assert "val/joint_mse" not in client.get_run(results["V1"].run_id).data.metrics


def test_every_run_records_its_convergence_diagnostic(smoke_runs):
    runs, results = smoke_runs
    client = _client(runs)
    for result in results.values():
        run = client.get_run(result.run_id)
        # 3 epochs, all validated, tail = the last epoch: too few points to show a plateau
        assert run.data.tags["convergence"] == "still learning", run.data.tags.get("convergence_reason")
        assert run.data.metrics["convergence/converged"] == 0.0
        assert run.data.metrics["convergence/best_epoch"] == run.data.metrics["best/epoch"]


def test_best_values_are_those_of_the_lowest_validation_loss_epoch(smoke_runs):
    runs, results = smoke_runs
    client = _client(runs)
    rid = results["E3"].run_id
    loss = _history(client, rid, "val/loss")
    best_epoch = min(loss, key=loss.get)
    run = client.get_run(rid)
    assert run.data.metrics["best/epoch"] == best_epoch and run.data.tags["best_epoch"] == str(best_epoch)
    acc = _history(client, rid, "val/final_accuracy")
    assert run.data.metrics["best/val/final_accuracy"] == pytest.approx(acc[best_epoch])


def test_exported_best_weights_load_with_weights_only_and_reproduce_the_metric(
    smoke_runs, tmp_path, dataset, monkeypatch
):
    runs, results = smoke_runs
    client = _client(runs)
    rid = results["E3"].run_id
    path = Path(client.download_artifacts(rid, "checkpoints/best.pt", str(tmp_path)))
    net, payload = load_network(path)  # torch.load(weights_only=True) inside
    assert (
        payload["kind"] == "embodied" and payload["epoch"] == client.get_run(rid).data.metrics["best/epoch"]
    )
    from repro.training.train import build_datamodule

    dm = build_datamodule(_cfg(monkeypatch, runs, dataset, "experiment=E3"))
    dm.setup("fit")
    correct = total = 0
    with torch.no_grad():
        for batch in dm.val_dataloader():
            out = net(batch["frames"], batch["frame_index"], batch["joints"])
            correct += int((out.count_logits[:, -1].argmax(-1) == batch["ball_count"]).sum())
            total += len(batch["ball_count"])
    assert correct / total == pytest.approx(client.get_run(rid).data.metrics["best/val/final_accuracy"])


def test_hidden_states_of_both_layers_for_the_whole_validation_set(smoke_runs, tmp_path):
    runs, results = smoke_runs
    client = _client(runs)
    rid = results["E3"].run_id
    names = {a.path for a in client.list_artifacts(rid, "hidden_states")}
    assert {"hidden_states/epoch_001.npz", "hidden_states/epoch_003.npz", "hidden_states/best.npz"} <= names
    h = np.load(client.download_artifacts(rid, "hidden_states/epoch_003.npz", str(tmp_path)))
    n_val = len(h["sample_id"])
    assert h["hidden_layer1"].shape == (n_val, 11, 512) and h["hidden_layer2"].shape == (n_val, 11, 512)
    assert int(h["epoch"]) == 3 and set(h["ball_count"]) <= set(range(1, 11))
    assert (h["sequence_length"] == h["ball_count"] + 1).all()
    assert h["visual_features"].shape == (int(h["sequence_length"].sum()), 256)
    assert (h["visual_ball_count"] == h["ball_count"][h["visual_sequence"]]).all()
    v = np.load(client.download_artifacts(results["V1"].run_id, "hidden_states/epoch_003.npz", str(tmp_path)))
    assert "hidden_layer1" not in v and v["visual_features"].shape == (len(v["sample_id"]), 256)


def test_finished_run_is_skipped_and_not_duplicated(smoke_runs, dataset, monkeypatch):
    runs, results = smoke_runs
    again = train(_cfg(monkeypatch, runs, dataset, "experiment=E3", "trainer.max_epochs=3"))
    assert again.status == "skipped" and again.run_id == results["E3"].run_id
    client = _client(runs)
    exp = client.get_experiment_by_name("repro-smoke")
    assert len(client.search_runs([exp.experiment_id], f"tags.`{RUN_KEY_TAG}` = '{again.run_key}'")) == 1


def test_a_run_that_fails_is_marked_failed(tmp_path, dataset, monkeypatch):
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty_torch_home"))
    with pytest.raises(FileNotFoundError, match="alexnet"):
        train(_cfg(monkeypatch, tmp_path / "runs", dataset, "experiment=E9"))
    client = _client(tmp_path / "runs")
    (run,) = client.search_runs([client.get_experiment_by_name("repro-smoke").experiment_id])
    assert run.info.status == "FAILED" and "alexnet" in run.data.tags["error"].lower()


def test_a_tiny_training_set_is_overfit(tmp_path, dataset, monkeypatch):
    result = train(
        _cfg(
            monkeypatch,
            tmp_path / "runs",
            dataset,
            "experiment=E3",
            "data.train_limit=4",
            "data.batch_size=4",
            "trainer.max_epochs=40",
            "optim.lr=1e-3",
            "tracking.capture_best=false",
            "tracking.capture_last=false",
            "tracking.capture_epochs=[]",
        )
    )
    # The fake joints are random per frame, so only the count part of the loss can be driven to zero.
    loss = _history(_client(tmp_path / "runs"), result.run_id, "train/count_loss")
    acc = _history(_client(tmp_path / "runs"), result.run_id, "train/final_accuracy")
    assert loss[40] < 0.1 * loss[1], loss
    assert acc[40] == 1.0


def _kill_after_epoch(cmd: list[str], env: dict[str, str], runs: Path, epoch: int) -> None:
    """Start training in a subprocess and SIGKILL it once `epoch` epochs are logged and a checkpoint exists."""
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.time() + 300
    while time.time() < deadline:
        for progress in (runs / "checkpoints").glob("*/val_confusion.json"):
            try:
                done = len(json.loads(progress.read_text()))
            except ValueError:  # being written
                continue
            if done >= epoch and (progress.parent / "last.ckpt").is_file():
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                return
        if proc.poll() is not None:
            pytest.fail("training ended before it could be interrupted")
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    pytest.fail("training did not reach the epoch to interrupt at")


@pytest.mark.parametrize("val_every", [1, 2], ids=["validate-every-epoch", "validate-every-2"])
def test_resume_after_kill_gives_the_same_metrics_as_an_uninterrupted_run(
    tmp_path, dataset, val_every, monkeypatch
):
    overrides = [
        "experiment=E6",
        "trainer.max_epochs=4",  # killed after epoch 2, resumed for epochs 3 and 4
        f"trainer.check_val_every_n_epoch={val_every}",
        "tracking.keep_checkpoints=true",
        "data.batch_size=4",
    ]
    straight = train(_cfg(monkeypatch, tmp_path / "a", dataset, *overrides))
    twin = train(_cfg(monkeypatch, tmp_path / "b", dataset, *overrides))  # same seed, same CPU, same metrics
    runs = tmp_path / "c"
    env = {**os.environ, "REPRO_RUNS_DIR": str(runs)}
    cmd = [sys.executable, "-m", "repro.cli", "train", "profile=smoke", f"dataset.out_dir={dataset}",
           "tracking.system_metrics=false", *overrides]  # fmt: skip
    _kill_after_epoch(
        cmd, env, runs, epoch=2 // val_every
    )  # validated epochs: 2 (every epoch) or 1 (epoch 2)
    client = _client(runs)
    (killed,) = client.search_runs([client.get_experiment_by_name("repro-smoke").experiment_id])
    assert killed.info.status == "RUNNING"  # SIGKILL leaves no chance to mark it
    resumed = train(_cfg(monkeypatch, runs, dataset, *overrides))
    assert resumed.status == "finished" and resumed.run_id == killed.info.run_id
    assert client.get_run(resumed.run_id).info.status == "FINISHED"
    for key in ("val/loss", "val/final_accuracy", "train/loss", "val/joint_mse"):
        a = _history(_client(tmp_path / "a"), straight.run_id, key)
        b = _history(_client(tmp_path / "b"), twin.run_id, key)
        c = _history(client, resumed.run_id, key)
        assert (
            sorted(a)
            == sorted(c)
            == (list(range(val_every, 5, val_every)) if key.startswith("val/") else [1, 2, 3, 4])
        )
        assert a == b, key
        assert a == pytest.approx(c, rel=1e-6, abs=1e-9), key


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mlflow_ui_serves_the_runs_on_localhost(smoke_runs):
    import urllib.request

    runs, results = smoke_runs
    port = _free_port()
    env = {**os.environ, "REPRO_RUNS_DIR": str(runs)}
    server = subprocess.Popen(
        [sys.executable, "-m", "repro.cli", "mlflow-ui", f"tracking.ui_port={port}"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    base = f"http://127.0.0.1:{port}/api/2.0/mlflow"
    try:
        deadline = time.time() + 120
        while True:
            try:
                with urllib.request.urlopen(
                    f"{base}/experiments/get-by-name?experiment_name=repro-smoke"
                ) as r:
                    experiment = json.load(r)["experiment"]
                break
            except OSError:
                if time.time() > deadline or server.poll() is not None:
                    pytest.fail("the MLflow UI did not come up")
                time.sleep(0.5)
        request = urllib.request.Request(
            f"{base}/runs/search",
            data=json.dumps({"experiment_ids": [experiment["experiment_id"]]}).encode(),
            headers={"Content-Type": "application/json"},
        )
        with urllib.request.urlopen(request) as r:
            found = {run["info"]["run_id"] for run in json.load(r)["runs"]}
        assert {res.run_id for res in results.values()} <= found
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)


def test_checkpoints_are_written_every_n_epochs_and_at_the_last(tmp_path):
    """`tracking.checkpoint_every_n_epochs`: the checkpoint callback of a run writes `last` (and `best`) at
    the end of every n-th epoch and of the last one, whatever n divides, and the last one holds the last epoch."""
    from repro.training.callbacks import AtomicModelCheckpoint, ValidateLastEpoch

    saved: list[int] = []

    class Recording(AtomicModelCheckpoint):
        def _save_checkpoint(self, trainer, filepath):
            saved.append(trainer.current_epoch + 1)
            super()._save_checkpoint(trainer, filepath)

    ckpt = Recording(
        dirpath=tmp_path, filename="best", monitor="val/loss", mode="min", save_top_k=1, save_last=True,
        save_on_train_epoch_end=True, every_n_epochs=3, auto_insert_metric_name=False,
        enable_version_counter=False,
    )  # fmt: skip
    tiny_lightning_fit([ValidateLastEpoch(), ckpt], max_epochs=7, check_val_every_n_epoch=3)
    assert sorted(set(saved)) == [3, 6, 7]  # not the epochs in between
    assert torch.load(tmp_path / "last.ckpt", weights_only=False)["epoch"] == 6  # 0-based: the 7th, the last
