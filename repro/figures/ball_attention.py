"""Claim 10's measure: the share of Grad-CAM mass on the visited ball, per validation sequence, seed and layer.

The simulation writes, per frame, the pixel position and apparent diameter of the ball the arm visits
(`visited_ball_px`, `visited_ball_diameter_px` in each sequence's sidecar `{N}_balls/sim/<sample_id>_sim.json`,
`repro.data.generate.write.write_sequence`); the real recordings have no sidecar, so on them the measure cannot be
computed (nor could the paper, which shows the maps only). For every seed of E3 and V1 at 10 % data this module
runs the figure stage's Grad-CAM (`compute.final_frame_gradcam`, as Fig. 2c) on every validation sequence at its
final real frame, where the visited ball is the last one, and scores each map with `compute.visited_ball_share`,
for the run's best weights and for an untrained network of the same configuration, initialised with the run's
seed (the claim's untrained baseline: runs keep no early weights). The table is what `repro.reporting.claims.maps`
judges; it is kept as `gradcam_shares_<condition>.csv` beside the claims, like the headline numbers.
"""

from __future__ import annotations

import json
import math
import types
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro.figures import compute
from repro.reporting.claims.kept import SHARE_COLUMNS as COLUMNS
from repro.tracking.reader import RunRecord

ROWS = ("E3", "V1")  # embodied against vision-only, the comparison of claim 10
FRACTION = 0.1
WEIGHTS = ("trained", "untrained")
NO_SIDECAR = (
    "the recordings have no ball positions (only the simulation writes each frame's visited ball, in "
    "{N}_balls/sim/<sample_id>_sim.json; the real data has none), so the share of Grad-CAM on the ball cannot be "
    "computed here"
)


def _sidecar(data_root: Path, ball_count: int, sample_id: str) -> Path:
    from repro.data.generate.write import sim_relpath

    # sim_relpath reads only these two fields of a generation job: the one place that names the sidecar.
    return data_root / sim_relpath(types.SimpleNamespace(ball_count=ball_count, sample_id=sample_id))


def _shown(path: Path) -> str:
    """A path as a committed claims.md may name it: never absolute (`sources.provenance_path`)."""
    from repro.figures.sources import provenance_path

    return provenance_path(path) or f".../{Path(path).name}"


def visited_balls(val_set: Any) -> dict[int, compute.Ball] | str:
    """Index in ``val_set`` -> the ball visited at the sequence's final real frame, in the cache's square
    pixels (`compute.ball_in_square`), from the simulation sidecars of the frame cache's dataset; a reason
    (str) when the dataset has none. Raises ValueError naming the file when a sidecar lacks the ball."""
    from repro.data.format import image_relpath
    from repro.data.reader import frame_format

    cache = val_set.cache
    if "data_root" not in cache.meta:
        return f"the frame cache {_shown(cache.path)} does not name its dataset (meta.json has no data_root)"
    data_root = Path(cache.meta["data_root"])
    if not data_root.is_dir():
        return (
            f"the frame cache's dataset folder {_shown(data_root)} is not here (its sidecars hold the balls)"
        )
    out: dict[int, compute.Ball] = {}
    for i, row in enumerate(np.asarray(val_set.rows)):
        n, sample_id = int(cache.ball_count[row]), str(cache.sample_ids[row])
        path = _sidecar(data_root, n, sample_id)
        if not path.is_file():
            if out:
                raise ValueError(
                    f"{path}: no simulation sidecar, though other sequences of the dataset have one"
                )
            return NO_SIDECAR
        sim = json.loads(path.read_text())
        try:
            centre, diameter = sim["visited_ball_px"][n], sim["visited_ball_diameter_px"][n]
        except (KeyError, IndexError, TypeError) as err:
            raise ValueError(
                f"{path}: no visited_ball_px / visited_ball_diameter_px at frame {n} ({err})"
            ) from None
        if centre is None or diameter is None:
            raise ValueError(f"{path}: the visited ball of frame {n} is null")
        fmt = frame_format(data_root / str(image_relpath(n, sample_id, n)))
        out[i] = compute.ball_in_square(centre, diameter, (fmt.width_px, fmt.height_px), cache.image_size)
    return out


def _untrained(run: RunRecord) -> Any:
    """A network of the run's configuration, freshly initialised with the run's seed (no weights loaded)."""
    import torch

    from repro.training.modules import build_network

    payload = torch.load(run.artifact_file("checkpoints/best.pt"), map_location="cpu", weights_only=True)
    with torch.random.fork_rng():  # the stage's own random state is left as it was
        torch.manual_seed(int(run.seed))
        net = build_network({"kind": payload["kind"], **dict(payload["model"])}, int(payload["max_count"]) + 1,
                            int(payload["joint_dim"]))  # fmt: skip
    return net.eval()


def attention_table(
    runs: Sequence[RunRecord],
    frames_source: Any,  # image size (px) -> validation `SequenceDataset`; None: no frames
    rows: Sequence[str] = ROWS,
    fraction: float = FRACTION,
) -> pd.DataFrame | str:
    """Every validation sequence's visited-ball share (`COLUMNS`) for every run of ``rows`` at ``fraction`` with
    a best checkpoint, trained and untrained; a reason (str) when nothing can be computed. A run that fails
    is left out (the claim then counts its seeds and says so)."""
    from repro.training.weights import load_network

    if frames_source is None:
        return "no validation frames given to the figure stage (frames_source)"
    at = [r for r in runs if r.row in rows and math.isclose(r.fraction, fraction)]
    at = [r for r in at if "checkpoints/best.pt" in r.artifacts]
    if not at:
        return f"no run of {', '.join(rows)} at {round(100 * fraction)} % has a best checkpoint (checkpoints/best.pt)"
    parts, sets, why = [], {}, []
    for run in sorted(at, key=lambda r: (rows.index(r.row), r.seed)):
        size = int(run.params.get("data.image_size", "0"))
        try:
            if size not in sets:
                val_set = frames_source(size)
                sets[size] = (val_set, visited_balls(val_set))
            val_set, balls = sets[size]
            if isinstance(balls, str):
                return balls
            fingerprint, cached = run.tags.get("dataset_fingerprint"), val_set.cache.meta.get("fingerprint")
            if fingerprint and cached and fingerprint != cached:
                why.append(f"{run.label}: the frame cache is not the run's dataset")
                continue
            trained, _ = load_network(run.artifact_file("checkpoints/best.pt"))
            for weights, net in (("trained", trained), ("untrained", _untrained(run))):
                shares = compute.visited_ball_shares(net, run.model_kind, val_set, balls)
                parts.append(shares.assign(run_id=run.run_id, row=run.row, seed=run.seed, weights=weights))
        except Exception as err:  # noqa: BLE001 - one run's failure leaves it out, with the reason
            why.append(f"{run.label}: {type(err).__name__}: {err}")
    if not parts:
        return "; ".join(why) or "no Grad-CAM shares"
    return pd.concat(parts, ignore_index=True)[COLUMNS]
