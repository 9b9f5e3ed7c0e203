"""Callbacks that write a run to MLflow so that tables and figures can be rebuilt from the store alone.

- `EpochMetricsLogger`: every epoch's train/val metrics (per-number accuracy included) at step = epoch,
  the best-epoch values (selection by validation loss, as the official trainer) as `best/*`, and the
  validation confusion matrix of every epoch.
- `HiddenStateCapture`: at chosen epochs (first, early, best, last) the LSTM hidden states of both layers
  at every step for the whole validation set, with labels, sample ids, final predictions and the visual
  features of every distinct frame, as `hidden_states/epoch_XXX.npz` (and `best.npz`).
- `AtomicModelCheckpoint`: Lightning's ModelCheckpoint, but a checkpoint is written to a temporary file
  and renamed, so a run killed while saving still has an intact `last.ckpt` to resume from.

A write that finds the disk full raises `repro.diskfull.DiskFull` naming the file, its partial file removed.
- `RNGState`: saves and restores the global RNGs in checkpoints, so that a resumed run draws the same
  dropout masks as an uninterrupted one.
- `ValidateLastEpoch`: the last epoch is always validated (and so captured as `epoch_<max>.npz`, the epoch of
  `last.pt`), also when `max_epochs` is not a multiple of `check_val_every_n_epoch`.
- `PlateauStop` (opt-in: `callbacks=early_stop`): ends the run at the validation where the convergence rule's
  patience says it has plateaued, and records the stop; a stopped run's last epoch is checkpointed and
  captured as the last one.
"""

from __future__ import annotations

import dataclasses
import json
import os
import random
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import lightning as L
import numpy as np
import pandas as pd
import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from repro import readings
from repro.diskfull import writing
from repro.tracking.settings import early_stop_settings
from repro.training import convergence

if TYPE_CHECKING:
    from repro.tracking.client import Tracker


class TrainingRun(Protocol):
    """What the callbacks that write to the store are given (`repro.tracking.lifecycle.TrackedRun`)."""

    tracker: Tracker
    run_id: str | None
    checkpoint_dir: Path


def _epoch(trainer: L.Trainer) -> int:
    return int(trainer.current_epoch) + 1  # 1-based, as the official epoch_K checkpoints


