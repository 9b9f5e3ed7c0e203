"""`repro simulate`: record the counting dataset in simulation and write it in the real data's format.

The dataset replays a collection log (`repro.data.collection_log`): for `dataset=paper`, one simulated twin of
every real recording (same sample_id, count, start and end time, splits), in a lab whose light and placements
follow the clock of the real week (`repro.sim.lab`, `dataset.conditions`).

Determinism: every recording has its own seed, `[seed, date, time, microseconds]` of its sample_id, so the output
is the same byte for byte whatever the number of worker processes, in whatever order they finish, and for a
recording regenerated alone (`dataset.sample_ids=[...]`). Writes are
atomic (temporary file, then rename) and the sequence JSON is written last, so an interrupted run is
resumed by running the same command again: finished sequences are kept, the rest are recorded.
"""

from __future__ import annotations

import copy
import dataclasses
import datetime as dt
import functools
import hashlib
import json
import multiprocessing
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

from repro import provenance
from repro.data.collection_log import (
    CollectionLog,
    LogEntry,
    csv_text,
    official_log,
    read_documents,
    select,
    synthetic_log,
)
from repro.data.errors import DatasetConfigError, DatasetError
from repro.data.format import (
    CONDITIONS,
    DATA_DIR_NAME,
    SPLITS_DIR_NAME,
    image_relpath,
    metadata_relpath,
    sequence_document,
)
from repro.data.splits import WRITTEN_SPLITS, sequence_counts, split_csv_name
from repro.process import watch_parent
from repro.progress import progress_bar

GENERATION_FILE = "generation.json"
MANIFEST_FILE = "manifest.json"
# Version of the simulated lab (scene, lab model, camera response, layouts). Part of a dataset's identity, so a
# dataset made by another version is never mistaken for this one.
SIM_VERSION = 2
# The real log's clock is the lab's local time, British Summer Time; frame timestamps are POSIX seconds of it.
LAB_TIMEZONE = dt.timezone(dt.timedelta(hours=1), "BST")
FRAME_TAIL_S = 0.5  # from the last frame to the end of a recording (the log's collection_time), at most


def _from_yaml(name: str) -> Any:
    """A `SimulateConfig` field whose default is the YAML's (`yaml_defaults`)."""
    return dataclasses.field(default_factory=lambda: copy.deepcopy(yaml_defaults()[name]))


@dataclasses.dataclass(frozen=True)
class SimulateConfig:
    """What `repro simulate` records. A field left out takes its value from conf/dataset/paper.yaml (the
    dataset) or conf/simulate.yaml (`workers`, `progress`): the YAML is the one place of every default."""

    out_dir: Path
    seed: int = _from_yaml("seed")
    workers: int = _from_yaml("workers")
    width: int = _from_yaml("width")
    height: int = _from_yaml("height")
    distribution: str = _from_yaml("distribution")
    max_count: int = _from_yaml("max_count")
    total: int | None = _from_yaml("total")
    jpeg_quality: int = _from_yaml("jpeg_quality")
    progress: bool = _from_yaml("progress")
    # One of CONDITIONS (docs/simulation.md, "The lab over the week"); `fixed`: every recording gets the
    # conditions of `fixed_sample_id` (None: the log's middle recording).
    conditions: str = _from_yaml("conditions")
    fixed_sample_id: str | None = _from_yaml("fixed_sample_id")
    # None: the simulator's defaults (repro.sim.task.VIEW_DISTANCE_RANGE_M, every layout family equally likely).
    view_distance_m: tuple[float, float] | None = _from_yaml("view_distance_m")
    layouts: tuple[tuple[str, float], ...] | None = _from_yaml("layouts")
    sample_ids: tuple[str, ...] = _from_yaml("sample_ids")  # record only these recordings of the log

    def __post_init__(self) -> None:
        check_conditions(self.conditions)
        if self.view_distance_m is not None:
            object.__setattr__(self, "view_distance_m", tuple(float(v) for v in self.view_distance_m))
        if self.layouts is not None:
            layouts = self.layouts.items() if hasattr(self.layouts, "items") else self.layouts
            object.__setattr__(self, "layouts", tuple((str(k), float(v)) for k, v in layouts))
        object.__setattr__(self, "sample_ids", tuple(normalise_sample_id(v) for v in self.sample_ids))

    @property
    def uses_official_log(self) -> bool:
        """The paper's dataset replays the real log; any other setting gets a synthetic log."""
        return self.distribution == "zipf" and self.max_count == 10 and self.total in (None, 1188)

    def identity(self) -> dict[str, Any]:
        """What determines the bytes written (not how many workers write them, nor which of them are asked for)."""
        return {
            "seed": self.seed,
            "width": self.width,
            "height": self.height,
            "distribution": self.distribution,
            "max_count": self.max_count,
            "total": self.total,
            "jpeg_quality": self.jpeg_quality,
            "image_format": "jpg",
            "log": "official" if self.uses_official_log else "synthetic",
            "conditions": self.conditions,
            "fixed_sample_id": self.fixed_sample_id if self.conditions == "fixed" else None,
            "view_distance_m": None if self.view_distance_m is None else list(self.view_distance_m),
            "layouts": None if self.layouts is None else dict(self.layouts),
            "sim_version": SIM_VERSION,
        }


