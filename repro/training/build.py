"""What a composed run config builds, each in one place: the DataModule, the LightningModule, the callbacks and
the Lightning Trainer. `repro train`, the grid's wall-time estimate (`repro.grid.estimate.estimate_wall_time`) and
`repro bench` build theirs here, so that they time and train the same thing.

    dm = datamodule_from_config(cfg)                          # `data:` (conf/data/default.yaml)
    module = module_from_config(cfg)                          # `model:`, `optim:`, `scheduler:`
    callbacks = callbacks_from_config(cfg, run=run, dirpath=run.checkpoint_dir)   # `callbacks:`
    trainer = trainer_from_config(cfg, callbacks)             # `trainer:` (conf/trainer/default.yaml)

A run's length is `trainer.max_epochs`, or, with `budget.steps` (conf/train.yaml), a number of optimizer steps
that `apply_budget` turns into epochs for the run's data fraction before anything is built or keyed
(`epoch_plan`: its training sequences over the batch size).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from repro.data.datamodule import datamodule_from_config
from repro.progress import lightning_progress_bar
from repro.tracking.cells import EpochPlan, apply_budget, epoch_plan, key_fingerprint, train_sequences
from repro.tracking.identity import run_key
from repro.tracking.settings import trainer_precision
from repro.training.modules import CountingModule, build_module

__all__ = [
    "EpochPlan",
    "apply_budget",
    "callbacks_from_config",
    "cell_key",
    "datamodule_from_config",
    "dataset_fingerprint",
    "epoch_plan",
    "key_fingerprint",
    "module_from_config",
    "train_sequences",
    "trainer_from_config",
]


def _plain(section: Any) -> Any:
    return OmegaConf.to_container(section, resolve=True) if isinstance(section, DictConfig) else section


def module_from_config(cfg: DictConfig) -> CountingModule:
    """The LightningModule of a composed run config: the network and losses of `model:` (its `kind`), the
    optimiser of `optim:` and the learning-rate schedule of `scheduler:` (null: none), the classes of
    `dataset.max_count` and the joint inputs of `data.joint_indices`. Randomly initialised (pretrained
    encoders read their ImageNet weights); speed options are applied apart (`repro.training.speed`)."""
    return build_module(
        str(cfg.model.kind),
        model=_plain(cfg.model),
        optim=_plain(cfg.optim),
        scheduler=_plain(cfg.get("scheduler")),
        max_count=int(cfg.dataset.max_count),
        joint_dim=len(cfg.data.joint_indices),
    )


def callbacks_from_config(cfg: DictConfig, **given: Any) -> list[L.Callback]:
    """The callbacks of `callbacks:` (conf/callbacks/default.yaml), in its order; null entries are left out. A
    key set to ??? there takes the value of the same name in ``given`` (`run`, `dirpath`); one not given is an
    error that names it."""
    out = []
    for name, spec in (cfg.get("callbacks") or {}).items():
        if spec is None:
            continue
        runtime = {}
        for key in spec:
            if OmegaConf.is_missing(spec, key):
                if key not in given:
                    raise ValueError(f"callbacks.{name}.{key} is given at fit time, and nothing gave it")
                runtime[key] = given[key]
        out.append(instantiate(spec, **runtime, _convert_="all"))
    return out


def trainer_from_config(cfg: DictConfig, callbacks: Sequence[L.Callback] = (), **overrides: Any) -> L.Trainer:
    """The Lightning Trainer of `trainer:` (conf/trainer/default.yaml: its `_target_` and Trainer arguments),
    with ``callbacks`` and ``overrides`` (Trainer arguments that replace the config's, e.g. the estimate's
    `max_epochs=2`). `precision: auto-bf16` becomes the precision this machine runs it in
    (`repro.tracking.settings.trainer_precision`)."""
    section = OmegaConf.to_container(cfg.trainer, resolve=True)
    assert isinstance(section, dict)
    settings = {**section, **overrides}
    settings["precision"] = trainer_precision(settings)
    if "enable_progress_bar" in settings:  # a bar redraws itself: in a log file it is off (repro.progress)
        settings["enable_progress_bar"] = lightning_progress_bar(bool(settings["enable_progress_bar"]))
    return instantiate(settings, callbacks=list(callbacks), _convert_="all")


# --- a run's key ----------------------------------------------------------------------------------------------


def dataset_fingerprint(cfg: DictConfig) -> str:
    """The content hash of a run's dataset, as its run key holds it (the cache's `fingerprint`), without
    building the cache."""
    return datamodule_from_config(cfg).read().fingerprint()


def cell_key(cfg: DictConfig, fingerprint: str | None = None) -> str:
    """The run key of a composed run config, the key `repro train` runs it under: its step budget applied
    (`apply_budget`, written into ``cfg``), then `repro.tracking.identity.run_key` of the resolved config and
    its dataset's ``fingerprint`` (default: `dataset_fingerprint`) with the split CSVs it reads
    (`repro.tracking.cells.key_fingerprint`). `repro train`, the grid's cells (`repro.grid.cells.grid_cells`)
    and the studies' arms (`repro.grid.arms.arm_cells`) are keyed here."""
    apply_budget(cfg)
    if fingerprint is None:
        fingerprint = dataset_fingerprint(cfg)
    return run_key(OmegaConf.to_container(cfg, resolve=True), key_fingerprint(cfg, fingerprint))
