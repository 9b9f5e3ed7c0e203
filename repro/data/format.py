"""The on-disk format of the real dataset (`ball_data_collection`, OSF), written and parsed here.

Layout (docs/official_code.md §1.2-§1.4)::

    <parent>/ball_data_collection/{N}_balls/metadata/<sample_id>_metadata.json
    <parent>/ball_data_collection/{N}_balls/images/<sample_id>/frame_<k>.jpg     (simulated data; the
                                                                                  real data's image names
                                                                                  are whatever its JSON says)
    <parent>/Tools_script/ball_counting_dataset_{train,train_50,train_10,val}.csv

Sequence JSON: `sample_id, ball_count, sequence_length, collection_time, frames[image_path, joints (7),
label, timestamp]`. CSV columns: `json_path, sample_id, ball_count, sequence_length, collection_time,
folder_name, relative_path`.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path, PurePosixPath
from typing import Any

DATA_DIR_NAME = "ball_data_collection"
SPLITS_DIR_NAME = "Tools_script"
CSV_COLUMNS: tuple[str, ...] = (
    "json_path",
    "sample_id",
    "ball_count",
    "sequence_length",
    "collection_time",
    "folder_name",
    "relative_path",
)
JSON_KEYS: tuple[str, ...] = ("sample_id", "ball_count", "sequence_length", "collection_time", "frames")
FRAME_KEYS: tuple[str, ...] = ("image_path", "joints", "label", "timestamp")
N_JOINTS = 7  # Franka Panda joint1..joint7
# A dataset's conditions (`dataset.conditions`): whose time and placement epoch each recording's lab conditions
# come from (`repro.data.generate.plan.plan_jobs`; docs/simulation.md "The lab over the week")
CONDITIONS = ("as_recorded", "shuffled", "fixed")


def max_sequence_length(max_count: int) -> int:
    """The most frames a recording may have: one per ball and the empty table's first frame, `max_count + 1`
    (11 in the real dataset, the length the official loaders pad to, docs/official_code.md §2)."""
    return int(max_count) + 1


def folder_name(ball_count: int) -> str:
    return f"{ball_count}_balls"


def metadata_relpath(ball_count: int, sample_id: str) -> PurePosixPath:
    """Path of a sequence JSON relative to the data root (the CSV's `relative_path`)."""
    return PurePosixPath(folder_name(ball_count), "metadata", f"{sample_id}_metadata.json")


def image_relpath(ball_count: int, sample_id: str, frame: int, ext: str = "jpg") -> PurePosixPath:
    return PurePosixPath(folder_name(ball_count), "images", sample_id, f"frame_{frame:02d}.{ext}")


def sample_id_for(time: dt.datetime) -> str:
    """`YYYYMMDD_HHMMSS_ffffff`, the official id format (docs/official_code.md §1.3)."""
    return time.strftime("%Y%m%d_%H%M%S_%f")


def sequence_document(
    sample_id: str,
    ball_count: int,
    collection_time: dt.datetime,
    image_paths: list[str],
    joints: list[list[float]],
    labels: list[int],
    timestamps: list[float],
) -> dict[str, Any]:
    """The JSON document of one sequence, keys in the official order."""
    frames = [
        {"image_path": p, "joints": [float(v) for v in q], "label": int(lab), "timestamp": float(t)}
        for p, q, lab, t in zip(image_paths, joints, labels, timestamps, strict=True)
    ]
    return {
        "sample_id": sample_id,
        "ball_count": int(ball_count),
        "sequence_length": len(frames),
        "collection_time": collection_time.isoformat(),
        "frames": frames,
    }


def parse_collection_time(value: object) -> dt.datetime:
    """A sequence's `collection_time`, the end of its recording: an ISO 8601 string (`datetime.fromisoformat`,
    as `sequence_document` writes it); a `ValueError` naming the value otherwise."""
    try:
        if isinstance(value, str):
            return dt.datetime.fromisoformat(value)
    except ValueError:
        pass
    raise ValueError(
        f"collection_time {value!r} is not an ISO 8601 date and time (YYYY-MM-DDTHH:MM:SS.ffffff)"
    )


def csv_row(doc: dict[str, Any]) -> dict[str, Any]:
    """The split-CSV row of a sequence document. `json_path` is relative to the data root's parent."""
    rel = metadata_relpath(doc["ball_count"], doc["sample_id"])
    return {
        "json_path": str(PurePosixPath(DATA_DIR_NAME) / rel),
        "sample_id": doc["sample_id"],
        "ball_count": doc["ball_count"],
        "sequence_length": doc["sequence_length"],
        "collection_time": doc["collection_time"],
        "folder_name": folder_name(doc["ball_count"]),
        "relative_path": str(rel),
    }


def resolve_image_path(data_root: Path, image_path: str) -> Path:
    """Where a frame's `image_path` points, on this machine.

    The real JSONs hold absolute paths of the recording machine that contain a component named exactly
    `ball_data_collection`; the part after it is relative to the data root (docs/official_code.md §1.4). A relative path
    is taken relative to the data root. The official loader's legacy `1_ball` -> `1_balls` substring
    replacement corrupts correct paths (docs/official_code.md §7.18); here only a whole path component `1_ball` is
    renamed, and only when the file does not exist as written.
    """
    parts = PurePosixPath(image_path.replace("\\", "/")).parts
    if DATA_DIR_NAME in parts:
        rel = parts[len(parts) - 1 - parts[::-1].index(DATA_DIR_NAME) + 1 :]
        path = data_root.joinpath(*rel)
    elif not PurePosixPath(image_path).is_absolute():
        path = data_root.joinpath(*parts)
    else:
        path = Path(image_path)
    if not path.exists() and "1_ball" in path.parts:
        fixed = Path(*("1_balls" if p == "1_ball" else p for p in path.parts))
        if fixed.exists():
            return fixed
    return path
