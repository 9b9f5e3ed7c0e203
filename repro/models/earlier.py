"""The authors' earlier pipeline (rows E0 and V0, and E0's ablations E0-count and E0-frames): the models behind
their real-data training logs.

Built from what the earlier repository's code does (`Model_embodiment.py`, `Model_single_image.py`,
`Model_embodiment_ablation.py`; docs/anchor.md, docs/models.md),
in this package's interfaces, so that the same DataModule, losses, metrics and readings train and score them:

- ``EarlierCNN``: three blocks of Conv3x3(pad 1)-BatchNorm-ReLU-MaxPool2 (64, 128, 256 channels), ImageNet-normalised
  input. A frame of S px leaves an S/8 x S/8 map (8 x 8 at 64 px, 28 x 28 at 224 px), where AlexNet leaves 1 x 1 at 64.
- ``EarlierEmbodiedModel`` (E0): per step, the CNN map goes through a 1x1 conv to 256 (keys and values) and its
  global average through a Linear to 256; the 7 joints through an MLP (7-128-256-256) give the query of a
  one-head cross-modal attention over the map, and an integration MLP of [global, joints] (512-256-256) is added
  to the attended vector; a 1-layer LSTM of 512; a count head 512-256-128-C and a next-step joint head 512-256-256-J.
  The step-t joint input is the true joints[t] (teacher forcing) or, closed loop, the model's own prediction made
  at step t-1. Validation runs closed loop (the earlier trainer's `use_teacher_forcing=False`); training draws
  teacher forcing per batch with probability max(0.5, 1 - 0.01 * epoch).
- ``EarlierSingleImageClassifier`` (V0): the same CNN, a one-head spatial self-attention added to the map
  (residual), a global average, and a classifier 256-256-128-C with dropout 0.1 after both hidden layers.
- ``EarlierCountingOnlyModel`` (E0-count, the earlier ablation script's `EmbodiedCountingOnlyModel`): E0 without
  its joint head (lambda = 0): the same CNN, adapters, motor MLP, cross-modal fusion, LSTM and count head; the step-t
  joint input is always the recorded joints[t], in training and validation alike (open loop).
- ``EarlierVisualOnlyModel`` (E0-frames, the ablation script's `VisualOnlyCountingModel`): frames -> CNN -> global
  average -> Linear(256, 256) -> 1-layer LSTM of 512 -> the count head. No joints are read at any step and nothing
  is fed back: its ``joints`` argument is the embodied interface's and is never touched.

The two ablations follow `Model_embodiment_ablation.py` as `Main_embodiment_ablation.py` / `Train_embodiment_ablation.py`
run them (docs/models.md "The earlier pipeline's ablations"). Where they follow it: the modules and their widths
(E0's, from `Model_embodiment.py`), a 1-layer LSTM (the script's `--lstm_layers 1`), the cross-modal attention's
2 heads in E0-count (the script's `--attention_heads 2`; E0's `Main.py` has 1), the count loss alone (CE at every
padded step), and E0-count reading the recorded joints at every step: the ablation trainer calls the model with its
default `use_teacher_forcing=True` in training and in validation, so the "hold the last joints" branch of its
forward is reached only after the last step. Where they depart: the per-step loop is the package's (the CNN runs
once per distinct frame and the fusion of all steps at once, the same functions of the inputs); the visual-only
model has no `spatial_adapter`, which the earlier forward builds and never uses (no effect on its outputs or
gradients); the recipe is profile `earlier`'s, E0's (a constant learning rate over 350 epochs), where the ablation
script defaults to cosine annealing over 300 (`scheduler=cosine trainer.max_epochs=300`).

The earlier trainer z-scores all seven joints (the package's `model.motor_input: zscore`, with the training split's
statistics), and its count head has 11 classes (0-10), as here; its single-image head has 10 (1-10), here 11 with
class 0 never a label.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from repro.models.embodied import EmbodiedOutput
from repro.models.encoders import IMAGENET_MEAN, IMAGENET_STD

CHANNELS = (64, 128, 256)


class EarlierCNN(nn.Module):
    """The earlier pipeline's 3-layer CNN: ``[N, 3, S, S]`` uint8 or [0, 1] float -> map ``[N, 256, S/8, S/8]``."""

    out_dim = CHANNELS[-1]

    def __init__(self, channels: tuple[int, ...] = CHANNELS) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = 3
        for out in channels:
            layers += [
                nn.Conv2d(width, out, 3, padding=1),
                nn.BatchNorm2d(out),
                nn.ReLU(inplace=True),
                nn.MaxPool2d(2),
            ]
            width = out
        self.cnn = nn.Sequential(*layers)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def forward(self, images: Tensor) -> Tensor:
        x = images.to(self.mean.dtype) / 255.0 if images.dtype == torch.uint8 else images.to(self.mean.dtype)
        return self.cnn((x - self.mean) / self.std)


