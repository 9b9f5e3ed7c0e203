"""The MLflow run of one training run, from the decision to train to its end status: `TrackedRun`.

    with TrackedRun(tracker, key, name, checkpoint_dir, log_path, describe=...) as run:
        if run.state in (SKIPPED, BUSY):
            return ...                      # nothing to train
        trainer.fit(..., ckpt_path=run.resume_from)
        run.log_artifact(path, "checkpoints")
    # FINISHED on a clean exit; KILLED on KeyboardInterrupt or SystemExit, FAILED on any other exception (tag
    # `error`); the run's library log is logged as `logs/train.log` in every case but a full disk; `end_status`
    # is the status written (None where the store could not be written: the run stays RUNNING, resumable)

The decision, made on entering:

- another process holds the cell's lock file (`<checkpoint root>/<key>.lock`): BUSY, nothing is touched;
- the cell has a run that counts (`repro.tracking.identity.counted_run`: the newest FINISHED one) and
  `skip_finished`: SKIPPED, with that run's id and best metrics;
- an unfinished run and `last.ckpt` in the checkpoint folder, and `resume`: RESUMED into the newest unfinished
  run from `last.ckpt` (the other unfinished runs are deleted);
- otherwise NEW: unfinished runs (one that died before its first checkpoint) are deleted, the checkpoint folder
  is emptied and a run is created from `describe()` (tags, params, dict artifacts).

Every store write goes through `repro.tracking.retry.retry` (the `repro.tracking.client.Tracker`'s). The
end-status writes after an interrupt first release the store connection that an interrupted write may have left
open (`repro.tracking.retry.release_interrupted_writes`).
"""

from __future__ import annotations

import dataclasses
import fcntl
import shutil
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from repro.diskfull import is_disk_full
from repro.tracking.client import Tracker
from repro.tracking.identity import counted_run
from repro.tracking.retry import release_interrupted_writes

NEW, RESUMED, SKIPPED, BUSY = "new", "resumed", "skipped", "busy"


@dataclasses.dataclass
class RunDescription:
    """What a new run is created with: its tags, its params and dict artifacts (`{"config.json": {...}}`)."""

    tags: dict[str, str]
    params: dict[str, str]
    dicts: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class SystemMetrics:
    """MLflow's system metrics monitor for the run (CPU, memory) every `interval_s` seconds."""

    uri: str
    interval_s: float


def _lock(path: Path) -> IO[str] | None:
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "w")  # noqa: SIM115 - held for the whole run
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


