"""Grad-CAM (paper Methods "Visual attention"; Selvaraju et al. 2017) for the embodied model and the baselines.

L = ReLU(sum_k alpha_k A^k), alpha_k = (1/Z) sum_ij dy^c/dA^k_ij, on the conv outputs conv1, conv3, conv5
(``features[0]``, ``[6]``, ``[10]``), upsampled to the image size and min-max normalised to [0, 1].

Differences from the official ``SequenceGradCAM`` (docs/official_code.md §6, §7.13), on purpose:
- standard signed-mean weights, not mean |grad| + 0.1 mean |activation|;
- activations are the conv outputs themselves (ReLUs applied out of place), not tensors that torchvision's
  in-place ReLUs overwrote;
- activation and gradient are keyed by step: each padded step's frame gets its own encoder activation, and
  the CAM of step t uses the gradient of the step-t score w.r.t. the step-t activation (the official code
  pairs step t's activation with step t_target - t's gradient).
The model is put in eval mode while the maps are computed (dropout off) and restored afterwards.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from repro.models.baselines import SequencePoolingClassifier, SingleImageClassifier
from repro.models.embodied import EmbodiedCountingModel
from repro.models.encoders import CONV_LAYERS, VisualEncoder

DEFAULT_LAYERS: tuple[str, ...] = ("conv1", "conv3", "conv5")


@dataclass
class GradCAMResult:
    """Heatmaps ``[S, S]`` in [0, 1] per layer, and what they were computed from (for one frame)."""

    heatmaps: dict[str, np.ndarray]
    target_class: int
    score: float  # y^c, the logit of target_class
    step: int | None  # the padded step of the frame (None for the single-image model)
    activations: dict[str, Tensor]  # A, [K, h, w] per layer (detached)
    gradients: dict[str, Tensor]  # dy^c/dA, [K, h, w] per layer


def gradcam_heatmap(activation: Tensor, gradient: Tensor, size: tuple[int, int]) -> np.ndarray:
    """One Grad-CAM map from ``A [K, h, w]`` and ``dy^c/dA [K, h, w]``, bilinearly upsampled to ``size``
    and min-max normalised (all zeros if the map is constant)."""
    alpha = gradient.mean(dim=(-2, -1))  # [K]
    cam = torch.relu((alpha[:, None, None] * activation).sum(dim=0))
    cam = F.interpolate(cam[None, None].float(), size=size, mode="bilinear", align_corners=False)[0, 0]
    low, high = cam.min(), cam.max()
    cam = (cam - low) / (high - low) if high > low else torch.zeros_like(cam)
    return cam.detach().cpu().numpy().astype(np.float32)


@contextmanager
def _eval_mode(model: nn.Module) -> Iterator[None]:
    modes = {module: module.training for module in model.modules()}
    model.eval()
    try:
        with torch.enable_grad():
            yield
    finally:
        for module, training in modes.items():
            module.training = training


def _layer_indices(layers: Sequence[str]) -> list[int]:
    unknown = [name for name in layers if name not in CONV_LAYERS]
    if unknown:
        raise ValueError(f"unknown layers {unknown}; choose from {sorted(CONV_LAYERS)}")
    return [CONV_LAYERS[name] for name in layers]


def _encode_with_taps(
    encoder: VisualEncoder, images: Tensor, layers: Sequence[str]
) -> tuple[Tensor, dict[str, Tensor]]:
    features, outputs = encoder.forward_with_conv_outputs(images, _layer_indices(layers))
    return features, {name: outputs[CONV_LAYERS[name]] for name in layers}


def _result(
    score: Tensor,
    activations: dict[str, Tensor],
    row: int,
    size: tuple[int, int],
    target_class: int,
    step: int | None,
    retain_graph: bool = False,
) -> GradCAMResult:
    """Gradient of ``score`` w.r.t. row ``row`` of each layer's activation batch, and the heatmaps."""
    names = list(activations)
    grads = torch.autograd.grad(score, [activations[n] for n in names], retain_graph=retain_graph)
    acts = {n: activations[n][row].detach() for n in names}
    gradients = {n: g[row].detach() for n, g in zip(names, grads, strict=True)}
    return GradCAMResult(
        heatmaps={n: gradcam_heatmap(acts[n], gradients[n], size) for n in names},
        target_class=target_class,
        score=float(score.detach()),
        step=step,
        activations=acts,
        gradients=gradients,
    )


def _embodied_logits(
    model: EmbodiedCountingModel, images: Tensor, joints: Tensor, layers: Sequence[str]
) -> tuple[Tensor, dict[str, Tensor]]:
    """Count logits ``[L, C]`` of one sequence whose L padded steps each have their own encoder activation."""
    model.require_visual_stream("Grad-CAM")
    steps = images.shape[0]
    features, activations = _encode_with_taps(model.visual_encoder, images, layers)
    frame_index = torch.arange(steps, device=images.device)[None]
    out = model.forward_features(features, frame_index, joints[None].to(features.dtype))
    return out.count_logits[0], activations


