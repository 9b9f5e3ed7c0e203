"""`repro train`: one training run from a composed config, tracked in MLflow, resumable.

    repro train experiment=E9 data.fraction=0.1 seed=2048 profile=cpu

Compose (Hydra, conf/train.yaml), build the DataModule, the LightningModule, the callbacks and the Trainer from
their config sections (`repro.training.build`), fit, export the weights. The run's MLflow lifecycle is a
`repro.tracking.lifecycle.TrackedRun`, keyed by the run key (docs/training.md "Run identity"): running the same
command again skips a FINISHED run, resumes an interrupted one from its last checkpoint into the same MLflow
run, and restarts one that died before its first checkpoint. A run that raises is marked FAILED (KILLED on
Ctrl-C or SIGTERM), never FINISHED. A full disk, wherever the run writes (the cache, checkpoints, captures, the
store, its log), is one `repro.diskfull.DiskFull` naming the path being written and saying whether the run is
marked FAILED or, where the store could not be written either, left RUNNING, and how to go on (`repro` prints
it in one line, exit status 1).
"""

from __future__ import annotations

import dataclasses
import json
import signal
import time
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from repro.config import repo_root
from repro.data.format import DATA_DIR_NAME
from repro.data.reader import dataset_label
from repro.data.splits import split_for_fraction
from repro.diskfull import DiskFull, disk_full, remove_partial_copy
from repro.tracking.cells import cell_tags, key_fingerprint
from repro.tracking.client import Tracker
from repro.tracking.identity import flatten, git_state, package_versions, run_identity, run_tags
from repro.tracking.lifecycle import RunDescription, SystemMetrics, TrackedRun
from repro.tracking.migration import upgrade_run_keys
from repro.training.build import (
    apply_budget,
    callbacks_from_config,
    cell_key,
    module_from_config,
    trainer_from_config,
)
from repro.training.build import datamodule_from_config as build_datamodule  # the name the CLI imports
from repro.training.callbacks import AtomicModelCheckpoint, EpochMetricsLogger
from repro.training.runlog import route_to_file
from repro.training.speed import apply_options
from repro.training.weights import export_from_checkpoint

__all__ = ["TrainResult", "build_datamodule", "main", "run_log_path", "run_name", "train"]


@dataclasses.dataclass
class TrainResult:
    status: str  # "finished" | "skipped" | "busy"
    run_id: str | None
    run_key: str
    best: dict[str, float]


def run_name(cfg: DictConfig) -> str:
    if cfg.get("run_name"):
        return str(cfg.run_name)
    return f"{cfg.row}-{round(100 * float(cfg.data.fraction))}pct-s{cfg.seed}"


def run_log_path(cfg: DictConfig, key: str) -> Path:
    """The run's library log (`repro.training.runlog`), beside its checkpoints; logged as `logs/train.log`."""
    return Path(cfg.tracking.checkpoint_dir) / "logs" / key / "train.log"


def _describe(
    cfg: DictConfig, container: dict[str, Any], fingerprint: str, extra_tags: dict[str, str]
) -> RunDescription:
    """What a new run is created with: its tags, its flattened config as params, its config and identity."""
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
        **extra_tags,  # a step budget's conversion (`repro.training.build.EpochPlan.tags`)
    }
    dicts = {"config.json": container, "identity.json": run_identity(container, fingerprint)}
    return RunDescription(tags, flatten(container), dicts)


