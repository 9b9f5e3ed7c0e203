"""MLflow tracking on an embedded SQLite store with artifacts under `runs/`.

MLflow 3 refuses the old `./mlruns` file store, so the default is `sqlite:///<runs>/mlflow.db` with an
explicit artifact root `<runs>/mlartifacts/<experiment>`. Several training processes may write the same
store: every write goes through `_retry`, which waits out SQLite's "database is locked".

A run is identified by its *run key*, a hash of its resolved configuration without output locations
(`run_key`), stored as the tag `repro.run_key`. That is how a rerun finds the run it should resume or skip.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import random
import subprocess
import time
from collections.abc import Callable, Iterable
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

from mlflow.entities import Metric, Param, RunTag
from mlflow.tracking import MlflowClient

T = TypeVar("T")
RUN_KEY_TAG = "repro.run_key"
# Config sections and keys that say where outputs go or how fast they are made, not what is computed.
NON_IDENTITY_KEYS = (
    "tracking",
    "trainer.enable_progress_bar",
    "data.num_workers",
    "data.cache_dir",
    "dataset.out_dir",
)
TRACKED_PACKAGES = ("repro", "torch", "torchvision", "lightning", "mlflow", "numpy", "mujoco", "dm-control")


def sqlite_uri(path: str | Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


def _is_locked(err: BaseException) -> bool:
    text = str(err).lower()
    return "database is locked" in text or "database table is locked" in text or "busy" in text


def _retry(fn: Callable[..., T], *args: Any, attempts: int = 30, **kwargs: Any) -> T:
    delay = 0.05
    for attempt in range(attempts):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - MLflow wraps SQLAlchemy errors in several types
            if attempt == attempts - 1 or not _is_locked(err):
                raise
            time.sleep(delay * (1 + random.random()))
            delay = min(delay * 2, 2.0)
    raise AssertionError("unreachable")


def _drop(cfg: dict[str, Any], dotted: str) -> None:
    head, _, rest = dotted.partition(".")
    if head in cfg:
        if rest:
            if isinstance(cfg[head], dict):
                _drop(cfg[head], rest)
        else:
            del cfg[head]


def run_key(cfg: dict[str, Any], dataset_fingerprint: str) -> str:
    """Hash of the resolved config without output settings, plus the dataset's content hash."""
    identity = json.loads(json.dumps(cfg, sort_keys=True, default=str))
    for key in NON_IDENTITY_KEYS:
        _drop(identity, key)
    blob = json.dumps({"config": identity, "dataset": dataset_fingerprint}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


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
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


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
        _retry(client.search_experiments, max_results=1)  # creates the tables if needed
    return client


class Tracker:
    """A thin, retrying layer over `MlflowClient` for one experiment."""

    def __init__(self, uri: str, artifact_root: str | Path, experiment_name: str) -> None:
        self.uri = uri
        self.client = open_store(uri)
        self.experiment_name = experiment_name
        self.experiment_id = self._experiment(Path(artifact_root))

    def _experiment(self, artifact_root: Path) -> str:
        exp = _retry(self.client.get_experiment_by_name, self.experiment_name)
        if exp is not None:
            return exp.experiment_id
        location = (artifact_root / self.experiment_name).resolve()
        location.mkdir(parents=True, exist_ok=True)
        try:
            return _retry(
                self.client.create_experiment, self.experiment_name, artifact_location=location.as_uri()
            )
        except Exception:  # created concurrently by another process
            exp = _retry(self.client.get_experiment_by_name, self.experiment_name)
            if exp is None:
                raise
            return exp.experiment_id

    def find_runs(self, key: str) -> list[Any]:
        return _retry(
            self.client.search_runs,
            [self.experiment_id],
            filter_string=f"tags.`{RUN_KEY_TAG}` = '{key}'",
            order_by=["attributes.start_time DESC"],
        )

    def create_run(self, key: str, run_name: str, tags: dict[str, str], params: dict[str, str]) -> str:
        run = _retry(
            self.client.create_run, self.experiment_id, run_name=run_name, tags={RUN_KEY_TAG: key, **tags}
        )
        items = [Param(k, v) for k, v in params.items()]
        for i in range(0, len(items), 90):
            _retry(self.client.log_batch, run.info.run_id, params=items[i : i + 90])
        return run.info.run_id

    def log_metrics(self, run_id: str, metrics: dict[str, float], step: int) -> None:
        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, int(step)) for k, v in metrics.items()]
        for i in range(0, len(items), 500):
            _retry(self.client.log_batch, run_id, metrics=items[i : i + 500])

    def set_tags(self, run_id: str, tags: dict[str, str]) -> None:
        _retry(self.client.log_batch, run_id, tags=[RunTag(k, str(v)[:5000]) for k, v in tags.items()])

    def log_artifact(self, run_id: str, path: str | Path, artifact_path: str | None = None) -> None:
        _retry(self.client.log_artifact, run_id, str(path), artifact_path)

    def log_dict(self, run_id: str, data: dict[str, Any], artifact_file: str) -> None:
        _retry(self.client.log_dict, run_id, data, artifact_file)

    def terminate(self, run_id: str, status: str) -> None:
        _retry(self.client.set_terminated, run_id, status)

    def delete(self, run_id: str) -> None:
        _retry(self.client.delete_run, run_id)

    def run(self, run_id: str) -> Any:
        return _retry(self.client.get_run, run_id)

    def metric_history(self, run_id: str, key: str) -> list[Any]:
        return _retry(self.client.get_metric_history, run_id, key)

    def download(self, run_id: str, path: str, dst: str | Path) -> Path:
        return Path(_retry(self.client.download_artifacts, run_id, path, str(dst)))
