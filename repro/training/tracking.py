"""MLflow tracking on an embedded SQLite store with artifacts under `runs/`.

MLflow 3 refuses the old `./mlruns` file store, so the default is `sqlite:///<runs>/mlflow.db` with an
explicit artifact root `<runs>/mlartifacts/<experiment>`. Several training processes may write the same
store: every write goes through `retry`, which waits out SQLite's "database is locked".

A run is identified by its *run key* (`run_key`), a hash of its *identity* (`run_identity`); docs/training.md
"Run identity" says what it holds and what it leaves out. The key is stored as the tag `repro.run_key`; that is
how a rerun finds the run it should resume or skip, and how the tables and figures find a grid's runs. Of a
cell's runs, the one that counts is `counted_run`'s; a run's metric history is read by `Tracker.history`.
"""

from __future__ import annotations

import copy
import fcntl
import gc
import hashlib
import json
import os
import random
import sqlite3
import subprocess
import time
import traceback
import urllib.parse
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import pandas as pd
from mlflow.entities import Metric, Param, RunTag
from mlflow.tracking import MlflowClient

from repro import provenance
from repro.data.cache import CACHE_VERSION
from repro.training.early_stop import early_stop_settings

T = TypeVar("T")
RUN_KEY_TAG = "repro.run_key"
# The scheme of a run's key: "3" (today) holds the class paths (`_target_`) and the `scheduler:` section; "2"
# left out every `_target_` and had `optim.scheduler: cosine | none`; runs without the tag predate `run_identity`.
# `upgrade_run_keys` re-keys runs of an older scheme from their logged config.
KEY_SCHEME_TAG = "repro.key_scheme"
KEY_SCHEME = "3"
# Bump when a change to the training code changes what a run computes (its losses, batches, metrics): every
# run key changes with it, so the grid trains again and the tables use only the new runs.
TRAINING_CODE_VERSION = 1
# Tags a user groups runs by (the MLflow UI, `repro.store.load_runs`): row, fraction, seed and condition.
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


