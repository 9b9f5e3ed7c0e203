"""A recording process of `repro simulate`: its simulator and lab (made once per process), and the recording
of one job into the dataset."""

from __future__ import annotations

import multiprocessing
import os
from pathlib import Path
from typing import Any

from repro.data.generate.config import SimulateConfig
from repro.data.generate.plan import Job, lab_conditions
from repro.data.generate.write import write_sequence
from repro.process import watch_parent

_RECORDER = None  # this process's simulator (`init_worker`)
_LAB = None  # this process's lab over the week


def init_worker(cfg: SimulateConfig) -> None:
    """Make this process's simulator and lab (a pool's initializer, or the driver itself with one worker)."""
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


def _record(job: Job, data_root: Path, jpeg_quality: int) -> tuple[str, int]:
    conditions = lab_conditions(job, _LAB)
    rec = _RECORDER.record(job.ball_count, list(job.seed), conditions)
    write_sequence(job, rec, data_root, jpeg_quality, conditions.summary())
    return job.sample_id, len(rec.frames)


def record_job(args: tuple[Job, Path, int]) -> tuple[str, int]:
    """Record and write one job, ``(job, data_root, jpeg_quality)``; returns its sample_id and frame count."""
    return _record(*args)


def close_worker() -> None:
    """Close this process's simulator (the driver's, when it recorded with one worker)."""
    _RECORDER.close()
