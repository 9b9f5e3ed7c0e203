"""The grid's progress while it runs: how many cells are done, running, failed, killed and left, as the store
reader counts them, and the line (with an estimate of the time left) a thread prints every so often."""

from __future__ import annotations

import math
import statistics
import threading
import time
from typing import Any

from repro.grid.cells import Cell
from repro.tracking.client import Tracker


def grid_status(tracker: Tracker, cells: list[Cell]) -> dict[str, Any]:
    """Counts of done / running / failed / killed / left cells, and the wall times of finished runs, as the
    store reader counts them (`repro.tracking.reader.load_runs`, the same reader as the tables' and the
    figures')."""
    from repro.tracking.reader import load_runs

    found = load_runs(tracker, cells)
    status: dict[str, Any] = {"done": len(found.runs), "running": 0, "failed": 0, "killed": 0, "left": 0}
    status["wall_s"] = [float(r.tags["train_wall_s"]) for r in found.runs if "train_wall_s" in r.tags]
    for missing in found.missing:
        status[
            {"RUNNING": "running", "FAILED": "failed", "KILLED": "killed"}.get(missing.status, "left")
        ] += 1
    return status


def progress_line(status: dict[str, Any], total: int, parallel: int, elapsed_s: float) -> str:
    line = (
        f"[grid] {status['done']}/{total} done, {status['running']} running, {status['failed']} failed, "
        f"{status['killed']} killed, {status['left']} left"
    )
    todo = status["running"] + status["left"]
    if status["wall_s"] and todo:
        per_run = statistics.median(status["wall_s"])
        eta = per_run * math.ceil(todo / max(1, parallel))
        line += f"; about {eta / 60:.0f} min left ({per_run:.0f} s per run, {parallel} at a time)"
    elif todo:
        line += f"; {elapsed_s / 60:.0f} min so far, no run finished yet to estimate from"
    return line


class ProgressReporter(threading.Thread):
    def __init__(self, tracker: Tracker, cells: list[Cell], parallel: int, every_s: float = 30.0) -> None:
        super().__init__(daemon=True)
        self.tracker, self.cells, self.parallel, self.every_s = tracker, cells, parallel, every_s
        self.stop = threading.Event()
        self.t0 = time.time()
        self.last = ""

    def report(self) -> None:
        try:
            line = progress_line(
                grid_status(self.tracker, self.cells), len(self.cells), self.parallel, time.time() - self.t0
            )
        except Exception as err:  # noqa: BLE001 - progress is advisory; never stop the sweep for it
            line = f"[grid] progress unavailable ({err})"
        if line != self.last:
            print(line, flush=True)
            self.last = line

    def run(self) -> None:
        while not self.stop.wait(self.every_s):
            self.report()


def cells_left(tracker: Tracker, cells: list[Cell]) -> list[Cell]:
    """The cells without a FINISHED run (the store reader's `missing`)."""
    from repro.tracking.reader import load_runs

    missing = {(m.row, round(m.fraction, 6), m.seed) for m in load_runs(tracker, cells).missing}
    return [c for c in cells if (c.row, round(c.fraction, 6), c.seed) in missing]
