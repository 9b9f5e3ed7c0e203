"""The embodied model without its visual stream (`visual_stream=false`, joints only; beyond the paper)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
import pytest
import torch
from omegaconf import OmegaConf
from torch import Tensor

from repro.models import (
    EmbodiedCountingModel,
    embodied_gradcam,
    embodied_losses,
    padded_images,
    reference_embodied_forward,
    synthetic_batch,
)
from repro.tracking.identity import run_key
from repro.training.modules import build_module, build_network
from repro.training.weights import export_from_checkpoint, load_network

ROOT = Path(__file__).resolve().parents[1]
BALL_COUNTS = [1, 4, 10, 2]


@pytest.fixture
def batch() -> dict[str, Tensor]:
    return synthetic_batch(BALL_COUNTS, image_size=64, seed=3)


def joints_only(**kwargs: Any) -> EmbodiedCountingModel:
    torch.manual_seed(0)
    return EmbodiedCountingModel(visual_stream=False, **kwargs).eval()


def model_cfg(**overrides: Any) -> dict[str, Any]:
    """conf/model/embodied.yaml with ``overrides``: what a run's `model:` section holds."""
    cfg = OmegaConf.to_container(OmegaConf.load(ROOT / "conf/model/embodied.yaml"))
    return {**cfg, **overrides}


def test_the_default_config_builds_the_visual_stream() -> None:
    assert model_cfg()["visual_stream"] is True
    assert build_network(model_cfg(), 11, 2).visual_stream


def test_forward_gives_counts_and_joint_predictions_without_a_visual_encoder(batch) -> None:
    model = joints_only()
    out = model(batch["frames"], batch["frame_index"], batch["joints"])
    b, steps = batch["frame_index"].shape
    assert out.count_logits.shape == (b, steps, 11)
    assert out.joint_pred.shape == (b, steps, 2)
    assert [h.shape for h in out.hidden_states] == [(b, steps, 512)] * 2
    assert out.visual_features.shape == (0, 256)
    assert out.gate_weights is None
    assert model.visual_encoder is None
    assert not any(name.startswith("visual_encoder") for name in model.state_dict())
    assert model.lstm.layers[0].input_size == 256  # the motor features alone
    full = EmbodiedCountingModel()
    visual_params = sum(p.numel() for p in full.visual_encoder.parameters())
    lstm_input_params = 4 * 512 * 256  # weight_ih of the bottom layer on the visual half
    assert sum(p.numel() for p in model.parameters()) == (
        sum(p.numel() for p in full.parameters()) - visual_params - lstm_input_params
    )


def test_the_output_ignores_the_frames_and_follows_the_joints(batch) -> None:
    model = joints_only()
    with torch.no_grad():
        out = model(batch["frames"], batch["frame_index"], batch["joints"])
        other_frames = model(255 - batch["frames"], batch["frame_index"], batch["joints"])
        other_joints = model(batch["frames"], batch["frame_index"], batch["joints"] + 0.5)
    torch.testing.assert_close(other_frames.count_logits, out.count_logits, rtol=0, atol=0)
    torch.testing.assert_close(other_frames.joint_pred, out.joint_pred, rtol=0, atol=0)
    assert not torch.allclose(other_joints.count_logits, out.count_logits)
    assert not torch.allclose(other_joints.joint_pred, out.joint_pred)


def test_distinct_frame_path_equals_the_padded_reference_path(batch) -> None:
    model = joints_only(lstm_dropout=0.0, mlp_dropout=0.0).train()
    fast = model(batch["frames"], batch["frame_index"], batch["joints"])
    naive = reference_embodied_forward(model, padded_images(batch), batch["joints"])
    torch.testing.assert_close(fast.count_logits, naive.count_logits, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(fast.joint_pred, naive.joint_pred, atol=1e-5, rtol=1e-5)
    assert naive.visual_features.shape == (0, 256)


def test_a_gradient_reaches_every_parameter(batch) -> None:
    model = joints_only().train()
    out = model(batch["frames"], batch["frame_index"], batch["joints"])
    embodied_losses(out, batch, joint_loss_weight=0.3, count_loss_steps="all")["loss"].mean().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())


def test_features_given_to_a_joints_only_model_are_refused(batch) -> None:
    with pytest.raises(ValueError, match="visual_stream=false"):
        joints_only().forward_features(torch.zeros(3, 256), batch["frame_index"], batch["joints"])


