"""CPU speed options: native bf16 read from /proc/cpuinfo, and each option keeps the model's results (the same
output, the same state dict, the same loss curve over the first 100 steps within tolerance)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from repro.config import compose
from repro.tracking import settings
from repro.training import speed
from repro.training.bench import Variant, loss_curve
from tests.conftest import write_fake_dataset

CPUINFO = "processor\t: 0\nmodel name\t: x\nflags\t\t: fpu sse2 avx2 {extra}\n\nprocessor\t: 1\n"


@pytest.mark.parametrize(("extra", "native"), [("amx_bf16 amx_tile", True), ("avx512f avx512_bf16", True),
                                               ("avx512f", False), ("", False)])  # fmt: skip
def test_native_bf16_is_read_from_the_cpu_flags(tmp_path: Path, extra: str, native: bool):
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO.format(extra=extra))
    assert settings.native_bf16(path) is native
    assert settings.precision_for("auto-bf16", "cpu", path) == ("bf16-mixed" if native else "32-true")
    assert settings.precision_for("32-true", "cpu", path) == "32-true"
    assert settings.precision_for("auto-bf16", "gpu", path) == "32-true"
    assert settings.precision_for("auto-bf16", "auto", path) == (
        "bf16-mixed" if native and not torch.cuda.is_available() else "32-true"
    )
    assert not settings.native_bf16(tmp_path / "absent")


def _net():
    from repro.models import EmbodiedCountingModel

    torch.manual_seed(0)
    return EmbodiedCountingModel(num_classes=11, joint_dim=2).eval()


def test_channels_last_and_compile_keep_the_state_dict_and_the_output():
    frames = torch.randint(0, 255, (6, 3, 64, 64), dtype=torch.uint8)
    ref = _net()
    want = ref.visual_encoder(frames)
    for apply in (speed.to_channels_last, speed.compile_encoder):
        net = _net()
        apply(net)
        assert list(net.state_dict()) == list(ref.state_dict())
        torch.testing.assert_close(net.visual_encoder(frames), want, rtol=1e-4, atol=1e-4)


TOLERANCE = 0.05  # max relative difference of the 10-step moving averages of the loss (docs/training.md)


def curve_difference(curve: np.ndarray, reference: np.ndarray) -> float:
    """Max relative difference between the 10-step moving averages of two loss curves."""
    smooth = np.convolve(curve, np.ones(10) / 10, "valid")
    base = np.convolve(reference, np.ones(10) / 10, "valid")
    rel = float((np.abs(smooth - base) / base).max())
    print(f"loss curve vs fp32: max relative difference of the 10-step means {rel:.4f}")
    return rel


@pytest.fixture(scope="module")
def cfg(tmp_path_factory):
    root = tmp_path_factory.mktemp("speed")
    dataset = write_fake_dataset(root / "fake", total=40)
    with pytest.MonkeyPatch.context() as env:  # the module's store, restored after the module
        env.setenv("REPRO_RUNS_DIR", str(root / "runs"))
        yield compose("train", ["profile=smoke", "experiment=E3", f"dataset.out_dir={dataset}",
                                "data.fraction=1.0", "tracking.system_metrics=false"])  # fmt: skip


@pytest.fixture(scope="module")
def fp32_curve(cfg):
    return np.array(loss_curve(cfg, Variant("fp32"), steps=100))


@pytest.mark.slow
def test_channels_last_gives_the_same_loss_curve_over_100_steps(cfg, fp32_curve):
    curve = np.array(loss_curve(cfg, Variant("channels_last", channels_last=True), steps=100))
    assert len(curve) == 100 and fp32_curve[-10:].mean() < fp32_curve[:10].mean()  # it learns
    # a different summation order: the curves agree at first and separate slowly (training amplifies rounding)
    assert np.allclose(curve[:5], fp32_curve[:5], rtol=1e-3)
    assert curve_difference(curve, fp32_curve) < TOLERANCE


@pytest.mark.slow
@pytest.mark.skipif(
    not settings.native_bf16(), reason="bf16 autocast is an option only where the CPU has native bf16"
)
def test_bf16_autocast_keeps_the_loss_curve_within_tolerance_over_100_steps(cfg, fp32_curve):
    curve = np.array(loss_curve(cfg, Variant("bf16", bf16=True), steps=100))
    # bf16 rounds activations to 8 bits of mantissa: the curves separate slowly; the tolerance is on the
    # curve smoothed over 10 steps, relative to the loss (docs/training.md, "Benchmark")
    assert curve_difference(curve, fp32_curve) < TOLERANCE


def test_speed_options_stay_out_of_the_run_key_and_auto_bf16_enters_as_what_runs(monkeypatch):
    from omegaconf import OmegaConf

    from repro.tracking.identity import run_identity, run_key

    cell = ["profile=cpu", "experiment=E3", "data.fraction=0.1", "seed=2048"]

    def key(*extra: str) -> str:
        return run_key(OmegaConf.to_container(compose("train", [*cell, *extra]), resolve=True), "manifest:x")

    assert key("speed.channels_last=true", "speed.compile=true") == key()
    monkeypatch.setattr(settings, "native_bf16", lambda cpuinfo="": True)
    cfg = OmegaConf.to_container(
        compose("train", [*cell, "trainer.precision=auto-bf16", "trainer.accelerator=cpu"]), resolve=True
    )
    assert run_identity(cfg, "manifest:x")["trainer"]["precision"] == "bf16-mixed"
    assert key("trainer.precision=auto-bf16", "trainer.accelerator=cpu") == key(
        "trainer.precision=bf16-mixed", "trainer.accelerator=cpu"
    )
    monkeypatch.setattr(settings, "native_bf16", lambda cpuinfo="": False)
    assert key("trainer.precision=auto-bf16", "trainer.accelerator=cpu") == key("trainer.accelerator=cpu")


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_the_benchmark_runs_the_configured_precision_and_prices_the_checkpoint(cfg, tmp_path):
    import json

    from omegaconf import OmegaConf

    from repro.training import bench
    from repro.training.bench import report, run_benchmark
    from repro.training.build import datamodule_from_config as build_datamodule

    cfg = OmegaConf.merge(
        cfg, {"trainer": {"precision": "auto-bf16"}, "tracking": {"checkpoint_every_n_epochs": 5}}
    )
    result = run_benchmark(
        cfg, repeats=1, n_batches=1, options=False, paired=2, out_path=tmp_path / "bench.json"
    )
    # the package step and its floor in the precision a run of this config trains in; the reference in fp32
    assert result["precision_setting"] == "auto-bf16"
    assert result["precision"] == settings.precision_for("auto-bf16", "cpu")
    dm = build_datamodule(cfg)
    dm.setup("fit")
    ep = result["epoch"]
    assert ep["train_batches"] == len(dm.train_dataloader())
    assert ep["checkpoint_mb"] > 1 and ep["checkpoint_write_s"] > 0  # the model and Adam's state, written
    assert ep["checkpoint_every_n_epochs"] == 5
    assert ep["checkpoint_s_per_epoch"] == pytest.approx(ep["checkpoint_write_s"] / 5)
    text = report(result)
    assert "every 5 epoch(s)" in text and result["precision"] in text
    # the paired floors: each option against fp32 on one batch, the fp32-vs-fp32 control among them
    paired = result["paired_floor"]
    assert "fp32 (control)" in paired and "channels_last" in paired
    assert ("bf16 autocast" in paired) is settings.native_bf16()
    assert all(r["pairs"] == 2 and r["q1"] <= r["median"] <= r["q3"] for r in paired.values())
    assert "in pairs on one batch" in text and "fp32 (control)" in text
    # the bound: 2.5x the reference-style step, judged on the measured speed-up
    assert result["speedup_bound"] == bench.SPEEDUP_BOUND == 2.5
    assert bench.meets_speedup_bound(result) is (result["speedup"] >= 2.5)
    for speedup, held in ((2.49, False), (2.5, True), (3.1, True)):
        judged = {**result, "speedup": speedup}
        assert bench.meets_speedup_bound(judged) is held
        assert ("BELOW the bound" in report(judged)) is not held and "must stay >= 2.5x" in report(judged)
    assert json.loads((tmp_path / "bench.json").read_text())["speedup"] == pytest.approx(result["speedup"])


def test_the_bench_and_the_run_build_the_same_trainer_from_the_config(monkeypatch):
    """`repro.training.build.trainer_from_config` is the one Trainer builder: the bench's Trainer takes the run
    config's arguments (here a changed clipping norm and validation interval), with only its own few overrides."""
    from repro.training import bench
    from repro.training.build import trainer_from_config

    cfg = compose(
        "train", ["profile=smoke", "trainer.gradient_clip_val=0.5", "trainer.check_val_every_n_epoch=3"]
    )
    run, timed = trainer_from_config(cfg), bench._trainer(cfg, "32-true")
    for trainer in (run, timed):
        assert trainer.gradient_clip_val == 0.5 and trainer.max_epochs in (cfg.trainer.max_epochs, 1)
        assert trainer.check_val_every_n_epoch == 3
    assert run.max_epochs == cfg.trainer.max_epochs and timed.max_epochs == 1 and timed.limit_val_batches == 0
    monkeypatch.setattr(settings, "native_bf16", lambda cpuinfo="": True)
    auto = compose("train", ["profile=smoke", "trainer.precision=auto-bf16", "trainer.accelerator=cpu"])
    assert trainer_from_config(auto).precision == "bf16-mixed"  # our one value, resolved in the builder
