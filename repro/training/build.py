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

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from repro.data.datamodule import datamodule_from_config
from repro.data.reader import default_splits_dir, read_split_csv
from repro.data.splits import split_csv_name, split_for_fraction
from repro.overrides import OverrideError
from repro.progress import lightning_progress_bar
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


# --- a run's length: epochs, or a budget of optimizer steps -------------------------------------------
@dataclasses.dataclass(frozen=True)
class EpochPlan:
    """How long a run trains: the optimizer steps of one epoch (its training sequences in batches, over the
    gradient accumulation) and its epochs, either `trainer.max_epochs` or those of a step budget (`budget.steps`:
    the fewest whole epochs that hold it, so a run takes at least its budget and the last epoch is complete),
    and its validation interval in epochs (`trainer.check_val_every_n_epoch`, or `budget.val_every_steps`'s)."""

    fraction: float
    train_sequences: int
    batch_size: int
    steps_per_epoch: int
    epochs: int
    val_every_epochs: int
    budget_steps: int | None = None  # `budget.steps`; None: the epochs are `trainer.max_epochs`
    val_every_steps: int | None = None  # `budget.val_every_steps`; None: `trainer.check_val_every_n_epoch`

    @property
    def batches_per_epoch(self) -> int:
        """The training batches of one epoch (the last one may be short): what the estimate times a step of."""
        return math.ceil(self.train_sequences / self.batch_size)

    @property
    def steps(self) -> int:
        """The optimizer steps of the whole run."""
        return self.epochs * self.steps_per_epoch

    def line(self) -> str:
        """What `repro train` prints for a run with a step budget."""
        budget = f"budget.steps={self.budget_steps}; " if self.budget_steps is not None else ""
        val = f" (budget.val_every_steps={self.val_every_steps})" if self.val_every_steps is not None else ""
        return (
            f"[train] length at {round(100 * self.fraction)} % data: {self.epochs} epochs x {self.steps_per_epoch} "
            f"steps = {self.steps} optimizer steps ({budget}{self.train_sequences} training sequences, batch "
            f"{self.batch_size}), validated every {self.val_every_epochs} epochs{val}"
        )

    def tags(self) -> dict[str, str]:
        """The run's tags for the conversion (its params hold `budget.*`, `trainer.max_epochs` and
        `trainer.check_val_every_n_epoch`)."""
        tags = {"steps_per_epoch": str(self.steps_per_epoch), "train_sequences": str(self.train_sequences)}
        if self.budget_steps is not None:
            tags.update(budget_steps=str(self.budget_steps), budget_epochs=str(self.epochs))
        if self.val_every_steps is not None:
            tags.update(
                val_every_steps=str(self.val_every_steps), val_every_epochs=str(self.val_every_epochs)
            )
        return tags


def train_sequences(cfg: DictConfig) -> int:
    """The training sequences of a run: the rows of its data fraction's split CSV (the rows its DataModule
    trains on: `repro.data.reader.read_dataset` reads a split from that file, one sequence per row), at most
    `data.train_limit`."""
    data = cfg.data
    splits_dir = Path(data.splits_dir) if data.get("splits_dir") else default_splits_dir(Path(data.root))
    n = len(read_split_csv(splits_dir / split_csv_name(split_for_fraction(float(data.fraction)))))
    limit = data.get("train_limit")
    return min(n, int(limit)) if limit else n


def _steps_setting(cfg: DictConfig, key: str) -> int | None:
    value = OmegaConf.select(cfg, key, default=None)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise OverrideError(key, f"must be a positive number of optimizer steps or null, not {value!r}")
    return value


