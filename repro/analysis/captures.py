"""One run's capture (the arrays of its `hidden_states/<name>.npz`, a mapping of name -> array) to the analyses'
inputs and fits: the hidden state per sequence at a chosen step, the jPCA of a layer under each method, the
PCA of the encoder features at the final real frames.

Plain arrays in, fitted analyses out (no file I/O): Table 2, the claims (`repro.reporting`) and the figure
stage's cache (`repro.figures.analyses`) select the states and fits here, one definition for all of them.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from repro.analysis.jpca import JPCA, JPCA_METHODS, fit_hidden_states
from repro.analysis.visual_pca import VisualFeaturePCA

# --- hidden states (Table 2, Fig. 5) ---
STATE_STEPS = ("true_final", "padded_last")
JPCA_VARIANTS = ("official", "churchland", "midpoint")  # every table reports all three


def sequence_states(capture: Mapping[str, np.ndarray], layer: str, step: str = "true_final") -> np.ndarray:
    """One hidden state per sequence, (n_sequences, 512): at the true final step (index ``ball_count`` =
    ``sequence_length - 1``, the last real frame; default) or the padded last step (index 10, the official
    analysis's "step-10 state"). ``layer`` is a capture array name (``hidden_layer1`` bottom, ``hidden_layer2`` top)."""
    H = np.asarray(capture[layer], dtype=float)
    if step == "true_final":
        index = np.asarray(capture["sequence_length"]) - 1
    elif step == "padded_last":
        index = np.full(H.shape[0], H.shape[1] - 1)
    else:
        raise ValueError(f"step must be one of {STATE_STEPS}; got {step!r}")
    return H[np.arange(H.shape[0]), index]


def fit_jpca(
    capture: Mapping[str, np.ndarray], layer: str, method: str, step: str = "true_final", n_null: int = 0
) -> JPCA:
    """jPCA of the count-mean trajectories of one layer (Fig. 5h-k, Table 2), with the method's settings
    (`repro.analysis.JPCA_METHODS`; "official": PCA fitted on all N*T states as the official analysis,
    "churchland" and "midpoint": on the condition means). Terminal phase read at the true final step
    (``step="true_final"``, step n for count n) or the padded last step."""
    if method not in JPCA_METHODS:
        raise ValueError(f"jPCA method must be one of {tuple(JPCA_METHODS)}; got {method!r}")
    return fit_hidden_states(capture[layer], capture["ball_count"], method, terminal=step, n_null=n_null)


# --- visual encoder (Fig. 2d, claim 11) ---
def final_frame_mask(capture: Mapping[str, np.ndarray]) -> np.ndarray:
    """Rows of ``visual_features`` that are the final real frame of their sequence."""
    last = capture["sequence_length"][capture["visual_sequence"]] - 1
    return capture["visual_step"] == last


def visual_pca(
    capture: Mapping[str, np.ndarray], frames: str = "final"
) -> tuple[VisualFeaturePCA, np.ndarray]:
    """PCA of the encoder features of a capture (Fig. 2d); ``frames`` "final" (the final real frame of each
    sequence: the same images for every model kind) or "all" (every captured distinct frame; the single-image
    baseline captures only final frames). Returns the fitted analysis and each frame's numerosity."""
    feats = np.asarray(capture["visual_features"], dtype=float)
    if not len(feats):
        raise ValueError("the capture holds no visual features: its model has model.visual_stream=false")
    counts = np.asarray(capture["visual_ball_count"])
    if frames == "final":
        keep = final_frame_mask(capture)
        feats, counts = feats[keep], counts[keep]
    elif frames != "all":
        raise ValueError(f"frames must be 'final' or 'all'; got {frames!r}")
    return VisualFeaturePCA(n_components=2).fit(feats, counts), counts