class EpochMetricsLogger(L.Callback):
    """Writes to ``run`` (its store and its checkpoint folder, where `val_confusion.json` is kept)."""

    def __init__(self, run: TrainingRun) -> None:
        self.tracker = run.tracker
        self.run_id = str(run.run_id)
        self.out_dir = Path(run.checkpoint_dir)
        self.best_loss = float("inf")
        self.best_epoch = 0
        self.best: dict[str, float] = {}
        self.confusions: dict[int, list[list[int]]] = {}

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not pl_module.epoch_metrics:
            return
        epoch = _epoch(trainer)
        metrics = dict(pl_module.epoch_metrics)
        self.confusions[epoch] = pl_module.metrics["val"].confusion.tolist()
        if metrics["val/loss"] < self.best_loss:
            self.best_loss, self.best_epoch = metrics["val/loss"], epoch
            self.best = {f"best/{k}": v for k, v in metrics.items() if k.startswith("val/")}
            self.best["best/epoch"] = float(epoch)
            self.tracker.set_tags(self.run_id, {"best_epoch": str(epoch)})
        metrics.update(self.best)
        self.tracker.log_metrics(self.run_id, metrics, step=epoch)
        path = self.out_dir / "val_confusion.json"
        with writing(path):
            self.out_dir.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.confusions))

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        """Epochs without validation (`trainer.check_val_every_n_epoch` > 1) still log their training metrics."""
        if self.confusions.get(_epoch(trainer)) is not None:
            return  # logged with the validation metrics
        metrics = {f"train/{k}": v for k, v in pl_module.metrics["train"].compute().items()}
        metrics["lr"] = float(trainer.optimizers[0].param_groups[0]["lr"])
        self.tracker.log_metrics(self.run_id, metrics, step=_epoch(trainer))

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        path = self.out_dir / "val_confusion.json"
        if path.is_file():
            self.tracker.log_artifact(self.run_id, path, "metrics")
        if not trainer.interrupted:
            self.log_readings()

    def log_readings(self) -> dict[str, float]:
        """Every reading at the best and the last validation and the maximum over validations
        (`repro.readings`: `best/val/last_real_accuracy`, `last/val/padded_final_accuracy`, ...), from the run's
        history in the store, so a resumed run logs the same as an uninterrupted one."""
        history = self.tracker.history(self.run_id, readings.HISTORY_KEYS)
        out = readings.history_readings(history) if len(history) else {}
        if out:
            self.tracker.log_metrics(self.run_id, out, step=int(history.index.max()))
        return out

    def state_dict(self) -> dict[str, Any]:
        return {
            "best_loss": self.best_loss,
            "best_epoch": self.best_epoch,
            "best": self.best,
            "confusions": {str(k): v for k, v in self.confusions.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best_loss = float(state["best_loss"])
        self.best_epoch = int(state["best_epoch"])
        self.best = dict(state["best"])
        self.confusions = {int(k): v for k, v in state["confusions"].items()}


def capture_arrays(capture: dict[str, list[np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.concatenate(v) for k, v in capture.items()}


class HiddenStateCapture(L.Callback):
    """Writes `<checkpoint folder>/hidden_states/<name>.npz` of ``run`` and logs them to its store."""

    def __init__(self, run: TrainingRun, epochs: list[int], best: bool, last: bool) -> None:
        self.tracker = run.tracker
        self.run_id = str(run.run_id)
        self.out_dir = Path(run.checkpoint_dir) / "hidden_states"
        self.epochs = {int(e) for e in epochs}
        self.best = best
        self.last = last
        self.best_loss = float("inf")

    def _write(self, arrays: dict[str, np.ndarray], name: str, epoch: int, log: bool) -> Path:
        path = self.out_dir / f"{name}.npz"
        tmp = path.with_suffix(".tmp.npz")
        with writing(path, tmp):  # a full disk: no half-written file left
            self.out_dir.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(tmp, epoch=np.int64(epoch), **arrays)
            tmp.replace(path)
        if log:
            self.tracker.log_artifact(self.run_id, path, "hidden_states")
        return path

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not pl_module.capture:
            return
        epoch = _epoch(trainer)
        arrays = capture_arrays(pl_module.capture)
        # the last epoch: the budget's, or the one a `PlateauStop` (earlier in the callbacks) just stopped at
        if epoch in self.epochs or (self.last and (epoch == trainer.max_epochs or trainer.should_stop)):
            self._write(arrays, f"epoch_{epoch:03d}", epoch, log=True)
        loss = pl_module.epoch_metrics.get("val/loss", float("inf"))
        if self.best and loss < self.best_loss:
            self.best_loss = loss
            self._write(arrays, "best", epoch, log=False)  # logged once, at the end of training

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        path = self.out_dir / "best.npz"
        if self.best and path.is_file():
            self.tracker.log_artifact(self.run_id, path, "hidden_states")

    def state_dict(self) -> dict[str, Any]:
        return {"best_loss": self.best_loss}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.best_loss = float(state["best_loss"])


class RNGState(L.Callback):
    """Global torch / numpy / python RNG states in the checkpoint (tensors and plain types only, so the
    checkpoint loads with `weights_only=True`)."""

    def state_dict(self) -> dict[str, Any]:
        kind, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 - the global state itself
        return {
            "torch": torch.get_rng_state(),
            "numpy": (kind, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)),
            "python": random.getstate(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        torch.set_rng_state(state["torch"])
        kind, keys, pos, has_gauss, cached = state["numpy"]
        np.random.set_state((kind, keys.numpy().astype(np.uint32), pos, has_gauss, cached))  # noqa: NPY002
        version, internal, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))


def checkpoint_interval(tracking: Any) -> int:
    """Epochs between checkpoint writes, from a run config's `tracking` section (`checkpoint_every_n_epochs`,
    default 1; the last epoch is always written)."""
    return max(1, int(tracking.get("checkpoint_every_n_epochs", 1)))


class AtomicModelCheckpoint(ModelCheckpoint):
    """Lightning's checkpoint written through a temporary file (a kill mid-write leaves the previous one), at
    every n-th training epoch's end (`every_n_epochs`) and always at the last epoch's (`max_epochs`, or the
    epoch a callback stopped the run at)."""

    def on_train_epoch_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        every = self._every_n_epochs
        last = trainer.max_epochs is not None and trainer.current_epoch + 1 >= trainer.max_epochs
        if (last or trainer.should_stop) and every >= 1:  # should_stop: an early stop's epoch is the last
            self._every_n_epochs = 1
        try:
            super().on_train_epoch_end(trainer, pl_module)
            # Lightning writes `last` only at a step that wrote a top-k checkpoint: on epochs where the validation
            # loss did not improve, `last.ckpt` (the resume point, exported as `last.pt`) stayed at the best
            # epoch. Write it at every checkpoint epoch (a second write at the same step is skipped).
            n = self._every_n_epochs
            if (
                n >= 1
                and (trainer.current_epoch + 1) % n == 0
                and self._should_save_on_train_epoch_end(trainer)
                and not self._should_skip_saving_checkpoint(trainer)
            ):
                self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))
        finally:
            self._every_n_epochs = every

    def _save_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        tmp = f"{filepath}.tmp"
        with writing(filepath, tmp):  # a full disk names the checkpoint and leaves no partial `.tmp`
            super()._save_checkpoint(trainer, tmp)
        if trainer.is_global_zero:
            os.replace(tmp, filepath)
        self._last_checkpoint_saved = filepath


class ValidateLastEpoch(L.Callback):
    """Validate the last epoch whatever `check_val_every_n_epoch` is.

    Lightning validates after epochs that are multiples of `check_val_every_n_epoch` and does not add a final
    validation, so with 180 epochs validated every 7 the last validated epoch would be 175: the `last` capture
    and the last validation metrics would describe an earlier network than `last.pt`. Lightning reads the
    trainer's attribute at every epoch end, so it is set to 1 for the last epoch only (the other epochs keep the
    configured interval, and a resumed run does the same as an uninterrupted one)."""

    def __init__(self) -> None:
        self.every: int | None = None

    def on_train_epoch_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if self.every is None:
            self.every = trainer.check_val_every_n_epoch
        if self.every is None or trainer.max_epochs is None or trainer.max_epochs < 1:
            return
        last = trainer.current_epoch + 1 == trainer.max_epochs
        trainer.check_val_every_n_epoch = 1 if last else self.every


EARLY_STOP_TAG = "early_stop"  # plateau | none (trained its whole budget)
EARLY_STOP_EPOCH_TAG = "early_stop_epoch"
EARLY_STOP_REASON_TAG = "early_stop_reason"


class PlateauStop(L.Callback):
    """Stop a run once it has plateaued by the convergence rule's patience (docs/training.md "Early stop").

    At each validation from `min_epochs` on, the validation history so far goes through the rule itself
    (`repro.training.convergence.diagnose`, its `patience_fraction` set to this one's): the run stops when the
    best validation loss and the highest reported accuracy are older than the last `patience_fraction` of the
    epochs so far and that window holds the rule's `min_window_points` validations, i.e. when the rule, read at
    this epoch, decides by patience. A plateau that has not learned ("not learned": at most the rule's margin
    above the step-only floor, e.g. a network still in its latent period, as the sorted curricula for their
    first 150 epochs) stops the run only with `stop_unlearned`. So a run stopped with the rule's own fraction is
    one the end-of-run diagnosis calls a plateau. The stop is written to the run as tags (`early_stop`,
    `early_stop_epoch`, `early_stop_reason`); a run that trains its whole budget gets `early_stop: none`.
    ``patience_fraction`` / ``min_epochs`` None: the rule's fraction, and no minimum but the rule's own."""

    def __init__(
        self,
        run: TrainingRun,
        patience_fraction: float | None = None,
        min_epochs: int | None = None,
        stop_unlearned: bool = False,
    ) -> None:
        settings = early_stop_settings(patience_fraction, min_epochs, stop_unlearned)
        self.tracker = run.tracker
        self.run_id = str(run.run_id)
        self.patience_fraction = float(settings["patience_fraction"])
        self.min_epochs = int(settings["min_epochs"])
        self.stop_unlearned = bool(settings["stop_unlearned"])
        self.rule = dataclasses.replace(
            convergence.ConvergenceRule(), patience_fraction=self.patience_fraction
        )
        self.history: dict[
            int, dict[str, float]
        ] = {}  # epoch -> the validation's loss and reported accuracies
        self.stopped_epoch = 0
        self.reason = ""

    def plateau(self, history: pd.DataFrame, counts: np.ndarray | None) -> str | None:
        """Why the run has plateaued at the last epoch of ``history`` (index: validated epochs), or None."""
        epoch = int(history.index.max())
        if epoch < self.min_epochs:
            return None
        d = convergence.diagnose(history, counts, self.rule)
        recent = epoch - max(d.best_epoch, d.peak_epoch) < self.patience_fraction * epoch
        if d.status == convergence.STILL_LEARNING or recent:
            return None  # too few validations in the window, or the best epoch or peak lies in it (the trend test's)
        if d.status == convergence.NOT_LEARNED and not self.stop_unlearned:
            return None
        return f"{d.status}: {d.reason}"

    def on_validation_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking or not pl_module.epoch_metrics:
            return
        epoch = _epoch(trainer)
        metrics = pl_module.epoch_metrics
        self.history[epoch] = {k: float(metrics[k]) for k in convergence.HISTORY_KEYS if k in metrics}
        if trainer.max_epochs is not None and epoch >= trainer.max_epochs:
            return  # the budget ends here anyway
        counts = convergence.confusion_counts(pl_module.metrics["val"].confusion)
        reason = self.plateau(pd.DataFrame.from_dict(self.history, orient="index"), counts)
        if reason is None:
            return
        trainer.should_stop = True  # Lightning ends the fit after this epoch (its checkpoint is written)
        self.stopped_epoch, self.reason = epoch, reason
        self.tracker.set_tags(
            self.run_id,
            {
                EARLY_STOP_TAG: "plateau",
                EARLY_STOP_EPOCH_TAG: str(epoch),
                EARLY_STOP_REASON_TAG: reason[:500],
            },
        )
        print(f"[train] early stop at epoch {epoch} of {trainer.max_epochs}: {reason}", flush=True)

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if not trainer.interrupted and not self.stopped_epoch:
            self.tracker.set_tags(self.run_id, {EARLY_STOP_TAG: "none"})

    def state_dict(self) -> dict[str, Any]:
        return {"history": {str(k): v for k, v in self.history.items()}, "stopped_epoch": self.stopped_epoch,
                "reason": self.reason}  # fmt: skip

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.history = {int(k): dict(v) for k, v in state["history"].items()}
        self.stopped_epoch = int(state["stopped_epoch"])
        self.reason = str(state["reason"])


class ConvergenceDiagnostic(L.Callback):
    """At the end of fit: the run's diagnosis (`repro.training.convergence.diagnose`) from its history in the store, logged to the run.
    The validation counts are the row sums of the last validation's confusion matrix."""

    def __init__(self, run: Any, rule: convergence.ConvergenceRule | None = None) -> None:
        # run: a `repro.training.callbacks.TrainingRun` (its store and run id)
        self.tracker = run.tracker
        self.run_id = str(run.run_id)
        self.rule = rule or convergence.ConvergenceRule()
        self.diagnosis: convergence.Diagnosis | None = None

    def on_fit_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.interrupted:
            return
        history = self.tracker.history(self.run_id, convergence.HISTORY_KEYS)
        if history.empty:
            return
        try:
            counts = convergence.confusion_counts(pl_module.metrics["val"].confusion)
            self.diagnosis = convergence.diagnose(history, counts, self.rule)
        except Exception as err:  # noqa: BLE001 - the run trained; its diagnosis says why it could not be made
            self.diagnosis = convergence.Diagnosis.of_error(err)
        self.tracker.log_metrics(self.run_id, self.diagnosis.metrics(), step=int(history.index.max()))
        self.tracker.set_tags(self.run_id, self.diagnosis.tags())
        print(f"[train] convergence: {self.diagnosis.status} ({self.diagnosis.reason})", flush=True)