def normalise_sample_id(value: Any) -> str:
    """A sample_id as given on the command line: Hydra reads `20250620_185247_695732` as the integer
    20250620185247695732 (underscores are digit separators there), so 20 digits are split back into the id."""
    text = str(value)
    if isinstance(value, int) and text.isdigit() and len(text) == 20:
        return f"{text[:8]}_{text[8:14]}_{text[14:]}"
    return text


# The run-time options of `repro simulate` (conf/simulate.yaml), not keys of a dataset.
RUNTIME_FIELDS = ("workers", "progress")
# Keys of a dataset config that say what the dataset is (run tags, `repro check-data`), not how to record it.
DESCRIPTIVE_KEYS = ("name", "simulated")


@functools.cache
def yaml_defaults() -> dict[str, Any]:
    """`SimulateConfig`'s defaults: the keys of conf/dataset/paper.yaml and conf/simulate.yaml that name a field
    (all but `out_dir`, which the YAML writes with the `${runs_dir:}` resolver)."""
    from omegaconf import OmegaConf

    from repro.config import conf_dir

    fields = {f.name for f in dataclasses.fields(SimulateConfig)} - {"out_dir"}
    values: dict[str, Any] = {}
    for path in (conf_dir() / "dataset" / "paper.yaml", conf_dir() / "simulate.yaml"):
        values |= {k: v for k, v in OmegaConf.to_container(OmegaConf.load(path)).items() if k in fields}
    missing = sorted(fields - set(values))
    if missing:
        raise DatasetConfigError(
            conf_dir() / "dataset" / "paper.yaml",
            f"no default for {', '.join(missing)} (nor in simulate.yaml)",
        )
    return values


def _config_source(values: dict[str, Any]) -> Path | str:
    """Where a dataset config comes from, for messages: conf/dataset/<name>.yaml (with any overrides)."""
    from repro.config import conf_dir, repo_relative

    path = conf_dir() / "dataset" / f"{values.get('name')}.yaml"
    return repo_relative(path) if path.is_file() else "the dataset config"


def simulate_config(dataset: Any, **runtime: Any) -> SimulateConfig:
    """A `SimulateConfig` from a dataset config (conf/dataset/*.yaml, composed with the command line's
    overrides) plus run-time options (workers, progress). A key the generator does not know (a typo) and a
    value it refuses are a `DatasetConfigError` naming the file and the key."""
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(dataset, resolve=True) if OmegaConf.is_config(dataset) else dict(dataset)
    source = _config_source(values)
    known = {f.name for f in dataclasses.fields(SimulateConfig)} - set(RUNTIME_FIELDS)
    unknown = sorted(set(values) - known - set(DESCRIPTIVE_KEYS))
    if unknown:
        raise DatasetConfigError(
            source,
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(f'dataset.{k}' for k in unknown)}; "
            f"known keys: {', '.join(sorted(known | set(DESCRIPTIVE_KEYS)))}",
        )
    if values.get("out_dir") is None:
        raise DatasetConfigError(source, "dataset.out_dir is not set")
    kwargs = {k: v for k, v in values.items() if k in known}
    kwargs["out_dir"] = Path(kwargs["out_dir"])
    try:
        return SimulateConfig(**kwargs, **runtime)
    except ValueError as err:
        raise DatasetConfigError(source, str(err)) from err


