"""Progress bars on a terminal, a few plain lines in a log.

A tqdm or Lightning progress bar redraws itself with carriage returns; written to a file (a grid's log,
`make ... > log`, CI) each redraw becomes a line, thousands per stage. Every progress bar of the package is made
here: on a terminal it is tqdm's; otherwise it prints one line every `LINE_EVERY_PCT` percent and one when the
stage ends, and Lightning's bar is off (the `[train]` lines say when a run starts and ends).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

T = TypeVar("T")
LINE_EVERY_PCT = 10


def on_terminal(stream: IO[str] | None = None) -> bool:
    """Whether progress output (stderr, where tqdm and Lightning write it) goes to a terminal."""
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or replaced stream
        return False


def lightning_progress_bar(configured: bool) -> bool:
    """Lightning's `enable_progress_bar`: as configured on a terminal, off otherwise."""
    return bool(configured) and on_terminal()


class LineProgress:
    """tqdm's interface as far as the package uses it (iterate, `update`, `close`, a context manager), printing
    `desc: n/total unit (pct %), s` every `LINE_EVERY_PCT` percent and a last line when closed."""

    def __init__(
        self,
        iterable: Iterable[Any] | None = None,
        total: int | None = None,
        desc: str = "",
        unit: str = "it",
        disable: bool = False,
        file: IO[str] | None = None,
    ) -> None:
        self.iterable, self.desc, self.unit, self.disable = iterable, desc, unit, disable
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.n, self.file = total, 0, file
        self.t0 = time.perf_counter()
        self._next_pct = LINE_EVERY_PCT
        self._closed = False

    def _print(self, done: bool = False) -> None:
        total = f"/{self.total}" if self.total else ""
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        what = "done, " if done else ""
        print(
            f"{self.desc}: {what}{self.n}{total} {self.unit}{pct}, {time.perf_counter() - self.t0:.0f} s",
            file=self.file or sys.stderr,
            flush=True,
        )

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.disable or not self.total:
            return
        pct = 100 * self.n / self.total
        if pct >= self._next_pct and self.n < self.total:
            self._print()
            while self._next_pct <= pct:
                self._next_pct += LINE_EVERY_PCT

    def close(self) -> None:
        if not self._closed and not self.disable:
            self._print(done=True)
        self._closed = True

    def __iter__(self) -> Iterator[Any]:
        assert self.iterable is not None
        try:
            for item in self.iterable:
                yield item
                self.update()
        finally:
            if self.total is None or self.n >= self.total:
                self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def progress_bar(
    iterable: Iterable[T] | None = None,
    *,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
) -> Any:
    """A progress bar over `iterable` (or updated by hand): tqdm's on a terminal, `LineProgress` otherwise."""
    if on_terminal():
        from tqdm.auto import tqdm

        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=disable)
    return LineProgress(iterable, total=total, desc=desc, unit=unit, disable=disable)
