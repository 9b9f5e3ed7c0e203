"""Stopping a grid gracefully (local launcher): the driver's SIGINT / SIGTERM handler, which passes SIGTERM on
to its job processes and waits for their cells to release their locks, and the job processes' handlers and
parent watchdog.

SIGINT (Ctrl-C) or SIGTERM (`timeout`, `kill`, a service manager) to the driver, or to its whole process group,
stops the running jobs: each marks its MLflow run KILLED, keeps its checkpoints and removes its lock file, then
the driver prints one line and exits (130 / 143). A job whose driver is gone (killed with SIGKILL) stops the same
way by itself (parent-death signal and a parent watchdog). Running the same command again resumes.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from repro.process import EXIT_CODES, SignalInterrupt, parent_gone, signal_self, watch_parent

# The driver puts its pid here before the sweep; a job process whose parent has this pid is a local (joblib/loky)
# worker and installs the handlers below. Submitit and SLURM jobs keep submitit's own signal handling.
WORKER_PARENT_ENV = "REPRO_GRID_DRIVER_PID"
STOP = threading.Event()  # in a job process: a stop was asked; no new cell starts
IN_JOB = threading.Event()  # in a job process: a cell is training now


def driver_pid() -> int:
    """The driver's pid as the driver put it in `WORKER_PARENT_ENV` (0: none)."""
    return int(os.environ.get(WORKER_PARENT_ENV, "0") or 0)


def _job_signal(signum: int, _first: bool) -> None:
    """SIGINT / SIGTERM in a local job: the first one interrupts the cell being trained (`train` marks its run
    KILLED and keeps its checkpoints; `SignalInterrupt` raises only while `IN_JOB` is set); later ones are
    ignored so that the clean-up is not interrupted. An idle worker whose driver is gone has nothing to clean up."""
    STOP.set()
    if not IN_JOB.is_set() and parent_gone(driver_pid()):
        os._exit(EXIT_CODES.get(signum, 1))


_JOB_SIGNALS = SignalInterrupt(on_signal=_job_signal, interrupt=IN_JOB.is_set)


def install_job_handlers() -> None:
    """In a local worker (main thread): the signal handlers above for the worker's life, and a watchdog that
    stops the job the same way (SIGTERM) when the driver is gone."""
    parent = os.environ.get(WORKER_PARENT_ENV)
    if not parent or int(parent) != os.getppid() or threading.current_thread() is not threading.main_thread():
        return
    _JOB_SIGNALS.install()
    watch_parent(signal_self(signal.SIGTERM), int(parent), death_signal=signal.SIGTERM)


def _children(pid: int) -> list[int]:
    """Process ids whose parent is `pid` (from /proc; empty where there is no /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


class GridInterrupted(KeyboardInterrupt):  # not an Exception: Hydra would print it with a traceback
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class DriverStop(SignalInterrupt):
    """The driver's SIGINT / SIGTERM handler while the sweep runs: pass SIGTERM on to the job processes, wait
    until their cells have released their locks (runs marked KILLED, checkpoints kept), then stop the sweep
    (`GridInterrupted`)."""

    def __init__(self, lock_paths: list[Path], grace_s: float = 120.0) -> None:
        super().__init__(on_signal=self._stop_jobs, error=GridInterrupted)
        self.lock_paths, self.grace_s = lock_paths, grace_s

    def _stop_jobs(self, signum: int, first: bool) -> None:
        if not first:
            return  # already stopping
        STOP.set()  # jobs run in this process (one at a time) start no new cell
        print(
            f"[grid] {signal.Signals(signum).name}: stopping the running jobs (their runs are marked KILLED and keep "
            "their checkpoints) ...",
            flush=True,
        )
        children = _children(os.getpid())
        for pid in children:
            try:
                os.kill(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.time() + self.grace_s
        while children and time.time() < deadline and any(p.exists() for p in self.lock_paths):
            time.sleep(0.2)
