"""`repro grid` (`make reproduce-table1`): every cell of Table 1 through Hydra multirun.

    repro grid profile=cpu                      # the profile's grid, local processes in parallel
    repro grid profile=paper launcher=slurm     # the same on a SLURM cluster (hydra-submitit-launcher)

A cell is one (row, data fraction, seed). Each Hydra job calls `repro.training.train.train`, which skips a
FINISHED run and resumes an unfinished one (run keys, see `repro.tracking.identity`), so killing the sweep and
starting it again completes the grid without duplicate runs. Before the sweep starts, the driver measures a few
training steps of the slowest cell and prints an estimate of the grid's wall time on this machine; while it runs,
it prints how many cells are done, running and left, and an estimate of the time left, from the MLflow store.
With `launcher=slurm` the estimate also sets each job's time and memory requests (`slurm_requests`).

Stopping (local launcher): SIGINT (Ctrl-C) or SIGTERM (`timeout`, `kill`, a service manager) to the driver, or
to its whole process group, stops the running jobs gracefully: each marks its MLflow run KILLED, keeps its
checkpoints and removes its lock file, then the driver prints one line and exits (130 / 143). A job whose
driver is gone (killed with SIGKILL) stops the same way by itself (parent-death signal and a parent watchdog).
Running the same command again resumes.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
from omegaconf import DictConfig, OmegaConf

from repro.config import conf_dir
from repro.kinds import KINDS
from repro.kinds import kind as model_kind
from repro.overrides import OverrideError, compose_checked
from repro.process import (
    EXIT_CODES,
    SignalInterrupt,
    parent_gone,
    peak_host_memory_mb,
    signal_self,
    watch_parent,
)
from repro.tracking.client import Tracker

LAUNCHERS = ("local", "slurm", "submitit_local")


@dataclasses.dataclass(frozen=True)
class Cell:
    row: str
    fraction: float
    seed: int
    key: str
    cfg: DictConfig | None = dataclasses.field(
        default=None, compare=False, repr=False
    )  # the cell's composed config

    @property
    def name(self) -> str:
        return f"{self.row}-{round(100 * self.fraction)}pct-s{self.seed}"


def grid_cells(cfg: DictConfig, overrides: Sequence[str] = ()) -> list[Cell]:
    """The grid of a composed config (`cfg.grid`), with each cell's run key. Every cell is composed (and its
    values checked) before the dataset's cache is read: an override that does not apply to a row is an
    `OverrideError` naming the key and the row, raised before anything is built."""
    from repro.training.build import cell_key
    from repro.training.train import build_datamodule

    profile = str(cfg.profile_name)
    composed = []
    for row, fraction, seed in grid_triples(cfg.grid):
        base = [
            f"profile={profile}",
            f"experiment={row}",
            f"data.fraction={fraction}",
            f"seed={seed}",
        ]
        try:
            cell_cfg = compose_checked("train", [*base, *overrides])
        except OverrideError as err:
            raise _row_error(err, str(row), base) from err
        composed.append((str(row), float(fraction), int(seed), cell_cfg))
    fingerprint = build_datamodule(cfg).load_cache().meta["fingerprint"]
    return [Cell(row, fraction, seed, cell_key(c, fingerprint), c) for row, fraction, seed, c in composed]


def row_fractions(grid: DictConfig, row: str) -> list[float]:
    """The data fractions the grid runs ``row`` at: `grid.by_row.<row>.fractions` where the profile gives the
    row its own (profile cpu-curve runs its curricula at 10 % only), else `grid.fractions`."""
    own = (grid.get("by_row") or {}).get(row) or {}
    return [float(f) for f in (own["fractions"] if "fractions" in own else grid.fractions)]


def cell_seeds(grid: DictConfig, row: str, fraction: float) -> list[int]:
    """The seeds of ``row`` at ``fraction``, the most particular setting first: `grid.by_row.<row>.by_fraction.
    <fraction>.seeds` (profile cpu-curve: E3's second seed at 50 and 100 %, for claim 9), else `grid.by_row.<row>.
    seeds`, else `grid.by_fraction.<fraction>.seeds` (cpu-curve: one seed at 50 and 100 %, the cpu profile's three
    at 10 %), else `grid.seeds`."""
    own = (grid.get("by_row") or {}).get(row) or {}
    own_at = _at_fraction(own.get("by_fraction"), fraction)
    if own_at is not None:
        return own_at
    if "seeds" in own:
        return [int(x) for x in own["seeds"]]
    at = _at_fraction(grid.get("by_fraction"), fraction)
    return at if at is not None else [int(x) for x in grid.seeds]


def _at_fraction(by_fraction: Any, fraction: float) -> list[int] | None:
    """The seeds a ``by_fraction`` mapping gives ``fraction``, or None where it gives none."""
    for at, spec in (by_fraction or {}).items():
        if math.isclose(float(at), float(fraction)) and spec and "seeds" in spec:
            return [int(x) for x in spec["seeds"]]
    return None


def grid_triples(grid: DictConfig) -> list[tuple[str, float, int]]:
    """Every (row, fraction, seed) of the grid, in the order rows, fractions, seeds."""
    return [
        (str(row), f, seed)
        for row in grid.rows
        for f in row_fractions(grid, str(row))
        for seed in cell_seeds(grid, str(row), f)
    ]


def sweep_axis(grid: DictConfig, axis: str) -> list:
    """Every fraction (``axis="fractions"``) or seed (``"seeds"``) of some cell, in order: Hydra's multirun
    sweeps rows x these fractions x these seeds, and a job outside the grid (`in_grid`) returns at once."""
    index = {"fractions": 1, "seeds": 2}[axis]
    return sorted({t[index] for t in grid_triples(grid)})


def in_grid(cfg: DictConfig) -> bool:
    """Whether a composed cell (row, data fraction, seed) is one of the grid's cells (`grid_triples`)."""
    row, fraction, seed = str(cfg.get("row")), float(cfg.data.fraction), int(cfg.seed)
    return any(r == row and math.isclose(f, fraction) and s == seed for r, f, s in grid_triples(cfg.grid))


def _row_error(err: OverrideError, row: str, base: list[str]) -> OverrideError:
    """An override that fails for one row of the grid: the grid applies every override to every row (an
    override is not dropped for the rows it does not fit), so say which row and how to run without it."""
    where = f"row {row} (experiment={row})"
    if err.reason.startswith("no such setting"):
        kind = OmegaConf.select(compose_checked("train", base), "model.kind", default="?")
        where = f"not a setting of {where}, whose model is {kind}"
    else:
        where = f"{err.reason}, in {where}"
    return OverrideError(
        err.key,
        f"{where}; the grid applies each override to every row: leave the row out (grid.rows=[...]) "
        f"or train it alone (repro train experiment={row} ...)",
    )


def grid_status(tracker: Tracker, cells: list[Cell]) -> dict[str, Any]:
    """Counts of done / running / failed / killed / left cells, and the wall times of finished runs, as the
    store reader counts them (`repro.tracking.reader.load_runs`, the same reader as the tables' and the figures')."""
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


# --- stopping: the driver's signals and the jobs' --------------------------------------------------
# The driver puts its pid here before the sweep; a job process whose parent has this pid is a local (joblib/loky)
# worker and installs the handlers below. Submitit and SLURM jobs keep submitit's own signal handling.
WORKER_PARENT_ENV = "REPRO_GRID_DRIVER_PID"
_STOP = threading.Event()  # in a job process: a stop was asked; no new cell starts
_IN_JOB = threading.Event()  # in a job process: a cell is training now


def _driver_pid() -> int:
    return int(os.environ.get(WORKER_PARENT_ENV, "0") or 0)


def _job_signal(signum: int, _first: bool) -> None:
    """SIGINT / SIGTERM in a local job: the first one interrupts the cell being trained (`train` marks its run
    KILLED and keeps its checkpoints; `SignalInterrupt` raises only while `_IN_JOB` is set); later ones are
    ignored so that the clean-up is not interrupted. An idle worker whose driver is gone has nothing to clean up."""
    _STOP.set()
    if not _IN_JOB.is_set() and parent_gone(_driver_pid()):
        os._exit(EXIT_CODES.get(signum, 1))


_JOB_SIGNALS = SignalInterrupt(on_signal=_job_signal, interrupt=_IN_JOB.is_set)


def _install_job_handlers() -> None:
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
        _STOP.set()  # jobs run in this process (one at a time) start no new cell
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


# --- the Hydra job ---------------------------------------------------------------------------------
@hydra.main(config_path=str(conf_dir()), config_name="train", version_base="1.3")
def grid_job(cfg: DictConfig) -> str:
    """One cell. Returns its status; errors that are about the machine (e.g. ImageNet weights missing) are
    recorded in MLflow (FAILED, with the reason) and do not stop the other cells. A cell stopped by a signal
    returns "killed" (its run is KILLED, its checkpoints kept)."""
    return run_cell(
        cfg
    )  # a module-level function: the job is pickled by reference, without this module's state


def run_cell(cfg: DictConfig) -> str:
    _install_job_handlers()
    if _STOP.is_set():
        return "killed"
    if not in_grid(cfg):  # in the multirun's product, left out by grid.by_row / grid.by_fraction
        return "not in grid"
    import torch

    threads = cfg.grid.get("threads_per_job")
    if threads:
        torch.set_num_threads(int(threads))
    from repro.training.train import train

    _IN_JOB.set()
    try:
        return train(cfg).status
    except (KeyboardInterrupt, SystemExit):
        if not _STOP.is_set():
            raise
        return "killed"  # Lightning turns the interrupt into SystemExit(1) after its graceful shutdown
    except Exception as err:  # noqa: BLE001 - the run is already marked FAILED with the error
        print(
            f"[grid] {cfg.row} fraction {cfg.data.fraction} seed {cfg.seed} failed: {type(err).__name__}: {err}"
        )
        return "failed"
    finally:
        _IN_JOB.clear()
        parent = _driver_pid()
        if _STOP.is_set() and parent and parent != os.getpid() and parent_gone(parent):
            os._exit(EXIT_CODES[signal.SIGTERM])  # the driver is gone: nobody to return the result to


# --- the wall-time estimate ------------------------------------------------------------------------
MODEL_COST = {name: k.cost for name, k in KINDS.items()}  # ranks rows by cost per step (repro/kinds.py)


def slowest_cell(cells: Sequence[Cell]) -> Cell:
    """The cell expected to take longest: the largest data fraction, then the costliest model. Among cells that
    cost the same, a randomly initialised one: a pretrained row trains the same network at the same cost per
    step, and timing it would need the ImageNet weight file on the driver's machine."""

    def cost(c: Cell) -> tuple[Any, ...]:
        kind = str(c.cfg.model.kind) if c.cfg else ""
        random_init = not bool(OmegaConf.select(c.cfg, "model.pretrained", default=False)) if c.cfg else True
        cost_rank = model_kind(kind).cost if c.cfg else max(MODEL_COST.values())  # an unknown kind: one line
        return (c.fraction, cost_rank, random_init, c.row, c.seed)

    return max(cells, key=cost)


@dataclasses.dataclass(frozen=True)
class WallTimeEstimate:
    """A run's wall time from measured parts: a training step, a validation pass, and what else an epoch costs
    (checkpoint saves, callbacks), scaled to the run's batches and epochs."""

    cell: Cell
    steps_measured: int
    train_step_s: float
    val_pass_s: float  # one validation over the whole validation set
    epoch_overhead_s: float  # per checkpointed epoch besides its steps and validation: checkpoints, callbacks
    train_batches: int
    epochs: int
    val_epochs: int
    checkpoint_epochs: int | None = None  # epochs that write checkpoints (None: every epoch)
    peak_host_mb: float | None = None  # the measuring process's peak resident memory and its data workers'
    device: str = "cpu"  # where the steps were timed: cpu or cuda

    @property
    def saves(self) -> int:
        """Epochs that write checkpoints."""
        return self.epochs if self.checkpoint_epochs is None else self.checkpoint_epochs

    @property
    def run_s(self) -> float:
        return (
            self.epochs * self.train_batches * self.train_step_s
            + self.saves * self.epoch_overhead_s
            + self.val_epochs * self.val_pass_s
        )

    def total_s(self, runs: int, parallel: int) -> float:
        return self.run_s * math.ceil(runs / max(1, parallel))

    def line(self, runs: int, parallel: int) -> str:
        return (
            f"[grid] estimate on this machine: {self.cell.name} (the slowest cell) takes {self.train_step_s:.2f} s per "
            f"training step (median of {self.steps_measured}) x {self.train_batches} steps per epoch x {self.epochs} "
            f"epochs, {self.epoch_overhead_s:.1f} s (checkpoints) x "
            f"{self.saves} checkpointed epochs, plus "
            f"{self.val_epochs} validations of {self.val_pass_s:.1f} s = about {_minutes(self.run_s)} per run; {runs} runs left, "
            f"{parallel} at a time: about {_minutes(self.total_s(runs, parallel))}"
        )


@dataclasses.dataclass(frozen=True)
class FractionEstimate:
    """The estimate's timing at one data fraction's length: the cells left at that fraction, the longest of their
    `repro.training.build.EpochPlan`s (steps per epoch, epochs) and the run it makes with the measured step,
    validation and checkpoint times (`WallTimeEstimate` at that plan's batches and epochs)."""

    fraction: float
    runs: int
    plan: Any  # repro.training.build.EpochPlan (imported lazily: torch and Lightning come with it)
    estimate: WallTimeEstimate

    def line(self, parallel: int) -> str:
        p = self.plan
        budget = f" (budget {p.budget_steps} steps)" if p.budget_steps is not None else ""
        return (
            f"[grid]   {round(100 * self.fraction):>3} % data: {p.steps_per_epoch} steps per epoch "
            f"({p.train_sequences} sequences, batch {p.batch_size}) x {p.epochs} epochs{budget} = {p.steps} steps, "
            f"{self.estimate.val_epochs} validations: about {_minutes(self.estimate.run_s)} per run; {self.runs} runs, "
            f"{parallel} at a time: about {_minutes(self.estimate.total_s(self.runs, parallel))}"
        )


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.1f} min"


def fraction_estimates(estimate: WallTimeEstimate, cells: Sequence[Cell]) -> list[FractionEstimate]:
    """Per data fraction of ``cells`` (those left), smallest first: ``estimate``'s measured times scaled to that
    fraction's steps per epoch and epochs (its cells' plans: the split CSV's sequences, the batch size, the
    epochs or the step budget's), with no more training. The step time is the slowest cell's, so each line is the
    costliest model's run at that fraction."""
    from repro.training.build import epoch_plan
    from repro.training.callbacks import checkpoint_interval

    out = []
    for fraction in sorted({c.fraction for c in cells}):
        group = [c for c in cells if c.fraction == fraction and c.cfg is not None]
        if not group:
            continue
        timed = []
        for cell in group:
            cfg = cell.cfg
            plan = epoch_plan(cfg)
            every = int(cfg.trainer.get("check_val_every_n_epoch", 1))
            at = dataclasses.replace(
                estimate,
                train_batches=plan.batches_per_epoch,
                epochs=plan.epochs,
                val_epochs=_epochs_every(plan.epochs, every),  # the last epoch is always validated
                checkpoint_epochs=_epochs_every(plan.epochs, checkpoint_interval(cfg.tracking)),
            )
            timed.append((at.run_s, plan, at))
        _, plan, at = max(timed, key=lambda t: t[0])
        out.append(FractionEstimate(fraction, len(group), plan, at))
    return out


def fraction_lines(estimate: WallTimeEstimate, cells: Sequence[Cell], parallel: int) -> list[str]:
    """The estimate's lines per data fraction (`fraction_estimates`), printed after `WallTimeEstimate.line`,
    and their sum, a closer total than the slowest cell's run times every run when the fractions differ."""
    parts = fraction_estimates(estimate, cells)
    if not parts:
        return []
    total = sum(p.estimate.total_s(p.runs, parallel) for p in parts)
    stop = any(c.cfg is not None and c.cfg.callbacks.get("early_stop") for c in cells)
    return [
        f"[grid] per data fraction, at the step time ({estimate.train_step_s:.2f} s) and validation "
        f"({estimate.val_pass_s:.1f} s) of {estimate.cell.name}:",
        *(p.line(parallel) for p in parts),
        f"[grid]   all fractions: about {_minutes(total)}"
        + (" at most (an early stop on plateau ends runs sooner)" if stop else ""),
    ]


def _epochs_every(epochs: int, every: int) -> int:
    """How many of ``epochs`` epochs fall on every ``every``-th one, the last epoch always included."""
    every = max(1, every)
    return epochs // every + (1 if epochs % every else 0)


def _epoch_timer() -> Any:
    """A Lightning callback recording, per epoch, its wall time, and the time of each training and validation
    batch."""
    import lightning as L

    class EpochTimer(L.Callback):
        def __init__(self) -> None:
            self.epochs: list[dict[str, Any]] = []
            self.t0 = 0.0

        def on_train_epoch_start(self, *args: Any) -> None:
            now = time.perf_counter()
            if self.epochs:
                self.epochs[-1]["wall"] = now - self.epochs[-1]["start"]
            self.epochs.append({"start": now, "train": [], "val": [], "wall": None})

        def on_fit_end(self, *args: Any) -> None:
            if self.epochs and self.epochs[-1]["wall"] is None:
                self.epochs[-1]["wall"] = time.perf_counter() - self.epochs[-1]["start"]

        def on_train_batch_start(self, *args: Any) -> None:
            self.t0 = time.perf_counter()

        def on_train_batch_end(self, *args: Any) -> None:
            self.epochs[-1]["train"].append(time.perf_counter() - self.t0)

        def on_validation_batch_start(self, *args: Any) -> None:
            self.t0 = time.perf_counter()

        def on_validation_batch_end(self, *args: Any) -> None:
            self.epochs[-1]["val"].append(time.perf_counter() - self.t0)

    return EpochTimer()


def estimate_wall_time(cell: Cell, steps: int = 5) -> WallTimeEstimate:
    """Train `cell` for two short epochs (`steps` training steps each, a whole validation, checkpoints saved as a
    run saves them) with the torch threads its job will have; time the steps, the validation and the rest of
    the second epoch, and scale them to the whole run (every epoch's batches, every validation)."""
    import torch
    from lightning.pytorch.callbacks import ModelCheckpoint

    from repro.training.build import datamodule_from_config, module_from_config, trainer_from_config
    from repro.training.callbacks import checkpoint_interval
    from repro.training.speed import apply_options

    cfg = cell.cfg
    assert cfg is not None
    threads_before = torch.get_num_threads()
    if cfg.grid.get("threads_per_job"):
        torch.set_num_threads(int(cfg.grid.threads_per_job))
    scratch = Path(cfg.tracking.checkpoint_dir).parent
    scratch.mkdir(parents=True, exist_ok=True)
    try:
        dm = datamodule_from_config(cfg)
        module = apply_options(module_from_config(cfg), cfg.speed)  # as the run trains it
        timer = _epoch_timer()
        with tempfile.TemporaryDirectory(dir=scratch, prefix=".estimate-") as tmp:
            checkpoint = ModelCheckpoint(
                dirpath=tmp, filename="best", monitor="val/loss", save_last=True, save_on_train_epoch_end=True
            )
            # the run's Trainer, for two short epochs, both validated (the second one is timed)
            trainer = trainer_from_config(
                cfg,
                [timer, checkpoint],
                max_epochs=2,
                limit_train_batches=steps,
                check_val_every_n_epoch=1,
                enable_progress_bar=False,
                default_root_dir=tmp,
            )
            trainer.fit(module, datamodule=dm)
        train_batches = len(dm.train_dataloader())
    finally:
        torch.set_num_threads(threads_before)
    peak_host_mb = peak_host_memory_mb(int(cfg.data.get("num_workers", 0) or 0))
    device = "cuda" if trainer.strategy.root_device.type == "cuda" else "cpu"
    epochs = int(cfg.trainer.max_epochs)
    every = int(cfg.trainer.get("check_val_every_n_epoch", 1))
    second = timer.epochs[-1]  # the first epoch pays for warm-up
    measured = (timer.epochs[0]["train"][1:] + second["train"]) or second["train"]
    val_pass_s = sum(second["val"])
    return WallTimeEstimate(
        cell=cell,
        steps_measured=len(measured),
        train_step_s=statistics.median(measured),
        val_pass_s=val_pass_s,
        epoch_overhead_s=max(0.0, second["wall"] - sum(second["train"]) - val_pass_s),
        train_batches=train_batches,
        epochs=epochs,
        val_epochs=_epochs_every(epochs, every),  # the last epoch is always validated
        checkpoint_epochs=_epochs_every(epochs, checkpoint_interval(cfg.tracking)),  # and always checkpointed
        peak_host_mb=peak_host_mb,
        device=device,
    )


# --- the SLURM requests: from the estimate, not constants --------------------------------------------
# The time request over the slowest cell's estimated run time: a slower node, a shared disk, a busy file system.
SLURM_TIME_SAFETY = 1.5
SLURM_TIME_MARGIN_MIN = 10  # plus start-up the estimate does not time: environment, the cache's first read
SLURM_MEM_SAFETY = 1.5  # the request over the measured peak host memory
SLURM_MEM_MIN_GB = 4
SLURM_REQUEST_KEYS = ("timeout_min", "mem_gb")


@dataclasses.dataclass(frozen=True)
class SlurmRequests:
    """Each array task's time and memory request (hydra.launcher.timeout_min, mem_gb) and how each was reached."""

    timeout_min: int
    mem_gb: int | None  # None: no memory measured; the launcher config's value stands
    reasons: dict[str, str]  # per key, how its value follows from the estimate
    device: str = "cpu"  # where the estimate was measured

    def _given(self, given: Sequence[str]) -> dict[str, str]:
        """The requests the command line sets itself (`hydra.launcher.timeout_min=600`): key -> its value."""
        out = {}
        for o in given:
            key, _, value = o.lstrip("+").partition("=")
            name = key.removeprefix("hydra.launcher.")
            if name != key and name in SLURM_REQUEST_KEYS:
                out[name] = value
        return out

    def overrides(self, given: Sequence[str] = ()) -> list[str]:
        """`hydra.launcher.<key>=<value>` for the requests the command line did not set itself."""
        values = {"timeout_min": self.timeout_min, "mem_gb": self.mem_gb}
        mine = self._given(given)
        return [f"hydra.launcher.{k}={v}" for k, v in values.items() if v is not None and k not in mine]

    def line(self, given: Sequence[str] = ()) -> str:
        """What each job asks for and why, the command line's values first."""
        values = {"timeout_min": self.timeout_min, "mem_gb": self.mem_gb}
        mine = self._given(given)
        parts = []
        for key in SLURM_REQUEST_KEYS:
            if key in mine:
                parts.append(f"{key}={mine[key]} (the command line's; the estimate's: {values[key]})")
            elif values[key] is None:
                parts.append(f"{key} of conf/hydra/launcher/slurm.yaml (not measured)")
            else:
                parts.append(f"{key}={values[key]} ({self.reasons[key]})")
        return f"[grid] SLURM requests per job: {', '.join(parts)}; estimated on this machine's {self.device}"


def slurm_requests(estimate: WallTimeEstimate) -> SlurmRequests:
    """The SLURM requests of one grid job from the wall-time estimate of the slowest cell: time
    `SLURM_TIME_SAFETY` x its run time + `SLURM_TIME_MARGIN_MIN`, memory `SLURM_MEM_SAFETY` x the measured peak
    host memory (at least `SLURM_MEM_MIN_GB`), both rounded up. Every task of the array gets the slowest cell's."""
    timeout = math.ceil(SLURM_TIME_SAFETY * estimate.run_s / 60) + SLURM_TIME_MARGIN_MIN
    reasons = {
        "timeout_min": f"{SLURM_TIME_SAFETY:g} x {estimate.run_s / 60:.1f} min of {estimate.cell.name}, the slowest "
        f"cell, + {SLURM_TIME_MARGIN_MIN} min"
    }
    mem = None
    if estimate.peak_host_mb is not None:
        mem = max(SLURM_MEM_MIN_GB, math.ceil(SLURM_MEM_SAFETY * estimate.peak_host_mb / 1024))
        reasons["mem_gb"] = (
            f"{SLURM_MEM_SAFETY:g} x {estimate.peak_host_mb / 1024:.1f} GB peak host memory, at least "
            f"{SLURM_MEM_MIN_GB}"
        )
    return SlurmRequests(timeout, mem, reasons, estimate.device)


# --- the driver ------------------------------------------------------------------------------------
def launcher_overrides(launcher: str, parallel: int, parallel_given: bool) -> list[str]:
    """Hydra overrides that pick the launcher. Local processes at a time come from `grid.parallel`; a SLURM
    array's `array_parallelism` belongs to the launcher config (conf/hydra/launcher/slurm.yaml) and is
    changed only by an explicit `parallel=N` on the command line."""
    if launcher == "local":
        return ["hydra/launcher=local", f"hydra.launcher.n_jobs={parallel}"]
    if launcher == "slurm":
        return [
            "hydra/launcher=slurm",
            *([f"hydra.launcher.array_parallelism={parallel}"] if parallel_given else []),
        ]
    return ["hydra/launcher=submitit_local"]


@dataclasses.dataclass(frozen=True)
class JobLayout:
    """How `repro grid` places its jobs: the launcher, how many run at a time, each job's torch CPU threads and
    the device it trains on."""

    launcher: str
    parallel: int  # jobs at a time as the driver counts them (the estimate, the progress line)
    parallel_given: bool  # `parallel=N` given (else a SLURM array keeps its own array_parallelism)
    threads_per_job: int | None  # torch CPU threads per job; None: torch's default
    accelerator: str  # what each job trains on: "gpu" or "cpu"
    devices_per_job: int

    def line(self) -> str:
        n = self.threads_per_job
        threads = f"{n} torch thread{'s' if n > 1 else ''}" if n else "torch's default threads"
        if self.launcher == "slurm" and not self.parallel_given:
            at_a_time = "array_parallelism of the launcher config"
        else:
            at_a_time = f"{self.parallel} at a time"
        device = "CPU" if self.accelerator == "cpu" else f"{self.devices_per_job} GPU"
        return f"launcher {self.launcher}, {at_a_time}, each job on {device} with {threads}"


def job_layout(
    cfg: DictConfig,
    launcher: str = "local",
    parallel: int | None = None,
    cuda_devices: int | None = None,
    cores: int | None = None,
) -> JobLayout:
    """The grid's job layout for a composed config. Jobs at a time: `parallel` (the command line), else
    `grid.parallel`, else one per device on a GPU, else the cores over `grid.threads_per_job`. One per device:
    the local launcher does not give a job a device of its own (every job's Trainer takes the first), so a GPU
    machine runs one job at a time; a cluster's GPUs are SLURM's (`launcher=slurm`, one GPU per array task).
    `cuda_devices` and `cores` default to this machine's."""
    g = cfg.grid
    accelerator = str(cfg.trainer.get("accelerator", "cpu"))
    if cuda_devices is None:
        import torch

        cuda_devices = torch.cuda.device_count() if torch.cuda.is_available() else 0
    on_gpu = accelerator in ("gpu", "cuda") or (accelerator == "auto" and cuda_devices > 0)
    threads = int(g.get("threads_per_job") or 0) or None
    devices = cfg.trainer.get("devices", 1)  # Lightning's "auto" / -1: every visible device
    if parallel:
        jobs = int(parallel)
    elif g.get("parallel"):
        jobs = int(g.parallel)
    elif on_gpu:
        jobs = 1
    else:
        jobs = max(1, (cores or os.cpu_count() or 1) // (threads or 1))
    return JobLayout(
        launcher=launcher,
        parallel=jobs,
        parallel_given=bool(parallel),
        threads_per_job=threads,
        accelerator="gpu" if on_gpu else "cpu",
        devices_per_job=(int(devices) if str(devices).isdigit() else cuda_devices) if on_gpu else 0,
    )


def sweep_argv(
    cfg: DictConfig, layout: JobLayout, rest: Sequence[str], extra: Sequence[str] = ()
) -> list[str]:
    """The Hydra multirun command line of the grid: every row, fraction and seed, the launcher's overrides,
    `extra` (the SLURM requests), then the user's overrides."""
    g = cfg.grid
    quiet = (
        []
        if any(o.startswith("trainer.enable_progress_bar=") for o in rest)
        else ["trainer.enable_progress_bar=false"]
    )
    return [
        "repro-grid",
        "--multirun",
        f"experiment={','.join(str(r) for r in g.rows)}",
        f"data.fraction={','.join(str(f) for f in sweep_axis(g, 'fractions'))}",
        f"seed={','.join(str(s) for s in sweep_axis(g, 'seeds'))}",
        *launcher_overrides(layout.launcher, layout.parallel, layout.parallel_given),
        *extra,
        "hydra/hydra_logging=none",  # the driver prints its own [grid] lines
        *quiet,  # progress bars of parallel jobs interleave; the driver reports progress instead
        *rest,
    ]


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
        left = _cells_left(tracker, cells)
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


def _cells_left(tracker: Tracker, cells: list[Cell]) -> list[Cell]:
    """The cells without a FINISHED run (the store reader's `missing`)."""
    from repro.tracking.reader import load_runs

    missing = {(m.row, round(m.fraction, 6), m.seed) for m in load_runs(tracker, cells).missing}
    return [c for c in cells if (c.row, round(c.fraction, 6), c.seed) in missing]


def main(argv: Sequence[str] | None = None) -> int:
    return run_grid(list(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
