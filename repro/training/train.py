"""`repro train`: one training run from a composed config, tracked in MLflow, resumable.

    repro train experiment=E9 data.fraction=0.1 seed=2048 profile=cpu

A run's identity is its run key (`repro.training.tracking.run_identity`: row, fraction, seed, condition,
training settings, the dataset's content hash, the code's version; no paths or output options). Running the same
command again skips a FINISHED run, resumes an interrupted one from its last checkpoint into the same
MLflow run, and restarts one that died before its first checkpoint (deleting the empty MLflow run).
A run that raises is marked FAILED (KILLED on Ctrl-C), never FINISHED.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import shutil
import signal
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from repro.config import repo_root
from repro.data.datamodule import CountingDataModule, datamodule_from_config
from repro.data.format import DATA_DIR_NAME
from repro.data.reader import dataset_label
from repro.data.splits import split_for_fraction
from repro.progress import lightning_progress_bar
from repro.training.callbacks import (
    AtomicModelCheckpoint,
    EpochMetricsLogger,
    HiddenStateCapture,
    RNGState,
    ValidateLastEpoch,
    checkpoint_interval,
)
from repro.training.convergence import ConvergenceDiagnostic
from repro.training.modules import build_module
from repro.training.runlog import route_to_file
from repro.training.speed import apply_options, trainer_precision
from repro.training.tracking import (
    Tracker,
    flatten,
    git_state,
    package_versions,
    run_identity,
    run_key,
    run_tags,
    upgrade_run_keys,
)
from repro.training.weights import export_from_checkpoint


@dataclasses.dataclass
class TrainResult:
    status: str  # "finished" | "skipped" | "busy"
    run_id: str | None
    run_key: str
    best: dict[str, float]


def build_module_from_config(cfg: DictConfig):
    """The LightningModule of a composed run config (model, optimiser, epochs, classes, joint inputs)."""
    return build_module(
        str(cfg.model.kind),
        model=OmegaConf.to_container(cfg.model, resolve=True),
        optim=OmegaConf.to_container(cfg.optim, resolve=True),
        max_epochs=int(cfg.trainer.max_epochs),
        max_count=int(cfg.dataset.max_count),
        joint_dim=len(cfg.data.joint_indices),
    )


def build_datamodule(cfg: DictConfig) -> CountingDataModule:
    """The run's DataModule, instantiated from `cfg.data` (`repro.data.datamodule.datamodule_from_config`)."""
    return datamodule_from_config(cfg)


def run_name(cfg: DictConfig) -> str:
    if cfg.get("run_name"):
        return str(cfg.run_name)
    return f"{cfg.row}-{round(100 * float(cfg.data.fraction))}pct-s{cfg.seed}"


def _lock(path: Path):
    path.parent.mkdir(parents=True, exist_ok=True)
    handle = open(path, "w")  # noqa: SIM115 - held for the whole run
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        return None
    return handle


def train(cfg: DictConfig) -> TrainResult:
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    container: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    dm = build_datamodule(cfg)
    cache = dm.load_cache()
    key = run_key(container, cache.meta["fingerprint"])
    t = cfg.tracking
    # Lightning's, PyTorch's and MLflow's log lines and warnings go to the run's log file (artifact logs/train.log)
    with route_to_file(run_log_path(cfg, key)):
        tracker = Tracker(str(t.uri), t.artifact_root, str(cfg.experiment_name))
        upgrade_run_keys(tracker)  # a store written before the current run identity
        ckpt_dir = Path(t.checkpoint_dir) / key
        lock = _lock(Path(t.checkpoint_dir) / f"{key}.lock")
        if lock is None:
            print(
                f"[train] {run_name(cfg)} ({key}) is being trained by another process; skipping", flush=True
            )
            return TrainResult("busy", None, key, {})
        try:
            return _train_locked(cfg, container, dm, key, tracker, ckpt_dir)
        finally:
            Path(lock.name).unlink(missing_ok=True)  # still held: nobody else can take it in between
            lock.close()


