"""A run's cell, as far as it is read from its config alone, without torch or Lightning: its length under a step
budget (`EpochPlan`, `epoch_plan`, `apply_budget`), the dataset fingerprint its key holds (`key_fingerprint`:
the dataset's, and the split CSVs it reads where that does not cover them) and its profile's plain cell
(`plain_cell_config`, `cell_tags`: the tags `cell_key` and `arm_overrides` that `repro train` writes and the
store's selector, `repro.tracking.select`, reads). `repro.training.build` keys and builds runs with these.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from repro.data.reader import default_splits_dir, read_split_csv
from repro.data.splits import VAL, split_csv_name, split_for_fraction
from repro.overrides import OverrideError
from repro.tracking.identity import ARM_TAG, CELL_KEY_TAG, arm_tags, run_identity, with_splits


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


# --- the dataset a key holds, and the run's plain cell ---------------------------------------------------------
def splits_dir_of(cfg: Any) -> Path:
    """The split folder a run config reads (`data.splits_dir`, else the one beside `data.root`)."""
    data = cfg["data"]
    return Path(data["splits_dir"]) if data.get("splits_dir") else default_splits_dir(Path(data["root"]))


def key_fingerprint(cfg: Any, fingerprint: str) -> str:
    """The dataset fingerprint a run key holds (`repro.tracking.identity.with_splits`): ``fingerprint`` (the
    dataset's) and, where it does not cover them, the split CSVs the run reads (its fraction's and the
    validation split's)."""
    folder = splits_dir_of(cfg)
    files = [folder / split_csv_name(s) for s in (split_for_fraction(float(cfg["data"]["fraction"])), VAL)]
    return with_splits(str(fingerprint), files, Path(cfg["data"]["root"]).parent / "manifest.json")


# What a plain cell takes from the run beside its cell's own settings: where the data is (no part of a key).
LOCATIONS = ("root", "splits_dir", "cache_dir")


def plain_cell_overrides(cfg: Mapping[str, Any]) -> list[str]:
    """The overrides that compose a run's plain cell: its profile, row, data fraction, seed, dataset and (for a
    dataset that has them, not the real recordings) its dataset condition, nothing else."""
    dataset = cfg.get("dataset") or {}
    out = [
        f"profile={cfg['profile_name']}",
        f"experiment={cfg['row']}",
        f"data.fraction={float(cfg['data']['fraction'])}",
        f"seed={int(cfg['seed'])}",
        f"dataset={dataset['name']}",
    ]
    if "conditions" in dataset:
        out.append(f"dataset.conditions={dataset.get('conditions') or 'as_recorded'}")
    return out


def plain_cell_config(cfg: Mapping[str, Any], sequences: int | None = None) -> DictConfig:
    """The composed config of a run's plain cell (`plain_cell_overrides`), reading its data where the run does
    (`LOCATIONS`), its step budget applied (``sequences``: its training sequences if known, else read from its
    split CSV). `OverrideError` when it cannot be composed (a row or profile that does not exist)."""
    from repro.overrides import compose_checked

    plain = compose_checked("train", plain_cell_overrides(cfg))
    for key in LOCATIONS:
        if (cfg.get("data") or {}).get(key) is not None:
            OmegaConf.update(plain, f"data.{key}", cfg["data"][key], force_add=True)
    return with_budget(plain, sequences)


def with_budget(cfg: DictConfig, sequences: int | None = None) -> DictConfig:
    """``cfg`` with its step budget applied (`apply_budget`), its training sequences ``sequences`` where known
    (None: read from its split CSV)."""
    if _steps_setting(cfg, "budget.steps") is not None or _steps_setting(cfg, "budget.val_every_steps"):
        plan = epoch_plan(cfg, sequences)
        cfg.trainer.max_epochs = plan.epochs
        cfg.trainer.check_val_every_n_epoch = plan.val_every_epochs
    return cfg


def cell_tags(
    cfg: Mapping[str, Any],
    fingerprint: str,
    precision: str | None = None,
    sequences: int | None = None,
) -> dict[str, str]:
    """The tags that say which cell a run is (`repro.tracking.identity.arm_tags`): the key of its profile's plain
    cell and what differs from it, from its resolved config ``cfg`` (a plain dict, its budget applied) and the
    fingerprint its key holds; ``precision``: the precision it ran in (None: this machine's, at train time).
    A run whose plain cell cannot be composed (a row outside the catalogue) is no grid cell: `cell_key` empty,
    `arm_overrides` saying why."""
    try:
        plain = plain_cell_config(cfg, sequences)
    except Exception as err:  # noqa: BLE001 - no plain cell is no grid cell: fail closed, say why
        why = f"no plain cell: {type(err).__name__}: {err}".split("\n")[0][:300]
        return {CELL_KEY_TAG: "", ARM_TAG: json.dumps({"?": why})}
    container = OmegaConf.to_container(plain, resolve=True)
    assert isinstance(container, dict)
    return arm_tags(
        run_identity(container, fingerprint, precision=precision),
        run_identity(cfg, fingerprint, precision=precision),
    )
