"""Every write to (and read from) the MLflow store goes through `retry`: several training processes may write one
SQLite store, and `retry` waits out SQLite's "database is locked". A write interrupted by a KeyboardInterrupt or
SystemExit lets go of its connection first (`release_interrupted_writes`)."""

from __future__ import annotations

import gc
import random
import time
import traceback
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


def _is_locked(err: BaseException) -> bool:
    text = str(err).lower()
    return "database is locked" in text or "database table is locked" in text or "busy" in text


def release_interrupted_writes(err: BaseException | None) -> None:
    """Let go of what a store write interrupted by ``err`` still holds.

    A signal handler's KeyboardInterrupt (Ctrl-C, or SIGTERM in `repro train` and the grid's jobs) can land in
    the middle of an MLflow write, inside SQLAlchemy's own commit or clean-up, and leave that write's SQLite
    connection open with the database's write lock: the frames of the exception's traceback still reference it.
    The process's own next write, the run marked KILLED, then waits on that lock until SQLite says "database
    is locked", and every retry fails alike (the grid's SIGTERM test, now and then). Clearing the finished
    frames of the traceback (and of the exceptions it chains, e.g. Lightning's SystemExit after the interrupt)
    drops those references; collecting closes the connection, which rolls the write back and frees the lock.
    The traceback still prints; only the finished frames' local variables are gone."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        traceback.clear_frames(err.__traceback__)
        err = err.__context__
    gc.collect()


def retry(fn: Callable[..., T], *args: Any, attempts: int = 30, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, retried while SQLite says the store is locked by another writer. A write
    interrupted by a KeyboardInterrupt or SystemExit lets go of its connection before the interrupt goes on
    (`release_interrupted_writes`), so that the writes made on the way out (the run marked KILLED) can lock."""
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - MLflow wraps SQLAlchemy errors in several types
            if attempt == attempts - 1 or not _is_locked(err):
                raise
            time.sleep(delay * (1 + random.random()))
            delay = min(delay * 2, 2.0)
        except BaseException as err:
            release_interrupted_writes(err)
            raise
    raise AssertionError("unreachable")