class CrossModalFusion(nn.Module):
    """Joints query the visual map (``heads`` heads; E0 one, E0-count two), plus an MLP of [global visual, joints]
    (the earlier `MultiModalFusion`)."""

    def __init__(self, dim: int = 256, dropout: float = 0.1, heads: int = 1) -> None:
        super().__init__()
        if heads < 1 or dim % heads:
            raise ValueError(f"attention_heads must divide the feature width {dim}, got {heads}")
        self.heads = heads
        self.query, self.key, self.value, self.out = (nn.Linear(dim, dim) for _ in range(4))
        self.attention_dropout = nn.Dropout(dropout)
        self.integration = nn.Sequential(
            nn.Linear(2 * dim, dim), nn.ReLU(), nn.Dropout(dropout), nn.Linear(dim, dim)
        )

    def forward(self, spatial: Tensor, global_: Tensor, motor: Tensor) -> Tensor:
        """``spatial [N, HW, D]``, ``global_ [N, D]``, ``motor [N, D]`` -> ``[N, D]``."""
        n, positions, dim = spatial.shape
        heads, width = self.heads, dim // self.heads
        q = self.query(motor).view(n, heads, 1, width)
        k = self.key(spatial).view(n, positions, heads, width).transpose(1, 2)  # [N, heads, HW, width]
        v = self.value(spatial).view(n, positions, heads, width).transpose(1, 2)
        scores = q @ k.transpose(-2, -1) / math.sqrt(width)  # [N, heads, 1, HW]
        attended = (self.attention_dropout(scores.softmax(-1)) @ v).transpose(1, 2).reshape(n, dim)
        return self.integration(torch.cat([global_, motor], -1)) + self.out(attended)


def _check_embodied_keys(
    name: str, feature_dim: int, num_layers: int, modality_gate: bool, visual_stream: bool
) -> None:
    """The embodied config's network keys that the earlier models do not have, refused in one line each."""
    if feature_dim != EarlierCNN.out_dim:
        raise ValueError(f"feature_dim is the CNN's last width, {EarlierCNN.out_dim}, got {feature_dim}")
    if num_layers != 1:
        raise ValueError(f"the earlier model has a 1-layer LSTM (num_layers=1), got {num_layers}")
    # A 1-layer LSTM has no dropout between layers (`lstm_dropout` has no effect, as in nn.LSTM), and the earlier
    # models have neither a gate nor a joints-only form.
    if modality_gate or not visual_stream:
        raise ValueError(f"the earlier model ({name}) has no modality_gate and always its visual stream")


