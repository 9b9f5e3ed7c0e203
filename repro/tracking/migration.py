"""Key migration: runs keyed under an older key scheme (`repro.tracking.identity.KEY_SCHEME_TAG`) get their key
under the current one (`upgrade_run_keys`), computed from their logged config in today's layout
(`current_layout`). `repro train` and the store's reader (`repro.tracking.reader.load_runs`) upgrade a store
before they look runs up by key.

The schemes: "3" (today) holds the class paths (`_target_`) and the `scheduler:` section; "2" left out every
`_target_` and had `optim.scheduler: cosine | none`; runs without the tag (scheme 1) predate `run_identity`.

A key is computed with the precision the run actually ran in (its `precision` tag), never as the reading
machine would resolve `auto-bf16`. A run trained before `repro train` wrote which cell it is (the tags
`cell_key` and `arm_overrides`, `repro.tracking.cells.cell_tags`) gets them here, once, from its logged config:
the one place where a stored run's plain cell is composed (its training sequences from its `train_sequences`
tag, so no dataset need be on disk).
"""

from __future__ import annotations

import copy
import json
import tempfile
from collections.abc import Mapping
from typing import Any

from repro.kinds import KINDS
from repro.tracking.client import Tracker
from repro.tracking.identity import (
    CELL_KEY_TAG,
    CONDITION_TAG,
    KEY_SCHEME,
    KEY_SCHEME_TAG,
    PRECISION_TAG,
    RUN_KEY_TAG,
    dataset_condition,
    run_key,
)

# The network of each model kind, the class the code of schemes 1 and 2 built (`repro.training.modules.NETWORKS`)
_NETWORKS = {name: k.network for name, k in KINDS.items()}

# What the training code did with a config of key scheme 1 or 2, written out as today's sections: the
# scheduler choice `optim.scheduler` as a `scheduler:` section, and the Trainer arguments it set by hand.
_SCHEDULERS_OF_SCHEME_2 = {
    "cosine": lambda epochs: {"_target_": "torch.optim.lr_scheduler.CosineAnnealingLR", "T_max": epochs},
    "none": lambda epochs: {
        "_target_": "torch.optim.lr_scheduler.ConstantLR",
        "factor": 1.0,
        "total_iters": 0,
    },
}
_TRAINER_OF_SCHEME_2 = {
    "_target_": "lightning.pytorch.Trainer",
    "check_val_every_n_epoch": 1,
    "deterministic": False,
    "num_sanity_val_steps": 0,
    "logger": False,
    "enable_model_summary": False,
}


def current_layout(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """A config logged under key scheme 1 or 2 in today's layout, so that its run key is the one a run of the
    same meaning gets today: the classes the code of the time always used (`torch.optim.Adam`, the data class,
    the network of the model kind, the Lightning Trainer) and its scheduler choice as a `scheduler:` section."""
    out = copy.deepcopy(dict(cfg))
    optim = out["optim"] = dict(out.get("optim") or {})
    optim.setdefault("_target_", "torch.optim.Adam")
    trainer = dict(out.get("trainer") or {})
    out["speed"] = {k: trainer.pop(k) for k in ("channels_last", "compile") if k in trainer}
    out["trainer"] = {**_TRAINER_OF_SCHEME_2, **trainer}
    if "scheduler" in optim or "scheduler" not in out:  # the choice of the time (cosine when not given)
        choice = optim.pop("scheduler", "cosine") or "none"
        if choice not in _SCHEDULERS_OF_SCHEME_2:
            raise ValueError(f"optim.scheduler {choice!r} of an old run config is neither cosine nor none")
        out["scheduler"] = _SCHEDULERS_OF_SCHEME_2[choice](trainer.get("max_epochs"))
    out["data"] = {"_target_": "repro.data.datamodule.CountingDataModule", **dict(out.get("data") or {})}
    model = out["model"] = dict(out.get("model") or {})
    if model.get("kind") in _NETWORKS:
        model.setdefault("_target_", _NETWORKS[model["kind"]])
    return out


def upgrade_run_keys(tracker: Tracker) -> int:
    """Give the runs keyed under an older scheme (`KEY_SCHEME_TAG` other than `KEY_SCHEME`) their key under the
    current one, computed from their `config.json` artifact in today's layout (`current_layout`), their
    `dataset_fingerprint` tag and the precision they ran in (their `precision` tag); the old key is kept as
    `repro.run_key_v<scheme>` (v1: runs without the tag). Runs before the tag are taken as made by training code
    version 1. A run without the tags of its cell (`cell_key`, `arm_overrides`) gets them (`cell_tags`). Returns
    how many runs were changed; a run without its config keeps its old key (and so matches no current cell) and
    no cell tags (the selector takes it as plain)."""
    from repro.tracking.cells import cell_tags

    if getattr(tracker, "_keys_upgraded", False):  # runs written since then have the current scheme
        return 0
    n = 0
    for run in tracker.runs():
        tags = run.data.tags
        if "row" not in tags or "dataset_fingerprint" not in tags:
            continue
        rekey = tags.get(KEY_SCHEME_TAG) != KEY_SCHEME
        if not rekey and CELL_KEY_TAG in tags:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            try:
                cfg = json.loads(tracker.download(run.info.run_id, "config.json", tmp).read_text())
                cfg = current_layout(cfg) if rekey else cfg
            except Exception:  # noqa: BLE001 - no config artifact (or unreadable): leave the run as it is
                continue
        precision = tags.get(PRECISION_TAG) or None
        fingerprint = tags["dataset_fingerprint"]
        new: dict[str, str] = {}
        if rekey:
            new = {
                RUN_KEY_TAG: run_key(cfg, fingerprint, precision),
                f"repro.run_key_v{tags.get(KEY_SCHEME_TAG, '1')}": tags.get(RUN_KEY_TAG, ""),
                KEY_SCHEME_TAG: KEY_SCHEME,
                CONDITION_TAG: dataset_condition(cfg),
            }
        if CELL_KEY_TAG not in tags:
            sequences = tags.get("train_sequences")
            new |= cell_tags(cfg, fingerprint, precision, int(sequences) if sequences else None)
        tracker.set_tags(run.info.run_id, new)
        n += 1
    tracker._keys_upgraded = True
    return n
