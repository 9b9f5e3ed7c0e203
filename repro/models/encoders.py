"""AlexNet visual encoder (paper Methods, "Visual encoder"): conv features + global average pooling -> 256-d.

Pretrained weights are torchvision's ``AlexNet_Weights.IMAGENET1K_V1``, read from disk only. Nothing here
downloads: an offline machine must fail at once with a message saying where the file goes.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from urllib.parse import urlparse

import torch
from torch import Tensor, nn
from torchvision.models import AlexNet_Weights, alexnet

ALEXNET_WEIGHTS = AlexNet_Weights.IMAGENET1K_V1
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# Indices in ``alexnet().features`` of the conv layers used by Grad-CAM (docs/official_code.md §6): conv1, conv3, conv5.
CONV_LAYERS: dict[str, int] = {"conv1": 0, "conv2": 3, "conv3": 6, "conv4": 8, "conv5": 10}


class PretrainedWeightsMissing(FileNotFoundError):
    """The ImageNet AlexNet weight file is not on disk (this package never downloads it)."""


class PretrainedWeightsInvalid(ValueError):
    """A weight file was found but does not hold AlexNet conv weights of the expected keys and shapes."""


def default_weights_path() -> Path:
    """Where torchvision's hub cache keeps the AlexNet file: ``$TORCH_HOME/hub/checkpoints/<file>``."""
    file_name = os.path.basename(urlparse(ALEXNET_WEIGHTS.url).path)
    return Path(torch.hub.get_dir()) / "checkpoints" / file_name


def _expected_feature_shapes() -> dict[str, torch.Size]:
    with torch.device("meta"):  # shapes only: no memory, no init cost, no RNG use
        return {k: v.shape for k, v in alexnet(weights=None).features.state_dict().items()}


def load_alexnet_features_state_dict(path: str | os.PathLike[str]) -> dict[str, Tensor]:
    """Read an AlexNet state dict from ``path`` and return the ``features`` part (keys ``0.weight`` ...).

    Accepts a full torchvision AlexNet state dict (``features.*`` and ``classifier.*``) or a features-only
    one (with or without the ``features.`` prefix). Raises ``PretrainedWeightsMissing`` if the file does not
    exist and ``PretrainedWeightsInvalid`` if keys or shapes do not match.
    """
    path = Path(path)
    if not path.is_file():
        raise PretrainedWeightsMissing(
            f"Pretrained AlexNet weights not found at {path}. This package never downloads them. Copy the "
            f"torchvision file {ALEXNET_WEIGHTS.url} (AlexNet_Weights.IMAGENET1K_V1) to that path, or to "
            f"{default_weights_path()} (the torch hub cache, which follows TORCH_HOME), or set the model option "
            f"`weights_path=<file>`; or train from random init with `pretrained=False`."
        )
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # unpickling errors have many types; all mean "not a plain state dict"
        raise PretrainedWeightsInvalid(f"Could not read {path} as a torch state dict: {err}") from err
    if not isinstance(raw, Mapping):
        raise PretrainedWeightsInvalid(f"{path} holds a {type(raw).__name__}, not a state dict")

    state: dict[str, Tensor] = {}
    for key, value in raw.items():
        if key.startswith("classifier."):
            continue  # the AlexNet classifier is not used (docs/official_code.md §3)
        state[key.removeprefix("features.")] = value

    expected = _expected_feature_shapes()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise PretrainedWeightsInvalid(
            f"{path} is not an AlexNet state dict: missing keys {missing}, unexpected keys {unexpected}"
        )
    wrong = [
        f"{k}: {tuple(state[k].shape)} (expected {tuple(s)})"
        for k, s in expected.items()
        if state[k].shape != s
    ]
    if wrong:
        raise PretrainedWeightsInvalid(f"{path} has AlexNet keys with wrong shapes: {'; '.join(wrong)}")
    return state


class VisualEncoder(nn.Module):
    """``alexnet().features`` (5 convs, ReLUs, 3 max-pools) + ``AdaptiveAvgPool2d(1)`` -> ``[N, 256]``.

    Input: ``[N, 3, S, S]`` RGB, uint8 (0..255) or float in [0, 1]; converted and ImageNet-normalised here,
    also for random init, as the official code does (docs/official_code.md §2, §7.16). The constructor reads no files: the
    ImageNet weights are loaded into a built encoder by `load_imagenet_weights` (torchvision's `weights=` style,
    kept outside the model), so rebuilding a trained network never needs them.
    """

    out_dim = 256

    def __init__(self) -> None:
        super().__init__()
        self.features = alexnet(weights=None).features
        self.pool = nn.AdaptiveAvgPool2d(1)
        # Constants, not state: kept out of checkpoints.
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def load_imagenet_weights(self, weights_path: str | os.PathLike[str] | None = None) -> VisualEncoder:
        """Load the ImageNet AlexNet conv weights (``weights_path``, else the torch hub cache file
        ``default_weights_path()``) into this encoder; returns it. Errors name the file and what to do."""
        path = Path(weights_path) if weights_path is not None else default_weights_path()
        self.features.load_state_dict(load_alexnet_features_state_dict(path))
        return self

    def normalise(self, images: Tensor) -> Tensor:
        """uint8 or [0, 1] float RGB -> ImageNet-normalised float of the encoder's dtype."""
        if images.dtype == torch.uint8:
            x = images.to(self.mean.dtype) / 255.0
        elif images.is_floating_point():
            x = images.to(self.mean.dtype)
        else:
            raise TypeError(f"images must be uint8 or floating point, got {images.dtype}")
        return (x - self.mean) / self.std

    def forward(self, images: Tensor) -> Tensor:
        return self.pool(self.features(self.normalise(images))).flatten(1)

    def forward_with_conv_outputs(
        self, images: Tensor, layers: Sequence[int] = (0, 6, 10)
    ) -> tuple[Tensor, dict[int, Tensor]]:
        """Same result as ``forward`` plus the (pre-ReLU) outputs of the conv modules ``features[i]``.

        torchvision's ReLUs are in-place: a forward hook on a conv would keep a tensor that the next ReLU
        overwrites (the official Grad-CAM bug, docs/official_code.md §6). Here ReLUs are applied out of place, so each
        returned tensor is the conv output itself and is part of the graph (usable with autograd.grad).
        """
        wanted = set(layers)
        outputs: dict[int, Tensor] = {}
        x = self.normalise(images)
        for index, module in enumerate(self.features):
            x = torch.relu(x) if isinstance(module, nn.ReLU) else module(x)
            if index in wanted:
                outputs[index] = x
        missing = wanted - set(outputs)
        if missing:
            raise IndexError(f"features has no layers {sorted(missing)}")
        return self.pool(x).flatten(1), outputs


def load_imagenet_weights(model: nn.Module, weights_path: str | os.PathLike[str] | None = None) -> nn.Module:
    """The ImageNet AlexNet conv weights loaded into ``model.visual_encoder`` (E7-E12, V3, V4); returns
    ``model``. Called by whoever builds a network to train (`repro.training.modules`), never by a constructor."""
    encoder = model if isinstance(model, VisualEncoder) else model.visual_encoder
    if encoder is None:  # the embodied model with visual_stream=false
        raise ValueError(
            "pretrained=true loads ImageNet weights into the visual encoder; visual_stream=false has none"
        )
    encoder.load_imagenet_weights(weights_path)
    return model
