"""The MLflow store: an `MlflowClient` on an embedded SQLite store (`open_store`, `sqlite_uri`) and `Tracker`, the
retrying layer over it for one experiment, whose artifacts are kept under `<runs>/mlartifacts/<experiment>`.

MLflow 3 refuses the old `./mlruns` file store, so the default is `sqlite:///<runs>/mlflow.db` with an
explicit artifact root `<runs>/mlartifacts/<experiment>`. Several training processes may write the same
store: every write goes through `repro.tracking.retry.retry`. A store copied or moved with its `runs/` folder is
re-pointed at the copy's artifact folder on opening (`repoint_artifacts`).
"""

from __future__ import annotations

import fcntl
import os
import sqlite3
import time
import urllib.parse
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import pandas as pd
from mlflow.entities import Metric, Param, RunTag
from mlflow.tracking import MlflowClient

from repro.tracking.identity import RUN_KEY_TAG
from repro.tracking.retry import retry


def sqlite_uri(path: str | Path) -> str:
    return f"sqlite:///{Path(path).resolve()}"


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
        self.artifact_root = Path(artifact_root)
        self.experiment_id = self._experiment(Path(artifact_root))
        self._keys_upgraded = False  # `repro.tracking.migration.upgrade_run_keys` has run on this store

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
        diagnosis, `repro.tracking.reader.RunRecord.history`)."""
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
