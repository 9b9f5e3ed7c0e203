"""Rows E0 and V0, the authors' earlier models (repro/models/earlier.py), and the `model.motor_input` option."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from repro.models import (
    EarlierEmbodiedModel,
    EarlierSingleImageClassifier,
    single_image_losses,
    synthetic_batch,
)
from repro.models.earlier import EarlierCNN
from repro.tracking.identity import run_key
from repro.training.modules import build_module

ROOT = Path(__file__).resolve().parents[1]
BALL_COUNTS = [1, 4, 10, 2]


@pytest.fixture
def batch() -> dict[str, torch.Tensor]:
    b = synthetic_batch(BALL_COUNTS, image_size=64, seed=3)
    b["joints"] = torch.randn(len(BALL_COUNTS), b["frame_index"].shape[1], 7)
    return b


@pytest.mark.parametrize(("size", "side"), [(64, 8), (128, 16), (224, 28)])
def test_the_earlier_cnn_keeps_a_map_of_an_eighth_of_the_frame(size: int, side: int) -> None:
    out = EarlierCNN()(torch.zeros(2, 3, size, size, dtype=torch.uint8))
    assert out.shape == (2, 256, side, side)


def test_e0_gives_counts_and_next_joints_at_every_step_from_one_lstm_layer(batch) -> None:
    torch.manual_seed(0)
    out = EarlierEmbodiedModel().eval()(batch["frames"], batch["frame_index"], batch["joints"])
    B, L = batch["frame_index"].shape
    assert out.count_logits.shape == (B, L, 11) and out.joint_pred.shape == (B, L, 7)
    assert len(out.hidden_states) == 1 and out.hidden_states[0].shape == (B, L, 512)
    assert out.visual_features.shape == (batch["frames"].shape[0], 256)


def test_e0_runs_closed_loop_in_eval_and_teacher_forced_early_in_training(batch) -> None:
    torch.manual_seed(0)
    model = EarlierEmbodiedModel(mlp_dropout=0.0)
    later = batch["joints"].clone()
    later[:, 1:] += 5.0  # change every joint input after the first step
    model.eval()
    with torch.no_grad():
        a = model(batch["frames"], batch["frame_index"], batch["joints"]).count_logits
        b = model(batch["frames"], batch["frame_index"], later).count_logits
    torch.testing.assert_close(a, b)  # closed loop: only joints[:, 0] is read
    model.train()
    for m in model.modules():  # BatchNorm in train mode would differ anyway: compare with it frozen
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()
    model.set_epoch(0)  # teacher forcing with probability 1
    with torch.no_grad():
        c = model(batch["frames"], batch["frame_index"], batch["joints"]).count_logits
        d = model(batch["frames"], batch["frame_index"], later).count_logits
    torch.testing.assert_close(c[:, 0], d[:, 0])
    assert not torch.allclose(c[:, 1:], d[:, 1:])


@pytest.mark.parametrize(("epoch", "probability"), [(0, 1.0), (30, 0.7), (50, 0.5), (200, 0.5)])
def test_the_teacher_forcing_probability_decays_to_a_half(epoch: int, probability: float) -> None:
    model = EarlierEmbodiedModel().train()
    model.set_epoch(epoch)
    assert model.teacher_forcing_probability() == pytest.approx(probability)
    assert model.eval().teacher_forcing_probability() == 0.0


def test_e0_refuses_what_it_does_not_have() -> None:
    with pytest.raises(ValueError, match="1-layer LSTM"):
        EarlierEmbodiedModel(num_layers=2)
    with pytest.raises(ValueError, match="no modality_gate"):
        EarlierEmbodiedModel(modality_gate=True)


def test_v0_scores_every_real_frame_once_and_weighs_frames_equally(batch) -> None:
    torch.manual_seed(0)
    net = EarlierSingleImageClassifier().eval()
    logits = net(batch["frames"])
    assert logits.shape == (batch["frames"].shape[0], 11)
    res = single_image_losses(logits, batch, frames_mode="all_real")
    labels = torch.repeat_interleave(batch["ball_count"], batch["sequence_length"])
    torch.testing.assert_close(res["distinct_loss"].mean(), F.cross_entropy(logits, labels))
    assert res["real_steps"].sum(1).tolist() == batch["sequence_length"].tolist()


def module_cfg(path: str, **overrides) -> dict:
    return {**OmegaConf.to_container(OmegaConf.load(ROOT / path)), **overrides}


def embodied_module(motor_input: str):
    model = module_cfg("conf/model/embodied.yaml", motor_input=motor_input)
    optim = {"_target_": "torch.optim.Adam", "lr": 1e-4}
    return build_module("embodied", model=model, optim=optim, scheduler=None, max_count=10, joint_dim=2)


def test_motor_input_zscore_and_change_use_the_fitted_statistics(batch) -> None:
    joints = torch.tensor([[[1.0, 2.0], [3.0, 2.0], [3.0, 6.0]]])
    z = embodied_module("zscore")
    z.motor_shift.copy_(torch.tensor([1.0, 2.0]))
    z.motor_scale.copy_(torch.tensor([2.0, 4.0]))
    torch.testing.assert_close(z.motor_features(joints), torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]]))
    c = embodied_module("change")
    c.motor_scale.copy_(torch.tensor([2.0, 4.0]))
    torch.testing.assert_close(c.motor_features(joints), torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]]))
    raw = embodied_module("raw")
    assert raw.motor_features(joints) is joints
    assert "motor_scale" in z.state_dict()  # kept in every checkpoint, so a resumed run reads the same


def test_an_unknown_motor_input_is_refused_naming_the_key() -> None:
    with pytest.raises(
        ValueError, match="model.motor_input: must be one of raw, zscore, change, not 'angles'"
    ):
        embodied_module("angles")


def test_the_joint_statistics_are_the_training_splits(fake_dataset: Path, tmp_path: Path) -> None:
    from repro.data.datamodule import CountingDataModule

    dm = CountingDataModule.with_defaults(
        root=fake_dataset / "ball_data_collection", cache_dir=tmp_path / "cache", image_size=64,
        joint_indices=(0, 5), fraction=1.0,
    )  # fmt: skip
    stats = dm.joint_statistics()
    cache, rows = dm.train_set.cache, dm.train_set.rows
    every = np.concatenate([cache.joints[cache.offsets[r] : cache.offsets[r + 1]][:, [0, 5]] for r in rows])
    np.testing.assert_allclose(stats["mean"], every.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats["std"], every.std(0), rtol=1e-6)
    assert stats["change_std"].shape == (2,)


def test_motor_input_at_its_default_keeps_the_run_key_and_another_value_changes_it() -> None:
    cfg = {"row": "E3", "seed": 2048, "data": {"fraction": 0.1}, "dataset": {"max_count": 10}}
    model = module_cfg("conf/model/embodied.yaml")
    before = {k: v for k, v in model.items() if k != "motor_input"}  # a config from before the option
    key = run_key({**cfg, "model": before}, "fp")
    assert run_key({**cfg, "model": model}, "fp") == key
    assert run_key({**cfg, "model": {**model, "motor_input": "zscore"}}, "fp") != key


def test_rows_e0_and_v0_compose_the_earlier_models_under_profile_earlier() -> None:
    from repro.config import compose

    e0 = compose("train", ["experiment=E0", "profile=earlier"])
    assert e0.model._target_ == "repro.models.EarlierEmbodiedModel" and e0.model.motor_input == "zscore"
    assert list(e0.data.joint_indices) == list(range(7)) and e0.data.batch_size == 16
    assert e0.scheduler._target_.endswith("ConstantLR") and e0.trainer.max_epochs == 350
    assert e0.trainer.check_val_every_n_epoch == 1
    v0 = compose("train", ["experiment=V0", "profile=earlier"])
    assert (
        v0.model._target_ == "repro.models.EarlierSingleImageClassifier"
        and v0.model.frames_mode == "all_real"
    )


def test_zero_inputs_give_a_frames_only_and_a_clock_only_model(batch) -> None:
    def fit_batch(zero_inputs: str, b: dict) -> torch.Tensor:
        torch.manual_seed(0)
        model = module_cfg(
            "conf/model/embodied.yaml", zero_inputs=zero_inputs, mlp_dropout=0.0, lstm_dropout=0.0
        )
        optim = {"_target_": "torch.optim.Adam", "lr": 1e-4}
        m = build_module(
            "embodied", model=model, optim=optim, scheduler=None, max_count=10, joint_dim=2
        ).eval()
        with torch.no_grad():
            m.forward_batch(b, "train")
        return m.metrics["train"].compute()["loss"]

    b = synthetic_batch(BALL_COUNTS, image_size=64, seed=3)
    other_joints = {**b, "joints": b["joints"] + 1.0}
    other_frames = {**b, "frames": 255 - b["frames"]}
    assert fit_batch("joints", b) == fit_batch("joints", other_joints)  # the joints are not read
    assert fit_batch("joints", b) != fit_batch("joints", other_frames)  # the frames are
    assert fit_batch("all", b) == fit_batch("all", other_frames) == fit_batch("all", other_joints)
    assert fit_batch("none", b) != fit_batch("none", other_joints)
    with pytest.raises(ValueError, match="model.zero_inputs: must be one of none, joints, all"):
        fit_batch("frames", b)


def test_the_clock_only_model_encodes_one_frame_and_learns_as_if_it_encoded_all() -> None:
    """zero_inputs=all encodes one constant frame per batch and shares its feature: the loss and every gradient
    are those of encoding each zero frame on its own (the encoder has no dropout and no batch statistics)."""
    b = synthetic_batch(BALL_COUNTS, image_size=64, seed=3)
    model = module_cfg("conf/model/embodied.yaml", zero_inputs="all", mlp_dropout=0.0, lstm_dropout=0.0)
    optim = {"_target_": "torch.optim.Adam", "lr": 1e-4}
    torch.manual_seed(0)
    m = build_module("embodied", model=model, optim=optim, scheduler=None, max_count=10, joint_dim=2).double()
    b["joints"] = b["joints"].double()  # float64: the two sums of the shared gradient agree to rounding
    calls: list[int] = []
    m.net.visual_encoder.register_forward_hook(lambda _m, args, _o: calls.append(args[0].shape[0]))
    m.forward_batch(b, "train").backward()
    assert calls == [1]  # one frame encoded, not the batch's F distinct frames
    shared = {n: p.grad.clone() for n, p in m.net.named_parameters() if p.grad is not None}
    m.zero_grad()
    m.metrics["train"].reset()
    b = {**b, "frames": torch.zeros_like(b["frames"]), "joints": torch.zeros_like(b["joints"])}
    out = m.net(b["frames"], b["frame_index"], b["joints"])  # every (zero) frame encoded
    from repro.models import embodied_losses

    loss = embodied_losses(
        out,
        b,
        joint_loss_weight=float(model["joint_loss_weight"]),
        count_loss_steps=model["count_loss_steps"],
    )["loss"].mean()
    loss.backward()
    assert b["frames"].shape[0] > 1
    for name, p in m.net.named_parameters():
        if name in shared:
            torch.testing.assert_close(shared[name], p.grad, rtol=1e-7, atol=1e-10)
