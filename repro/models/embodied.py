"""Embodied counting model (paper Methods, "Model architecture"; official ``SimplifiedEmbodiedCountingModel``).

visual encoder (256) + motor MLP (256) -> [optional modality gate] -> concat (512) -> 2-layer LSTM (512)
-> count head and next-step motor head at every step. Where the paper and the official code differ see
docs/models.md. With ``visual_stream=False`` (joints only, beyond the paper) there is no visual encoder: the
LSTM reads the motor features alone (256) and the frames are never encoded.

The visual encoder runs once per distinct frame of the batch (``frames [F, ...]``); the padded steps gather
their feature by ``frame_index``. This equals running it on all B*L padded steps (``reference.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from repro.models.encoders import VisualEncoder
from repro.overrides import refused_setting  # noqa: F401 - declared with the up-front checks, re-exported here


@dataclass
class EmbodiedOutput:
    """Per-step outputs of ``EmbodiedCountingModel`` (B sequences, L padded steps)."""

    count_logits: Tensor  # [B, L, C]
    joint_pred: Tensor | None  # [B, L, J]; step t predicts joints[t + 1], the last step's output is unused;
    # None for a network without a joint head (E0-count, E0-frames: `predicts_joints = False`)
    hidden_states: tuple[Tensor, ...]  # one [B, L, H] per LSTM layer, bottom (input side) -> top
    visual_features: Tensor  # [F, 256], one row per distinct frame; [0, 256] without the visual stream
    gate_weights: Tensor | None  # [B, L, 2] (w_visual, w_motor), or None without the gate


def motor_encoder_mlp(joint_dim: int, motor_dim: int, dropout: float) -> nn.Sequential:
    """Linear(J, 256)-ReLU-Dropout-Linear(256, 256)-ReLU-Dropout-Linear(256, 256) (docs/official_code.md §3)."""
    return nn.Sequential(
        nn.Linear(joint_dim, motor_dim),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(motor_dim, motor_dim),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(motor_dim, motor_dim),
    )


def count_head_mlp(hidden_size: int, num_classes: int, dropout: float) -> nn.Sequential:
    """Linear(512, 256)-ReLU-Dropout-Linear(256, 128)-ReLU-Linear(128, C) (official MLP, docs/official_code.md §3)."""
    return nn.Sequential(
        nn.Linear(hidden_size, 256),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(256, 128),
        nn.ReLU(),
        nn.Linear(128, num_classes),
    )


def motor_head_mlp(hidden_size: int, joint_dim: int, dropout: float) -> nn.Sequential:
    """Linear(512, 256)-ReLU-Dropout-Linear(256, 256)-ReLU-Linear(256, J) (docs/official_code.md §3)."""
    return nn.Sequential(
        nn.Linear(hidden_size, 256),
        nn.ReLU(),
        nn.Dropout(dropout),
        nn.Linear(256, 256),
        nn.ReLU(),
        nn.Linear(256, joint_dim),
    )


class ModalityGate(nn.Module):
    """Official softmax gate (docs/official_code.md §3, §7.1): concat -> Linear(512, 256)-ReLU-Linear(256, 2)-Softmax."""

    def __init__(self, visual_dim: int, motor_dim: int, hidden: int = 256) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(visual_dim + motor_dim, hidden), nn.ReLU(), nn.Linear(hidden, 2))

    def forward(self, visual: Tensor, motor: Tensor) -> Tensor:
        """``[..., 2]`` weights (w_visual, w_motor) summing to 1."""
        return torch.softmax(self.net(torch.cat([visual, motor], dim=-1)), dim=-1)


class StackedLSTM(nn.Module):
    """``nn.LSTM(num_layers=n, dropout=p)`` written as n single-layer LSTMs with ``nn.Dropout`` between them.

    Same maths (and, on CPU, the same dropout masks for the same RNG state, because both run time-major and
    drop the [L, B, H] output of each non-top layer), but the per-step hidden states of every layer are
    returned, which the neural analyses need (docs/official_code.md §6: both layers are analysed).
    """

    def __init__(self, input_size: int, hidden_size: int, num_layers: int, dropout: float) -> None:
        super().__init__()
        sizes = [input_size] + [hidden_size] * (num_layers - 1)
        self.layers = nn.ModuleList(nn.LSTM(size, hidden_size, num_layers=1) for size in sizes)
        self.dropout = nn.Dropout(dropout)
        self.hidden_size = hidden_size

    @property
    def num_layers(self) -> int:
        return len(self.layers)

    def forward(self, x: Tensor) -> tuple[Tensor, ...]:
        """``x [B, L, D]`` -> one ``[B, L, H]`` hidden-state tensor per layer, bottom -> top (zero init)."""
        x = x.transpose(0, 1)  # time-major, as nn.LSTM computes internally
        hidden: list[Tensor] = []
        for index, layer in enumerate(self.layers):
            if index > 0:
                x = self.dropout(x)
            x, _ = layer(x)
            hidden.append(x.transpose(0, 1))
        return tuple(hidden)

    @torch.no_grad()
    def load_from_lstm(self, lstm: nn.LSTM) -> None:
        """Copy the weights of a multi-layer ``nn.LSTM`` (e.g. an official checkpoint's ``lstm.*``)."""
        if lstm.num_layers != self.num_layers or lstm.hidden_size != self.hidden_size or lstm.bidirectional:
            raise ValueError("nn.LSTM shape does not match this StackedLSTM")
        for index, layer in enumerate(self.layers):
            for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
                getattr(layer, f"{name}_l0").copy_(getattr(lstm, f"{name}_l{index}"))


class EmbodiedCountingModel(nn.Module):
    """The embodied model. Defaults follow the paper where it is explicit (LSTM dropout 0.3, no gate) and the
    official code elsewhere (11 classes 0..10, MLP dropout 0.1, head sizes); see docs/models.md."""

    def __init__(
        self,
        num_classes: int = 11,
        joint_dim: int = 2,
        feature_dim: int = 256,
        motor_dim: int = 256,
        hidden_size: int = 512,
        num_layers: int = 2,
        lstm_dropout: float = 0.3,
        mlp_dropout: float = 0.1,
        modality_gate: bool = False,
        visual_stream: bool = True,
    ) -> None:
        super().__init__()
        if feature_dim != VisualEncoder.out_dim:
            raise ValueError(
                f"feature_dim is fixed by AlexNet conv5 at {VisualEncoder.out_dim}, got {feature_dim}"
            )
        if modality_gate and not visual_stream:
            raise ValueError(
                "modality_gate=true weighs the visual against the motor stream; visual_stream=false has no visual one"
            )
        self.num_classes = num_classes
        self.joint_dim = joint_dim
        self.feature_dim = feature_dim
        # Built first, as always: with the visual stream every layer draws the initial weights it drew before
        # the option existed.
        self.visual_encoder: VisualEncoder | None = VisualEncoder() if visual_stream else None
        self.motor_encoder = motor_encoder_mlp(joint_dim, motor_dim, mlp_dropout)
        self.gate = ModalityGate(feature_dim, motor_dim) if modality_gate else None
        # Joints only: the LSTM reads the 256 motor features, not 512 with a zero visual half. Both compute the
        # same functions from the same initial distribution (nn.LSTM draws every weight from U(+-1/sqrt(H)),
        # whatever its input width; weights on an always-zero input get no gradient), so 256 only drops dead
        # weights and their matmul.
        lstm_input = feature_dim + motor_dim if visual_stream else motor_dim
        self.lstm = StackedLSTM(lstm_input, hidden_size, num_layers, lstm_dropout)
        self.count_head = count_head_mlp(hidden_size, num_classes, mlp_dropout)
        self.motor_head = motor_head_mlp(hidden_size, joint_dim, mlp_dropout)

    @property
    def visual_stream(self) -> bool:
        """Whether the model has its visual encoder (the ``visual_stream`` option)."""
        return self.visual_encoder is not None

    def require_visual_stream(self, purpose: str) -> None:
        """Refuse ``purpose`` (e.g. "Grad-CAM") on a model built without the visual stream, naming the option."""
        if not self.visual_stream:
            raise ValueError(
                f"{purpose} needs the visual stream; this model has visual_stream=false (joints only)"
            )

    def fuse(self, visual: Tensor | None, joints: Tensor) -> tuple[Tensor, Tensor | None]:
        """Per-step LSTM input ``[..., 512]`` from visual features and (teacher-forced) joints ``[..., J]``;
        ``[..., 256]``, the motor features alone, without the visual stream (``visual`` is then not read)."""
        motor = self.motor_encoder(joints)
        if not self.visual_stream:
            return motor, None
        gate_weights = None
        if self.gate is not None:
            gate_weights = self.gate(visual, motor)
            visual = visual * gate_weights[..., :1]
            motor = motor * gate_weights[..., 1:]
        return torch.cat([visual, motor], dim=-1), gate_weights

    def forward_features(
        self, visual_features: Tensor, frame_index: Tensor, joints: Tensor
    ) -> EmbodiedOutput:
        """Everything after the visual encoder. ``visual_features [F, 256]``, ``frame_index [B, L]``,
        ``joints [B, L, J]`` (step t receives the true joints[t]: teacher forcing, docs/official_code.md §7.4).
        Without the visual stream ``visual_features`` is the empty ``[0, 256]`` that ``forward`` passes."""
        if self.visual_stream:
            visual = visual_features[frame_index]  # [B, L, 256]; padded steps share their frame's feature
        elif visual_features.shape[0]:
            raise ValueError(
                "visual_features given to a model with visual_stream=false; pass an empty [0, 256]"
            )
        else:
            visual = None
        x, gate_weights = self.fuse(visual, joints)
        hidden_states = self.lstm(x)
        top = hidden_states[-1]
        return EmbodiedOutput(
            count_logits=self.count_head(top),
            joint_pred=self.motor_head(top),
            hidden_states=hidden_states,
            visual_features=visual_features,
            gate_weights=gate_weights,
        )

    def forward(self, frames: Tensor, frame_index: Tensor, joints: Tensor) -> EmbodiedOutput:
        if self.visual_encoder is None:  # joints only: the frames are not read
            return self.forward_features(joints.new_zeros((0, self.feature_dim)), frame_index, joints)
        return self.forward_features(self.visual_encoder(frames), frame_index, joints)
