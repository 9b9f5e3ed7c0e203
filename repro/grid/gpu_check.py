"""`make gpu-check`: the paper profile on this machine's GPU, measured before its grid is started.

    python -m repro.grid.gpu_check [--epochs 3] [--estimate-steps 5] [--allow-cpu] [key=value ...]

Trains E3 and V1 under `profile=paper` at 10 % data for a few epochs (the run's builders of
`repro.training.build`, nothing tracked), and measures for each the median training step, the throughput
(sequences and frames per second), the peak GPU memory (`torch.cuda.max_memory_allocated`), the peak host memory
and the precision the Trainer runs in. Then it times the slowest cell of the profile's whole grid (144 runs) as
`repro grid` does (`repro.grid.estimate.estimate_wall_time`) and gives the grid's wall time on this machine and the
SLURM requests it implies. One markdown table is printed and written to runs/gpu-check/gpu-check.md (and .json).

Without CUDA it says so in one line and exits 2; `--allow-cpu` runs it on the CPU (how it is tested).
`key=value` overrides apply to every composed config (e.g. `dataset.out_dir=...`, `data.image_size=64`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from typing import Any

ROWS = ("E3", "V1")  # the embodied model and the single-image baseline: the costliest and the cheapest step
NO_CUDA_EXIT = 2
COLUMNS = (
    "model",
    "device",
    "precision",
    "epochs",
    "steps timed",
    "median step (s)",
    "sequences/s",
    "frames/s",
    "peak GPU memory (MiB)",
    "peak host memory (MiB)",
)
GRID_COLUMNS = (
    "grid",
    "runs",
    "slowest cell",
    "step (s)",
    "per run (min)",
    "at a time",
    "total (h)",
    "SLURM timeout_min",
    "SLURM mem_gb",
)


@dataclasses.dataclass(frozen=True)
class ModelCheck:
    row: str
    device: str
    precision: str
    epochs: int
    steps_timed: int
    median_step_s: float
    sequences_per_s: float
    frames_per_s: float  # the frames of the batch's sequences (each sequence's distinct frames)
    peak_gpu_mib: float | None  # None on the CPU
    peak_host_mib: float  # this process's peak so far (and its data workers')

    def cells(self) -> list[str]:
        gpu = "-" if self.peak_gpu_mib is None else f"{self.peak_gpu_mib:.0f}"
        return [self.row, self.device, self.precision, str(self.epochs), str(self.steps_timed),
                f"{self.median_step_s:.3f}", f"{self.sequences_per_s:.1f}", f"{self.frames_per_s:.1f}", gpu,
                f"{self.peak_host_mib:.0f}"]  # fmt: skip


def _step_timer() -> Any:
    """A Lightning callback timing each training step (synchronised with the GPU, so that a step's time is its
    kernels' and not only their launch) and counting its sequences and frames."""
    import lightning as L
    import torch

    def sync() -> None:
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            torch.cuda.synchronize()

    class StepTimer(L.Callback):
        def __init__(self) -> None:
            self.steps: list[tuple[float, int, int]] = []  # (seconds, sequences, frames)
            self.t0 = 0.0

        def on_train_batch_start(self, trainer: Any, module: Any, batch: Any, batch_idx: int) -> None:
            sync()
            self.t0 = time.perf_counter()

        def on_train_batch_end(
            self, trainer: Any, module: Any, outputs: Any, batch: Any, batch_idx: int
        ) -> None:
            sync()
            lengths = batch["sequence_length"]
            self.steps.append((time.perf_counter() - self.t0, int(lengths.shape[0]), int(lengths.sum())))

    return StepTimer()


def check_model(cfg: Any) -> ModelCheck:
    """Train one composed config for its `trainer.max_epochs` with the run's DataModule, module and Trainer
    (no checkpoints, no tracking) and measure its steps. The first step is left out of the timing (CUDA
    context, cuDNN's algorithm search) where there are more."""
    import lightning as L
    import torch

    from repro.process import peak_host_memory_mb
    from repro.training.build import datamodule_from_config, module_from_config, trainer_from_config
    from repro.training.speed import apply_options

    L.seed_everything(int(cfg.seed), workers=True, verbose=False)  # as a run seeds itself
    dm = datamodule_from_config(cfg)
    dm.load_cache()  # built before the first step, as in a run (prepare_data), and not timed
    module = apply_options(module_from_config(cfg), cfg.speed)
    timer = _step_timer()
    if torch.cuda.is_available():
        torch.cuda.reset_peak_memory_stats()
    with tempfile.TemporaryDirectory(prefix=".gpu-check-") as tmp:
        trainer = trainer_from_config(
            cfg, [timer], enable_checkpointing=False, enable_progress_bar=False, default_root_dir=tmp
        )
        trainer.fit(module, datamodule=dm)
    on_gpu = trainer.strategy.root_device.type == "cuda"
    timed = timer.steps[1:] or timer.steps
    seconds = sum(s for s, _, _ in timed)
    return ModelCheck(
        row=str(cfg.row),
        device=torch.cuda.get_device_name(trainer.strategy.root_device) if on_gpu else "cpu",
        precision=str(trainer.precision),
        epochs=int(trainer.current_epoch),
        steps_timed=len(timed),
        median_step_s=statistics.median(s for s, _, _ in timed),
        sequences_per_s=sum(n for _, n, _ in timed) / seconds,
        frames_per_s=sum(f for _, _, f in timed) / seconds,
        peak_gpu_mib=torch.cuda.max_memory_allocated() / 2**20 if on_gpu else None,
        peak_host_mib=peak_host_memory_mb(int(cfg.data.num_workers)),
    )


def grid_estimate(overrides: Sequence[str], steps: int) -> dict[str, Any]:
    """The paper profile's grid as `repro grid` would run it here: its cells, the job layout, the wall-time
    estimate of its slowest cell (`steps` steps timed) and the SLURM requests that follow from it."""
    from repro.grid.cells import grid_cells
    from repro.grid.estimate import estimate_wall_time, slowest_cell
    from repro.grid.launch import job_layout, slurm_requests
    from repro.overrides import compose_checked

    cfg = compose_checked("train", ["profile=paper", *overrides])
    cells = grid_cells(cfg, list(overrides))
    layout = job_layout(cfg)
    estimate = estimate_wall_time(slowest_cell(cells), steps)
    slurm = slurm_requests(estimate)
    return {
        "profile": str(cfg.profile_name),
        "runs": len(cells),
        "layout": layout.line(),
        "parallel": layout.parallel,
        "slowest_cell": estimate.cell.name,
        "train_step_s": estimate.train_step_s,
        "run_s": estimate.run_s,
        "total_s": estimate.total_s(len(cells), layout.parallel),
        "estimate_line": estimate.line(len(cells), layout.parallel),
        "slurm_timeout_min": slurm.timeout_min,
        "slurm_mem_gb": slurm.mem_gb,
        "slurm_line": slurm.line(overrides),
    }


def markdown(models: Sequence[ModelCheck], grid: dict[str, Any], epochs: int) -> str:
    def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
        return [
            f"| {' | '.join(header)} |",
            f"|{'---|' * len(header)}",
            *(f"| {' | '.join(r)} |" for r in rows),
        ]

    grid_row = [grid["profile"], str(grid["runs"]), grid["slowest_cell"], f"{grid['train_step_s']:.3f}",
                f"{grid['run_s'] / 60:.1f}", str(grid["parallel"]), f"{grid['total_s'] / 3600:.1f}",
                str(grid["slurm_timeout_min"]), "-" if grid["slurm_mem_gb"] is None else str(grid["slurm_mem_gb"])]  # fmt: skip
    return "\n".join(
        [
            f"# gpu-check: profile=paper, {', '.join(m.row for m in models)} at 10 % data for {epochs} epochs",
            "",
            *table(COLUMNS, [m.cells() for m in models]),
            "",
            *table(GRID_COLUMNS, [grid_row]),
            "",
            grid["estimate_line"],
            f"[grid] {grid['layout']}",
            grid["slurm_line"],
            "",
        ]
    )


def parse_args(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        prog="python -m repro.grid.gpu_check", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--epochs", type=int, default=3, help="epochs of E3 and of V1 (default 3)")
    parser.add_argument(
        "--estimate-steps", type=int, default=5, help="training steps of the slowest cell timed (default 5)"
    )
    parser.add_argument("--allow-cpu", action="store_true", help="run on the CPU where there is no CUDA")
    parser.add_argument("--probe", action="store_true", help="only say whether CUDA is here (exit 0 or 2)")
    parser.add_argument("overrides", nargs="*", help="key=value overrides of every composed config")
    args = parser.parse_args(list(argv))
    if args.epochs < 1 or args.estimate_steps < 1:
        parser.error("--epochs and --estimate-steps must be at least 1")
    return args, list(args.overrides)


def main(argv: Sequence[str] | None = None) -> int:
    args, overrides = parse_args(sys.argv[1:] if argv is None else argv)
    import torch

    if not torch.cuda.is_available() and not args.allow_cpu:
        print(
            "[gpu-check] no CUDA device on this machine: nothing to check (--allow-cpu runs it on the CPU)",
            file=sys.stderr,
        )
        return NO_CUDA_EXIT
    if args.probe:
        return 0
    from repro.config import runs_dir
    from repro.overrides import OverrideError, compose_checked
    from repro.training.runlog import route_to_file

    out = runs_dir() / "gpu-check"
    try:
        cfgs = [
            compose_checked(
                "train",
                [
                    "profile=paper",
                    f"experiment={row}",
                    "data.fraction=0.1",
                    f"trainer.max_epochs={args.epochs}",
                    *overrides,
                ],
            )  # fmt: skip
            for row in ROWS
        ]
    except OverrideError as err:
        print(f"repro: error: {err}", file=sys.stderr)
        return 2
    print(
        f"[gpu-check] training {', '.join(ROWS)} for {args.epochs} epochs; library log {out / 'gpu-check.log'}"
    )
    with route_to_file(out / "gpu-check.log"):
        models = []
        for cfg in cfgs:
            models.append(check_model(cfg))
            print(f"[gpu-check] {cfg.row}: median step {models[-1].median_step_s:.3f} s", flush=True)
        grid = grid_estimate(overrides, args.estimate_steps)
    text = markdown(models, grid, args.epochs)
    out.mkdir(parents=True, exist_ok=True)
    (out / "gpu-check.md").write_text(text)
    record = {"models": [dataclasses.asdict(m) for m in models], "grid": grid, "epochs": args.epochs}
    (out / "gpu-check.json").write_text(json.dumps(record, indent=2) + "\n")
    print(text)
    print(f"[gpu-check] wrote {out / 'gpu-check.md'} and {out / 'gpu-check.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
