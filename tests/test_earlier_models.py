"""Rows E0 and V0, the authors' earlier models (repro/models/earlier.py), and the `model.motor_input` option."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf

from repro.models import (
    EarlierCountingOnlyModel,
    EarlierEmbodiedModel,
    EarlierSingleImageClassifier,
    EarlierVisualOnlyModel,
    single_image_losses,
    synthetic_batch,
)
from repro.models.earlier import CrossModalFusion, EarlierCNN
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


# --- the earlier pipeline's ablations, rows E0-count and E0-frames -------------------------------------------------


def frozen(model: torch.nn.Module, train: bool) -> torch.nn.Module:
    """``model`` in train or eval mode with its BatchNorm frozen (train-mode batch statistics would differ anyway)."""
    model.train(train)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.eval()
    return model


@pytest.mark.parametrize("network", [EarlierCountingOnlyModel, EarlierVisualOnlyModel])
def test_the_ablations_give_counts_at_every_step_and_no_joint_prediction(batch, network) -> None:
    torch.manual_seed(0)
    net = network().eval()
    out = net(batch["frames"], batch["frame_index"], batch["joints"])
    B, L = batch["frame_index"].shape
    assert out.count_logits.shape == (B, L, 11) and out.joint_pred is None
    assert len(out.hidden_states) == 1 and out.hidden_states[0].shape == (B, L, 512)
    assert out.visual_features.shape == (batch["frames"].shape[0], 256)
    assert not hasattr(net, "motor_head") and not network.predicts_joints
    # nothing of the network is 7 wide at its output side: no head predicts the joints
    assert all(m.out_features != 7 for m in net.modules() if isinstance(m, torch.nn.Linear))
    with pytest.raises(ValueError, match="1-layer LSTM"):
        network(num_layers=2)


@pytest.mark.parametrize("train", [False, True])
def test_e0_frames_reads_no_joints_at_any_step_in_training_or_evaluation(batch, train) -> None:
    torch.manual_seed(0)
    net = frozen(EarlierVisualOnlyModel(mlp_dropout=0.0), train)
    joints = batch["joints"].clone().requires_grad_(True)
    out = net(batch["frames"], batch["frame_index"], joints)
    out.count_logits.sum().backward()
    assert joints.grad is None  # the joints are not in the graph
    nan = torch.full_like(batch["joints"], float("nan"))  # read anywhere, NaN would reach every later output
    for other in (nan, batch["joints"] + 5.0, None):
        again = net(batch["frames"], batch["frame_index"], other).count_logits
        torch.testing.assert_close(again, out.count_logits)


def test_e0_frames_at_step_t_is_a_function_of_the_frames_up_to_t_alone(batch) -> None:
    """No teacher-forcing schedule and no feedback: training and evaluation give the same outputs (dropout off,
    BatchNorm frozen), and step t is what the first t + 1 frames give, whatever follows them."""
    torch.manual_seed(0)
    net = EarlierVisualOnlyModel(mlp_dropout=0.0)
    assert not hasattr(net, "set_epoch") and not hasattr(net, "teacher_forcing_probability")
    fi = batch["frame_index"]
    with torch.no_grad():
        evaluated = frozen(net, False)(batch["frames"], fi).count_logits
        torch.testing.assert_close(frozen(net, True)(batch["frames"], fi).count_logits, evaluated)
        for t in range(fi.shape[1]):
            head = frozen(net, False)(batch["frames"], fi[:, : t + 1]).count_logits
            torch.testing.assert_close(head, evaluated[:, : t + 1])


@pytest.mark.parametrize("train", [False, True])
def test_e0_count_reads_the_recorded_joints_at_every_step_never_its_predictions(batch, train) -> None:
    """E0 in evaluation reads only joints[:, 0] (closed loop); E0-count reads joints[:, t] at step t in evaluation
    and training alike: changing step s's joints changes the counts from step s on and none before."""
    torch.manual_seed(0)
    net = frozen(EarlierCountingOnlyModel(mlp_dropout=0.0), train)
    fi, joints = batch["frame_index"], batch["joints"]
    with torch.no_grad():
        base = net(batch["frames"], fi, joints).count_logits
        for s in (0, 3, fi.shape[1] - 1):
            changed = joints.clone()
            changed[:, s] += 5.0
            out = net(batch["frames"], fi, changed).count_logits
            torch.testing.assert_close(out[:, :s], base[:, :s])
            assert (out[:, s] - base[:, s]).abs().amax(-1).min() > 0  # every sequence's step s moved


