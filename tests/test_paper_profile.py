"""The paper profile's path before a GPU is lent: its shapes (224 px, batch 32, the full AlexNet) trained on the
CPU through `repro train`'s code path, the grid's job layout for one device, and the SLURM requests that come
from the wall-time estimate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from repro.config import compose
from repro.experiments import paper_rows
from repro.grid.cells import Cell
from repro.grid.estimate import WallTimeEstimate, slowest_cell
from repro.grid.launch import job_layout, slurm_requests, sweep_argv
from tests.conftest import write_fake_dataset

# 44 sequences: 32 in the full training split (exactly one batch of the paper's 32), 13 for validation
PAPER_BATCH_TOTAL = 44


@pytest.fixture(scope="module")
def batch32_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_fake_dataset(tmp_path_factory.mktemp("paper") / "fake", total=PAPER_BATCH_TOTAL)


def _paper_cfg(env: pytest.MonkeyPatch, runs: Path, dataset: Path, row: str) -> Any:
    env.setenv("REPRO_RUNS_DIR", str(runs))  # read when the config's paths resolve: while it trains
    return compose(
        "train",
        [
            "profile=paper",
            f"experiment={row}",
            f"dataset.out_dir={dataset}",
            "data.fraction=1.0",  # the full split: 32 sequences, one batch of 32
            "trainer.accelerator=cpu",  # the one difference from a GPU run
            "trainer.max_epochs=1",
            "+trainer.limit_train_batches=1",  # one training step of batch 32 at 224 px is the point
            "+trainer.limit_val_batches=1",
            "tracking.system_metrics=false",
        ],
    )


@pytest.mark.slow
def test_paper_shapes_train_on_the_cpu_through_the_train_path(tmp_path, batch32_data, monkeypatch):
    """E3 and V1 at the paper's 224 px, batch 32 and full AlexNet, one step each through `repro.training.train`
    (the builders of `repro.training.build`, the Trainer of conf/trainer, MLflow tracking): the batches that
    reach the network have the paper's shapes, the loss is finite, the weights move, the run is FINISHED."""
    import repro.training.train as train_mod
    from repro.models.encoders import _expected_feature_shapes

    seen: dict[str, list[dict[str, Any]]] = {}
    built: dict[str, Any] = {}

    def recording_module(cfg):
        module = real_builder(cfg)
        row = str(cfg.row)
        built[row] = (module, {k: v.detach().clone() for k, v in module.state_dict().items()})
        forward_batch = module.forward_batch

        def forward_and_record(batch, stage):
            loss = forward_batch(batch, stage)
            record = {k: tuple(v.shape) for k, v in batch.items() if torch.is_tensor(v)}
            seen.setdefault(row, []).append({**record, "stage": stage, "loss": float(loss.detach())})
            return loss

        module.forward_batch = forward_and_record
        module.net.visual_encoder.register_forward_pre_hook(
            lambda _m, args: seen.setdefault(f"{row}/encoder", []).append(tuple(args[0].shape))
        )
        return module

    real_builder = train_mod.module_from_config
    monkeypatch.setattr(train_mod, "module_from_config", recording_module)
    runs = tmp_path / "runs"
    results = {row: train_mod.train(_paper_cfg(monkeypatch, runs, batch32_data, row)) for row in ("E3", "V1")}

    client = MlflowClient(f"sqlite:///{runs / 'mlflow.db'}")
    for row, result in results.items():
        assert result.status == "finished"
        run = client.get_run(result.run_id)
        assert run.info.status == "FINISHED" and run.data.tags["row"] == row
        assert run.data.params["data.image_size"] == "224" and run.data.params["data.batch_size"] == "32"
        assert run.data.params["trainer.accelerator"] == "cpu"
        (train_batch,) = [b for b in seen[row] if b["stage"] == "train"]  # one step
        frames = train_batch["frames"]
        # 32 sequences padded to 11 steps; their distinct frames at 224 px
        assert train_batch["frame_index"] == (32, 11) and train_batch["labels"] == (32, 11)
        assert train_batch["sequence_length"] == (32,) and frames[1:] == (3, 224, 224)
        assert all(torch.isfinite(torch.tensor(b["loss"])) for b in seen[row])
        module, before = built[row]
        encoder = module.net.visual_encoder.features.state_dict()
        assert {k: v.shape for k, v in encoder.items()} == _expected_feature_shapes()  # the whole AlexNet
        after = module.state_dict()
        assert any(not torch.equal(before[k], after[k]) for k in before)  # one optimiser step changed them
        assert any(not torch.equal(before[f"net.visual_encoder.features.{k}"], v) for k, v in encoder.items())
    # E3 encodes every distinct frame of the batch; V1 only the 32 final frames (the paper's single image)
    e3_train = next(b for b in seen["E3"] if b["stage"] == "train")
    assert seen["E3/encoder"][0] == e3_train["frames"] and e3_train["frames"][0] > 32
    assert seen["V1/encoder"][0] == (32, 3, 224, 224)
    assert seen["E3"][0]["joints"] == (32, 11, 2)


