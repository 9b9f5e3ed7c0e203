"""Models, losses and the equality of the distinct-frame path with the padded reference path."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.models import alexnet

from repro.models import (
    EmbodiedCountingModel,
    PretrainedWeightsInvalid,
    PretrainedWeightsMissing,
    SequencePoolingClassifier,
    SingleImageClassifier,
    StackedLSTM,
    VisualEncoder,
    default_weights_path,
    embodied_losses,
    load_imagenet_weights,
    padded_images,
    reference_embodied_forward,
    reference_sequence_pooling_forward,
    reference_single_image_frame_losses,
    sequence_pooling_losses,
    single_image_losses,
    synthetic_batch,
)

SIZE_PX = 64  # AlexNet features need >= 63 px
BALL_COUNTS = [1, 4, 10, 2]


@pytest.fixture(scope="module")
def batch() -> dict[str, Tensor]:
    return synthetic_batch(BALL_COUNTS, image_size=SIZE_PX, seed=3)


def n_params(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def grads_of(model: nn.Module, loss_fn: Callable[[], Tensor]) -> tuple[Tensor, dict[str, Tensor]]:
    model.zero_grad(set_to_none=True)
    loss = loss_fn()
    loss.backward()
    grads = {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}
    return loss.detach(), grads


def assert_same_loss_and_grads(
    model: nn.Module, fast: Callable[[], Tensor], naive: Callable[[], Tensor]
) -> None:
    loss_fast, grads_fast = grads_of(model, fast)
    loss_naive, grads_naive = grads_of(model, naive)
    torch.testing.assert_close(loss_fast, loss_naive, atol=1e-5, rtol=1e-5)
    assert grads_fast.keys() == grads_naive.keys()
    assert len(grads_fast) == len(list(model.parameters()))  # every parameter gets a gradient
    for name in grads_fast:
        scale = grads_naive[name].abs().max().clamp_min(1e-12)
        torch.testing.assert_close(
            grads_fast[name], grads_naive[name], atol=1e-5 * float(scale), rtol=1e-4, msg=name
        )


# ----------------------------------------------------------------------------------------------- sizes


def test_parameter_counts_match_official() -> None:
    """docs/official_code.md §3-§4: counts computed from the official layer sizes."""
    model = EmbodiedCountingModel(modality_gate=True)
    assert n_params(model.visual_encoder) == 2_469_696
    assert n_params(model.motor_encoder) == 132_352
    assert n_params(model.lstm) == 4_202_496
    assert n_params(model.count_head) == 165_643
    assert n_params(model.motor_head) == 197_634
    assert n_params(model.gate) == 131_842
    assert n_params(model) == 7_299_663
    assert n_params(EmbodiedCountingModel()) == 7_167_821
    assert n_params(SingleImageClassifier()) == 2_504_011
    for pooling in ("mean", "max", "last"):
        assert n_params(SequencePoolingClassifier(pooling=pooling)) == 2_504_011


def test_normalisation_buffers_are_not_checkpoint_state() -> None:
    keys = VisualEncoder().state_dict().keys()
    assert not any(k in ("mean", "std") for k in keys)
    assert all(k.startswith("features.") for k in keys)


def test_feature_dim_is_fixed_by_alexnet() -> None:
    with pytest.raises(ValueError, match="256"):
        EmbodiedCountingModel(feature_dim=128)


# ----------------------------------------------------------------------------------------------- encoder


def test_encoder_uint8_and_float_inputs_agree(batch: dict[str, Tensor]) -> None:
    encoder = VisualEncoder().eval()
    frames = batch["frames"][:3]
    with torch.no_grad():
        a = encoder(frames)
        b = encoder(frames.float() / 255.0)
    assert a.shape == (3, 256)
    torch.testing.assert_close(a, b)
    with pytest.raises(TypeError):
        encoder(frames.long())


def _random_alexnet_state(seed: int) -> dict[str, Tensor]:
    torch.manual_seed(seed)
    return alexnet(weights=None).state_dict()


def test_pretrained_from_torch_hub_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path))
    path = default_weights_path()
    assert path == tmp_path / "hub" / "checkpoints" / "alexnet-owt-7be5be79.pth"
    path.parent.mkdir(parents=True)
    state = _random_alexnet_state(11)  # full AlexNet: features.* and classifier.*
    torch.save(state, path)
    encoder = VisualEncoder().load_imagenet_weights()
    for key, value in encoder.features.state_dict().items():
        torch.testing.assert_close(value, state[f"features.{key}"])


@pytest.mark.parametrize("prefixed", [True, False])
def test_pretrained_from_explicit_features_only_file(tmp_path: Path, prefixed: bool) -> None:
    features = alexnet(weights=None).features.state_dict()
    state = {(f"features.{k}" if prefixed else k): v for k, v in features.items()}
    path = tmp_path / "my_alexnet.pt"
    torch.save(state, path)
    model = load_imagenet_weights(EmbodiedCountingModel(), str(path))
    for key, value in model.visual_encoder.features.state_dict().items():
        torch.testing.assert_close(value, features[key])


def test_pretrained_missing_file_says_where_to_put_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))
    with pytest.raises(PretrainedWeightsMissing) as info:
        load_imagenet_weights(SingleImageClassifier())
    message = str(info.value)
    assert str(tmp_path / "torch_home" / "hub" / "checkpoints" / "alexnet-owt-7be5be79.pth") in message
    assert "weights_path" in message
    assert isinstance(info.value, FileNotFoundError)
    missing = tmp_path / "nowhere.pth"
    with pytest.raises(PretrainedWeightsMissing, match=str(missing)):
        VisualEncoder().load_imagenet_weights(missing)


def test_pretrained_wrong_shapes_or_keys_name_the_file(tmp_path: Path) -> None:
    state = alexnet(weights=None).state_dict()
    state["features.3.weight"] = torch.zeros(10, 64, 5, 5)
    path = tmp_path / "bad.pth"
    torch.save(state, path)
    with pytest.raises(PretrainedWeightsInvalid, match=r"bad\.pth.*features\.3\.weight|3\.weight"):
        VisualEncoder().load_imagenet_weights(path)
    torch.save({"foo": torch.zeros(1)}, path)
    with pytest.raises(PretrainedWeightsInvalid, match="bad.pth"):
        VisualEncoder().load_imagenet_weights(path)
    path.write_bytes(b"not a checkpoint")
    with pytest.raises(PretrainedWeightsInvalid, match="bad.pth"):
        VisualEncoder().load_imagenet_weights(path)


# ----------------------------------------------------------------------------------------------- embodied


@pytest.mark.parametrize("gate", [False, True])
def test_embodied_output_shapes(batch: dict[str, Tensor], gate: bool) -> None:
    model = EmbodiedCountingModel(modality_gate=gate).eval()
    with torch.no_grad():
        out = model(batch["frames"], batch["frame_index"], batch["joints"])
    b, steps = batch["frame_index"].shape
    assert out.count_logits.shape == (b, steps, 11)
    assert out.joint_pred.shape == (b, steps, 2)
    assert [h.shape for h in out.hidden_states] == [(b, steps, 512)] * 2
    assert out.visual_features.shape == (batch["frames"].shape[0], 256)
    if gate:
        assert out.gate_weights is not None and out.gate_weights.shape == (b, steps, 2)
        torch.testing.assert_close(out.gate_weights.sum(-1), torch.ones(b, steps))
    else:
        assert out.gate_weights is None


@pytest.mark.parametrize("mode", ["eval", "train"])
def test_stacked_lstm_equals_multilayer_lstm(mode: str) -> None:
    """The stack of single-layer LSTMs with Dropout between them is nn.LSTM(num_layers=2, dropout=p); on CPU
    even the dropout masks agree for the same RNG state."""
    torch.manual_seed(0)
    official = nn.LSTM(12, 16, num_layers=2, batch_first=True, dropout=0.3)
    stacked = StackedLSTM(12, 16, num_layers=2, dropout=0.3)
    stacked.load_from_lstm(official)
    official.train(mode == "train")
    stacked.train(mode == "train")
    x = torch.randn(3, 11, 12)
    torch.manual_seed(5)
    expected, (h_n, _) = official(x)
    torch.manual_seed(5)
    hidden = stacked(x)
    torch.testing.assert_close(hidden[-1], expected)
    for layer in range(2):  # final hidden state of each layer
        torch.testing.assert_close(hidden[layer][:, -1], h_n[layer])


def test_dropout_is_where_the_options_say(batch: dict[str, Tensor]) -> None:
    model = EmbodiedCountingModel(lstm_dropout=0.3, mlp_dropout=0.1)
    assert model.lstm.dropout.p == 0.3
    drops = [
        m.p for name, m in model.named_modules() if isinstance(m, nn.Dropout) and not name.startswith("lstm")
    ]
    assert drops == [0.1] * 4  # motor encoder x2, count head, motor head
    args = (batch["frames"], batch["frame_index"], batch["joints"])
    model.train()
    with torch.no_grad():
        a, b = model(*args).count_logits, model(*args).count_logits
    assert not torch.allclose(a, b)
    model.eval()
    with torch.no_grad():
        torch.testing.assert_close(model(*args).count_logits, model(*args).count_logits)


@pytest.mark.parametrize(
    ("mode", "gate", "count_loss_steps"),
    [("eval", False, "all"), ("eval", True, "final"), ("train", False, "all"), ("train", True, "all")],
)
def test_embodied_distinct_frames_equal_padded_reference(
    batch: dict[str, Tensor], mode: str, gate: bool, count_loss_steps: str
) -> None:
    """Same loss and gradients as the official computation (encoder on B*L padded frames, per-step LSTM loop).
    Train mode uses dropout 0 (dropout consumes the RNG in a different order on the two paths); dropout
    itself is tested above."""
    torch.manual_seed(1)
    dropout = {} if mode == "eval" else {"lstm_dropout": 0.0, "mlp_dropout": 0.0}
    model = EmbodiedCountingModel(modality_gate=gate, **dropout).train(mode == "train")
    images = padded_images(batch)

    def fast() -> Tensor:
        out = model(batch["frames"], batch["frame_index"], batch["joints"])
        return embodied_losses(out, batch, count_loss_steps=count_loss_steps)["loss"].mean()

    def naive() -> Tensor:
        out = reference_embodied_forward(model, images, batch["joints"])
        return embodied_losses(out, batch, count_loss_steps=count_loss_steps)["loss"].mean()

    assert_same_loss_and_grads(model, fast, naive)
    with torch.no_grad():
        a = model(batch["frames"], batch["frame_index"], batch["joints"])
        b = reference_embodied_forward(model, images, batch["joints"])
    for x, y in zip(a.hidden_states, b.hidden_states, strict=True):
        torch.testing.assert_close(x, y, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        a.visual_features[batch["frame_index"]], b.visual_features.view(*x.shape[:2], -1)
    )
    if gate:
        torch.testing.assert_close(a.gate_weights, b.gate_weights)


def test_embodied_losses_match_official_formulas(batch: dict[str, Tensor]) -> None:
    torch.manual_seed(2)
    out = EmbodiedCountingModel().eval()(batch["frames"], batch["frame_index"], batch["joints"])
    losses = embodied_losses(out, batch, joint_loss_weight=0.3)
    b, steps = batch["labels"].shape
    assert all(v.shape == (b,) for v in losses.values())
    # Official trainer: CE over all B*L steps and MSE over B*(L-1)*J elements, batch means.
    official_ce = F.cross_entropy(out.count_logits.reshape(b * steps, -1), batch["labels"].reshape(-1))
    official_mse = F.mse_loss(out.joint_pred[:, :-1], batch["joints"][:, 1:])
    torch.testing.assert_close(losses["count_loss"].mean(), official_ce)
    torch.testing.assert_close(losses["motor_loss"].mean(), official_mse)
    torch.testing.assert_close(losses["loss"], losses["count_loss"] + 0.3 * losses["motor_loss"])
    final = embodied_losses(out, batch, count_loss_steps="final")["count_loss"]
    torch.testing.assert_close(
        final, F.cross_entropy(out.count_logits[:, -1], batch["ball_count"], reduction="none")
    )
    with pytest.raises(ValueError):
        embodied_losses(out, batch, count_loss_steps="last")


# ----------------------------------------------------------------------------------------------- baselines


@pytest.mark.parametrize("pooling", ["mean", "max", "last"])
@pytest.mark.parametrize("pool_over", ["padded", "real"])
def test_sequence_pooling_distinct_frames_equal_padded_reference(
    batch: dict[str, Tensor], pooling: str, pool_over: str
) -> None:
    torch.manual_seed(3)
    model = SequencePoolingClassifier(pooling=pooling, pool_over=pool_over).eval()
    images = padded_images(batch)

    def fast() -> Tensor:
        logits = model(batch["frames"], batch["frame_index"], batch["sequence_length"])
        return sequence_pooling_losses(logits, batch).mean()

    def naive() -> Tensor:
        logits = reference_sequence_pooling_forward(model, images, batch["sequence_length"])
        return sequence_pooling_losses(logits, batch).mean()

    assert_same_loss_and_grads(model, fast, naive)


def test_sequence_pooling_means(batch: dict[str, Tensor]) -> None:
    """padded = multiplicity-weighted mean of the distinct features (official); real = mean of the N+1 real
    frames (paper's formula)."""
    torch.manual_seed(4)
    padded = SequencePoolingClassifier(pool_over="padded").eval()
    real = SequencePoolingClassifier(pool_over="real").eval()
    real.load_state_dict(padded.state_dict())
    with torch.no_grad():
        feats = padded.visual_encoder(batch["frames"])
        got_padded = padded(batch["frames"], batch["frame_index"], batch["sequence_length"])
        got_real = real(batch["frames"], batch["frame_index"], batch["sequence_length"])
        start = 0
        for i, length in enumerate(batch["sequence_length"].tolist()):
            own = feats[start : start + length]
            weights = torch.ones(length)
            weights[-1] += 11 - length
            weighted = (own * weights[:, None]).sum(0) / 11
            torch.testing.assert_close(got_padded[i], padded.head(weighted), atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(got_real[i], real.head(own.mean(0)), atol=1e-5, rtol=1e-5)
            start += length


def test_single_image_all_padded_equals_per_frame_ce(batch: dict[str, Tensor]) -> None:
    """'all_padded' = official per-frame CE over the B*L padded frames, without re-running the encoder."""
    torch.manual_seed(5)
    model = SingleImageClassifier().eval()
    images = padded_images(batch)

    def fast() -> Tensor:
        return single_image_losses(model(batch["frames"]), batch, frames_mode="all_padded")["loss"].mean()

    def naive() -> Tensor:
        return reference_single_image_frame_losses(model, images, batch["ball_count"]).mean()

    assert_same_loss_and_grads(model, fast, naive)
    with torch.no_grad():
        logits = model(batch["frames"])
        out = single_image_losses(logits, batch, frames_mode="all_padded")
        torch.testing.assert_close(
            out["frame_loss"], reference_single_image_frame_losses(model, images, batch["ball_count"])
        )
        naive_pred = model(images.flatten(0, 1)).argmax(-1).view(batch["frame_index"].shape)
    assert torch.equal(out["frame_pred"], naive_pred)


def test_single_image_final_uses_last_real_frame(batch: dict[str, Tensor]) -> None:
    torch.manual_seed(6)
    model = SingleImageClassifier().eval()
    with torch.no_grad():
        logits = model(batch["frames"])
    assert logits.shape == (batch["frames"].shape[0], 11)
    out = single_image_losses(logits, batch, frames_mode="final")
    last = torch.cumsum(batch["sequence_length"], 0) - 1  # synthetic frames are stored sequence by sequence
    torch.testing.assert_close(out["final_logits"], logits[last])
    torch.testing.assert_close(
        out["loss"], F.cross_entropy(logits[last], batch["ball_count"], reduction="none")
    )
    assert torch.equal(out["final_pred"], logits[last].argmax(-1))
    with pytest.raises(ValueError):
        single_image_losses(logits, batch, frames_mode="every")


def test_synthetic_batch_format(batch: dict[str, Tensor]) -> None:
    assert batch["frames"].dtype == torch.uint8
    assert batch["frames"].shape[0] == sum(n + 1 for n in BALL_COUNTS)
    assert batch["frame_index"].shape == (len(BALL_COUNTS), 11)
    assert torch.equal(batch["labels"][:, -1], batch["ball_count"])
    assert torch.equal(batch["sequence_length"], batch["ball_count"] + 1)
    # padding repeats the last real step
    for i, n in enumerate(BALL_COUNTS):
        assert (batch["frame_index"][i, n:] == batch["frame_index"][i, n]).all()
        assert (batch["joints"][i, n:] == batch["joints"][i, n]).all()


def test_benchmark_runs() -> None:
    from repro.models.reference import benchmark

    (row,) = benchmark(image_sizes=(SIZE_PX,), batch_size=3, repeats=1, warmup=0)
    assert row["padded_frames"] == 33 and row["distinct_frames"] <= 33
    assert row["distinct_s"] > 0 and row["reference_s"] > 0