def check_conditions(conditions: str) -> str:
    if conditions not in CONDITIONS:
        raise ValueError(
            f"dataset.conditions={conditions!r} is not a known condition; known: {', '.join(CONDITIONS)}"
        )
    return conditions


@dataclasses.dataclass(frozen=True)
class Job:
    """One recording to make: the log entry and whose time (and placement epoch) its lab conditions come from."""

    entry: LogEntry
    seed: tuple[int, ...]
    conditions_from: str  # sample_id of the recording whose time gives the conditions
    conditions_time: dt.datetime
    epoch: int
    epoch_start: dt.datetime

    @property
    def sample_id(self) -> str:
        return self.entry.sample_id

    @property
    def ball_count(self) -> int:
        return self.entry.ball_count

    @property
    def splits(self) -> tuple[str, ...]:
        return self.entry.splits

    @property
    def start(self) -> dt.datetime:
        return self.entry.start


def collection_log(cfg: SimulateConfig) -> CollectionLog:
    if cfg.uses_official_log:
        return official_log()
    return synthetic_log(sequence_counts(cfg.distribution, cfg.max_count, cfg.total), cfg.seed)


def recording_seed(seed: int, sample_id: str) -> tuple[int, ...]:
    """A recording's seed from its sample_id alone (date, time, microseconds), so it can be regenerated alone."""
    day, clock, micro = sample_id.split("_")
    return (int(seed), int(day), int(clock), int(micro))


def plan_jobs(cfg: SimulateConfig, log: CollectionLog | None = None) -> list[Job]:
    """One job per log entry (time order). `as_recorded`: the conditions of its own time and placement epoch;
    `shuffled`: those of another recording, by a random permutation of the log (same variety, no relation to the
    count); `fixed`: those of one recording for all."""
    log = log or collection_log(cfg)
    entries = log.entries
    epochs, epoch_starts = log.epochs(), log.epoch_starts()
    n = len(entries)
    if cfg.conditions == "as_recorded":
        donors = np.arange(n)
    elif cfg.conditions == "shuffled":
        donors = np.random.default_rng([cfg.seed, 49157]).permutation(n)
    elif cfg.conditions == "fixed":
        ids = [e.sample_id for e in entries]
        if cfg.fixed_sample_id is None:
            k = n // 2
        elif cfg.fixed_sample_id in ids:
            k = ids.index(cfg.fixed_sample_id)
        else:
            raise ValueError(
                f"dataset.fixed_sample_id={cfg.fixed_sample_id!r} is not in the {log.source} log"
            )
        donors = np.full(n, k)
    else:  # a name that no rule above handles is refused, never taken for one of them
        check_conditions(cfg.conditions)
        raise ValueError(f"dataset.conditions={cfg.conditions!r} has no rule in plan_jobs")
    jobs = [
        Job(
            entry=e,
            seed=recording_seed(cfg.seed, e.sample_id),
            conditions_from=entries[d].sample_id,
            conditions_time=entries[d].start,
            epoch=epochs[d],
            epoch_start=epoch_starts[d],
        )
        for e, d in zip(entries, donors, strict=True)
    ]
    if cfg.sample_ids:
        wanted = {e.sample_id for e in select(log, cfg.sample_ids)}
        jobs = [j for j in jobs if j.sample_id in wanted]
    return jobs


def frame_timestamps(job: Job) -> list[float]:
    """POSIX seconds of the N + 1 frames, spread over the recording's real duration: the home frame at the start,
    the visits at random intervals (each about the same length), the last one shortly before the end."""
    n = job.ball_count
    rng = np.random.default_rng([*job.seed, 15485863])
    duration = job.entry.duration_s
    tail = min(FRAME_TAIL_S, 0.05 * duration)
    steps = rng.gamma(6.0, 1.0, size=n)
    offsets = np.concatenate([[0.0], np.cumsum(steps) / steps.sum() * (duration - tail)])
    t0 = job.start.replace(tzinfo=LAB_TIMEZONE).timestamp()
    return [round(t0 + float(t), 6) for t in offsets]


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
_LAB = None


