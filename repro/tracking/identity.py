"""What a run is: its identity and key, the tags and params it is created with, and which of a key's runs counts.

A run is identified by its *run key* (`run_key`), a hash of its *identity* (`run_identity`); docs/training.md
"Run identity" says what it holds and what it leaves out. The key is stored as the tag `repro.run_key`; that is
how a rerun finds the run it should resume or skip, and how the tables and figures find a grid's runs. Of a
cell's runs, the one that counts is `counted_run`'s. The identity holds the settings in effect where a config
leaves them to the machine or to a default (`repro.tracking.settings`: the precision, the early stop's). A run is
created with `run_tags`, its flattened config (`flatten`) as params, and what made it (`git_state`,
`package_versions`).
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from repro import provenance
from repro.data.cache import CACHE_VERSION
from repro.tracking import settings

T = TypeVar("T")
RUN_KEY_TAG = "repro.run_key"
# The scheme of a run's key: "3" (today) holds the class paths (`_target_`) and the `scheduler:` section; "2"
# left out every `_target_` and had `optim.scheduler: cosine | none`; runs without the tag predate `run_identity`.
# `repro.tracking.migration.upgrade_run_keys` re-keys runs of an older scheme from their logged config.
KEY_SCHEME_TAG = "repro.key_scheme"
KEY_SCHEME = "3"
# Bump when a change to the training code changes what a run computes (its losses, batches, metrics): every
# run key changes with it, so the grid trains again and the tables use only the new runs.
TRAINING_CODE_VERSION = 1
# Tags a user groups runs by (the MLflow UI, `repro.tracking.reader.load_runs`): row, fraction, seed, condition.
CONDITION_TAG = "condition"
DEFAULT_CONDITION = "as_recorded"
# What a run's identity (`run_identity`) leaves out of the sections it takes: locations, reporting and speed,
# not the maths. Every other key counts, `_target_` (the class that a section builds) included.
NOT_IDENTITY = {
    "data": ("root", "splits_dir", "cache_dir", "num_workers"),
    "model": ("weights_path",),  # where the ImageNet weights are read from; `pretrained` says whether
    "trainer": ("enable_progress_bar", "accelerator", "logger", "enable_model_summary"),
}
# Model options added after runs were recorded, at the value that computes what those runs computed: left out of
# the identity at that value, so those runs keep their keys; any other value enters it (a new run).
IDENTITY_DEFAULTS = {"model": {"visual_stream": True, "motor_input": "raw", "zero_inputs": "none"}}
TRACKED_PACKAGES = ("repro", "torch", "torchvision", "lightning", "mlflow", "numpy", "mujoco", "dm-control")
# The precision a run trained in, resolved (`auto-bf16` -> bf16-mixed or 32-true)
PRECISION_TAG = "precision"
# Which cell a run is, written when it trains (`arm_tags`): the key of its profile's plain cell (row, fraction,
# seed, dataset and condition, nothing else overridden), and what differs from that cell (`arm_difference`, as
# JSON: {} for the plain cell itself). The store's one selector (`repro.tracking.select`) reads them.
CELL_KEY_TAG = "cell_key"
ARM_TAG = "arm_overrides"
# A fingerprint's part for split CSVs that the dataset's own fingerprint does not cover (`with_splits`)
SPLITS_PART = "+splits:"


def dataset_condition(cfg: Mapping[str, Any]) -> str:
    """The dataset condition of a run's config (`dataset.conditions`: as_recorded | shuffled | fixed)."""
    return str((cfg.get("dataset") or {}).get("conditions") or DEFAULT_CONDITION)


def _section(section: Mapping[str, Any] | None, leave_out: tuple[str, ...] = ()) -> dict[str, Any]:
    # `_target_` stays: another optimiser, network or data class is another experiment.
    return {k: v for k, v in (section or {}).items() if k not in leave_out}


