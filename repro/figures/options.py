"""The figure stage's choices (`FigureOptions`, docs/figures.md "Choices") and how a config names them."""

from __future__ import annotations

import dataclasses
from typing import Any

from repro.analysis import JPCA_VARIANTS, STATE_STEPS
from repro.figures.analyses import CAPTURES


@dataclasses.dataclass(frozen=True)
class FigureOptions:
    """The figure stage's choices (docs/figures.md).

    capture: "last" (the last epoch's hidden states and `last.pt` weights, like the paper's "epoch 250"),
        "best" (the lowest-validation-loss epoch: `best.npz`, `best.pt`) or "first" (the earliest captured
        epoch: a near-untrained baseline for the representational measures; Grad-CAM is left out, since runs
        keep only the best and last weights).
    state_step: the state of a sequence for tuning curves, RSA and the terminal jPCA phase: "true_final" (the
        last real frame, step = ball_count) or "padded_last" (step 10, the official analysis's step-10 state).
    jpca_method: the variant drawn in Fig. 5h-k and the supplementary jPCA grids: "official" (what produced the
        paper's Table 2), "churchland" (Churchland et al. 2012's method) or "midpoint" (docs/analysis.md);
        Table 2 and headline.csv report all three.
    pca_frames: Fig. 2d features: "final" (the final real frame of each sequence, every model kind) or "all".
    fraction: the data fraction of Fig. 2 and Fig. 4c (the paper: 10 %).
    gradcam / render_setup: compute Grad-CAM (needs `frames_source`) / render the simulated set-up (a
        subprocess running `repro.sim.gallery`).
    """

    capture: str = "last"
    state_step: str = "true_final"
    jpca_method: str = "official"
    pca_frames: str = "final"
    fraction: float = 0.1
    gradcam: bool = True
    render_setup: bool = True

    def __post_init__(self) -> None:
        checks = {
            "capture": CAPTURES,
            "state_step": STATE_STEPS,
            "jpca_method": JPCA_VARIANTS,
            "pca_frames": ("final", "all"),
        }
        for name, allowed in checks.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}; got {getattr(self, name)!r}")


def options_from_config(cfg: Any) -> FigureOptions:
    """`FigureOptions` from an optional `figures:` section of the config (keys as the dataclass fields)."""
    section = cfg.get("figures") if hasattr(cfg, "get") else None
    if not section:
        return FigureOptions()
    names = {f.name for f in dataclasses.fields(FigureOptions)}
    return FigureOptions(**{k: v for k, v in dict(section).items() if k in names})