def sqlite_uri(path: str | Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


def _is_locked(err: BaseException) -> bool:
    text = str(err).lower()
    return "database is locked" in text or "database table is locked" in text or "busy" in text


def release_interrupted_writes(err: BaseException | None) -> None:
    """Let go of what a store write interrupted by ``err`` still holds.

    A signal handler's KeyboardInterrupt (Ctrl-C, or SIGTERM in `repro train` and the grid's jobs) can land in
    the middle of an MLflow write, inside SQLAlchemy's own commit or clean-up, and leave that write's SQLite
    connection open with the database's write lock: the frames of the exception's traceback still reference it.
    The process's own next write, the run marked KILLED, then waits on that lock until SQLite says "database
    is locked", and every retry fails alike (the grid's SIGTERM test, now and then). Clearing the finished
    frames of the traceback (and of the exceptions it chains, e.g. Lightning's SystemExit after the interrupt)
    drops those references; collecting closes the connection, which rolls the write back and frees the lock.
    The traceback still prints; only the finished frames' local variables are gone."""
    seen: set[int] = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        traceback.clear_frames(err.__traceback__)
        err = err.__context__
    gc.collect()


def retry(fn: Callable[..., T], *args: Any, attempts: int = 30, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``, retried while SQLite says the store is locked by another writer. A write
    interrupted by a KeyboardInterrupt or SystemExit lets go of its connection before the interrupt goes on
    (`release_interrupted_writes`), so that the writes made on the way out (the run marked KILLED) can lock."""
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - MLflow wraps SQLAlchemy errors in several types
            if attempt == attempts - 1 or not _is_locked(err):
                raise
            time.sleep(delay * (1 + random.random()))
            delay = min(delay * 2, 2.0)
        except BaseException as err:
            release_interrupted_writes(err)
            raise
    raise AssertionError("unreachable")


# The precision a run trained in, resolved (`auto-bf16` -> bf16-mixed or 32-true)
PRECISION_TAG = "precision"


def dataset_condition(cfg: Mapping[str, Any]) -> str:
    """The dataset condition of a run's config (`dataset.conditions`: as_recorded | shuffled | fixed)."""
    return str((cfg.get("dataset") or {}).get("conditions") or DEFAULT_CONDITION)


def _settings(section: Mapping[str, Any] | None, leave_out: tuple[str, ...] = ()) -> dict[str, Any]:
    # `_target_` stays: another optimiser, network or data class is another experiment.
    return {k: v for k, v in (section or {}).items() if k not in leave_out}


def _without_defaults(settings: dict[str, Any], section: str) -> dict[str, Any]:
    defaults = IDENTITY_DEFAULTS.get(section, {})
    return {k: v for k, v in settings.items() if not (k in defaults and defaults[k] == v)}


def run_identity(cfg: Mapping[str, Any], dataset_fingerprint: str) -> dict[str, Any]:
    """What defines a run, from its resolved config (a plain dict) and its dataset's content hash: what
    docs/training.md "Run identity" lists (the cell, the data, model, optim, scheduler and trainer sections less
    `NOT_IDENTITY`, the dataset's content hash, the code's version)."""
    data = _settings(cfg.get("data"), NOT_IDENTITY["data"])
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
        "model": _without_defaults(_settings(cfg.get("model"), NOT_IDENTITY["model"]), "model"),
        "optim": _settings(cfg.get("optim")),
        "scheduler": _settings(cfg.get("scheduler")),
        "trainer": _trainer_identity(cfg.get("trainer")),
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
    return {"_target_": str(spec.get("_target_")), **early_stop_settings(**given)}


def _trainer_identity(section: Mapping[str, Any] | None) -> dict[str, Any]:
    """The trainer settings of the identity, precision as this machine runs it (`auto-bf16` is bf16-mixed on a
    CPU with native bf16 and 32-true elsewhere: different numbers, so different runs)."""
    settings = _settings(section, NOT_IDENTITY["trainer"])
    if settings.get("precision") == "auto-bf16":
        from repro.training.speed import trainer_precision

        settings["precision"] = trainer_precision(section or {})
    return settings


def counted_run(runs: Iterable[T], status: Callable[[T], str] = lambda run: run.info.status) -> T | None:
    """The run of a cell that counts: the newest FINISHED one of ``runs`` (newest first, as `Tracker.find_runs`
    and `Tracker.runs` return them), or None. ``status`` reads a run's status (default: an MLflow run's).
    `repro train` skips a cell that has one, and the tables and figures (`repro.store.load_runs`) use it."""
    return next((run for run in runs if status(run) == "FINISHED"), None)


def run_key(cfg: Mapping[str, Any], dataset_fingerprint: str) -> str:
    """The run key: a hash of `run_identity` (20 hex digits)."""
    identity = run_identity(cfg, dataset_fingerprint)
    blob = json.dumps(identity, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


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


def open_store(uri: str) -> MlflowClient:
    """An `MlflowClient` on `uri`; a new SQLite store is created under a file lock.

    MLflow creates the tables of a fresh SQLite file without a lock, so two processes opening a new store at
    once (a grid's first jobs, a reader polling a store being created) can collide on "table already exists".
    """
    os.environ.setdefault("MLFLOW_SQLALCHEMYSTORE_POOLCLASS", "NullPool")
    if not uri.startswith("sqlite:///"):
        return MlflowClient(tracking_uri=uri)
    db = Path(uri.removeprefix("sqlite:///"))
    db.parent.mkdir(parents=True, exist_ok=True)
    with open(db.with_name(db.name + ".init.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        client = MlflowClient(tracking_uri=uri)
        retry(client.search_experiments, max_results=1)  # creates the tables if needed
    return client


def _local_path(uri: str) -> Path | None:
    """The folder of a `file:` URI or a plain path; None for a remote location (s3://, ...)."""
    parsed = urllib.parse.urlparse(uri)
    if parsed.scheme == "file":
        return Path(urllib.parse.unquote(parsed.path))
    return Path(uri) if not parsed.scheme else None


def repoint_artifacts(uri: str, experiment_id: str, recorded: str, location: Path) -> None:
    """Point an experiment of the SQLite store `uri` at the artifact folder `location`: its new runs write
    there, and its recorded runs read and write there too, except a run whose files are at the ``recorded``
    location and not under `location` (a store copied or moved with its `runs/` has them all under `location`).

    MLflow records artifact locations as absolute URIs and has no call that changes them, so the store's
    `experiments` and `runs` tables are updated in one transaction."""
    if not uri.startswith("sqlite:///"):
        return
    location.mkdir(parents=True, exist_ok=True)
    prefix = recorded.rstrip("/") + "/"
    moved: list[str] = []
    con = sqlite3.connect(uri.removeprefix("sqlite:///"), timeout=30)
    try:
        with con:
            con.execute(
                "UPDATE experiments SET artifact_location = ? WHERE experiment_id = ?",
                (location.as_uri(), int(experiment_id)),
            )
            rows = con.execute(
                "SELECT run_uuid, artifact_uri FROM runs WHERE experiment_id = ?", (int(experiment_id),)
            ).fetchall()
            for run_id, artifact_uri in rows:
                old, relative = _local_path(artifact_uri), artifact_uri.removeprefix(prefix)
                if artifact_uri == relative or old is None:  # not under the recorded location
                    continue
                if (location / relative).is_dir() or not old.is_dir():
                    con.execute(
                        "UPDATE runs SET artifact_uri = ? WHERE run_uuid = ?",
                        ((location / relative).as_uri(), run_id),
                    )
                    moved.append(run_id)
    finally:
        con.close()
    # MLflow keeps each run's artifact repository in a cache of the process keyed by the run id alone
    from mlflow.tracking._tracking_service import utils

    for run_id in moved:
        getattr(utils, "_artifact_repos_cache", {}).pop(run_id, None)


class Tracker:
    """A thin, retrying layer over `MlflowClient` for one experiment.

    The experiment's artifacts are kept under ``artifact_root``: a store copied or moved with its `runs/`
    folder, whose recorded locations are the original folder's, is re-pointed there on opening
    (`repoint_artifacts`), so that no run of the copy writes into the original."""

    def __init__(self, uri: str, artifact_root: str | Path, experiment_name: str) -> None:
        self.uri = uri
        self.client = open_store(uri)
        self.experiment_name = experiment_name
        self.experiment_id = self._experiment(Path(artifact_root))
        self._keys_upgraded = False  # `upgrade_run_keys` has run on this store

    def _experiment(self, artifact_root: Path) -> str:
        location = (artifact_root / self.experiment_name).resolve()
        exp = retry(self.client.get_experiment_by_name, self.experiment_name)
        if exp is not None:
            recorded = _local_path(exp.artifact_location)
            if recorded is not None and not recorded.resolve().is_relative_to(artifact_root.resolve()):
                retry(repoint_artifacts, self.uri, exp.experiment_id, exp.artifact_location, location)
            return exp.experiment_id
        location.mkdir(parents=True, exist_ok=True)
        try:
            return retry(
                self.client.create_experiment, self.experiment_name, artifact_location=location.as_uri()
            )
        except Exception:  # created concurrently by another process
            exp = retry(self.client.get_experiment_by_name, self.experiment_name)
            if exp is None:
                raise
            return exp.experiment_id

    def find_runs(self, key: str) -> list[Any]:
        return retry(
            self.client.search_runs,
            [self.experiment_id],
            filter_string=f"tags.`{RUN_KEY_TAG}` = '{key}'",
            order_by=["attributes.start_time DESC"],
        )

    def create_run(self, key: str, run_name: str, tags: dict[str, str], params: dict[str, str]) -> str:
        run = retry(
            self.client.create_run, self.experiment_id, run_name=run_name, tags={RUN_KEY_TAG: key, **tags}
        )
        items = [Param(k, v) for k, v in params.items()]
        for i in range(0, len(items), 90):
            retry(self.client.log_batch, run.info.run_id, params=items[i : i + 90])
        return run.info.run_id

    def log_metrics(self, run_id: str, metrics: dict[str, float], step: int) -> None:
        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, int(step)) for k, v in metrics.items()]
        for i in range(0, len(items), 500):
            retry(self.client.log_batch, run_id, metrics=items[i : i + 500])

    def runs(self, filter_string: str = "") -> list[Any]:
        """Every run of the experiment (newest first), read page by page."""
        out: list[Any] = []
        token = None
        while True:
            page = retry(
                self.client.search_runs,
                [self.experiment_id],
                filter_string=filter_string,
                max_results=5000,
                order_by=["attributes.start_time DESC"],
                page_token=token,
            )
            out += list(page)
            token = page.token
            if not token:
                return out

    def mark_running(self, run_id: str) -> None:
        retry(self.client.update_run, run_id, status="RUNNING")

    def set_tags(self, run_id: str, tags: dict[str, str]) -> None:
        retry(self.client.log_batch, run_id, tags=[RunTag(k, str(v)[:5000]) for k, v in tags.items()])

    def log_artifact(self, run_id: str, path: str | Path, artifact_path: str | None = None) -> None:
        retry(self.client.log_artifact, run_id, str(path), artifact_path)

    def log_dict(self, run_id: str, data: dict[str, Any], artifact_file: str) -> None:
        retry(self.client.log_dict, run_id, data, artifact_file)

    def terminate(self, run_id: str, status: str) -> None:
        retry(self.client.set_terminated, run_id, status)

    def delete(self, run_id: str) -> None:
        retry(self.client.delete_run, run_id)

    def run(self, run_id: str) -> Any:
        return retry(self.client.get_run, run_id)

    def metric_history(self, run_id: str, key: str) -> list[Any]:
        return retry(self.client.get_metric_history, run_id, key)

    def history(self, run_id: str, keys: Iterable[str]) -> pd.DataFrame:
        """The run's epoch history: index `epoch` (the metrics' step, 1-based), one column per metric of
        ``keys`` (NaN on epochs that did not log it). The one reader of metric histories (the convergence
        diagnosis, `repro.store.RunRecord.history`)."""
        columns = {key: {m.step: m.value for m in self.metric_history(run_id, key)} for key in keys}
        frame = pd.DataFrame(columns).sort_index()
        frame.index.name = "epoch"
        return frame

    def list_artifacts(self, run_id: str, path: str | None = None) -> list[str]:
        """Every artifact file of the run under ``path`` (all of them by default), folders walked."""
        out = []
        for item in retry(self.client.list_artifacts, run_id, path):
            out += self.list_artifacts(run_id, item.path) if item.is_dir else [item.path]
        return out

    def download(self, run_id: str, path: str, dst: str | Path) -> Path:
        return Path(retry(self.client.download_artifacts, run_id, path, str(dst)))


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
    from repro.training.modules import NETWORKS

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
    if model.get("kind") in NETWORKS:
        model.setdefault("_target_", NETWORKS[model["kind"]])
    return out


def upgrade_run_keys(tracker: Tracker) -> int:
    """Give the runs keyed under an older scheme (`KEY_SCHEME_TAG` other than `KEY_SCHEME`) their key under the
    current one, computed from their `config.json` artifact in today's layout (`current_layout`) and their
    `dataset_fingerprint` tag; the old key is kept as `repro.run_key_v<scheme>` (v1: runs without the tag). Runs
    before the tag are taken as made by training code version 1. Returns how many runs were re-keyed; a run
    without its config keeps its old key (and so matches no current cell)."""
    import tempfile

    if getattr(tracker, "_keys_upgraded", False):  # runs written since then have the current scheme
        return 0
    n = 0
    for run in tracker.runs():
        tags = run.data.tags
        if tags.get(KEY_SCHEME_TAG) == KEY_SCHEME or "row" not in tags or "dataset_fingerprint" not in tags:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            try:
                cfg = json.loads(tracker.download(run.info.run_id, "config.json", tmp).read_text())
                cfg = current_layout(cfg)
            except Exception:  # noqa: BLE001 - no config artifact (or unreadable): leave the run as it is
                continue
        tracker.set_tags(
            run.info.run_id,
            {
                RUN_KEY_TAG: run_key(cfg, tags["dataset_fingerprint"]),
                f"repro.run_key_v{tags.get(KEY_SCHEME_TAG, '1')}": tags.get(RUN_KEY_TAG, ""),
                KEY_SCHEME_TAG: KEY_SCHEME,
                CONDITION_TAG: dataset_condition(cfg),
            },
        )
        n += 1
    tracker._keys_upgraded = True
    return n