def _motor_encoder(joint_dim: int, dim: int, dropout: float) -> nn.Sequential:
    """The earlier `EmbodimentEncoder`: J-128-256-256."""
    return nn.Sequential(
        nn.Linear(joint_dim, dim // 2),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(dim // 2, dim),
        nn.ReLU(),
        nn.Linear(dim, dim),
    )


def _count_head(hidden_size: int, dim: int, num_classes: int, dropout: float) -> nn.Sequential:
    """The earlier `CountingDecoder`: 512-256-128-C."""
    return nn.Sequential(
        nn.Linear(hidden_size, dim),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(dim, dim // 2),
        nn.ReLU(),
        nn.Linear(dim // 2, num_classes),
    )


def _run_lstm(lstm: nn.LSTMCell, inputs: Tensor) -> Tensor:
    """``inputs [B, L, D]`` through the cell from a zero state -> hidden states ``[B, L, H]``."""
    h = c = inputs.new_zeros((inputs.shape[0], lstm.hidden_size))
    hidden = []
    for t in range(inputs.shape[1]):
        h, c = lstm(inputs[:, t], (h, c))
        hidden.append(h)
    return torch.stack(hidden, 1)


class EarlierEmbodiedModel(nn.Module):
    """E0: the earlier embodied model (module docstring). ``forward(frames [F, 3, S, S], frame_index [B, L],
    joints [B, L, J]) -> EmbodiedOutput``; the CNN runs once per distinct frame. ``set_epoch`` sets the epoch that
    the teacher-forcing probability of training decays with.

    It reads its own joint predictions back in (closed loop in validation, and in training whenever a batch is
    not teacher-forced), so zeroing its joints (`model.zero_inputs`) would not make it frames only: the module and
    the command line refuse it, naming the earlier pipeline's frames-only model, row E0-frames."""

    predicts_joints = True  # a next-step joint head, trained with lambda = model.joint_loss_weight
    reads_own_predictions = True  # closed loop: `model.zero_inputs` is refused (repro.models.embodied)
    frames_only_row = "E0-frames"

    def __init__(
        self,
        num_classes: int = 11,
        joint_dim: int = 7,
        feature_dim: int = 256,
        hidden_size: int = 512,
        num_layers: int = 1,
        mlp_dropout: float = 0.1,
        lstm_dropout: float = 0.0,
        modality_gate: bool = False,
        visual_stream: bool = True,
        teacher_forcing_start: float = 1.0,
        teacher_forcing_decay: float = 0.01,
        teacher_forcing_min: float = 0.5,
    ) -> None:
        super().__init__()
        _check_embodied_keys("E0", feature_dim, num_layers, modality_gate, visual_stream)
        self.num_classes, self.joint_dim, self.feature_dim = num_classes, joint_dim, feature_dim
        self.tf_start, self.tf_decay, self.tf_min = (
            teacher_forcing_start,
            teacher_forcing_decay,
            teacher_forcing_min,
        )
        self.epoch = 0
        self.visual_stream = True  # the module's capture reads it: every frame is encoded
        self.cnn = EarlierCNN()
        self.spatial_adapter = nn.Conv2d(feature_dim, feature_dim, 1)
        self.global_adapter = nn.Linear(feature_dim, feature_dim)
        self.motor_encoder = _motor_encoder(joint_dim, feature_dim, mlp_dropout)
        self.fusion = CrossModalFusion(feature_dim, mlp_dropout)
        self.lstm = nn.LSTMCell(feature_dim, hidden_size)
        self.count_head = _count_head(hidden_size, feature_dim, num_classes, mlp_dropout)
        self.motor_head = nn.Sequential(
            nn.Linear(hidden_size, feature_dim),
            nn.ReLU(),
            nn.Dropout(mlp_dropout),
            nn.Linear(feature_dim, feature_dim),
            nn.ReLU(),
            nn.Linear(feature_dim, joint_dim),
        )

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def teacher_forcing_probability(self) -> float:
        """The chance that a training batch is teacher-forced at the current epoch; 0 in eval mode."""
        if not self.training:
            return 0.0
        return max(self.tf_min, self.tf_start - self.tf_decay * self.epoch)

    def encode(self, frames: Tensor) -> tuple[Tensor, Tensor]:
        """``frames [F, 3, S, S]`` -> spatial keys ``[F, HW, D]`` and global features ``[F, D]``."""
        fmap = self.cnn(frames)
        spatial = self.spatial_adapter(fmap).flatten(2).transpose(1, 2)
        return spatial, self.global_adapter(fmap.mean(dim=(2, 3)))

    def forward(self, frames: Tensor, frame_index: Tensor, joints: Tensor) -> EmbodiedOutput:
        spatial, global_ = self.encode(frames)
        batch, steps = frame_index.shape
        teacher = bool(torch.rand(()) < self.teacher_forcing_probability())
        h = c = joints.new_zeros((batch, self.lstm.hidden_size))
        current = joints[:, 0]
        logits, preds, hidden = [], [], []
        for t in range(steps):
            index = frame_index[:, t]
            fused = self.fusion(spatial[index], global_[index], self.motor_encoder(current))
            h, c = self.lstm(fused, (h, c))
            pred = self.motor_head(h)
            logits.append(self.count_head(h))
            preds.append(pred)
            hidden.append(h)
            if t + 1 < steps:
                current = joints[:, t + 1] if teacher else pred
        return EmbodiedOutput(
            count_logits=torch.stack(logits, 1),
            joint_pred=torch.stack(preds, 1),
            hidden_states=(torch.stack(hidden, 1),),
            visual_features=global_,
            gate_weights=None,
        )


class EarlierCountingOnlyModel(nn.Module):
    """E0-count: the earlier ablation's `EmbodiedCountingOnlyModel` (module docstring): E0 without its joint head.
    ``forward(frames [F, 3, S, S], frame_index [B, L], joints [B, L, J]) -> EmbodiedOutput`` with
    ``joint_pred=None``; the step-t joint input is the recorded ``joints[:, t]`` at every step, in training and in
    evaluation, so no output depends on a prediction. Its module keys are E0's (less ``motor_head``).

    ``attention_heads``: the cross-modal attention's heads, 2 as the ablation script runs it (E0: 1)."""

    predicts_joints = False  # no joint head: no motor loss, no joint MSE (its row's lambda is 0)
    reads_own_predictions = False

    def __init__(
        self,
        num_classes: int = 11,
        joint_dim: int = 7,
        feature_dim: int = 256,
        hidden_size: int = 512,
        num_layers: int = 1,
        attention_heads: int = 2,
        mlp_dropout: float = 0.1,
        lstm_dropout: float = 0.0,
        modality_gate: bool = False,
        visual_stream: bool = True,
    ) -> None:
        super().__init__()
        _check_embodied_keys("E0-count", feature_dim, num_layers, modality_gate, visual_stream)
        self.num_classes, self.joint_dim, self.feature_dim = num_classes, joint_dim, feature_dim
        self.visual_stream = True  # the module's capture reads it: every frame is encoded
        self.cnn = EarlierCNN()
        self.spatial_adapter = nn.Conv2d(feature_dim, feature_dim, 1)
        self.global_adapter = nn.Linear(feature_dim, feature_dim)
        self.motor_encoder = _motor_encoder(joint_dim, feature_dim, mlp_dropout)
        self.fusion = CrossModalFusion(feature_dim, mlp_dropout, attention_heads)
        self.lstm = nn.LSTMCell(feature_dim, hidden_size)
        self.count_head = _count_head(hidden_size, feature_dim, num_classes, mlp_dropout)

    encode = EarlierEmbodiedModel.encode  # the same CNN, adapters and keys: spatial [F, HW, D], global [F, D]

    def forward(self, frames: Tensor, frame_index: Tensor, joints: Tensor) -> EmbodiedOutput:
        spatial, global_ = self.encode(frames)
        index = frame_index.flatten()  # every step's frame, [B * L]
        fused = self.fusion(spatial[index], global_[index], self.motor_encoder(joints.flatten(0, 1)))
        hidden = _run_lstm(self.lstm, fused.view(*frame_index.shape, -1))
        return EmbodiedOutput(
            count_logits=self.count_head(hidden),
            joint_pred=None,
            hidden_states=(hidden,),
            visual_features=global_,
            gate_weights=None,
        )


class EarlierVisualOnlyModel(nn.Module):
    """E0-frames: the earlier ablation's `VisualOnlyCountingModel` (module docstring): frames -> CNN -> global
    average -> Linear -> LSTM -> count head. ``forward(frames [F, 3, S, S], frame_index [B, L], joints=None) ->
    EmbodiedOutput`` with ``joint_pred=None``: ``joints`` is the embodied interface's argument and is never read,
    at any step, in training or evaluation. ``joint_dim`` is accepted as the embodied kind's networks take it (the
    module passes it) and builds nothing."""

    predicts_joints = False  # no joint head: no motor loss, no joint MSE (its row's lambda is 0)
    reads_own_predictions = False
    reads_joints = False

    def __init__(
        self,
        num_classes: int = 11,
        joint_dim: int = 7,
        feature_dim: int = 256,
        hidden_size: int = 512,
        num_layers: int = 1,
        mlp_dropout: float = 0.1,
        lstm_dropout: float = 0.0,
        modality_gate: bool = False,
        visual_stream: bool = True,
    ) -> None:
        super().__init__()
        _check_embodied_keys("E0-frames", feature_dim, num_layers, modality_gate, visual_stream)
        self.num_classes, self.feature_dim = num_classes, feature_dim
        self.visual_stream = True  # the module's capture reads it: every frame is encoded
        self.cnn = EarlierCNN()
        self.global_adapter = nn.Linear(feature_dim, feature_dim)
        self.lstm = nn.LSTMCell(feature_dim, hidden_size)
        self.count_head = _count_head(hidden_size, feature_dim, num_classes, mlp_dropout)

    def encode(self, frames: Tensor) -> Tensor:
        """``frames [F, 3, S, S]`` -> global features ``[F, D]`` (the earlier `visual_global`)."""
        return self.global_adapter(self.cnn(frames).mean(dim=(2, 3)))

    def forward(self, frames: Tensor, frame_index: Tensor, joints: Tensor | None = None) -> EmbodiedOutput:
        global_ = self.encode(frames)
        hidden = _run_lstm(self.lstm, global_[frame_index])  # [B, L, H]
        return EmbodiedOutput(
            count_logits=self.count_head(hidden),
            joint_pred=None,
            hidden_states=(hidden,),
            visual_features=global_,
            gate_weights=None,
        )


class SpatialSelfAttention(nn.Module):
    """One-head self-attention over the map's positions, added to the map (the earlier `SpatialAttention`)."""

    def __init__(self, dim: int = 256, dropout: float = 0.1) -> None:
        super().__init__()
        self.query, self.key, self.value, self.out = (nn.Linear(dim, dim) for _ in range(4))
        self.dropout = nn.Dropout(dropout)

    def forward(self, fmap: Tensor) -> Tensor:
        x = fmap.flatten(2).transpose(1, 2)  # [N, HW, D]
        scores = self.query(x) @ self.key(x).transpose(1, 2) / math.sqrt(x.shape[-1])
        attended = self.out(self.dropout(scores.softmax(-1)) @ self.value(x))
        return fmap + attended.transpose(1, 2).reshape(fmap.shape)


class EarlierVisualEncoder(nn.Module):
    """V0's encoder: CNN, spatial self-attention, global average -> ``[N, 256]``."""

    out_dim = EarlierCNN.out_dim

    def __init__(self, dropout: float = 0.1) -> None:
        super().__init__()
        self.cnn = EarlierCNN()
        self.attention = SpatialSelfAttention(self.out_dim, dropout)

    def forward(self, images: Tensor) -> Tensor:
        return self.attention(self.cnn(images)).mean(dim=(2, 3))


class EarlierSingleImageClassifier(nn.Module):
    """V0: the earlier single-image CNN. ``visual_encoder`` and ``head`` as `SingleImageClassifier`'s."""

    def __init__(self, num_classes: int = 11, mlp_dropout: float = 0.1) -> None:
        super().__init__()
        self.num_classes = num_classes
        self.visual_encoder = EarlierVisualEncoder(mlp_dropout)
        dim = EarlierVisualEncoder.out_dim
        self.head = nn.Sequential(
            nn.Linear(dim, 256),
            nn.ReLU(),
            nn.Dropout(mlp_dropout),
            nn.Linear(256, 128),
            nn.ReLU(),
            nn.Dropout(mlp_dropout),
            nn.Linear(128, num_classes),
        )

    def forward(self, frames: Tensor) -> Tensor:
        return self.head(self.visual_encoder(frames))
