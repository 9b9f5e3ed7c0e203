"""`repro simulate`: record the counting dataset in simulation and write it in the real data's format.

Determinism: every sequence has its own seed, `[seed, ball_count, index]`, so the output is the same
byte for byte whatever the number of worker processes and in whatever order they finish. Writes are
atomic (temporary file, then rename) and the sequence JSON is written last, so an interrupted run is
resumed by running the same command again: finished sequences are kept, the rest are recorded.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import json
import multiprocessing
import os
import platform
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from repro.data.errors import DatasetError
from repro.data.format import (
    CSV_COLUMNS,
    DATA_DIR_NAME,
    SPLITS_DIR_NAME,
    csv_row,
    image_relpath,
    metadata_relpath,
    sample_id_for,
    sequence_document,
)
from repro.data.splits import SPLITS, plan_splits, sequence_counts, split_csv_name, split_sizes

COLLECTION_START = dt.datetime(2025, 6, 20, 9, 0, 0)  # the real recordings are dated 2025-06-20..26
SECONDS_PER_SEQUENCE = 60.0
GENERATION_FILE = "generation.json"
MANIFEST_FILE = "manifest.json"


@dataclasses.dataclass(frozen=True)
class SimulateConfig:
    out_dir: Path
    seed: int = 0
    workers: int = 2
    width: int = 640
    height: int = 480
    distribution: str = "zipf"
    max_count: int = 10
    total: int | None = None
    jpeg_quality: int = 95
    progress: bool = True

    def identity(self) -> dict[str, Any]:
        """What determines the bytes written (not how many workers write them)."""
        return {
            "seed": self.seed,
            "width": self.width,
            "height": self.height,
            "distribution": self.distribution,
            "max_count": self.max_count,
            "total": self.total,
            "jpeg_quality": self.jpeg_quality,
            "image_format": "jpg",
        }


@dataclasses.dataclass(frozen=True)
class Job:
    ball_count: int
    index: int
    splits: tuple[str, ...]
    seed: tuple[int, int, int]
    start: dt.datetime

    @property
    def sample_id(self) -> str:
        return sample_id_for(self.start)


def plan_jobs(cfg: SimulateConfig) -> list[Job]:
    counts = sequence_counts(cfg.distribution, cfg.max_count, cfg.total)
    jobs = []
    for g, planned in enumerate(plan_splits(counts, cfg.seed)):
        rng = np.random.default_rng([cfg.seed, 104729, planned.ball_count, planned.index])
        offset = g * SECONDS_PER_SEQUENCE + float(rng.uniform(0, 30)) + int(rng.integers(0, 1_000_000)) * 1e-6
        start = COLLECTION_START + dt.timedelta(seconds=round(offset, 6))
        jobs.append(
            Job(
                planned.ball_count,
                planned.index,
                planned.splits,
                (cfg.seed, planned.ball_count, planned.index),
                start,
            )
        )
    return jobs


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def _json_bytes(obj: Any) -> bytes:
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


# --- worker side ---------------------------------------------------------------------------------
_RECORDER = None


def _init_worker(width: int, height: int, max_balls: int) -> None:
    global _RECORDER
    from multiprocessing.util import Finalize

    from repro.sim import CountingRecorder

    _RECORDER = CountingRecorder(width=width, height=height, max_balls=max_balls)
    Finalize(_RECORDER, _RECORDER.close, exitpriority=10)


def _record(job: Job, data_root: Path, jpeg_quality: int) -> tuple[str, int]:
    rec = _RECORDER.record(job.ball_count, list(job.seed))
    write_sequence(job, rec, data_root, jpeg_quality)
    return job.sample_id, len(rec.frames)


def write_sequence(job: Job, rec: Any, data_root: Path, jpeg_quality: int = 95) -> dict[str, Any]:
    """Write one recorded episode (`repro.sim.EpisodeRecord`): images, simulation sidecar, then the JSON."""
    import cv2

    rng = np.random.default_rng([*job.seed, 15485863])
    step_s = 3.0 + rng.uniform(0.0, 1.5, size=job.ball_count)
    t0 = job.start.timestamp()
    timestamps = [round(t0 + float(t), 6) for t in np.concatenate([[0.0], np.cumsum(step_s)])]
    image_paths = []
    for k, frame in enumerate(rec.frames):
        rel = image_relpath(job.ball_count, job.sample_id, k)
        ok, buf = cv2.imencode(
            ".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]
        )
        if not ok:
            raise RuntimeError(f"JPEG encoding failed for {rel}")
        _atomic_write(data_root / str(rel), buf.tobytes())
        image_paths.append(f"{DATA_DIR_NAME}/{rel}")
    sim = {
        "sample_id": job.sample_id,
        "seed": list(job.seed),
        "ball_positions_m": np.round(rec.ball_positions_m, 6).tolist(),
        "ball_rgb": np.round(rec.ball_rgb, 6).tolist(),
        "visited_ball_px": [
            None if np.isnan(r).any() else np.round(r, 3).tolist() for r in rec.visited_ball_px
        ],
    }
    _atomic_write(data_root / sim_relpath(job), _json_bytes(sim))
    end = job.start + dt.timedelta(seconds=round(timestamps[-1] - t0 + 1.0, 6))
    doc = sequence_document(
        job.sample_id, job.ball_count, end, image_paths, rec.joints.tolist(), rec.labels.tolist(), timestamps
    )
    _atomic_write(data_root / str(metadata_relpath(job.ball_count, job.sample_id)), _json_bytes(doc))
    return doc


def _record_star(args: tuple[Job, Path, int]) -> tuple[str, int]:
    return _record(*args)


# --- driver --------------------------------------------------------------------------------------
def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("repro", "mujoco", "dm-control", "mujoco-menagerie", "numpy", "opencv-python-headless"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    try:
        import mujoco_menagerie

        out["menagerie_commit"] = mujoco_menagerie.commit()
    except Exception:  # noqa: BLE001 - provenance only
        pass
    return out


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _check_out_dir(cfg: SimulateConfig) -> None:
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
        _atomic_write(gen, _json_bytes(cfg.identity()))


def write_split_csvs(jobs: Iterable[Job], splits_dir: Path, data_root: Path) -> dict[str, dict[int, int]]:
    rows: dict[str, list[dict[str, Any]]] = {s: [] for s in SPLITS}
    for job in sorted(jobs, key=lambda j: (j.ball_count, j.sample_id)):
        doc = json.loads((data_root / str(metadata_relpath(job.ball_count, job.sample_id))).read_text())
        for split in job.splits:
            rows[split].append(csv_row(doc))
    counts: dict[str, dict[int, int]] = {}
    for split, items in rows.items():
        lines = [",".join(CSV_COLUMNS)] + [",".join(str(r[c]) for c in CSV_COLUMNS) for r in items]
        _atomic_write(splits_dir / split_csv_name(split), ("\n".join(lines) + "\n").encode())
        per: dict[int, int] = {}
        for r in items:
            per[r["ball_count"]] = per.get(r["ball_count"], 0) + 1
        counts[split] = dict(sorted(per.items()))
    return counts


def simulate(cfg: SimulateConfig) -> dict[str, Any]:
    """Generate (or finish generating) the dataset; return its manifest."""
    data_root = cfg.out_dir / DATA_DIR_NAME
    splits_dir = cfg.out_dir / SPLITS_DIR_NAME
    jobs = plan_jobs(cfg)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    _check_out_dir(cfg)
    pending = [j for j in jobs if not is_done(j, data_root)]
    n_frames_new = sum(j.ball_count + 1 for j in pending)
    t0 = time.perf_counter()
    if pending:
        print(
            f"[simulate] {len(pending)} of {len(jobs)} sequences to record ({n_frames_new} frames, "
            f"{cfg.width}x{cfg.height}) with {cfg.workers} worker(s) into {data_root}",
            flush=True,
        )
        # Fail here, with the message, if the robot model cannot be had (a worker whose initialiser
        # fails only breaks the pool).
        from repro.sim.robot import panda_model_path

        panda_model_path()
        args = [(j, data_root, cfg.jpeg_quality) for j in pending]
        bar = tqdm(total=len(pending), desc="simulate", unit="seq", disable=not cfg.progress)
        if cfg.workers <= 1:
            _init_worker(cfg.width, cfg.height, cfg.max_count)
            try:
                for a in args:
                    _record_star(a)
                    bar.update()
            finally:
                _RECORDER.close()
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                cfg.workers,
                mp_context=ctx,
                initializer=_init_worker,
                initargs=(cfg.width, cfg.height, cfg.max_count),
            ) as pool:
                for future in as_completed([pool.submit(_record_star, a) for a in args]):
                    future.result()
                    bar.update()
        bar.close()
    elapsed = time.perf_counter() - t0
    split_counts = write_split_csvs(jobs, splits_dir, data_root)
    files: dict[str, str] = {}
    for job in jobs:
        for path in sequence_files(job, data_root):
            files[path.relative_to(cfg.out_dir).as_posix()] = _sha256(path)
    for split in SPLITS:
        path = splits_dir / split_csv_name(split)
        files[path.relative_to(cfg.out_dir).as_posix()] = _sha256(path)
    dataset_hash = hashlib.sha256(
        "".join(f"{k}:{v}\n" for k, v in sorted(files.items())).encode()
    ).hexdigest()
    counts = sequence_counts(cfg.distribution, cfg.max_count, cfg.total)
    manifest = {
        "generator": "repro simulate",
        "settings": cfg.identity(),
        "packages": package_versions(),
        "n_sequences": len(jobs),
        "n_frames": sum(j.ball_count + 1 for j in jobs),
        "sequences_per_count": {str(k): v for k, v in counts.items()},
        "planned_split_sizes": {str(k): v for k, v in split_sizes(counts).items()},
        "split_counts": {s: {str(k): v for k, v in c.items()} for s, c in split_counts.items()},
        "dataset_sha256": dataset_hash,
        "files": dict(sorted(files.items())),
    }
    _atomic_write(cfg.out_dir / MANIFEST_FILE, _json_bytes(manifest))
    if pending:
        timing = {
            "sequences": len(pending),
            "frames": n_frames_new,
            "wall_s": round(elapsed, 2),
            "frames_per_s": round(n_frames_new / elapsed, 2),
            "workers": cfg.workers,
            "size": f"{cfg.width}x{cfg.height}",
        }
        _atomic_write(cfg.out_dir / "generation_timing.json", _json_bytes(timing))
        print(
            f"[simulate] recorded {len(pending)} sequences / {n_frames_new} frames in {elapsed:.1f} s "
            f"({n_frames_new / elapsed:.1f} frames/s)",
            flush=True,
        )
    else:
        print(
            f"[simulate] {len(jobs)} sequences already present in {data_root}; nothing to record", flush=True
        )
    print(
        f"[simulate] manifest {cfg.out_dir / MANIFEST_FILE} (dataset sha256 {dataset_hash[:16]})", flush=True
    )
    return manifest