def epoch_plan(cfg: DictConfig, sequences: int | None = None) -> EpochPlan:
    """The `EpochPlan` of a composed run config; ``sequences``: its training sequences if already known
    (default: `train_sequences`). Lightning steps the optimizer every `accumulate_grad_batches` batches and at
    an epoch's last batch: ceil(batches / accumulation) steps per epoch, batches = ceil(sequences / batch size).
    `budget.val_every_steps` validates every floor(N / steps per epoch) epochs (at least every epoch), so that a
    run validates at least every N steps at any fraction."""
    n = train_sequences(cfg) if sequences is None else int(sequences)
    batch = int(cfg.data.batch_size)
    accumulate = int(cfg.trainer.get("accumulate_grad_batches") or 1)
    per_epoch = max(1, math.ceil(math.ceil(n / batch) / accumulate))
    budget = _steps_setting(cfg, "budget.steps")
    epochs = math.ceil(budget / per_epoch) if budget is not None else int(cfg.trainer.max_epochs)
    val_steps = _steps_setting(cfg, "budget.val_every_steps")
    every = (
        max(1, val_steps // per_epoch) if val_steps is not None else int(cfg.trainer.check_val_every_n_epoch)
    )
    return EpochPlan(float(cfg.data.fraction), n, batch, per_epoch, epochs, every, budget, val_steps)


def apply_budget(cfg: DictConfig) -> EpochPlan | None:
    """With `budget.steps` or `budget.val_every_steps` set: the run's `EpochPlan`, written to
    `trainer.max_epochs` and `trainer.check_val_every_n_epoch` (so the cosine schedule's
    `T_max: ${trainer.max_epochs}`, the checkpoint interval, the last validation and the run key follow); else
    None and ``cfg`` untouched. Idempotent: the driver of a grid and each of its jobs call it on the same cell."""
    if _steps_setting(cfg, "budget.steps") is None and _steps_setting(cfg, "budget.val_every_steps") is None:
        return None
    plan = epoch_plan(cfg)
    cfg.trainer.max_epochs = plan.epochs
    cfg.trainer.check_val_every_n_epoch = plan.val_every_epochs
    return plan


# --- a run's key ----------------------------------------------------------------------------------------------


def dataset_fingerprint(cfg: DictConfig) -> str:
    """The content hash of a run's dataset, as its run key holds it (the cache's `fingerprint`), without
    building the cache."""
    return datamodule_from_config(cfg).read().fingerprint()


def cell_key(cfg: DictConfig, fingerprint: str | None = None) -> str:
    """The run key of a composed run config, the key `repro train` runs it under: its step budget applied
    (`apply_budget`, written into ``cfg``), then `repro.tracking.identity.run_key` of the resolved config and
    its dataset's ``fingerprint`` (default: `dataset_fingerprint`). `repro train`, the grid's cells
    (`repro.grid.cells.grid_cells`) and the studies' arms (`repro.grid.arms.arm_cells`) are keyed here."""
    apply_budget(cfg)
    if fingerprint is None:
        fingerprint = dataset_fingerprint(cfg)
    return run_key(OmegaConf.to_container(cfg, resolve=True), fingerprint)


def plain_cell_key(tags: Mapping[str, str], extra: Sequence[str] = ()) -> str | None:
    """The run key that the grid cell named by a stored run's tags has: its profile, row, data fraction, seed,
    dataset and condition with nothing else overridden (but ``extra``, e.g. `scheduler=cosine`), keyed as
    `repro train` keys it (`cell_key`) on the run's own dataset fingerprint (its `dataset_fingerprint` tag), so
    the dataset need not be on disk. A run whose key differs is a study's arm (`repro.grid.arms`: another image
    size, another joint form, ...), which a table of the grid's cells must not count. None when the tags do not
    name a cell or its config cannot be composed (a profile or row that no longer exists)."""
    needed = ("profile", "row", "fraction", "seed", "dataset_fingerprint")
    if any(not tags.get(k) for k in needed):
        return None
    return _plain_cell_key(
        tuple(str(tags[k]) for k in needed),
        str(tags.get("dataset", "paper")),
        str(tags.get("condition", "as_recorded")),
        tuple(extra),
    )


@functools.lru_cache(maxsize=4096)
def _plain_cell_key(
    named: tuple[str, ...], dataset: str, condition: str, extra: tuple[str, ...]
) -> str | None:
    from repro.overrides import compose_checked

    profile, row, fraction, seed, fingerprint = named
    overrides = [
        f"profile={profile}",
        f"experiment={row}",
        f"data.fraction={fraction}",
        f"seed={seed}",
        f"dataset={dataset}",
        f"dataset.conditions={condition}",
        *extra,
    ]
    try:
        cfg = compose_checked("train", overrides)
        return cell_key(cfg, fingerprint)
    except (OverrideError, ValueError, KeyError, OSError, LookupError):
        return None
