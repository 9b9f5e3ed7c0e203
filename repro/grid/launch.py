"""How the grid is launched: the launcher and its Hydra overrides, the jobs' layout (how many at a time, each
job's threads and device), each SLURM job's time and memory requests from the wall-time estimate, and the Hydra
multirun command line that puts them together."""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence

from omegaconf import DictConfig

from repro.grid.cells import sweep_axis
from repro.grid.estimate import WallTimeEstimate

LAUNCHERS = ("local", "slurm", "submitit_local")  # `repro grid launcher=...`

# The SLURM requests come from the estimate, not constants.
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
