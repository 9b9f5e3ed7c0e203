"""The figure stage's only input: finished runs read back from the MLflow store.

Everything the figures need comes from here (STYLE.md: "a figure is regenerated from tracked runs, never
from state left in memory by training"): per-epoch metric histories, best values, the hidden-state captures
and the exported networks. Plotting and analysis code receives plain `RunRecord`s and arrays.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro.training.tracking import Tracker

# The figure stage downloads hundreds of small artifacts; MLflow's per-file progress bar would bury its own log.
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


@dataclasses.dataclass
class RunRecord:
    """One finished run: what it is (row, fraction, seed, ...) and what it produced."""

    run_id: str
    row: str  # Table 1 row: E1..E12, V1..V4 (or "custom")
    fraction: float  # 0.1, 0.5, 1.0
    seed: int
    model_kind: str  # embodied | single_image | sequence_pooling
    profile: str
    params: dict[str, str]
    best: dict[str, float]  # best/* metrics (the epoch of lowest validation loss)
    history: pd.DataFrame  # index: epoch (1-based); columns: metric names (val/final_accuracy, ...)
    artifacts: list[str]  # artifact paths, e.g. hidden_states/epoch_010.npz, checkpoints/best.pt
    _tracker: Tracker | None = dataclasses.field(default=None, repr=False)
    _cache_dir: Path | None = dataclasses.field(default=None, repr=False)

    @property
    def pretrained(self) -> bool:
        return self.params.get("model.pretrained", "False") == "True"

    @property
    def label(self) -> str:
        return f"{self.row} {round(100 * self.fraction)}% s{self.seed}"

    def hidden_state_names(self) -> list[str]:
        """Captured epochs: ["epoch_001", ..., "best"]."""
        return sorted(Path(a).stem for a in self.artifacts if a.startswith("hidden_states/"))

    def last_capture(self) -> str | None:
        epochs = [n for n in self.hidden_state_names() if n.startswith("epoch_")]
        return max(epochs) if epochs else None

    def hidden_states(self, name: str) -> dict[str, np.ndarray]:
        """One capture (see docs/training.md for its arrays), downloaded once into the cache folder."""
        return dict(np.load(self._download(f"hidden_states/{name}.npz")))

    def network(self, which: str = "best") -> tuple[Any, dict[str, Any]]:
        """The exported network (`checkpoints/<which>.pt`), rebuilt and in eval mode."""
        from repro.training.weights import load_network

        return load_network(self._download(f"checkpoints/{which}.pt"))

    def _download(self, path: str) -> Path:
        if self._tracker is None or self._cache_dir is None:
            raise RuntimeError(f"run {self.run_id} was not loaded from a store; cannot fetch {path}")
        if path not in self.artifacts:
            raise FileNotFoundError(f"run {self.label} ({self.run_id}) has no artifact {path}")
        local = self._cache_dir / self.run_id / path
        if not local.is_file():
            local.parent.mkdir(parents=True, exist_ok=True)
            # MLflow writes `dst/<file name>` for a file artifact; download into a scratch folder, then move.
            with tempfile.TemporaryDirectory(dir=local.parent) as tmp:
                got = self._tracker.download(self.run_id, path, tmp)
                os.replace(got if got.is_file() else Path(tmp) / path, local)
        return local


def _artifacts(tracker: Tracker, run_id: str, path: str | None = None) -> list[str]:
    out = []
    for item in tracker.client.list_artifacts(run_id, path):
        if item.is_dir:
            out += _artifacts(tracker, run_id, item.path)
        else:
            out.append(item.path)
    return out


def _history(tracker: Tracker, run_id: str, keys: Iterable[str]) -> pd.DataFrame:
    columns: dict[str, dict[int, float]] = {}
    for key in keys:
        if key.startswith(("system/", "best/")):
            continue
        columns[key] = {m.step: m.value for m in tracker.metric_history(run_id, key)}
    frame = pd.DataFrame(columns).sort_index()
    frame.index.name = "epoch"
    return frame


def load_runs(tracker: Tracker, cache_dir: str | Path, rows: Iterable[str] | None = None) -> list[RunRecord]:
    """Every FINISHED run of the tracker's experiment (optionally only some Table 1 rows)."""
    wanted = set(rows) if rows is not None else None
    records = []
    for run in tracker.client.search_runs(
        [tracker.experiment_id], "attributes.status = 'FINISHED'", max_results=10000
    ):
        tags = run.data.tags
        if "row" not in tags or (wanted is not None and tags["row"] not in wanted):
            continue
        records.append(
            RunRecord(
                run_id=run.info.run_id,
                row=tags["row"],
                fraction=float(tags.get("fraction", "nan")),
                seed=int(tags.get("seed", -1)),
                model_kind=tags.get("model_kind", ""),
                profile=tags.get("profile", ""),
                params=dict(run.data.params),
                best={k: v for k, v in run.data.metrics.items() if k.startswith("best/")},
                history=_history(tracker, run.info.run_id, run.data.metrics),
                artifacts=_artifacts(tracker, run.info.run_id),
                _tracker=tracker,
                _cache_dir=Path(cache_dir),
            )
        )
    # A cell trained again with other settings has several FINISHED runs: keep the newest of each.
    newest: dict[tuple[str, float, int], RunRecord] = {}
    for record in records:  # search order: newest first
        newest.setdefault((record.row, record.fraction, record.seed), record)
    return sorted(newest.values(), key=lambda r: (r.row, r.fraction, r.seed))


def select(
    runs: Iterable[RunRecord], row: str | None = None, fraction: float | None = None
) -> list[RunRecord]:
    return [
        r
        for r in runs
        if (row is None or r.row == row) and (fraction is None or math.isclose(r.fraction, fraction))
    ]