def test_e0_count_has_e0s_modules_less_the_joint_head_and_two_attention_heads() -> None:
    e0, count = EarlierEmbodiedModel(), EarlierCountingOnlyModel()
    keys = {k for k in e0.state_dict() if not k.startswith("motor_head.")}
    assert set(count.state_dict()) == keys
    assert count.fusion.heads == 2 and e0.fusion.heads == 1
    assert EarlierCountingOnlyModel(attention_heads=1).fusion.heads == 1
    with pytest.raises(ValueError, match="attention_heads must divide"):
        EarlierCountingOnlyModel(attention_heads=3)


def test_the_cross_modal_attention_of_two_heads_is_the_earlier_codes() -> None:
    """Against the earlier `MultiModalFusion` (Model_embodiment.py) with 2 heads, written out here."""
    torch.manual_seed(0)
    fusion = CrossModalFusion(256, dropout=0.0, heads=2).eval()
    spatial, global_, motor = torch.randn(3, 64, 256), torch.randn(3, 256), torch.randn(3, 256)
    B, HW, heads, d = 3, 64, 2, 128
    Q = fusion.query(motor.unsqueeze(1)).view(B, 1, heads, d).transpose(1, 2)
    K = fusion.key(spatial).view(B, HW, heads, d).transpose(1, 2)
    V = fusion.value(spatial).view(B, HW, heads, d).transpose(1, 2)
    w = torch.softmax(Q @ K.transpose(-2, -1) / np.sqrt(d), dim=-1)
    attended = fusion.out((w @ V).transpose(1, 2).contiguous().view(B, 1, 256).squeeze(1))
    want = fusion.integration(torch.cat([global_, motor], -1)) + attended
    torch.testing.assert_close(fusion(spatial, global_, motor), want)


def row_module(overrides: list[str]):
    from repro.overrides import compose_checked

    cfg = compose_checked("train", overrides)
    model = OmegaConf.to_container(cfg.model, resolve=True)
    optim = {"_target_": "torch.optim.Adam", "lr": 1e-4}
    return build_module("embodied", model=model, optim=optim, scheduler=None, max_count=10, joint_dim=7)


@pytest.mark.parametrize("name", ["E0-count", "E0-frames"])
def test_a_row_without_a_joint_head_has_no_joint_loss_and_no_joint_mse(batch, name) -> None:
    from repro.experiments import row

    m = row_module([f"experiment={name}", "profile=earlier"]).eval()
    assert m.model_cfg["joint_loss_weight"] == 0 and not row(name).predicts_joints
    with torch.no_grad():
        loss = m.forward_batch(batch, "train")
    metrics = m.metrics["train"].compute()
    assert torch.isfinite(loss) and metrics["loss"] == pytest.approx(metrics["count_loss"])
    assert not {"motor_loss", "joint_mse", "joint_mse_x100"} & set(metrics)
    with pytest.raises(ValueError, match="model.joint_loss_weight: .* has no joint head: must be 0"):
        row_module([f"experiment={name}", "profile=earlier", "model.joint_loss_weight=0.3"])


def test_through_the_module_e0_frames_reads_no_joints_and_e0_count_does(batch) -> None:
    def loss(name: str, joints: torch.Tensor) -> float:
        torch.manual_seed(0)
        m = row_module([f"experiment={name}", "profile=earlier", "model.mlp_dropout=0"]).eval()
        with torch.no_grad():
            return float(m.forward_batch({**batch, "joints": joints}, "train"))

    nan = torch.full_like(batch["joints"], float("nan"))
    assert (
        loss("E0-frames", batch["joints"]) == loss("E0-frames", nan) == loss("E0-frames", batch["joints"] * 3)
    )
    assert loss("E0-count", batch["joints"]) != loss("E0-count", batch["joints"] * 3)


