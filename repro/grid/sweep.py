"""`repro grid` (`make reproduce-table1`): the driver that runs every cell of Table 1 through Hydra multirun.

    repro grid profile=cpu                      # the profile's grid, local processes in parallel
    repro grid profile=paper launcher=slurm     # the same on a SLURM cluster (hydra-submitit-launcher)

A cell is one (row, data fraction, seed) (`repro.grid.cells`). Each Hydra job calls `repro.training.train.train`
(`repro.grid.job`), which skips a FINISHED run and resumes an unfinished one (run keys, see
`repro.tracking.identity`), so killing the sweep and starting it again completes the grid without duplicate runs.
Before the sweep starts, the driver measures a few training steps of the slowest cell and prints an estimate of
the grid's wall time on this machine (`repro.grid.estimate`); while it runs, it prints how many cells are done,
running and left, and an estimate of the time left, from the MLflow store (`repro.grid.progress`). With
`launcher=slurm` the estimate also sets each job's time and memory requests (`repro.grid.launch.slurm_requests`).
SIGINT / SIGTERM stop the running jobs gracefully and the same command resumes (`repro.grid.stopping`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from repro.config import conf_dir
from repro.grid.cells import grid_cells, sweep_axis
from repro.grid.estimate import estimate_wall_time, fraction_lines, slowest_cell
from repro.grid.job import run_cell
from repro.grid.launch import LAUNCHERS, job_layout, slurm_requests, sweep_argv
from repro.grid.progress import ProgressReporter, cells_left, grid_status, progress_line
from repro.grid.stopping import WORKER_PARENT_ENV, DriverStop
from repro.overrides import OverrideError, compose_checked
from repro.process import EXIT_CODES
from repro.tracking.client import Tracker


# The Hydra job. Here, not in repro.grid.job: Hydra names the job after the module of its task function (the
# `sweep` of hydra.job.name, the SLURM job name, joblib's job ids).
@hydra.main(config_path=str(conf_dir()), config_name="train", version_base="1.3")
def grid_job(cfg: DictConfig) -> str:
    """One cell. Returns its status; errors that are about the machine (e.g. ImageNet weights missing) are
    recorded in MLflow (FAILED, with the reason) and do not stop the other cells. A cell stopped by a signal
    returns "killed" (its run is KILLED, its checkpoints kept)."""
    return run_cell(
        cfg
    )  # a module-level function: the job is pickled by reference, without this module's state


def run_grid(overrides: Sequence[str]) -> int:
    """Compose the profile's grid, estimate its wall time, report what is left, run the sweep, report the
    outcome. `--cfg` prints the composed config instead."""
    own: dict[str, Any] = {"launcher": "local", "parallel": None}
    rest = []
    show = False
    for o in overrides:
        k, _, v = o.partition("=")
        if o == "--cfg":
            show = True
        elif k in own:
            own[k] = v
        else:
            rest.append(o)
    if own["launcher"] not in LAUNCHERS:
        raise OverrideError(
            "launcher", f"{own['launcher']!r} is not a launcher; choose one of {', '.join(LAUNCHERS)}"
        )
    if own["parallel"] is not None and not (own["parallel"].isdigit() and int(own["parallel"]) > 0):
        raise OverrideError("parallel", f"must be a positive integer, not {own['parallel']!r}")
    # Hydra's own settings (`hydra.launcher.partition=gpu`, `hydra.launcher.timeout_min=600`) are the sweep's, for
    # the launcher it picks; the run config is composed without them (with the default launcher they would not fit)
    cfg = compose_checked("train", [o for o in rest if not _is_hydra(o)])
    if show:
        print(OmegaConf.to_yaml(cfg, resolve=True))
        return 0
    from repro.training.runlog import route_to_file

    log_path = Path(cfg.tracking.checkpoint_dir).parent / "logs" / f"grid-{cfg.profile_name}.log"
    try:
        with route_to_file(log_path):
            return _run_grid(cfg, own, rest, log_path)
    except KeyboardInterrupt:  # before the sweep started (while composing or estimating): no run to stop
        print("[grid] interrupted before the sweep started", flush=True)
        return EXIT_CODES[signal.SIGINT]


def _shape(g: DictConfig) -> str:
    """The grid's shape in words: 16 rows x 3 fractions x 3 seeds, or where `grid.by_row` / `grid.by_fraction`
    give some cells their own fractions or seeds, how many rows, fractions and seeds there are in all."""
    if not (g.get("by_row") or g.get("by_fraction")):
        return f"{len(g.rows)} rows x {len(g.fractions)} fractions x {len(g.seeds)} seeds"
    return (
        f"{len(g.rows)} rows at {len(sweep_axis(g, 'fractions'))} fractions with {len(sweep_axis(g, 'seeds'))} "
        "seeds (per row and fraction as grid.by_row and grid.by_fraction say)"
    )


def _is_hydra(override: str) -> bool:
    return override.lstrip("+~").startswith(("hydra.", "hydra/"))


def _run_grid(cfg: DictConfig, own: dict[str, Any], rest: list[str], log_path: Path) -> int:
    g = cfg.grid
    layout = job_layout(cfg, own["launcher"], int(own["parallel"]) if own["parallel"] else None)
    parallel = layout.parallel
    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    cells = grid_cells(cfg, [o for o in rest if not o.startswith("profile=") and not _is_hydra(o)])
    print(
        f"[grid] profile {cfg.profile_name}: {_shape(g)} = {len(cells)} runs, {_length(cfg)} at {cfg.data.image_size} px; {layout.line()}; "
        f"MLflow {cfg.tracking.uri} experiment {cfg.experiment_name}; library log {log_path}",
        flush=True,
    )
    reporter = ProgressReporter(tracker, cells, parallel, float(g.get("progress_every_s", 30)))
    status = grid_status(tracker, cells)
    todo = len(cells) - status["done"]
    steps = int(g.get("estimate_steps", 5) or 0)
    requests: list[str] = []
    if todo and steps:
        left = cells_left(tracker, cells)
        estimate = estimate_wall_time(slowest_cell(left), steps)
        print(estimate.line(todo, parallel), flush=True)
        print("\n".join(fraction_lines(estimate, left, parallel)), flush=True)
        if layout.launcher == "slurm":
            slurm = slurm_requests(estimate)
            requests = slurm.overrides(rest)
            print(slurm.line(rest), flush=True)
    elif todo and layout.launcher == "slurm":
        print(
            "[grid] SLURM requests per job: no estimate (grid.estimate_steps=0), so timeout_min and mem_gb of "
            "conf/hydra/launcher/slurm.yaml or the command line",
            flush=True,
        )
    reporter.report()
    argv = sweep_argv(cfg, layout, rest, requests)
    reporter.start()
    saved = sys.argv
    locks = [Path(cfg.tracking.checkpoint_dir) / f"{c.key}.lock" for c in cells]
    local = own["launcher"] == "local"
    if local:
        os.environ[WORKER_PARENT_ENV] = str(os.getpid())
    stopper = DriverStop(locks)
    try:
        with stopper if local else contextlib.nullcontext():
            sys.argv = argv
            grid_job()
    except SystemExit as exit_:  # Hydra exits on bad overrides
        if exit_.code not in (0, None) and stopper.signum is None:
            raise
    except KeyboardInterrupt:
        stopper.signum = stopper.signum or signal.SIGINT
    finally:
        sys.argv = saved
        reporter.stop.set()
        os.environ.pop(WORKER_PARENT_ENV, None)
    if stopper.signum is not None:
        status = grid_status(tracker, cells)
        print(
            f"[grid] stopped by {signal.Signals(stopper.signum).name}: {status['done']}/{len(cells)} done, "
            f"{status['killed']} killed (checkpoints kept), {status['failed']} failed, "
            f"{status['running'] + status['left']} left; run the same command again to resume",
            flush=True,
        )
        return EXIT_CODES.get(stopper.signum, 1)
    status = grid_status(tracker, cells)
    print(progress_line(status, len(cells), parallel, time.time() - reporter.t0), flush=True)
    return grid_exit_status(status, len(cells))


def _length(cfg: DictConfig) -> str:
    """A grid's run length in its first line: its epochs, or its step budget (converted per fraction below)."""
    steps = OmegaConf.select(cfg, "budget.steps", default=None)
    return f"{steps} optimizer steps" if steps is not None else f"{cfg.trainer.max_epochs} epochs"


def grid_exit_status(status: dict[str, Any], total: int) -> int:
    """0 when every cell has a FINISHED run; otherwise 1, with a line saying which outcomes stand in the way
    (a grid where cells failed or were killed is not a reproduced table, and `make` and CI must see it)."""
    if status["done"] == total:
        return 0
    print(
        f"[grid] incomplete: {total - status['done']} of {total} cells have no finished run ({status['failed']} "
        f"failed, {status['killed']} killed, {status['running']} running, {status['left']} not run); "
        "the reasons are in the [grid] lines above and in MLflow; run the same command again to resume or retry "
        "them",
        flush=True,
    )
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    return run_grid(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
