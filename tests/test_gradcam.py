"""Grad-CAM: shapes, localisation on a constructed model, step-keyed gradients, no in-place ReLU corruption."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from repro.models import (
    EmbodiedCountingModel,
    SequencePoolingClassifier,
    SingleImageClassifier,
    VisualEncoder,
    embodied_gradcam,
    embodied_gradcam_all_steps,
    overlay_heatmap,
    padded_images,
    sequence_pooling_gradcam,
    single_image_gradcam,
    synthetic_batch,
)

SIZE_PX = 64
LAYERS = ("conv1", "conv3", "conv5")


@pytest.fixture(scope="module")
def sequence() -> tuple[Tensor, Tensor]:
    """One padded sequence (4 balls: 5 real frames, 6 padded repeats): images [11, 3, S, S], joints [11, 2]."""
    batch = synthetic_batch([4], image_size=SIZE_PX, seed=7)
    return padded_images(batch)[0], batch["joints"][0]


@pytest.fixture(scope="module")
def embodied() -> EmbodiedCountingModel:
    torch.manual_seed(0)
    return EmbodiedCountingModel().eval()


def assert_heatmaps(result, size: int = SIZE_PX) -> None:
    assert set(result.heatmaps) == set(LAYERS)
    for heatmap in result.heatmaps.values():
        assert isinstance(heatmap, np.ndarray) and heatmap.shape == (size, size)
        assert heatmap.dtype == np.float32
        assert heatmap.min() >= 0.0 and heatmap.max() <= 1.0
        assert heatmap.max() == pytest.approx(1.0) or heatmap.max() == 0.0


def test_heatmap_shapes_and_range(embodied: EmbodiedCountingModel, sequence: tuple[Tensor, Tensor]) -> None:
    images, joints = sequence
    result = embodied_gradcam(embodied, images, joints, step=3)
    assert_heatmaps(result)
    assert result.step == 3
    with torch.no_grad():
        logits = embodied(images, torch.arange(11)[None], joints[None]).count_logits[0]
    assert result.target_class == int(logits[-1].argmax())  # default: prediction at the final step
    assert result.score == pytest.approx(float(logits[3, result.target_class]), abs=1e-4)

    all_steps = embodied_gradcam_all_steps(embodied, images, joints, target_class=2)
    assert [r.step for r in all_steps] == list(range(11))
    for r in all_steps:
        assert_heatmaps(r)
    single = embodied_gradcam(embodied, images, joints, step=6, target_class=2)
    for name in LAYERS:
        np.testing.assert_allclose(all_steps[6].heatmaps[name], single.heatmaps[name], atol=1e-5)

    torch.manual_seed(1)
    assert_heatmaps(single_image_gradcam(SingleImageClassifier(), images[0]))
    assert_heatmaps(sequence_pooling_gradcam(SequencePoolingClassifier(), images, sequence_length=5, step=2))


def test_gradcam_leaves_model_state_alone(sequence: tuple[Tensor, Tensor]) -> None:
    images, joints = sequence
    torch.manual_seed(2)
    model = EmbodiedCountingModel().train()
    embodied_gradcam(model, images, joints)
    assert model.training and all(m.training for m in model.modules())
    assert all(p.grad is None for p in model.parameters())


def _bright_square_detector() -> SingleImageClassifier:
    """Hand-set model whose class-3 logit grows with the image's bright area: conv1 averages its 11x11 input
    window, conv2-5 average the channels at the centre tap only (no extra blur), no biases; after ImageNet
    normalisation only bright regions stay positive through the ReLUs; the head sums the pooled features
    into class 3."""
    model = SingleImageClassifier()
    with torch.no_grad():
        for index, module in enumerate(model.visual_encoder.features):
            if isinstance(module, nn.Conv2d):
                module.bias.zero_()
                if index == 0:
                    module.weight.fill_(1.0 / module.weight[0].numel())
                else:
                    module.weight.zero_()
                    k = module.weight.shape[-1] // 2
                    module.weight[:, :, k, k] = 1.0 / module.weight.shape[1]
        for linear in (model.head[0], model.head[3]):
            linear.weight.zero_()
            linear.bias.zero_()
        model.head[0].weight.fill_(1.0 / 256)
        model.head[3].weight[3].fill_(1.0)
    return model


@pytest.mark.parametrize(("row", "col"), [(16, 16), (80, 72)])
def test_cam_concentrates_on_the_evidence(row: int, col: int) -> None:
    size, side = 128, 32  # conv5 is 7x7 at 128 px
    image = torch.zeros(3, size, size, dtype=torch.uint8)
    image[:, row : row + side, col : col + side] = 255
    result = single_image_gradcam(_bright_square_detector(), image, target_class=3)
    assert_heatmaps(result, size)

    square = np.zeros((size, size), dtype=bool)
    square[row : row + side, col : col + side] = True
    near = np.zeros((size, size), dtype=bool)  # square plus a margin for the larger receptive fields
    near[max(0, row - 16) : row + side + 16, max(0, col - 16) : col + side + 16] = True
    ys, xs = np.mgrid[:size, :size]
    centre = np.array([row + side / 2, col + side / 2])
    for name, heatmap in result.heatmaps.items():
        mass = heatmap.sum()
        centre_of_mass = np.array([(ys * heatmap).sum(), (xs * heatmap).sum()]) / mass
        assert np.linalg.norm(centre_of_mass - centre) < 10, name
        assert heatmap[near].sum() / mass > 0.8, name
    conv1 = result.heatmaps["conv1"]
    assert conv1[square].sum() / conv1.sum() > 0.9


def _tail(encoder: VisualEncoder, after: int) -> nn.Sequential:
    """``features[after + 1:]`` with out-of-place ReLUs (a leaf activation cannot be ReLU'd in place)."""
    tail = copy.deepcopy(encoder.features[after + 1 :])
    for module in tail:
        if isinstance(module, nn.ReLU):
            module.inplace = False
    return tail


def _independent_score_fn(
    model: EmbodiedCountingModel, images: Tensor, joints: Tensor, step: int, layer: int
):
    """score(A) = count logit at ``step`` with the conv ``layer`` output of step ``step``'s frame replaced by A;
    every other step's feature is computed with the plain encoder and held fixed."""
    encoder = model.visual_encoder
    with torch.no_grad():
        fixed = encoder(images)
        activation = encoder.features[: layer + 1](encoder.normalise(images[step : step + 1]))
    tail = _tail(encoder, layer)

    def score(a: Tensor, target: int) -> Tensor:
        feature = encoder.pool(tail(a)).flatten(1)
        features = torch.cat([fixed[:step], feature, fixed[step + 1 :]])
        out = model.forward_features(features, torch.arange(images.shape[0])[None], joints[None])
        return out.count_logits[0, step, target]

    return activation, score


@pytest.mark.parametrize(
    ("step", "layer_name", "layer"), [(2, "conv5", 10), (7, "conv1", 0), (0, "conv3", 6)]
)
def test_step_keyed_gradient_matches_independent_autograd(
    embodied: EmbodiedCountingModel, sequence: tuple[Tensor, Tensor], step: int, layer_name: str, layer: int
) -> None:
    images, joints = sequence
    target = 3
    result = embodied_gradcam(embodied, images, joints, step=step, target_class=target, layers=(layer_name,))
    activation, score = _independent_score_fn(embodied, images, joints, step, layer)
    a = activation.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(score(a, target), a)
    torch.testing.assert_close(result.activations[layer_name], activation[0])
    torch.testing.assert_close(result.gradients[layer_name], grad[0], atol=1e-7, rtol=1e-4)
    assert grad.abs().sum() > 0


def test_step_keyed_gradient_matches_finite_differences(sequence: tuple[Tensor, Tensor]) -> None:
    images, joints = sequence
    torch.manual_seed(3)
    model = EmbodiedCountingModel().double().eval()
    step, target = 4, 5
    result = embodied_gradcam(
        model, images, joints.double(), step=step, target_class=target, layers=("conv5",)
    )
    activation, score = _independent_score_fn(model, images, joints.double(), step, 10)
    grad = result.gradients["conv5"]
    # Probe the largest-gradient elements (non-zero, away from ReLU/max-pool kinks for tiny eps).
    flat = grad.abs().flatten().argsort(descending=True)[:4].tolist()
    eps = 1e-6
    with torch.no_grad():
        for index in flat:
            delta = torch.zeros_like(activation).flatten()
            delta[index] = eps
            delta = delta.view_as(activation)
            numeric = (score(activation + delta, target) - score(activation - delta, target)) / (2 * eps)
            assert float(numeric) == pytest.approx(float(grad.flatten()[index]), rel=1e-4, abs=1e-9)


def test_later_frames_get_no_gradient_from_an_earlier_step(
    embodied: EmbodiedCountingModel, sequence: tuple[Tensor, Tensor]
) -> None:
    """Causality: the score at step t depends on frames 0..t only, so keying by step matters (the official
    code pairs step t's activation with step (t_target - t)'s gradient)."""
    images, joints = sequence
    features, acts = embodied.visual_encoder.forward_with_conv_outputs(images, (10,))
    logits = embodied.forward_features(features, torch.arange(11)[None], joints[None]).count_logits[0]
    (grad,) = torch.autograd.grad(logits[3, 2], acts[10])
    assert grad[4:].abs().sum() == 0
    assert grad[3].abs().sum() > 0


def test_stored_activation_is_the_conv_output_not_overwritten_by_inplace_relu(sequence) -> None:
    images, _ = sequence
    torch.manual_seed(4)
    encoder = VisualEncoder().eval()
    features, outputs = encoder.forward_with_conv_outputs(images[:2], (0, 6, 10))
    x = encoder.normalise(images[:2])
    with torch.no_grad():
        torch.testing.assert_close(features, encoder(images[:2]))
        for index, act in outputs.items():
            expected = encoder.features[: index + 1](x)  # ends with the conv: pre-ReLU
            torch.testing.assert_close(act, expected)
            assert (act < 0).any()  # pre-ReLU values survived
    # The official hook pattern on torchvision's in-place ReLU keeps a tensor the ReLU has overwritten.
    stored = {}
    handle = encoder.features[0].register_forward_hook(lambda m, i, o: stored.setdefault("conv1", o))
    with torch.no_grad():
        encoder(images[:2])
    handle.remove()
    assert (stored["conv1"] >= 0).all()


def test_overlay(sequence: tuple[Tensor, Tensor]) -> None:
    images, _ = sequence
    frame = images[0]
    heatmap = np.zeros((SIZE_PX, SIZE_PX), dtype=np.float32)
    heatmap[:8, :8] = 1.0
    overlay = overlay_heatmap(frame, heatmap)
    assert overlay.shape == (SIZE_PX, SIZE_PX, 3) and overlay.dtype == np.uint8
    rgb = frame.permute(1, 2, 0).numpy()
    np.testing.assert_array_equal(overlay_heatmap(frame, heatmap, alpha=0.0), rgb)
    colour = overlay_heatmap(frame, heatmap, alpha=1.0)
    assert colour[0, 0, 0] > 100 and colour[0, 0, 2] < 50  # JET hot = red (RGB order)
    assert colour[-1, -1, 2] > 100 and colour[-1, -1, 0] < 50  # JET cold = blue
    expected = np.rint(0.5 * colour.astype(np.float32) + 0.5 * rgb.astype(np.float32))
    np.testing.assert_allclose(overlay.astype(np.float32), expected, atol=1)
    # float CHW input in [0, 1] and HWC input give the same overlay; a smaller heatmap is resized
    np.testing.assert_array_equal(overlay_heatmap(frame.float() / 255, heatmap), overlay)
    np.testing.assert_array_equal(overlay_heatmap(rgb, heatmap), overlay)
    assert overlay_heatmap(frame, heatmap[::2, ::2]).shape == (SIZE_PX, SIZE_PX, 3)