def test_rows_e0_count_and_e0_frames_compose_the_ablations_under_profile_earlier() -> None:
    from repro.config import compose
    from repro.experiments import row, row_label

    for name, target in (("E0-count", "EarlierCountingOnlyModel"), ("E0-frames", "EarlierVisualOnlyModel")):
        cfg = compose("train", [f"experiment={name}", "profile=earlier"])
        assert (
            cfg.row == name
            and cfg.model._target_ == f"repro.models.{target}"
            and cfg.model.kind == "embodied"
        )
        assert cfg.model.num_layers == 1 and cfg.model.joint_loss_weight == 0
        assert list(cfg.data.joint_indices) == list(range(7)) and cfg.data.batch_size == 16  # E0's batches
        assert cfg.scheduler._target_.endswith("ConstantLR") and cfg.trainer.max_epochs == 350
        assert name in cfg.grid.rows and row(name).variant_of == "E0"
        assert "earlier ablation" in row_label(name)
    assert compose("train", ["experiment=E0-count", "profile=earlier"]).model.attention_heads == 2
    assert compose("train", ["experiment=E0-count"]).model.motor_input == "zscore"  # E0's joints


def test_zeroed_joints_on_e0_are_refused_pointing_at_e0_frames(batch) -> None:
    """E0 feeds its own joint predictions back in: `model.zero_inputs` on it is refused, on the command line
    (`compose_checked`) and where the module is built, in one line that names E0-frames."""
    from repro.overrides import OverrideError, compose_checked

    for zero in ("joints", "all"):
        with pytest.raises(OverrideError, match=r"^model.zero_inputs: .*closed loop.*experiment=E0-frames$"):
            compose_checked("train", ["experiment=E0", "profile=earlier", f"model.zero_inputs={zero}"])
        model = {**module_cfg("conf/model/embodied.yaml"), "_target_": "repro.models.EarlierEmbodiedModel",
                 "num_layers": 1, "zero_inputs": zero}  # fmt: skip
        with pytest.raises(ValueError, match="model.zero_inputs: .*experiment=E0-frames"):
            build_module("embodied", model=model, optim={"_target_": "torch.optim.Adam"}, scheduler=None,
                         max_count=10, joint_dim=7)  # fmt: skip
    compose_checked("train", ["experiment=E0", "profile=earlier"])  # E0 itself composes
    compose_checked("train", ["experiment=E0-frames", "model.zero_inputs=joints"])  # reads no joints anyway
    compose_checked("train", ["experiment=E3", "model.zero_inputs=joints"])  # E3-frames' way stays


@pytest.mark.slow
@pytest.mark.parametrize("name", ["E0-count", "E0-frames"])
def test_the_ablation_rows_train_end_to_end_under_profile_earlier(tmp_path, monkeypatch, name) -> None:
    from mlflow.tracking import MlflowClient

    from repro.config import compose
    from repro.training.train import train
    from tests.conftest import write_fake_dataset

    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    data = write_fake_dataset(tmp_path / "fake", total=24)
    cfg = compose("train", [
        "profile=earlier", f"experiment={name}", f"dataset.out_dir={data}", "tracking.system_metrics=false",
        "trainer.max_epochs=2", "tracking.capture_epochs=[1]", "trainer.precision=32-true",
        "trainer.enable_progress_bar=false",
    ])  # fmt: skip
    result = train(cfg)
    client = MlflowClient(f"sqlite:///{runs / 'mlflow.db'}")
    run = client.get_run(result.run_id)
    assert run.info.status == "FINISHED" and run.data.tags.get("row", run.data.params.get("row")) == name
    metrics = run.data.metrics
    assert "val/loss" in metrics and "val/final_accuracy" in metrics
    assert not any("joint_mse" in k or "motor_loss" in k for k in metrics)
