"""The model kinds, declared once: each kind's label, its network class (for exported weights written before
`model._target_` existed), whether it predicts at every padded step (the embodied model) or once per sequence,
and its rank by cost per training step (the grid's estimate times the costliest cell). Every other module reads
the kinds from here: the catalogue (`repro.experiments`), the modules (`repro.training.modules`), the
convergence rule and the grid."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class ModelKind:
    name: str
    label: str  # how tables and figures name it
    network: str  # the network class's import path
    per_step: bool  # a prediction at every padded step (else one per sequence)
    cost: int  # rank by cost per training step, cheapest 1


KINDS: dict[str, ModelKind] = {
    k.name: k
    for k in (
        ModelKind("embodied", "embodied", "repro.models.EmbodiedCountingModel", per_step=True, cost=3),
        ModelKind(
            "single_image", "single image", "repro.models.SingleImageClassifier", per_step=False, cost=1
        ),
        ModelKind(
            "sequence_pooling",
            "sequence pooling",
            "repro.models.SequencePoolingClassifier",
            per_step=False,
            cost=2,
        ),
    )
}
MODEL_KINDS = tuple(KINDS)


def kind(name: str) -> ModelKind:
    """The kind called ``name``; an unknown name is refused in one line that lists the kinds."""
    if name not in KINDS:
        raise ValueError(f"unknown model kind {name!r}; choose one of {list(KINDS)}")
    return KINDS[name]