def run_log_path(cfg: DictConfig, key: str) -> Path:
    """The run's library log (`repro.training.runlog`), beside its checkpoints; logged as `logs/train.log`."""
    return Path(cfg.tracking.checkpoint_dir) / "logs" / key / "train.log"


def _log_run_log(tracker: Tracker, run_id: str, cfg: DictConfig, key: str) -> None:
    path = run_log_path(cfg, key)
    try:
        if path.is_file():
            tracker.log_artifact(run_id, path, "logs")
    except Exception as err:  # noqa: BLE001 - the log is a convenience; never fail a run for it
        print(f"[train] could not log {path} to run {run_id}: {err}", flush=True)


def _train_locked(
    cfg: DictConfig,
    container: dict[str, Any],
    dm: CountingDataModule,
    key: str,
    tracker: Tracker,
    ckpt_dir: Path,
) -> TrainResult:
    t = cfg.tracking
    name = run_name(cfg)
    runs = tracker.find_runs(key)
    finished = [r for r in runs if r.info.status == "FINISHED"]
    if finished and t.skip_finished:
        best = {k: v for k, v in finished[0].data.metrics.items() if k.startswith("best/")}
        print(f"[train] {name} already finished (run {finished[0].info.run_id}); skipping", flush=True)
        shutil.rmtree(run_log_path(cfg, key).parent, ignore_errors=True)  # nothing trained: no log
        return TrainResult("skipped", finished[0].info.run_id, key, best)
    last_ckpt = ckpt_dir / "last.ckpt"
    unfinished = [r for r in runs if r.info.status != "FINISHED"]
    if unfinished and last_ckpt.is_file() and t.resume:
        run_id = unfinished[0].info.run_id
        for stale in unfinished[1:]:
            tracker.delete(stale.info.run_id)
        tracker.mark_running(run_id)
        print(f"[train] resuming {name} (run {run_id}) from {last_ckpt}", flush=True)
        resume_from: Path | None = last_ckpt
    else:
        for stale in unfinished:
            tracker.delete(stale.info.run_id)
        shutil.rmtree(ckpt_dir, ignore_errors=True)
        fingerprint = str(dm.load_cache().meta["fingerprint"])
        tags = {
            **run_tags(container, fingerprint),
            # the data actually read: `data.root=...` elsewhere than the dataset's own folder is not that dataset
            "dataset": dataset_label(
                cfg.data.root, str(cfg.dataset.name), Path(cfg.dataset.out_dir) / DATA_DIR_NAME
            ),
            "data_root": str(Path(cfg.data.root).resolve()),
            "split": split_for_fraction(float(cfg.data.fraction)),
            **git_state(repo_root()),
            **{f"pkg.{k}": v for k, v in package_versions().items()},
        }
        run_id = tracker.create_run(key, name, tags, flatten(container))
        tracker.log_dict(run_id, container, "config.json")
        tracker.log_dict(run_id, run_identity(container, fingerprint), "identity.json")
        print(f"[train] {name}: new run {run_id} (key {key})", flush=True)
        resume_from = None

    monitor = None
    if t.system_metrics:
        from mlflow.system_metrics.system_metrics_monitor import SystemMetricsMonitor

        monitor = SystemMetricsMonitor(
            run_id,
            sampling_interval=float(t.system_metrics_interval_s),
            resume_logging=resume_from is not None,
            tracking_uri=str(t.uri),
        )
        monitor.start()
    try:
        module = build_module_from_config(cfg)
        apply_options(module, cfg.trainer)  # trainer.channels_last / trainer.compile: speed, not the maths
        checkpoint = AtomicModelCheckpoint(
            dirpath=ckpt_dir,
            filename="best",
            monitor="val/loss",
            mode="min",
            save_top_k=1,
            save_last=True,
            # Saved at the end of the training epoch, after its validation, so that a resumed run starts from a
            # clean epoch boundary. Lightning's default with `check_val_every_n_epoch` > 1 saves at validation
            # end, mid-way through the epoch's end, and a run resumed from there diverges from an uninterrupted
            # one (tests/test_training.py, validate-every-2).
            save_on_train_epoch_end=True,
            every_n_epochs=checkpoint_interval(t),  # and at the last epoch
            auto_insert_metric_name=False,
            enable_version_counter=False,
        )
        callbacks = [
            EpochMetricsLogger(tracker, run_id, ckpt_dir),
            HiddenStateCapture(
                tracker,
                run_id,
                ckpt_dir / "hidden_states",
                list(t.capture_epochs),
                bool(t.capture_best),
                bool(t.capture_last),
            ),
            RNGState(),
            ValidateLastEpoch(),
            ConvergenceDiagnostic(
                tracker, run_id
            ),  # after the last validation: docs/training.md "Convergence"
            checkpoint,
        ]
        tc = cfg.trainer
        trainer = L.Trainer(
            max_epochs=int(tc.max_epochs),
            accelerator=str(tc.accelerator),
            devices=tc.devices,
            precision=trainer_precision(tc),  # auto-bf16: by the CPU's flags
            gradient_clip_val=float(tc.gradient_clip_val),
            logger=False,
            callbacks=callbacks,
            num_sanity_val_steps=0,
            check_val_every_n_epoch=int(tc.get("check_val_every_n_epoch", 1)),
            enable_progress_bar=lightning_progress_bar(bool(tc.enable_progress_bar)),  # off in a log file
            enable_model_summary=False,
            default_root_dir=str(ckpt_dir),
            deterministic=bool(tc.get("deterministic", False)),
        )
        t0 = time.perf_counter()
        trainer.fit(module, datamodule=dm, ckpt_path=resume_from, weights_only=True)
        if trainer.interrupted:
            raise KeyboardInterrupt
        tracker.set_tags(run_id, {"train_wall_s": f"{time.perf_counter() - t0:.1f}"})
        for label, path in (("best", Path(checkpoint.best_model_path or last_ckpt)), ("last", last_ckpt)):
            out = ckpt_dir / f"{label}.pt"
            export_from_checkpoint(path, out, str(cfg.model.kind))
            tracker.log_artifact(run_id, out, "checkpoints")
        best = dict(callbacks[0].best)
        _log_run_log(tracker, run_id, cfg, key)
        tracker.terminate(run_id, "FINISHED")
        if not t.keep_checkpoints:  # everything needed later is now in MLflow's artifact store
            shutil.rmtree(ckpt_dir, ignore_errors=True)
            shutil.rmtree(run_log_path(cfg, key).parent, ignore_errors=True)
        print(
            f"[train] {name} finished: best epoch {callbacks[0].best_epoch}, "
            f"val final accuracy {best.get('best/val/final_accuracy', float('nan')):.3f}",
            flush=True,
        )
        return TrainResult("finished", run_id, key, best)
    except BaseException as err:
        status = "KILLED" if isinstance(err, (KeyboardInterrupt, SystemExit)) else "FAILED"
        try:
            # Lightning ends its graceful shutdown after an interrupt with SystemExit(1): name the interrupt
            cause = err.__context__ if isinstance(err, SystemExit) and err.__context__ is not None else err
            tracker.set_tags(run_id, {"error": f"{type(cause).__name__}: {cause}"[:4000]})
            _log_run_log(tracker, run_id, cfg, key)
            tracker.terminate(run_id, status)
        except Exception as track_err:  # noqa: BLE001 - never hide the training error behind this one
            print(f"[train] could not mark run {run_id} {status}: {track_err}", flush=True)
        raise
    finally:
        if monitor is not None:
            monitor.finish()
        torch.set_grad_enabled(True)


def main(cfg: DictConfig) -> int:
    """`repro train`: SIGTERM stops the run like Ctrl-C (KILLED, checkpoints kept); one line says so."""
    from repro.process import SignalInterrupt

    with SignalInterrupt() as stop:
        try:
            result = train(cfg)
        except (KeyboardInterrupt, SystemExit):
            if stop.signum is None:
                raise
            print(
                f"[train] stopped by {signal.Signals(stop.signum).name}: the run is marked KILLED and keeps its "
                "checkpoints; run the same command again to resume",
                flush=True,
            )
            return stop.exit_code
    print(
        json.dumps({"status": result.status, "run_id": result.run_id, "run_key": result.run_key}), flush=True
    )
    return 0
