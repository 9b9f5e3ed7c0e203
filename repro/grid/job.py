"""One cell in a grid's job process: train it (`repro.training.train.train`, which skips a FINISHED run and
resumes an unfinished one) with the job's torch threads, and return its status without stopping the other cells.
"""

from __future__ import annotations

import os
import signal

from omegaconf import DictConfig

from repro.grid.cells import in_grid
from repro.grid.stopping import IN_JOB, STOP, driver_pid, install_job_handlers
from repro.process import EXIT_CODES, parent_gone


def run_cell(cfg: DictConfig) -> str:
    """The body of `repro.grid.sweep.grid_job`: "killed", "not in grid", "failed" or the run's status."""
    install_job_handlers()
    if STOP.is_set():
        return "killed"
    if not in_grid(cfg):  # in the multirun's product, left out by grid.by_row / grid.by_fraction
        return "not in grid"
    import torch

    threads = cfg.grid.get("threads_per_job")
    if threads:
        torch.set_num_threads(int(threads))
    from repro.training.train import train

    IN_JOB.set()
    try:
        return train(cfg).status
    except (KeyboardInterrupt, SystemExit):
        if not STOP.is_set():
            raise
        return "killed"  # Lightning turns the interrupt into SystemExit(1) after its graceful shutdown
    except Exception as err:  # noqa: BLE001 - the run is already marked FAILED with the error
        print(
            f"[grid] {cfg.row} fraction {cfg.data.fraction} seed {cfg.seed} failed: {type(err).__name__}: {err}"
        )
        return "failed"
    finally:
        IN_JOB.clear()
        parent = driver_pid()
        if STOP.is_set() and parent and parent != os.getpid() and parent_gone(parent):
            os._exit(EXIT_CODES[signal.SIGTERM])  # the driver is gone: nobody to return the result to
