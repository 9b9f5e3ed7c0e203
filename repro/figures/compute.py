"""The figure stage's compute layer: runs and capture arrays in, frames, arrays and fitted analyses out.

No drawing and no store access: the figure modules (`fig2` ... `supplementary`) draw what these functions
return, `analyses.AnalysisCache` keeps each fit of a run once, and `sources` reads what they are given (a run's
capture, its network, the validation frames). The analyses themselves are `repro.analysis` (and
`repro.models.gradcam`); this module selects the states and metrics they are applied to. A capture's hidden
state per sequence, its jPCA fits and its visual PCA are `repro.analysis.captures` (Table 2 and the claims use
them too).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from repro.analysis import (
    AdjacentDistances,
    MonotonicDetectors,
    NumberSelectivity,
    RatioDistances,
    RepresentationalSimilarity,
    adjacent_distance_fits,
    ratio_distance_fits,
    sequence_states,
)
from repro.tracking.reader import RunRecord

# --- metrics over epochs and seeds (Fig. 2-4, supplementary) ---


def history_frame(runs: Sequence[RunRecord], metric: str, scale: float = 1.0) -> pd.DataFrame:
    """Epoch x seed table of one logged metric (columns = run labels).

    Only the epochs where the metric was logged: validation metrics exist every `check_val_every_n_epoch`
    epochs while training metrics fill every epoch of the run's history, and a curve through NaN gaps would
    draw nothing.
    """
    cols = {r.label: scale * r.history[metric].dropna() for r in runs if metric in r.history.columns}
    return pd.DataFrame(cols).sort_index().dropna(how="all")


COUNTS = tuple(range(1, 11))


def per_number_matrix(
    runs: Sequence[RunRecord], counts: Sequence[int] = COUNTS
) -> tuple[np.ndarray, np.ndarray]:
    """(epochs, accuracy [n_counts, n_epochs]) of `val/acc_number_<n>`, mean over the runs (seeds); NaN for a
    count absent from the validation set."""
    tables = {n: history_frame(runs, f"val/acc_number_{n}") for n in counts}
    epochs = sorted({int(e) for t in tables.values() for e in t.index})
    out = np.full((len(counts), len(epochs)), np.nan)
    for i, n in enumerate(counts):
        if not tables[n].empty:
            out[i] = tables[n].mean(axis=1).reindex(epochs).to_numpy()
    return np.array(epochs), out


def per_number_long(
    runs: Sequence[RunRecord], counts: Sequence[int] = COUNTS, scale: float = 1.0
) -> pd.DataFrame:
    """`val/acc_number_<n>` of every run in long form (epoch, count, run, accuracy), only the epochs where it
    was logged (`history_frame`); counts never logged are left out. The per-number trajectories (Fig. 2e)."""
    parts = []
    for n in counts:
        table = history_frame(runs, f"val/acc_number_{n}", scale)
        if table.empty:
            continue
        long = table.rename_axis(index="epoch", columns="run").stack().rename("accuracy").reset_index()
        parts.append(long.assign(count=int(n)))
    columns = ["epoch", "count", "run", "accuracy"]
    return pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)


# --- visual encoder (Fig. 2d) and Grad-CAM (Fig. 2c) ---
GRADCAM_COUNTS = (1, 2, 4, 8)
GRADCAM_LAYERS = ("conv1", "conv3", "conv5")


@dataclasses.dataclass
class GradCAMModel:
    """Grad-CAM overlays of one model for the chosen validation sequences (or why there are none)."""

    label: str  # e.g. "E3 embodied, random init (s2048, epoch 3)"
    row: str
    overlays: dict[tuple[int, str], np.ndarray] = dataclasses.field(default_factory=dict)  # (count, layer)
    predictions: dict[int, int] = dataclasses.field(default_factory=dict)
    message: str = ""  # non-empty: the model's row is drawn as missing with this text


@dataclasses.dataclass
class GradCAMData:
    counts: tuple[int, ...]
    layers: tuple[str, ...]
    frames: dict[int, np.ndarray]  # count -> RGB uint8 [S, S, 3] (the final real frame)
    sample_ids: dict[int, str]
    models: list[GradCAMModel]
    frame_message: str = ""


def gradcam_sequences(val_set: Any, counts: Sequence[int]) -> dict[int, int]:
    """Index in ``val_set`` of the first validation sequence of each count (counts absent are left out)."""
    ball_count = np.asarray(val_set.ball_count)
    return {int(n): int(np.flatnonzero(ball_count == n)[0]) for n in counts if np.any(ball_count == n)}


def final_frame_gradcam(
    model: Any, kind: str, val_set: Any, index: int, layers: Sequence[str] = GRADCAM_LAYERS
) -> tuple[Any, np.ndarray, str]:
    """Grad-CAM at the final real step of validation sequence ``index`` (Fig. 2c, claim 10): the
    `repro.models.gradcam.GradCAMResult`, the frame (RGB uint8 [S, S, 3]) and the sample id.

    Embodied: the count logit at step ``ball_count`` (the last real frame), gradient w.r.t. that step's own
    conv activation, target = the model's prediction at the final step (``embodied_gradcam``). Single image /
    sequence pooling: the final real frame."""
    from repro.data.datamodule import collate_sequences
    from repro.models.gradcam import embodied_gradcam, sequence_pooling_gradcam, single_image_gradcam
    from repro.models.reference import padded_images

    batch = collate_sequences([val_set[index]], val_set.max_len)
    images = padded_images(batch)[0]  # [L, 3, S, S] uint8
    step = int(batch["sequence_length"][0]) - 1  # the final real frame
    if kind == "embodied":
        res = embodied_gradcam(model, images, batch["joints"][0], step=step, layers=layers)
    elif kind == "sequence_pooling":
        res = sequence_pooling_gradcam(
            model, images, int(batch["sequence_length"][0]), step=step, layers=layers
        )
    else:
        res = single_image_gradcam(model, images[step], layers=layers)
    return res, images[step].permute(1, 2, 0).numpy(), str(batch["sample_id"][0])


def compute_gradcam(
    model: Any, kind: str, val_set: Any, picks: Mapping[int, int], layers: Sequence[str] = GRADCAM_LAYERS
) -> tuple[dict[tuple[int, str], np.ndarray], dict[int, int], dict[int, np.ndarray], dict[int, str]]:
    """Grad-CAM at the final real step of one validation sequence per count (Fig. 2c; `final_frame_gradcam`).
    Returns overlays (count, layer), predictions, frames, sample ids."""
    from repro.models.gradcam import overlay_heatmap

    overlays: dict[tuple[int, str], np.ndarray] = {}
    preds: dict[int, int] = {}
    frames: dict[int, np.ndarray] = {}
    ids: dict[int, str] = {}
    for n, index in picks.items():
        res, frame, sample_id = final_frame_gradcam(model, kind, val_set, index, layers)
        frames[n], ids[n], preds[n] = frame, sample_id, res.target_class
        for layer in layers:
            overlays[(n, layer)] = overlay_heatmap(frame, res.heatmaps[layer])
    return overlays, preds, frames, ids


# --- Grad-CAM on the visited ball (claim 10) ---
Ball = tuple[
    tuple[float, float], tuple[float, float]
]  # (centre (u, v), diameter (across, down)) in map pixels


def ball_in_square(
    centre_px: Sequence[float], diameter_px: float, recorded: tuple[int, int], size: int
) -> Ball:
    """A ball seen in a recorded frame of ``recorded`` = (width, height) px, as it lies in that frame resized to
    ``size`` x ``size`` (the frame cache's square resize, aspect not kept: `repro.data.cache`). Pixel-index
    coordinates (the centre of pixel (0, 0) is at u = v = 0, as `repro.sim.camera` projects), so a pixel edge
    maps to a pixel edge: u' = (u + 0.5) size / width - 0.5. The diameter becomes (across, down)."""
    width, height = recorded
    sx, sy = size / width, size / height
    u, v = float(centre_px[0]), float(centre_px[1])
    return ((u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5), (float(diameter_px) * sx, float(diameter_px) * sy)


def ball_mask(
    shape: tuple[int, int], centre_px: Sequence[float], diameter_px: float | Sequence[float]
) -> np.ndarray:
    """Pixels of an ``shape`` = (height, width) map whose centre lies inside the ball's disc (an ellipse where
    the diameter is (across, down)); the part of the disc outside the map is not in it."""
    across, down = (diameter_px, diameter_px) if np.isscalar(diameter_px) else diameter_px  # type: ignore[misc]
    v, u = np.mgrid[0 : shape[0], 0 : shape[1]]
    du, dv = (u - float(centre_px[0])) / (float(across) / 2), (v - float(centre_px[1])) / (float(down) / 2)
    return du**2 + dv**2 <= 1.0


def visited_ball_share(
    cam: np.ndarray, centre_px: Sequence[float], diameter_px: float | Sequence[float]
) -> float:
    """The share of a Grad-CAM map's mass (its sum, the map being >= 0) on the visited ball's disc (`ball_mask`;
    centre (u, v) and diameter in the map's pixels). A map without mass (Grad-CAM's min-max normalisation of a
    constant map gives zeros) is flat: its share is the disc's share of the pixels, as for a uniform map."""
    cam = np.asarray(cam, dtype=np.float64)
    if cam.ndim != 2 or (cam < 0).any() or not np.isfinite(cam).all():
        raise ValueError(f"a Grad-CAM map is a finite, non-negative 2-D array; got shape {cam.shape}")
    mask = ball_mask(cam.shape, centre_px, diameter_px)  # type: ignore[arg-type]
    total = cam.sum()
    return float(mask.mean()) if total <= 0 else float(cam[mask].sum() / total)


def visited_ball_shares(
    model: Any,
    kind: str,
    val_set: Any,
    balls: Mapping[int, Ball],
    layers: Sequence[str] = GRADCAM_LAYERS,
) -> pd.DataFrame:
    """Per validation sequence (``balls``: index in ``val_set`` -> its visited ball at the final real frame, in
    map pixels) and layer: the share of the Grad-CAM map's mass on that ball (`visited_ball_share`) and what a
    uniform map puts there (``uniform``, the disc's share of the pixels). Columns: sample_id, layer, share,
    uniform."""
    lines = []
    for index, (centre, diameter) in balls.items():
        res, _, sample_id = final_frame_gradcam(model, kind, val_set, index, layers)
        for layer in layers:
            cam = res.heatmaps[layer]
            uniform = float(ball_mask(cam.shape, centre, diameter).mean())
            lines.append({"sample_id": sample_id, "layer": layer,
                          "share": visited_ball_share(cam, centre, diameter), "uniform": uniform})  # fmt: skip
    return pd.DataFrame(lines, columns=["sample_id", "layer", "share", "uniform"])


# --- units and geometry (Fig. 5a-f, headline) ---
EXAMPLE_PREFERRED = (2, 5, 8)  # the paper's example units prefer 2, 5 and 8 (Fig. 5a)


@dataclasses.dataclass
class UnitAnalysis:
    selectivity: NumberSelectivity
    detectors: MonotonicDetectors
    examples: list[int]  # unit indices shown in Fig. 5a


def example_units(sel: NumberSelectivity, targets: Sequence[int] = EXAMPLE_PREFERRED) -> list[int]:
    """Number-selective units (above the 90th percentile) whose preferred counts are nearest to ``targets``
    (low / mid / high), the most selective first; distinct units; all units if none is selective."""
    pool = np.flatnonzero(sel.selective_)
    if pool.size == 0:
        pool = np.arange(sel.selectivity_index_.size)
    chosen: list[int] = []
    for t in targets:
        free = [u for u in pool if u not in chosen]
        if not free:
            break
        free_arr = np.array(free)
        distance = np.abs(sel.preferred_count_[free_arr] - t)
        best = free_arr[distance == distance.min()]
        chosen.append(int(best[np.argmax(sel.selectivity_index_[best])]))
    return chosen


def unit_analysis(
    capture: Mapping[str, np.ndarray], layer: str = "hidden_layer2", step: str = "true_final"
) -> UnitAnalysis:
    """Tuning curves, selectivity and positive/negative detectors of one layer (Fig. 5a-c; default the top
    LSTM layer, the paper's "layer 1")."""
    X = sequence_states(capture, layer, step)
    n = capture["ball_count"]
    sel = NumberSelectivity().fit(X, n)
    det = MonotonicDetectors().fit(X, n)
    return UnitAnalysis(sel, det, example_units(sel))


@dataclasses.dataclass
class GeometryAnalysis:
    rsa: RepresentationalSimilarity
    adjacent: AdjacentDistances | None
    ratio: RatioDistances
    adjacent_message: str = ""


def geometry_analysis(
    capture: Mapping[str, np.ndarray], layer: str = "hidden_layer1", step: str = "true_final"
) -> GeometryAnalysis:
    """RDM, adjacent-number distances and the ratio effect of one layer (Fig. 5d-f; default the bottom LSTM
    layer, the paper's "Layer2")."""
    rsa = RepresentationalSimilarity().fit(sequence_states(capture, layer, step), capture["ball_count"])
    try:
        adjacent, message = adjacent_distance_fits(rsa.rdm_, rsa.counts_), ""
    except ValueError as err:
        adjacent, message = None, str(err)
    return GeometryAnalysis(rsa, adjacent, ratio_distance_fits(rsa.rdm_, rsa.counts_), message)
