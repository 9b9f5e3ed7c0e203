"""A dataset's identity and record: `generation.json` (the settings that determine the bytes, which guards the
folder against other settings) and `manifest.json` (settings, package versions, counts per split, the sha256 of
every file and of the whole dataset)."""

from __future__ import annotations

import hashlib
import json
import platform
from pathlib import Path
from typing import Any

from repro import provenance
from repro.data.collection_log import CollectionLog
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME, SPLITS_DIR_NAME
from repro.data.generate.config import SimulateConfig
from repro.data.generate.plan import Job
from repro.data.generate.write import atomic_write, json_bytes, sequence_files
from repro.data.splits import WRITTEN_SPLITS, split_csv_name

GENERATION_FILE = "generation.json"
MANIFEST_FILE = "manifest.json"
SIM_PACKAGES = ("repro", "mujoco", "dm-control", "mujoco-menagerie", "numpy", "opencv-python-headless")


def package_versions() -> dict[str, str]:
    """The manifest's provenance: Python, the simulator's packages and the Menagerie commit."""
    out = {"python": platform.python_version(), **provenance.package_versions(SIM_PACKAGES)}
    try:
        import mujoco_menagerie

        out["menagerie_commit"] = mujoco_menagerie.commit()
    except Exception:  # noqa: BLE001 - provenance only
        pass
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def check_out_dir(cfg: SimulateConfig) -> None:
    """Write `generation.json` into a new folder; refuse a folder whose dataset was generated with other settings."""
    gen = cfg.out_dir / GENERATION_FILE
    if gen.is_file():
        previous = json.loads(gen.read_text())
        if previous != cfg.identity():
            diff = {k: (previous.get(k), v) for k, v in cfg.identity().items() if previous.get(k) != v}
            raise DatasetError(
                gen,
                f"{cfg.out_dir} holds a dataset generated with other settings {diff} (was, now); "
                "choose another out_dir or delete that folder",
            )
    else:
        atomic_write(gen, json_bytes(cfg.identity()))


def write_manifest(
    cfg: SimulateConfig, log: CollectionLog, jobs: list[Job], split_counts: dict[str, dict[int, int]]
) -> dict[str, Any]:
    """Write `manifest.json` of the dataset of ``jobs`` (every recording of ``log``, written) and return it."""
    data_root = cfg.out_dir / DATA_DIR_NAME
    splits_dir = cfg.out_dir / SPLITS_DIR_NAME
    files: dict[str, str] = {}
    for job in jobs:
        for path in sequence_files(job, data_root):
            files[path.relative_to(cfg.out_dir).as_posix()] = _sha256(path)
    for split in WRITTEN_SPLITS:
        path = splits_dir / split_csv_name(split)
        files[path.relative_to(cfg.out_dir).as_posix()] = _sha256(path)
    dataset_hash = hashlib.sha256(
        "".join(f"{k}:{v}\n" for k, v in sorted(files.items())).encode()
    ).hexdigest()
    counts = log.counts()
    manifest = {
        "generator": "repro simulate",
        "settings": cfg.identity(),
        "packages": package_versions(),
        "log": log.source,
        "n_sequences": len(jobs),
        "n_frames": sum(j.ball_count + 1 for j in jobs),
        "sequences_per_count": {str(k): v for k, v in counts.items()},
        "split_counts": {s: {str(k): v for k, v in c.items()} for s, c in split_counts.items()},
        "dataset_sha256": dataset_hash,
        "files": dict(sorted(files.items())),
    }
    atomic_write(cfg.out_dir / MANIFEST_FILE, json_bytes(manifest))
    return manifest
