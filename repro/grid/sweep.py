"""`repro grid` (`make reproduce-table1`): every cell of Table 1 through Hydra multirun.

    repro grid profile=cpu                      # the profile's grid, local processes in parallel
    repro grid profile=paper launcher=slurm     # the same on a SLURM cluster (hydra-submitit-launcher)

A cell is one (row, data fraction, seed). Each Hydra job calls `repro.training.train.train`, which skips a
FINISHED run and resumes an unfinished one (run keys, see `repro.training.tracking`), so killing the sweep and
starting it again completes the grid without duplicate runs. While the sweep runs, the driver prints how many
cells are done, running and left, and an estimate of the time left, from the MLflow store.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from repro.config import compose, conf_dir
from repro.training.tracking import Tracker, run_key

LAUNCHERS = ("local", "slurm", "submitit_local")


@dataclasses.dataclass(frozen=True)
class Cell:
    row: str
    fraction: float
    seed: int
    key: str

    @property
    def name(self) -> str:
        return f"{self.row}-{round(100 * self.fraction)}pct-s{self.seed}"


def grid_cells(cfg: DictConfig, overrides: Sequence[str] = ()) -> list[Cell]:
    """The grid of a composed config (`cfg.grid`), with each cell's run key."""
    from repro.training.train import build_datamodule

    fingerprint = build_datamodule(cfg).load_cache().meta["fingerprint"]
    profile = str(cfg.profile_name)
    cells = []
    for row in cfg.grid.rows:
        for fraction in cfg.grid.fractions:
            for seed in cfg.grid.seeds:
                cell_cfg = compose(
                    "train",
                    [
                        f"profile={profile}",
                        f"experiment={row}",
                        f"data.fraction={fraction}",
                        f"seed={seed}",
                        *overrides,
                    ],
                )
                container = OmegaConf.to_container(cell_cfg, resolve=True)
                cells.append(Cell(str(row), float(fraction), int(seed), run_key(container, fingerprint)))
    return cells


def grid_status(tracker: Tracker, cells: list[Cell]) -> dict[str, Any]:
    """Counts of done / running / failed / left cells, and the wall times of finished runs, as the store
    reader counts them (`repro.store.load_runs`, the same reader as the tables' and the figures')."""
    from repro.store import load_runs

    found = load_runs(tracker, cells)
    status: dict[str, Any] = {"done": len(found.runs), "running": 0, "failed": 0, "left": 0}
    status["wall_s"] = [float(r.tags["train_wall_s"]) for r in found.runs if "train_wall_s" in r.tags]
    for missing in found.missing:
        status[
            {"RUNNING": "running", "FAILED": "failed", "KILLED": "failed"}.get(missing.status, "left")
        ] += 1
    return status


def progress_line(status: dict[str, Any], total: int, parallel: int, elapsed_s: float) -> str:
    line = (
        f"[grid] {status['done']}/{total} done, {status['running']} running, {status['failed']} failed, "
        f"{status['left']} left"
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


# --- the Hydra job ---------------------------------------------------------------------------------
@hydra.main(config_path=str(conf_dir()), config_name="train", version_base="1.3")
def grid_job(cfg: DictConfig) -> str:
    """One cell. Returns its status; errors that are about the machine (e.g. ImageNet weights missing) are
    recorded in MLflow (FAILED, with the reason) and do not stop the other cells."""
    import torch

    threads = cfg.grid.get("threads_per_job")
    if threads:
        torch.set_num_threads(int(threads))
    from repro.training.train import train

    try:
        return train(cfg).status
    except Exception as err:  # noqa: BLE001 - the run is already marked FAILED with the error
        print(
            f"[grid] {cfg.row} fraction {cfg.data.fraction} seed {cfg.seed} failed: {type(err).__name__}: {err}"
        )
        return "failed"


def run_grid(overrides: Sequence[str]) -> int:
    """Compose the profile's grid, report what is left, run the sweep, report the outcome."""
    own = {"launcher": "local", "parallel": None}
    rest = []
    for o in overrides:
        k, _, v = o.partition("=")
        if k in own:
            own[k] = v
        else:
            rest.append(o)
    if own["launcher"] not in LAUNCHERS:
        raise ValueError(f"launcher={own['launcher']!r}: choose one of {LAUNCHERS}")
    cfg = compose("train", rest)
    g = cfg.grid
    parallel = int(
        own["parallel"]
        or g.get("parallel")
        or max(1, (os.cpu_count() or 1) // int(g.get("threads_per_job") or 1))
    )
    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    cells = grid_cells(cfg, [o for o in rest if not o.startswith("profile=")])
    print(
        f"[grid] profile {cfg.profile_name}: {len(g.rows)} rows x {len(g.fractions)} fractions x {len(g.seeds)} seeds "
        f"= {len(cells)} runs, {cfg.trainer.max_epochs} epochs at {cfg.data.image_size} px; launcher {own['launcher']}, "
        f"{parallel} at a time; MLflow {cfg.tracking.uri} experiment {cfg.experiment_name}",
        flush=True,
    )
    reporter = ProgressReporter(tracker, cells, parallel, float(g.get("progress_every_s", 30)))
    reporter.report()
    launcher_overrides = {
        "local": ["hydra/launcher=local", f"hydra.launcher.n_jobs={parallel}"],
        "submitit_local": ["hydra/launcher=submitit_local"],
        "slurm": ["hydra/launcher=slurm", f"hydra.launcher.array_parallelism={parallel}"],
    }[own["launcher"]]
    quiet = (
        []
        if any(o.startswith("trainer.enable_progress_bar=") for o in rest)
        else ["trainer.enable_progress_bar=false"]
    )
    argv = [
        "repro-grid",
        "--multirun",
        f"experiment={','.join(str(r) for r in g.rows)}",
        f"data.fraction={','.join(str(f) for f in g.fractions)}",
        f"seed={','.join(str(s) for s in g.seeds)}",
        *launcher_overrides,
        *quiet,  # progress bars of parallel jobs interleave; the driver reports progress instead
        *rest,
    ]
    reporter.start()
    saved = sys.argv
    try:
        sys.argv = argv
        grid_job()
    except SystemExit as exit_:  # Hydra exits on bad overrides
        if exit_.code not in (0, None):
            raise
    finally:
        sys.argv = saved
        reporter.stop.set()
    status = grid_status(tracker, cells)
    print(progress_line(status, len(cells), parallel, time.time() - reporter.t0), flush=True)
    return 0 if status["done"] + status["failed"] == len(cells) else 1


def main(argv: Sequence[str] | None = None) -> int:
    return run_grid(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