def _init_worker(cfg: SimulateConfig) -> None:
    global _RECORDER, _LAB
    from multiprocessing.util import Finalize

    from repro.sim import CountingRecorder
    from repro.sim.lab import LabWeek

    options: dict[str, Any] = {}
    if cfg.view_distance_m is not None:
        options["view_distance_m"] = cfg.view_distance_m
    if cfg.layouts is not None:
        options["layouts"] = dict(cfg.layouts)
    _RECORDER = CountingRecorder(width=cfg.width, height=cfg.height, max_balls=cfg.max_count, **options)
    _LAB = LabWeek(seed=cfg.seed, max_balls=cfg.max_count)
    Finalize(_RECORDER, _RECORDER.close, exitpriority=10)
    if multiprocessing.parent_process() is not None:
        # a worker whose driver is gone (killed, not interrupted) stops instead of rendering on as an orphan
        watch_parent(lambda: os._exit(1))


def lab_conditions(job: Job, lab: Any) -> Any:
    """The job's `repro.sim.lab.LabConditions`: the lab at its donor's time, in its donor's placement epoch."""
    return lab.conditions(
        job.conditions_time.replace(tzinfo=None),
        job.epoch,
        job.epoch_start.replace(tzinfo=LAB_TIMEZONE),
    )


def _record(job: Job, data_root: Path, jpeg_quality: int) -> tuple[str, int]:
    conditions = lab_conditions(job, _LAB)
    rec = _RECORDER.record(job.ball_count, list(job.seed), conditions)
    write_sequence(job, rec, data_root, jpeg_quality, conditions.summary())
    return job.sample_id, len(rec.frames)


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
        _atomic_write(data_root / str(rel), buf.tobytes())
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
    _atomic_write(data_root / sim_relpath(job), _json_bytes(sim))
    doc = sequence_document(
        job.sample_id,
        job.ball_count,
        job.entry.end,
        image_paths,
        rec.joints.tolist(),
        rec.labels.tolist(),
        timestamps,
    )
    _atomic_write(data_root / str(metadata_relpath(job.ball_count, job.sample_id)), _json_bytes(doc))
    return doc


def _record_star(args: tuple[Job, Path, int]) -> tuple[str, int]:
    return _record(*args)


# --- driver --------------------------------------------------------------------------------------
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


def write_split_csvs(log: CollectionLog, splits_dir: Path, data_root: Path) -> dict[str, dict[int, int]]:
    """The log's split CSVs, rows built from the written sequence JSONs (for the official log: byte-identical to
    the official files)."""
    docs = read_documents(data_root, log.entries)
    counts: dict[str, dict[int, int]] = {}
    for split in WRITTEN_SPLITS:
        _atomic_write(splits_dir / split_csv_name(split), csv_text(log, split, docs))
        per: dict[int, int] = {}
        for sid in log.layout.rows.get(split, ()):
            n = docs[sid]["ball_count"]
            per[n] = per.get(n, 0) + 1
        counts[split] = dict(sorted(per.items()))
    return counts


def simulate(cfg: SimulateConfig) -> dict[str, Any]:
    """Generate (or finish generating) the dataset; return its manifest."""
    data_root = cfg.out_dir / DATA_DIR_NAME
    splits_dir = cfg.out_dir / SPLITS_DIR_NAME
    log = collection_log(cfg)
    jobs = plan_jobs(cfg, log)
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
        bar = progress_bar(total=len(pending), desc="simulate", unit="seq", disable=not cfg.progress)
        if cfg.workers <= 1:
            _init_worker(cfg)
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
                initargs=(cfg,),
            ) as pool:
                for future in as_completed([pool.submit(_record_star, a) for a in args]):
                    future.result()
                    bar.update()
        bar.close()
    elapsed = time.perf_counter() - t0
    if cfg.sample_ids:
        everything = plan_jobs(dataclasses.replace(cfg, sample_ids=()), log)
        missing = sum(not is_done(j, data_root) for j in everything)
        if missing:
            print(
                f"[simulate] recorded {len(jobs)} named recording(s) in {elapsed:.1f} s; {missing} of "
                f"{len(everything)} recordings of the log are not in {data_root}, so the split CSVs and the "
                "manifest are written once they all are",
                flush=True,
            )
            return {"sample_ids": list(cfg.sample_ids), "missing": missing}
        jobs = everything
    split_counts = write_split_csvs(log, splits_dir, data_root)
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