def _without_defaults(values: dict[str, Any], section: str) -> dict[str, Any]:
    defaults = IDENTITY_DEFAULTS.get(section, {})
    return {k: v for k, v in values.items() if not (k in defaults and defaults[k] == v)}


def run_identity(
    cfg: Mapping[str, Any], dataset_fingerprint: str, precision: str | None = None
) -> dict[str, Any]:
    """What defines a run, from its resolved config (a plain dict) and its dataset's content hash: what
    docs/training.md "Run identity" lists (the cell, the data, model, optim, scheduler and trainer sections less
    `NOT_IDENTITY`, the dataset's content hash with the split CSVs where it does not cover them, `with_splits`,
    the code's version). ``precision``: the precision the run actually ran in (a stored run's `precision` tag),
    which stands for a `trainer.precision: auto-bf16` setting; None: `auto-bf16` as this machine runs it (right
    for the machine that trains, never for one that reads a stored run)."""
    data = _section(cfg.get("data"), NOT_IDENTITY["data"])
    identity = {
        "row": str(cfg.get("row")),
        "fraction": float(data.pop("fraction")),
        "seed": int(cfg["seed"]),
        "condition": dataset_condition(cfg),
        "dataset": {
            "fingerprint": str(dataset_fingerprint),
            "max_count": int((cfg.get("dataset") or {}).get("max_count", 10)),
        },
        "data": data,
        "model": _without_defaults(_section(cfg.get("model"), NOT_IDENTITY["model"]), "model"),
        "optim": _section(cfg.get("optim")),
        "scheduler": _section(cfg.get("scheduler")),
        "trainer": _trainer_identity(cfg.get("trainer"), precision),
        "code": {"training": TRAINING_CODE_VERSION, "cache": CACHE_VERSION},
    }
    early_stop = _early_stop_identity((cfg.get("callbacks") or {}).get("early_stop"))
    if early_stop is not None:  # off (null): absent, so the keys of runs without it stay what they were
        identity["early_stop"] = early_stop
    return identity