def train(cfg: DictConfig) -> TrainResult:
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    budget = apply_budget(cfg)  # `budget.*` in steps -> epochs at this fraction, before the key
    if budget is not None:
        print(budget.line(), flush=True)
    container: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    dm = build_datamodule(cfg)
    # the dataset's content hash, with the split CSVs read where it does not cover them (a key, tags, identity)
    fingerprint = key_fingerprint(cfg, str(dm.load_cache().meta["fingerprint"]))
    key = cell_key(cfg, fingerprint)
    # which cell it is, written now, where config and data are at hand: its plain cell's key, what differs
    cell = cell_tags(container, fingerprint)
    t = cfg.tracking
    tracked: TrackedRun | None = None
    try:
        # Lightning's, PyTorch's and MLflow's log lines and warnings go to the run's log file (logs/train.log)
        with route_to_file(run_log_path(cfg, key)):
            tracker = Tracker(str(t.uri), t.artifact_root, str(cfg.experiment_name))
            upgrade_run_keys(tracker)  # a store written under an older run identity
            tracked = TrackedRun(
                tracker,
                key,
                run_name(cfg),
                Path(t.checkpoint_dir) / key,
                run_log_path(cfg, key),
                lambda: _describe(cfg, container, fingerprint, {**(budget.tags() if budget else {}), **cell}),
                skip_finished=bool(t.skip_finished),
                resume=bool(t.resume),
                keep_checkpoints=bool(t.keep_checkpoints),
                system_metrics=SystemMetrics(str(t.uri), float(t.system_metrics_interval_s))
                if t.system_metrics
                else None,
            )
            with tracked as run:
                if not run.training:
                    return TrainResult(str(run.state), run.run_id, key, run.best)
                run.set_tags(cell)  # a resumed run from before the tags gets them too
                return _fit(cfg, dm, run)
    except Exception as err:
        full = disk_full(err, store=t.uri)
        if full is None:
            raise
        remove_partial_copy(err)  # an artifact copied into the store half-way
        raise DiskFull(full.path, _after_disk_full(tracked, str(t.uri))) from err
    finally:
        torch.set_grad_enabled(True)


def _after_disk_full(tracked: TrackedRun | None, store: str) -> str:
    """What a full disk left of the run, for its one line: its status in the store and how to go on."""
    if tracked is None or tracked.run_id is None or not tracked.training:
        return "no run was trained; free space and run the same command again"
    last = tracked.checkpoint_dir / "last.ckpt"
    again = f"resume it from {last}" if last.is_file() else "train it from the start"
    if tracked.end_status == "FAILED":
        return f"run {tracked.run_id} is marked FAILED; free space and run the same command again to {again}"
    return (
        f"run {tracked.run_id} could not be marked FAILED (its store {store.removeprefix('sqlite:///')} could "
        f"not be written either) and is left RUNNING; free space and run the same command again to {again}"
    )


def _fit(cfg: DictConfig, dm: Any, run: TrackedRun) -> TrainResult:
    """Fit the run's module (from `run.resume_from` when resuming), export `best.pt` and `last.pt`."""
    module = apply_options(
        module_from_config(cfg), cfg.speed
    )  # channels_last / compile: speed, not the maths
    callbacks = callbacks_from_config(cfg, run=run, dirpath=run.checkpoint_dir)
    trainer = trainer_from_config(cfg, callbacks, default_root_dir=str(run.checkpoint_dir))
    t0 = time.perf_counter()
    trainer.fit(module, datamodule=dm, ckpt_path=run.resume_from, weights_only=True)
    if trainer.interrupted:
        raise KeyboardInterrupt
    run.set_tags({"train_wall_s": f"{time.perf_counter() - t0:.1f}"})
    metrics = next(c for c in callbacks if isinstance(c, EpochMetricsLogger))
    checkpoint = next(c for c in callbacks if isinstance(c, AtomicModelCheckpoint))
    last = run.checkpoint_dir / "last.ckpt"
    for label, path in (("best", Path(checkpoint.best_model_path or last)), ("last", last)):
        out = run.checkpoint_dir / f"{label}.pt"
        export_from_checkpoint(path, out, str(cfg.model.kind))
        run.log_artifact(out, "checkpoints")
    best = dict(metrics.best)
    print(
        f"[train] {run.name} finished: best epoch {metrics.best_epoch}, "
        f"val final accuracy {best.get('best/val/final_accuracy', float('nan')):.3f}",
        flush=True,
    )
    return TrainResult("finished", run.run_id, run.key, best)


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
