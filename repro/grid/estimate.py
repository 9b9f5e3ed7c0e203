"""The grid's wall-time estimate: the slowest cell left, trained for a few steps on this machine, its measured
step, validation and checkpoint times scaled to a whole run, and per data fraction to each fraction's length."""

from __future__ import annotations

import dataclasses
import math
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from repro.grid.cells import Cell
from repro.kinds import KINDS
from repro.kinds import kind as model_kind
from repro.process import peak_host_memory_mb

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