def _early_stop_identity(spec: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """An enabled early stop (`callbacks.early_stop`, conf/callbacks/early_stop.yaml) ends runs at other epochs:
    its class and the settings in effect (the convergence rule's where the config says null) enter the key."""
    if not spec:
        return None
    given = {k: spec[k] for k in ("patience_fraction", "min_epochs", "stop_unlearned") if k in spec}
    return {"_target_": str(spec.get("_target_")), **settings.early_stop_settings(**given)}


def _trainer_identity(section: Mapping[str, Any] | None, precision: str | None = None) -> dict[str, Any]:
    """The trainer settings of the identity, `auto-bf16` as the run ran it: ``precision`` (the run's resolved
    `precision` tag) where given, else as this machine runs it (bf16-mixed on a CPU with native bf16 and 32-true
    elsewhere: different numbers, so different runs)."""
    resolved = _section(section, NOT_IDENTITY["trainer"])
    if resolved.get("precision") == "auto-bf16":
        resolved["precision"] = precision or settings.trainer_precision(section or {})
    return resolved


def _flat(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def arm_difference(plain: Mapping[str, Any], identity: Mapping[str, Any]) -> dict[str, Any]:
    """What makes a run an arm: the entries (flattened, `section.key`) of its ``identity`` that differ from its
    plain cell's (``plain``, both `run_identity`), with the run's value (None where the run lacks the entry)."""
    a, b = _flat(plain), _flat(identity)
    return {k: b.get(k) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)}


def arm_tags(plain: Mapping[str, Any], identity: Mapping[str, Any]) -> dict[str, str]:
    """The tags that say which cell a run is (`CELL_KEY_TAG`, `ARM_TAG`), from its plain cell's identity and its
    own (`run_identity`)."""
    diff = arm_difference(plain, identity)
    return {
        CELL_KEY_TAG: identity_key(plain),
        ARM_TAG: json.dumps(diff, sort_keys=True, default=str)[:5000],
    }


def splits_hash(files: Iterable[Path]) -> str:
    """The content hash of split CSV files (their names and bytes)."""
    h = hashlib.sha256()
    for path in sorted(Path(p) for p in files):
        h.update(f"{path.name}:".encode())
        h.update(hashlib.sha256(path.read_bytes()).digest())
    return h.hexdigest()[:20]


def with_splits(fingerprint: str, files: Iterable[Path], manifest: Path | None = None) -> str:
    """The dataset fingerprint a run key holds: ``fingerprint`` and, where it does not already cover the split
    CSVs ``files`` the run reads, `SPLITS_PART` and their hash (`splits_hash`). A content fingerprint
    (`content:`) hashes the splits it read; a simulated dataset's manifest fingerprint (`manifest:`) covers the
    split CSVs written with it, so it holds for those files and no other (the ``manifest``'s `files` say their
    sha256): a run on other split CSVs over the same recordings gets another key, and is not skipped as done."""
    if SPLITS_PART in fingerprint or not fingerprint.startswith("manifest:"):
        return fingerprint
    paths = [Path(p) for p in files]
    recorded: dict[str, str] = {}
    if manifest is not None and Path(manifest).is_file():
        try:
            recorded = dict(json.loads(Path(manifest).read_text()).get("files") or {})
        except ValueError:
            recorded = {}
    written = {Path(k).name: v for k, v in recorded.items()}
    same = all(
        written.get(p.name) == hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()
    )
    return fingerprint if same and paths else f"{fingerprint}{SPLITS_PART}{splits_hash(paths)}"


def counted_run(runs: Iterable[T], status: Callable[[T], str] = lambda run: run.info.status) -> T | None:
    """The run of a cell that counts: the newest FINISHED one of ``runs`` (newest first, as `Tracker.find_runs`
    and `Tracker.runs` return them), or None. ``status`` reads a run's status (default: an MLflow run's).
    `repro train` skips a cell that has one, and the tables and figures (`repro.tracking.reader.load_runs`) use
    it."""
    return next((run for run in runs if status(run) == "FINISHED"), None)


def identity_key(identity: Mapping[str, Any]) -> str:
    """The run key of an identity (`run_identity`): its hash, 20 hex digits."""
    blob = json.dumps(identity, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def run_key(cfg: Mapping[str, Any], dataset_fingerprint: str, precision: str | None = None) -> str:
    """The run key: a hash of `run_identity` (20 hex digits)."""
    return identity_key(run_identity(cfg, dataset_fingerprint, precision))


def run_tags(cfg: Mapping[str, Any], dataset_fingerprint: str) -> dict[str, str]:
    """The tags of a new run: its identity's factors (row, fraction, seed, condition) and what it ran on."""
    data = cfg["data"]
    return {
        "row": str(cfg.get("row")),
        "fraction": str(float(data["fraction"])),
        "seed": str(cfg["seed"]),
        CONDITION_TAG: dataset_condition(cfg),
        "model_kind": str(cfg["model"]["kind"]),
        PRECISION_TAG: str(_trainer_identity(cfg.get("trainer")).get("precision", "")),
        "profile": str(cfg.get("profile_name")),
        "dataset": str(cfg["dataset"]["name"]),
        "dataset_fingerprint": str(dataset_fingerprint),
        KEY_SCHEME_TAG: KEY_SCHEME,
    }


def flatten(cfg: dict[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in cfg.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, f"{name}."))
        else:
            out[name] = str(v)[:500]
    return out


def git_state(root: Path) -> dict[str, str]:
    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    sha = git("rev-parse", "HEAD") or "unknown"
    dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    return {"git_sha": sha, "git_dirty": str(dirty).lower()}


def package_versions(names: Iterable[str] = TRACKED_PACKAGES) -> dict[str, str]:
    """The versions tagged on every run (`repro.provenance`)."""
    return provenance.package_versions(names)