class TrackedRun:
    """The MLflow run of the training run with key ``key`` (see the module's docstring): entering decides and
    claims it, leaving marks its end status.

    checkpoint_dir: the run's checkpoint folder (`last.ckpt`, `best.ckpt`, captures); its lock file is beside it.
    log_path: the run's library log (`repro.training.runlog`), logged as `logs/train.log`.
    describe: what a new run is created with (called only when one is).
    keep_checkpoints: keep the checkpoint folder after the run finished (else it and the log are removed).
    """

    def __init__(
        self,
        tracker: Tracker,
        key: str,
        name: str,
        checkpoint_dir: str | Path,
        log_path: str | Path,
        describe: Callable[[], RunDescription],
        *,
        skip_finished: bool = True,
        resume: bool = True,
        keep_checkpoints: bool = False,
        system_metrics: SystemMetrics | None = None,
    ) -> None:
        self.tracker = tracker
        self.key = key
        self.name = name
        self.checkpoint_dir = Path(checkpoint_dir)
        self.log_path = Path(log_path)
        self.describe = describe
        self.skip_finished = skip_finished
        self.resume = resume
        self.keep_checkpoints = keep_checkpoints
        self.system_metrics = system_metrics
        self.state: str | None = None
        self.run_id: str | None = None
        self.resume_from: Path | None = None
        self.best: dict[str, float] = {}  # a SKIPPED run's best/* metrics
        self.end_status: str | None = None  # the status written to the store on leaving (None: not written)
        self._lock: IO[str] | None = None
        self._monitor: Any = None

    @property
    def training(self) -> bool:
        """True when the run is to be trained (NEW or RESUMED)."""
        return self.state in (NEW, RESUMED)

    # --- entering: the decision ---------------------------------------------------------------------------
    def __enter__(self) -> TrackedRun:
        self._lock = _lock(self.checkpoint_dir.parent / f"{self.key}.lock")
        if self._lock is None:
            print(
                f"[train] {self.name} ({self.key}) is being trained by another process; skipping", flush=True
            )
            self.state = BUSY
            return self
        try:
            self._decide()
            if self.training and self.system_metrics is not None:
                self._start_monitor()
        except BaseException as err:
            if (
                self.training and self.run_id is not None
            ):  # created, then its description could not be written
                self._mark_stopped(err)
            self._unlock()
            raise
        return self

    def _decide(self) -> None:
        tracker = self.tracker
        runs = tracker.find_runs(self.key)
        counted = counted_run(runs)
        if counted is not None and self.skip_finished:
            self.state, self.run_id = SKIPPED, counted.info.run_id
            self.best = {k: v for k, v in counted.data.metrics.items() if k.startswith("best/")}
            print(f"[train] {self.name} already finished (run {self.run_id}); skipping", flush=True)
            shutil.rmtree(self.log_path.parent, ignore_errors=True)  # nothing trained: no log
            return
        last = self.checkpoint_dir / "last.ckpt"
        unfinished = [r for r in runs if r.info.status != "FINISHED"]
        if unfinished and last.is_file() and self.resume:
            self.state, self.run_id, self.resume_from = RESUMED, unfinished[0].info.run_id, last
            for stale in unfinished[1:]:
                tracker.delete(stale.info.run_id)
            tracker.mark_running(self.run_id)
            print(f"[train] resuming {self.name} (run {self.run_id}) from {last}", flush=True)
            return
        for stale in unfinished:  # died before its first checkpoint: start again
            tracker.delete(stale.info.run_id)
        shutil.rmtree(self.checkpoint_dir, ignore_errors=True)
        what = self.describe()
        self.state = NEW
        self.run_id = tracker.create_run(self.key, self.name, what.tags, what.params)
        for artifact_file, data in what.dicts.items():
            tracker.log_dict(self.run_id, data, artifact_file)
        print(f"[train] {self.name}: new run {self.run_id} (key {self.key})", flush=True)

    def _start_monitor(self) -> None:
        from mlflow.system_metrics.system_metrics_monitor import SystemMetricsMonitor

        assert self.system_metrics is not None
        self._monitor = SystemMetricsMonitor(
            self.run_id,
            sampling_interval=float(self.system_metrics.interval_s),
            resume_logging=self.state == RESUMED,
            tracking_uri=self.system_metrics.uri,
        )
        self._monitor.start()

    # --- while training -----------------------------------------------------------------------------------
    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        self.tracker.log_artifact(self._id(), path, artifact_path)

    def set_tags(self, tags: dict[str, str]) -> None:
        self.tracker.set_tags(self._id(), tags)

    def _id(self) -> str:
        if self.run_id is None or not self.training:
            raise RuntimeError(f"run {self.name} ({self.key}) is not being trained ({self.state})")
        return self.run_id

    # --- leaving: the end status --------------------------------------------------------------------------
    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if self.training:
                if exc is None:
                    self._log_run_log()
                    self.tracker.terminate(self._id(), "FINISHED")
                    self.end_status = "FINISHED"
                    if not self.keep_checkpoints:  # everything needed later is now in MLflow's artifact store
                        shutil.rmtree(self.checkpoint_dir, ignore_errors=True)
                        shutil.rmtree(self.log_path.parent, ignore_errors=True)
                else:
                    self._mark_stopped(exc)
        finally:
            if self._monitor is not None:
                self._monitor.finish()
                self._monitor = None
            self._unlock()

    def _mark_stopped(self, err: BaseException) -> None:
        status = "KILLED" if isinstance(err, (KeyboardInterrupt, SystemExit)) else "FAILED"
        # Lightning ends its graceful shutdown after an interrupt with SystemExit(1): name the interrupt
        cause = err.__context__ if isinstance(err, SystemExit) and err.__context__ is not None else err
        error = f"{type(cause).__name__}: {cause}"[:4000]
        release_interrupted_writes(err)  # an interrupt outside `retry` too
        full = is_disk_full(err)  # the store is written first, the log (which needs space) is not copied
        try:
            self.tracker.set_tags(self._id(), {"error": error})
            if not full:
                self._log_run_log()
            self.tracker.terminate(self._id(), status)
            self.end_status = status
        except Exception as track_err:  # noqa: BLE001 - never hide the training error behind this one
            if (
                not full
            ):  # a full disk's one line says that the run could not be marked (`repro.training.train`)
                print(f"[train] could not mark run {self.run_id} {status}: {track_err}", flush=True)

    def _log_run_log(self) -> None:
        try:
            if self.log_path.is_file():
                self.tracker.log_artifact(self._id(), self.log_path, "logs")
        except Exception as err:  # noqa: BLE001 - the log is a convenience; never fail a run for it
            print(f"[train] could not log {self.log_path} to run {self.run_id}: {err}", flush=True)

    def _unlock(self) -> None:
        if self._lock is not None:
            Path(self._lock.name).unlink(missing_ok=True)  # still held: nobody else can take it in between
            self._lock.close()
            self._lock = None
