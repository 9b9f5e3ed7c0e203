"""A full disk, in one line that names the path being written: `DiskFull`, `writing`, `disk_full`.

A write that finds no space (``OSError`` ENOSPC or EDQUOT, or SQLite's "database or disk is full" inside an
MLflow store error) is turned into a `DiskFull` naming the file: by `writing(path)` around the write where the
path is known (the error of a plain `write` names none), and by `disk_full(err)` where it is found afterwards
(a copy's error names its destination, a store's error its database). `repro` reports a `DiskFull` as one line
`error: no space left on device writing <path>...` with exit status 1 (`repro.cli`); what it says about the run
and the partial files is its `after`.
"""

from __future__ import annotations

import contextlib
import errno
import os
from collections.abc import Iterator
from pathlib import Path

DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
SQLITE_FULL = "database or disk is full"  # sqlite3.OperationalError's text for SQLITE_FULL


class DiskFull(OSError):
    """No space left on the device while writing ``path``; ``after`` says what became of the work (the run's
    status, the partial files removed), appended to the message after a semicolon."""

    def __init__(self, path: str | Path, after: str = "") -> None:
        super().__init__(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        self.path = Path(path)
        self.after = after

    def __str__(self) -> str:
        return f"no space left on device writing {self.path}" + (f"; {self.after}" if self.after else "")

    def __reduce__(self):  # pickled with its own arguments (OSError's are errno, strerror, filename)
        return (type(self), (str(self.path), self.after))


def _chain(err: BaseException | None) -> Iterator[BaseException]:
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        yield err
        err = err.__cause__ or err.__context__


def is_disk_full(err: BaseException | None) -> bool:
    """Whether ``err`` or an error it was raised from or while handling is a full disk."""
    return disk_full(err) is not None


def disk_full(err: BaseException | None, store: str | Path | None = None) -> DiskFull | None:
    """The full disk behind ``err`` (itself, its cause or its context) as a `DiskFull` naming the path being
    written, or None when no error in the chain is a full disk. The path: a `DiskFull`'s own; an ``OSError``'s
    destination (a copy's second file name) or file name; for SQLite's "database or disk is full", ``store``
    (the store's database file or URI). A full disk whose path nothing names is `unknown path`."""
    found: BaseException | None = None
    for e in _chain(err):
        if isinstance(e, DiskFull):
            return e
        if found is None and (
            (isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS) or SQLITE_FULL in str(e).lower()
        ):
            found = e
    if found is None:
        return None
    if isinstance(found, OSError) and (found.filename2 or found.filename):
        return DiskFull(os.fsdecode(found.filename2 or found.filename))
    if store is not None and SQLITE_FULL in str(found).lower():
        return DiskFull(str(store).removeprefix("sqlite:///"))
    return DiskFull("unknown path")


def remove_partial_copy(err: BaseException | None) -> Path | None:
    """Remove the destination of a copy that a full disk stopped half-way (the second file name of a disk-full
    ``OSError`` in the chain of ``err``, as `shutil` names it: an artifact copied into the store); returns it."""
    for e in _chain(err):
        if isinstance(e, OSError) and e.errno in DISK_FULL_ERRNOS and e.filename2:
            path = Path(os.fsdecode(e.filename2))
            if path.is_file():
                _remove((path,))
                return path
    return None


@contextlib.contextmanager
def writing(path: str | Path, *partial: str | Path) -> Iterator[Path]:
    """Within the block, a full disk raises `DiskFull(path)`; the files ``partial`` (a temporary file being
    written, say) are removed first, so that nothing half-written is left behind."""
    try:
        yield Path(path)
    except DiskFull:
        _remove(partial)
        raise
    except OSError as err:
        if err.errno not in DISK_FULL_ERRNOS:
            raise
        _remove(partial)
        raise DiskFull(path) from err


def _remove(paths: tuple[str | Path, ...]) -> None:
    for p in paths:
        with contextlib.suppress(OSError):
            Path(p).unlink(missing_ok=True)
