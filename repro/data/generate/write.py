"""Writing the dataset in the real data's format: one recorded episode's images, simulation sidecar and
sequence JSON (atomically, the JSON last, so a sequence whose JSON is there is complete), and the split CSVs."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from repro.data.collection_log import CollectionLog, csv_text, read_documents
from repro.data.format import DATA_DIR_NAME, image_relpath, metadata_relpath, sequence_document
from repro.data.generate.plan import Job, frame_timestamps
from repro.data.splits import WRITTEN_SPLITS, split_csv_name


def atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def json_bytes(obj: Any) -> bytes:
    return (json.dumps(obj, indent=2) + "\n").encode()


def sequence_files(job: Job, data_root: Path) -> list[Path]:
    n = job.ball_count
    return [data_root / str(image_relpath(n, job.sample_id, k)) for k in range(n + 1)] + [
        data_root / str(sim_relpath(job)),
        data_root / str(metadata_relpath(n, job.sample_id)),
    ]


def sim_relpath(job: Job) -> str:
    """Simulation ground truth beside the real format (ball positions, colours), not read by loaders."""
    return f"{job.ball_count}_balls/sim/{job.sample_id}_sim.json"


def is_done(job: Job, data_root: Path) -> bool:
    meta = data_root / str(metadata_relpath(job.ball_count, job.sample_id))
    if not meta.is_file():
        return False
    try:
        doc = json.loads(meta.read_text())
    except (OSError, ValueError):
        return False
    return doc.get("sequence_length") == job.ball_count + 1 and all(
        p.is_file() for p in sequence_files(job, data_root)
    )


def write_sequence(
    job: Job, rec: Any, data_root: Path, jpeg_quality: int = 95, conditions: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Write one recorded episode (`repro.sim.EpisodeRecord`): images, simulation sidecar, then the JSON."""
    import cv2

    timestamps = frame_timestamps(job)
    image_paths = []
    for k, frame in enumerate(rec.frames):
        rel = image_relpath(job.ball_count, job.sample_id, k)
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        )
        if not ok:
            raise RuntimeError(f"JPEG encoding failed for {rel}")
        atomic_write(data_root / str(rel), buf.tobytes())
        image_paths.append(f"{DATA_DIR_NAME}/{rel}")
    sim = {
        "sample_id": job.sample_id,
        "seed": list(job.seed),
        "layout": getattr(rec, "layout", None),
        "conditions_from": job.conditions_from,
        "conditions": conditions,
        "ball_positions_m": np.round(rec.ball_positions_m, 6).tolist(),
        "ball_rgb": np.round(rec.ball_rgb, 6).tolist(),
        "visited_ball_px": [
            None if np.isnan(r).any() else np.round(r, 3).tolist() for r in rec.visited_ball_px
        ],
        "visited_ball_diameter_px": [
            None if np.isnan(v) else round(float(v), 3) for v in rec.visited_ball_diameter_px
        ],
        "visible_balls": [int(v) for v in rec.visible_balls],
        "exposure_gain": None if rec.exposure_gain is None else np.round(rec.exposure_gain, 4).tolist(),
    }
    atomic_write(data_root / sim_relpath(job), json_bytes(sim))
    doc = sequence_document(
        job.sample_id,
        job.ball_count,
        job.entry.end,
        image_paths,
        rec.joints.tolist(),
        rec.labels.tolist(),
        timestamps,
    )
    atomic_write(data_root / str(metadata_relpath(job.ball_count, job.sample_id)), json_bytes(doc))
    return doc


def write_split_csvs(log: CollectionLog, splits_dir: Path, data_root: Path) -> dict[str, dict[int, int]]:
    """The log's split CSVs, rows built from the written sequence JSONs (for the official log: byte-identical to
    the official files)."""
    docs = read_documents(data_root, log.entries)
    counts: dict[str, dict[int, int]] = {}
    for split in WRITTEN_SPLITS:
        atomic_write(splits_dir / split_csv_name(split), csv_text(log, split, docs))
        per: dict[int, int] = {}
        for sid in log.layout.rows.get(split, ()):
            n = docs[sid]["ball_count"]
            per[n] = per.get(n, 0) + 1
        counts[split] = dict(sorted(per.items()))
    return counts