@pytest.mark.parametrize(
    ("build", "match"),
    [
        (lambda: EmbodiedCountingModel(visual_stream=False, modality_gate=True), "modality_gate=true"),
        (
            lambda: build_module(
                "embodied", model=model_cfg(visual_stream=False, pretrained=True), optim=OPTIM, **SIZES
            ),
            "pretrained=true",
        ),
    ],
    ids=["gate", "pretrained"],
)
def test_options_that_need_the_visual_stream_are_refused_in_one_line(build, match) -> None:
    with pytest.raises(ValueError, match=match) as err:
        build()
    assert "visual_stream=false" in str(err.value) and "\n" not in str(err.value)


def test_gradcam_is_refused_in_one_line(batch) -> None:
    images = padded_images(batch)[0]
    with pytest.raises(ValueError, match="Grad-CAM needs the visual stream") as err:
        embodied_gradcam(joints_only(), images, batch["joints"][0])
    assert "visual_stream=false" in str(err.value) and "\n" not in str(err.value)


# --------------------------------------------------------------------------------- through Lightning

OPTIM = {"_target_": "torch.optim.Adam", "lr": 1e-3, "weight_decay": 1e-5}
SIZES = {"scheduler": None, "max_count": 10, "joint_dim": 2}  # a constant rate; counts 0..10; joints 1 and 6


from repro.training.bench import _Batches  # noqa: E402 - pre-collated batches, one per item


def _fit(visual_stream: bool, tmp_path: Path, **model: Any) -> tuple[Any, L.Trainer]:
    batches = []
    for seed in range(2):
        b = synthetic_batch(BALL_COUNTS, image_size=64, seed=seed)
        b["sample_id"] = [f"s{seed}-{i}" for i in range(len(BALL_COUNTS))]
        batches.append(b)
    loader = torch.utils.data.DataLoader(_Batches(batches), batch_size=None, shuffle=False)
    L.seed_everything(0, verbose=False)
    module = build_module(
        "embodied", model=model_cfg(visual_stream=visual_stream, **model), optim=OPTIM, **SIZES
    )
    trainer = L.Trainer(
        max_epochs=1, accelerator="cpu", devices=1, logger=False, enable_checkpointing=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
        default_root_dir=tmp_path,
    )  # fmt: skip
    trainer.fit(module, train_dataloaders=loader, val_dataloaders=loader)
    return module, trainer


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_a_training_step_logs_the_same_metrics_and_captures_no_frame(tmp_path) -> None:
    joints, trainer = _fit(False, tmp_path / "joints")
    full, _ = _fit(True, tmp_path / "full")
    assert joints.epoch_metrics.keys() == full.epoch_metrics.keys()
    assert all(torch.isfinite(torch.tensor(v)) for v in joints.epoch_metrics.values())
    capture = joints.capture
    assert capture.keys() == full.capture.keys()
    assert sum(len(x) for x in capture["final_pred"]) == 2 * len(BALL_COUNTS)
    for name in ("visual_features", "visual_ball_count", "visual_step", "visual_sequence"):
        assert sum(len(x) for x in capture[name]) == 0, name
    assert sum(len(x) for x in full.capture["visual_features"]) > 0

    # the exported weights rebuild the joints-only network (its config says visual_stream=false)
    ckpt = tmp_path / "last.ckpt"
    trainer.save_checkpoint(ckpt)
    export_from_checkpoint(ckpt, tmp_path / "last.pt", "embodied")
    net, _ = load_network(tmp_path / "last.pt")
    assert not net.visual_stream
    b = synthetic_batch(BALL_COUNTS, image_size=64, seed=5)
    with torch.no_grad():
        expected = joints.net.eval()(b["frames"], b["frame_index"], b["joints"]).count_logits
        torch.testing.assert_close(net(b["frames"], b["frame_index"], b["joints"]).count_logits, expected)


def test_the_option_at_its_default_keeps_the_run_key_and_off_changes_it() -> None:
    cfg = {"row": "E3", "seed": 2048, "data": {"fraction": 0.1}, "dataset": {"max_count": 10}}
    before = {k: v for k, v in model_cfg().items() if k != "visual_stream"}  # a config from before the option
    key = run_key({**cfg, "model": before}, "fp")
    assert run_key({**cfg, "model": model_cfg()}, "fp") == key
    assert run_key({**cfg, "model": model_cfg(visual_stream=False)}, "fp") != key