def test_one_gpu_grid_runs_one_job_at_a_time_on_its_device():
    """`repro grid profile=paper` on one GPU: 144 cells, the local launcher, one job at a time, one device each,
    torch's default threads. Without grid.parallel the one-device rule gives the same layout."""
    cfg = compose("train", ["profile=paper"])
    layout = job_layout(
        cfg, "local", cuda_devices=1, cores=16
    )  # trainer.accelerator=auto, as the profile has it
    assert (layout.launcher, layout.parallel, layout.accelerator, layout.devices_per_job) == (
        "local",
        1,
        "gpu",
        1,
    )
    assert layout.threads_per_job is None
    assert layout.line() == "launcher local, 1 at a time, each job on 1 GPU with torch's default threads"
    argv = sweep_argv(cfg, layout, [])
    assert "hydra/launcher=local" in argv and "hydra.launcher.n_jobs=1" in argv
    axes = {a.split("=")[0]: a.split("=")[1].split(",") for a in argv if a.split("=")[0] in ("experiment", "data.fraction", "seed")}  # fmt: skip
    assert axes["experiment"] == list(paper_rows()) and len(axes["experiment"]) == 16
    assert axes["data.fraction"] == ["0.1", "0.5", "1.0"] and axes["seed"] == ["2048", "4096", "8192"]
    assert len(axes["experiment"]) * len(axes["data.fraction"]) * len(axes["seed"]) == 144

    unset = compose("train", ["profile=paper", "grid.parallel=null", "trainer.accelerator=gpu"])
    assert job_layout(unset, "local", cuda_devices=1, cores=16).parallel == 1  # one per device, not per core
    on_cpu = compose("train", ["profile=paper", "grid.parallel=null", "grid.threads_per_job=2"])
    cpu_layout = job_layout(on_cpu, "local", cuda_devices=0, cores=16)
    assert (cpu_layout.parallel, cpu_layout.accelerator, cpu_layout.threads_per_job) == (8, "cpu", 2)
    slurm = job_layout(cfg, "slurm", cuda_devices=0, cores=4)
    assert "array_parallelism of the launcher config" in slurm.line()
    assert "hydra.launcher.array_parallelism=1" not in sweep_argv(cfg, slurm, [])


def _estimate(run_s_per_step: float, peak_host_mb: float | None, row: str = "E6") -> WallTimeEstimate:
    cell = Cell(row, 1.0, 2048, "key")
    # 250 epochs x 4 steps x run_s_per_step, no validation or checkpoints
    return WallTimeEstimate(cell, 5, run_s_per_step, 0.0, 0.0, 4, 250, 0, 0, peak_host_mb, "cuda")