def embodied_gradcam(
    model: EmbodiedCountingModel,
    images: Tensor,
    joints: Tensor,
    step: int = -1,
    target_class: int | None = None,
    layers: Sequence[str] = DEFAULT_LAYERS,
) -> GradCAMResult:
    """Grad-CAM of the frame at padded ``step`` of ONE sequence.

    ``images [L, 3, S, S]`` are the padded steps' frames (``padded_images(batch)[b]``), ``joints [L, J]``
    (teacher forcing, as in training). Score = count logit of ``target_class`` at ``step`` (default class: the
    prediction at the final padded step); gradient taken w.r.t. that step's own activation.
    """
    steps = images.shape[0]
    step = step % steps
    with _eval_mode(model):
        logits, activations = _embodied_logits(model, images, joints, layers)
        target = int(logits[-1].argmax()) if target_class is None else int(target_class)
        return _result(logits[step, target], activations, step, tuple(images.shape[-2:]), target, step)


def embodied_gradcam_all_steps(
    model: EmbodiedCountingModel,
    images: Tensor,
    joints: Tensor,
    target_class: int | None = None,
    layers: Sequence[str] = DEFAULT_LAYERS,
) -> list[GradCAMResult]:
    """``embodied_gradcam`` for every padded step (one forward, one backward per step), same target class."""
    steps = images.shape[0]
    with _eval_mode(model):
        logits, activations = _embodied_logits(model, images, joints, layers)
        target = int(logits[-1].argmax()) if target_class is None else int(target_class)
        size = tuple(images.shape[-2:])
        return [
            _result(logits[t, target], activations, t, size, target, t, retain_graph=t < steps - 1)
            for t in range(steps)
        ]


def single_image_gradcam(
    model: SingleImageClassifier,
    image: Tensor,
    target_class: int | None = None,
    layers: Sequence[str] = DEFAULT_LAYERS,
) -> GradCAMResult:
    """Grad-CAM of one frame ``image [3, S, S]`` for the single-image baseline (default class: its prediction)."""
    with _eval_mode(model):
        features, activations = _encode_with_taps(model.visual_encoder, image[None], layers)
        logits = model.head(features)[0]
        target = int(logits.argmax()) if target_class is None else int(target_class)
        return _result(logits[target], activations, 0, tuple(image.shape[-2:]), target, None)


def sequence_pooling_gradcam(
    model: SequencePoolingClassifier,
    images: Tensor,
    sequence_length: int,
    step: int = -1,
    target_class: int | None = None,
    layers: Sequence[str] = DEFAULT_LAYERS,
) -> GradCAMResult:
    """Grad-CAM of the frame at padded ``step`` of one sequence for the pooling baseline: score = pooled logit
    of ``target_class`` (default: the prediction), gradient w.r.t. that step's own activation."""
    steps = images.shape[0]
    step = step % steps
    with _eval_mode(model):
        features, activations = _encode_with_taps(model.visual_encoder, images, layers)
        frame_index = torch.arange(steps, device=images.device)[None]
        length = torch.tensor([sequence_length], device=images.device)
        logits = model.forward_features(features, frame_index, length)[0]
        target = int(logits.argmax()) if target_class is None else int(target_class)
        return _result(logits[target], activations, step, tuple(images.shape[-2:]), target, step)


def _to_hwc_uint8(image: Tensor | np.ndarray) -> np.ndarray:
    array = image.detach().cpu().numpy() if isinstance(image, Tensor) else np.asarray(image)
    if array.ndim != 3:
        raise ValueError(f"expected one RGB image, got shape {array.shape}")
    if array.shape[0] == 3 and array.shape[-1] != 3:
        array = array.transpose(1, 2, 0)
    if array.dtype != np.uint8:
        array = np.clip(np.rint(array.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(array)


def overlay_heatmap(image: Tensor | np.ndarray, heatmap: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """RGB uint8 ``[S, S, 3]``: the JET-coloured heatmap blended over the frame (``alpha`` = heatmap share,
    0.5 as in the official ``generate_gradcam_overlay``). ``image``: CHW or HWC, uint8 or float in [0, 1]."""
    rgb = _to_hwc_uint8(image)
    heat = np.asarray(heatmap, dtype=np.float32)
    if heat.shape != rgb.shape[:2]:
        heat = cv2.resize(heat, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)
    heat_u8 = np.clip(np.rint(heat * 255.0), 0, 255).astype(np.uint8)
    colour = cv2.cvtColor(cv2.applyColorMap(heat_u8, cv2.COLORMAP_JET), cv2.COLOR_BGR2RGB)
    blended = alpha * colour.astype(np.float32) + (1.0 - alpha) * rgb.astype(np.float32)
    return np.clip(np.rint(blended), 0, 255).astype(np.uint8)