def test_the_benchmark_is_refused_in_one_line() -> None:
    from repro.training.bench import run_benchmark

    cfg = OmegaConf.create({"model": model_cfg(visual_stream=False)})
    with pytest.raises(ValueError, match="model.visual_stream=false"):
        run_benchmark(cfg)


def test_the_encoder_speed_options_leave_a_joints_only_model_as_it_is(batch) -> None:
    from repro.training.speed import apply_options

    model = joints_only()
    before = model(batch["frames"], batch["frame_index"], batch["joints"]).count_logits
    assert apply_options(model, {"channels_last": True, "compile": True}) is model
    after = model(batch["frames"], batch["frame_index"], batch["joints"]).count_logits
    torch.testing.assert_close(after, before, rtol=0, atol=0)


@pytest.mark.slow
def test_a_joints_only_run_trains_end_to_end_with_its_own_key(tmp_path, monkeypatch) -> None:
    """`repro train experiment=E3 model.visual_stream=false` on a small fake dataset: finished, the option logged,
    a capture without visual features, and best weights that rebuild the joints-only network."""
    import numpy as np
    from mlflow.tracking import MlflowClient

    from repro.config import compose
    from repro.tracking.identity import RUN_KEY_TAG
    from repro.training.train import train
    from tests.conftest import write_fake_dataset

    dataset = write_fake_dataset(tmp_path / "fake", total=40)
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    base = ["profile=smoke", f"dataset.out_dir={dataset}", "tracking.system_metrics=false", "experiment=E3"]
    result = train(compose("train", [*base, "model.visual_stream=false", "trainer.max_epochs=2"]))
    client = MlflowClient(f"sqlite:///{tmp_path / 'runs' / 'mlflow.db'}")
    run = client.get_run(result.run_id)
    assert run.info.status == "FINISHED" and run.data.params["model.visual_stream"] == "False"
    assert run.data.tags[RUN_KEY_TAG] == result.run_key
    h = np.load(client.download_artifacts(result.run_id, "hidden_states/best.npz", str(tmp_path)))
    assert h["visual_features"].shape == (0, 256) and len(h["visual_step"]) == 0
    assert h["hidden_layer1"].shape == (len(h["sample_id"]), 11, 512)
    net, _ = load_network(client.download_artifacts(result.run_id, "checkpoints/best.pt", str(tmp_path)))
    assert not net.visual_stream


def test_the_encoder_pca_of_a_joints_only_capture_is_refused_in_one_line() -> None:
    import numpy as np

    from repro.analysis.captures import visual_pca

    capture = {
        "visual_features": np.zeros((0, 256), np.float16),
        "visual_ball_count": np.zeros(0, np.int64),
        "visual_step": np.zeros(0, np.int64),
        "visual_sequence": np.zeros(0, np.int64),
        "sequence_length": np.array([2, 5]),
    }
    with pytest.raises(ValueError, match="model.visual_stream=false"):
        visual_pca(capture)


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_the_gates_weights_are_logged_per_stream_over_the_real_steps(tmp_path) -> None:
    """With the modality gate on, each epoch logs each stream's mean gate weight over the real (unpadded)
    steps; they sum to 1, and they are the mean of what the network's gate put out on those steps."""
    from repro.training.modules import gate_means

    b = synthetic_batch(BALL_COUNTS, image_size=64, seed=0)
    torch.manual_seed(0)
    net = EmbodiedCountingModel(modality_gate=True).eval()
    with torch.no_grad():
        w = net(b["frames"], b["frame_index"], b["joints"]).gate_weights
    means = gate_means(w, b["sequence_length"])
    for i, n in enumerate(b["sequence_length"].tolist()):
        torch.testing.assert_close(means["gate_visual"][i], w[i, :n, 0].mean())
    torch.testing.assert_close(means["gate_visual"] + means["gate_motor"], torch.ones(len(BALL_COUNTS)))
    assert gate_means(None, b["sequence_length"]) == {}

    m = _fit(True, tmp_path / "gate", modality_gate=True)[0].epoch_metrics
    assert 0.0 < m["val/gate_visual"] < 1.0
    assert m["val/gate_visual"] + m["val/gate_motor"] == pytest.approx(1.0)
    assert "val/gate_visual" not in _fit(True, tmp_path / "nogate")[0].epoch_metrics
