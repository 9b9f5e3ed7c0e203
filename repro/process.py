"""Process utilities shared by the simulator's workers, the grid's driver and jobs, and `repro train`.

- `watch_parent`: a worker whose parent is gone (killed with SIGKILL, out of memory) stops instead of going on
  as an orphan: a watchdog thread checks the parent every second, and on Linux a parent-death signal is armed
  too (delivered at once, but only when the thread that spawned the process is the one that died).
- `SignalInterrupt`: while active, SIGINT and SIGTERM raise `KeyboardInterrupt` (Ctrl-C and `kill`, `timeout`
  or a service manager stop the same way); the first signal is recorded and raises, later ones are ignored so
  that the clean-up after the first (runs marked KILLED, checkpoints kept) is not itself interrupted.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}  # the shell's status for a process stopped by each
_PR_SET_PDEATHSIG = 1
_watched_in: int | None = (
    None  # the process that runs a watchdog (a forked child inherits the flag, not the thread)
)


def parent_gone(parent: int) -> bool:
    """Whether the process `parent` is no longer this process's parent (it exited; init or a subreaper adopted us)."""
    return os.getppid() != parent


def watch_parent(
    on_gone: Callable[[], Any],
    parent: int | None = None,
    every_s: float = 1.0,
    death_signal: int | None = None,
) -> None:
    """Call `on_gone()` (in a daemon thread) once `parent` (default: the current parent) is gone; at once if it
    already is. `death_signal`: also ask Linux to send this signal when the parent dies (`prctl`). Once per
    process: a second call does nothing."""
    global _watched_in
    if _watched_in == os.getpid():
        return
    _watched_in = os.getpid()
    parent = os.getppid() if parent is None else parent
    if death_signal is not None and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(death_signal), 0, 0, 0)
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while not parent_gone(parent):
            time.sleep(every_s)
        on_gone()

    threading.Thread(target=watch, name="repro-parent-watch", daemon=True).start()


def signal_self(signum: int) -> Callable[[], None]:
    """An `on_gone` for `watch_parent`: send this process `signum`, so that its handler stops it cleanly."""
    return lambda: os.kill(os.getpid(), signum)


class SignalInterrupt:
    """Within the block (or from `install()` on), SIGINT and SIGTERM raise `KeyboardInterrupt`.

    `signum` is the first signal received (None: none yet). For every signal, `on_signal(signum, first)` runs
    first (e.g. pass the signal on to child processes); then the first one raises `error(signum)` (default
    `KeyboardInterrupt("SIGTERM")`) where `interrupt()` says so (default: always), and later ones are ignored.
    Outside the main thread signal handlers cannot be set, and this does nothing."""

    def __init__(
        self,
        signals: tuple[int, ...] = STOP_SIGNALS,
        on_signal: Callable[[int, bool], Any] | None = None,
        interrupt: Callable[[], bool] | None = None,
        error: Callable[[int], BaseException] | None = None,
    ) -> None:
        self.signals = signals
        self.on_signal, self.interrupt, self.error = on_signal, interrupt, error
        self.signum: int | None = None
        self._saved: dict[int, Any] = {}

    @property
    def exit_code(self) -> int:
        """The shell's status for a process stopped by the first signal (128 + its number)."""
        assert self.signum is not None
        return 128 + int(self.signum)

    def install(self) -> SignalInterrupt:
        if threading.current_thread() is threading.main_thread():
            for sig in self.signals:
                self._saved.setdefault(sig, signal.signal(sig, self._handle))
        return self

    def restore(self) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)
        self._saved.clear()

    def __enter__(self) -> SignalInterrupt:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.restore()

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if self.on_signal is not None:
            self.on_signal(signum, first)
        if first and (self.interrupt is None or self.interrupt()):
            raise (self.error or _keyboard_interrupt)(signum)


def _keyboard_interrupt(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt(signal.Signals(signum).name)


def peak_host_memory_mb(workers: int = 0) -> float:
    """This process's peak resident memory, plus `workers` times the largest of its finished children's (the
    DataLoader workers of a fit run in this process), in MiB. Linux reports ru_maxrss in KiB. Pages the workers
    share with this process are counted in each: an upper bound, which is what a memory request needs."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return (own + max(0, workers) * child) / 1024