def test_slurm_requests_come_from_the_estimate():
    est = _estimate(1.2, 6000.0)  # 1200 s = 20 min per run, 5.9 GB peak
    req = slurm_requests(est)
    assert req.timeout_min == 1.5 * 20 + 10 and req.mem_gb == 9  # ceil(1.5 x 5.86)
    assert req.line() == (
        "[grid] SLURM requests per job: timeout_min=40 (1.5 x 20.0 min of E6-100pct-s2048, the slowest cell, "
        "+ 10 min), mem_gb=9 (1.5 x 5.9 GB peak host memory, at least 4); estimated on this machine's cuda"
    )
    assert req.overrides() == ["hydra.launcher.timeout_min=40", "hydra.launcher.mem_gb=9"]
    # the user's own request wins, and the line says which value stands
    mine = ["hydra.launcher.timeout_min=600", "hydra.launcher.partition=gpu"]
    assert req.overrides(mine) == ["hydra.launcher.mem_gb=9"]
    assert "timeout_min=600 (the command line's; the estimate's: 40), mem_gb=9 (1.5 x" in req.line(mine)
    # a longer run asks for more; a small one never below the floor; no memory measured: the config's stands
    assert slurm_requests(_estimate(12.0, 6000.0)).timeout_min == 1.5 * 200 + 10
    assert slurm_requests(_estimate(1.2, 500.0)).mem_gb == 4
    unmeasured = slurm_requests(_estimate(1.2, None))
    assert unmeasured.mem_gb is None and unmeasured.overrides() == ["hydra.launcher.timeout_min=40"]
    assert "mem_gb of conf/hydra/launcher/slurm.yaml (not measured)" in unmeasured.line()


def test_slurm_requests_reach_the_launcher_config():
    """The requests, as `repro grid` passes them, compose into the submitit launcher's config; a request the
    user gives on the command line stands instead of the estimate's."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from repro.config import conf_dir

    cfg = compose("train", ["profile=paper"])
    requests = slurm_requests(_estimate(1.2, 6000.0))
    layout = job_layout(cfg, "slurm", cuda_devices=0)

    def launcher(rest: list[str]):
        argv = sweep_argv(cfg, layout, rest, requests.overrides(rest))
        GlobalHydra.instance().clear()
        try:
            with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
                over = ["profile=paper", *(a for a in argv if a.startswith("hydra"))]
                return hydra_compose("train", over, return_hydra_config=True).hydra.launcher
        finally:
            GlobalHydra.instance().clear()

    estimated = launcher([])
    assert estimated._target_.endswith("SlurmLauncher") and (estimated.timeout_min, estimated.mem_gb) == (
        40,
        9,
    )
    mine = launcher(["hydra.launcher.timeout_min=600", "hydra.launcher.partition=gpu"])
    assert (mine.timeout_min, mine.mem_gb, mine.partition) == (600, 9, "gpu")


def test_grid_takes_hydra_launcher_settings_on_its_command_line(tmp_path, monkeypatch, capsys):
    """`repro grid ... launcher=slurm hydra.launcher.timeout_min=600` composes: the run config is composed
    without Hydra's own settings, which go to the sweep."""
    from repro.grid.sweep import run_grid

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    over = [
        "profile=paper",
        "launcher=slurm",
        "hydra.launcher.timeout_min=600",
        "hydra.launcher.partition=gpu",
    ]
    assert run_grid([*over, "--cfg"]) == 0
    assert "profile_name: paper" in capsys.readouterr().out


def test_slowest_cell_is_a_random_init_row_that_costs_the_same():
    """The paper grid's slowest cells are embodied rows at 100 %; the estimate times one without pretraining (the
    same network and step), so it needs no ImageNet weights on the driver's machine."""
    cells = [
        Cell(row, fraction, 2048, row, compose("train", [f"experiment={row}", f"data.fraction={fraction}"]))
        for row, fraction in (("E9", 1.0), ("E3", 1.0), ("E12", 1.0), ("V1", 1.0), ("E6", 0.5))
    ]
    chosen = slowest_cell(cells)
    assert (chosen.row, chosen.fraction) == ("E3", 1.0)
    assert not OmegaConf.select(chosen.cfg, "model.pretrained")
