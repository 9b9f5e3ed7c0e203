"""The one reader of the MLflow store: which runs count, and why a cell has none.

    found = load_runs(tracker, keys=cells)      # cells: a grid's (row, fraction, seed, key)
    found = load_runs(tracker, profile="cpu", dataset="paper", wanted=triples)   # the selector's choice
    found.runs                                  # one FINISHED run per cell (the newest), Table 1's order
    found.missing                               # one `Missing` per cell without one: its status and reason
    found.reason("E9", 0.1)                     # why a (row, fraction) has no finished run, or None

The grid's progress (`repro.grid.progress`), the tables (`repro.reporting.table1`) and the figures (`repro.figures`)
all read the store through `load_runs`, so they agree on which runs count (`repro.tracking.identity.counted_run`,
the rule `repro train` skips by) and on what a missing cell says.
With `keys` (the grid's own accounting, the studies' arms), only runs whose run key
(`repro.tracking.identity.run_key`) is a wanted cell's count. Without `keys`, the runs that the store's one
selector chooses from their tags (`repro.tracking.select.select_runs`: filtered first, by profile, plain cells
or arms, dataset, condition and schedule, then one run per cell): what Table 1, its comparisons, the claims, the
anchor, the predictions and the figures read. Either way a store written before the current run identity, or
before runs said which cell they are, is upgraded first (`repro.tracking.migration.upgrade_run_keys`).

Records are read lazily: a run's metric history and artifact list are fetched when first used, so the tables
cost one query, and the figures fetch what their panels need. A record gives a run's files
(`RunRecord.artifact_file`); the network of exported weights is rebuilt by `repro.training.weights.load_network`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pandas as pd

from repro.experiments import row_index
from repro.tracking.client import Tracker
from repro.tracking.identity import CONDITION_TAG, DEFAULT_CONDITION, PRECISION_TAG, RUN_KEY_TAG, counted_run
from repro.tracking.migration import upgrade_run_keys
from repro.tracking.select import filter_runs, select_runs

# The figure stage downloads hundreds of small artifacts; MLflow's per-file progress bar would bury its own log.
os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")

# A missing cell's status, most telling first: a cell with several unfinished runs reports the first found.
MISSING_ORDER = ("RUNNING", "FAILED", "KILLED", "not run")


class CellLike(Protocol):
    row: str
    fraction: float
    seed: int
    key: str


def failure_reason(error: str) -> str:
    """A short reason for a FAILED run, from its `error` tag."""
    if "PretrainedWeightsMissing" in error or "ImageNet AlexNet weights" in error or "alexnet-owt" in error:
        return "ImageNet weights missing"
    return error.split("\n")[0][:80] or "failed"


@dataclasses.dataclass(frozen=True)
class Missing:
    """A wanted cell without a FINISHED run: the status of its latest attempt and a one-line reason."""

    row: str
    fraction: float
    seed: int
    status: str  # RUNNING | FAILED | KILLED | "not run"
    reason: (
        str  # what tables and figures print: "not run", "running", "killed", "ImageNet weights missing", ...
    )

    @property
    def text(self) -> str:
        """The reason as a sentence fragment: "run failed: ImageNet weights missing", "not run", ..."""
        return f"run failed: {self.reason}" if self.status == "FAILED" else self.reason


SCHEDULER_NAMES = {"CosineAnnealingLR": "cosine", "ConstantLR": "constant"}  # conf/scheduler/<name>.yaml


def scheduler_name(target: str | None) -> str:
    """The name of a learning-rate schedule from its class path (a `scheduler._target_`): "cosine", "constant",
    another class's name; "none" for no schedule (None)."""
    if target is None:
        return "none"
    name = target.rsplit(".", 1)[-1]
    return SCHEDULER_NAMES.get(name, name)


class _FromStore:
    """A `RunRecord` field read from the store on first use where it was not given: a descriptor-typed dataclass
    field. A value given to the constructor or assigned later wins; otherwise (None, the default) the record's
    method ``read`` fetches it once, and it is kept."""

    def __init__(self, read: str) -> None:
        self.read = read

    def __set_name__(self, owner: type, name: str) -> None:
        self.slot = f"_{name}_value"

    def __get__(self, record: Any, owner: type | None = None) -> Any:
        if record is None:
            return self
        if record.__dict__.get(self.slot) is None:
            record.__dict__[self.slot] = getattr(record, self.read)()
        return record.__dict__[self.slot]

    def __set__(self, record: Any, value: Any) -> None:
        record.__dict__[self.slot] = None if value is self else value  # the constructor's default: not given


@dataclasses.dataclass
class RunRecord:
    """One run: what it is (row, fraction, seed, condition, ...) and what it produced.

    ``history`` (index: epoch, 1-based; columns: metric names) and ``artifacts`` (artifact paths, e.g.
    `hidden_states/epoch_010.npz`, `checkpoints/best.pt`) are read from the store on first use unless given.
    """

    run_id: str
    row: str  # Table 1 row: E1..E12, V1..V4 (or "custom")
    fraction: float  # 0.1, 0.5, 1.0
    seed: int
    model_kind: str = ""  # embodied | single_image | sequence_pooling
    profile: str = ""
    params: dict[str, str] = dataclasses.field(default_factory=dict)
    best: dict[str, float] = dataclasses.field(
        default_factory=dict
    )  # best/* metrics (lowest validation loss)
    history: pd.DataFrame = dataclasses.field(default=_FromStore("_read_history"), repr=False, compare=False)
    artifacts: list[str] = dataclasses.field(default=_FromStore("_read_artifacts"), repr=False, compare=False)
    status: str = "FINISHED"
    start_time: int = 0  # ms since the epoch (MLflow's), what "newest" means across experiments
    # the latest value of every other summary metric the run logged (`convergence/*`: its recorded diagnosis)
    summary: dict[str, float] = dataclasses.field(default_factory=dict, repr=False)
    tags: dict[str, str] = dataclasses.field(default_factory=dict, repr=False)
    metric_keys: list[str] = dataclasses.field(default_factory=list, repr=False)
    tracker: Tracker | None = dataclasses.field(default=None, repr=False, compare=False)
    cache_dir: Path | None = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def condition(self) -> str:
        return self.tags.get(CONDITION_TAG, DEFAULT_CONDITION)

    @property
    def pretrained(self) -> bool:
        return self.params.get("model.pretrained", "False") == "True"

    @property
    def label(self) -> str:
        return f"{self.row} {round(100 * self.fraction)}% s{self.seed}"

    @property
    def precision(self) -> str:
        """The precision it trained in: the run's `precision` tag (resolved when it started), else its
        `trainer.precision` setting, which for `auto-bf16` does not say which (runs before the tag)."""
        setting = self.params.get("trainer.precision", "")
        return self.tags.get(PRECISION_TAG) or (
            f"{setting} (unresolved)" if setting.startswith("auto") else setting
        )

    @property
    def error(self) -> str:
        return self.tags.get("error", "")

    @property
    def scheduler(self) -> str:
        """The learning-rate schedule it trained with, from its `scheduler._target_` param (conf/scheduler/):
        "cosine", "constant", another class's name, "none" for `scheduler: null`; a run of the older scheme
        logged `optim.scheduler` (cosine | none) instead; "" when neither is logged."""
        target = self.params.get("scheduler._target_")
        if target is None:
            if self.params.get("scheduler") in ("None", "null"):
                return "none"
            return self.params.get("optim.scheduler", "")
        return scheduler_name(target)

    def reading(self, reading: str, selection: str = "best") -> float:
        """The validation accuracy (fraction) under ``reading`` at ``selection`` (`repro.readings`): at the best
        validation from the logged `best/*` metrics, otherwise from the run's history; NaN when the run has
        neither."""
        from repro import readings

        if selection == "best":
            value = readings.logged_best(self.best, reading)
            if value is not None:
                return value
        name = readings.metric_name(reading, selection)
        return self.readings().get(name, math.nan)

    def readings(self) -> dict[str, float]:
        """Every reading at every selection (`repro.readings.history_readings`), from the run's history."""
        from repro import readings

        if getattr(self, "_readings", None) is None:
            self._readings = readings.history_readings(self.history) if len(self.history) else {}
        return self._readings

    def sequence_scores(self, reading: str, capture: str = "best") -> tuple[np.ndarray, np.ndarray]:
        """(sample ids, per-sequence scores) of one capture under ``reading`` (`repro.readings.sequence_scores`),
        sorted by sample id so that runs scored on one validation set line up. LookupError: no such capture, or
        one without sample ids."""
        from repro import readings

        if capture not in self.hidden_state_names():
            raise LookupError(f"{self.label}: no {capture} capture")
        cap = self.hidden_states(capture)
        if "sample_id" not in cap:
            raise LookupError(f"{self.label}: its {capture} capture has no sample_id to align sequences by")
        return readings.aligned_scores(cap, reading)

    def hidden_state_names(self) -> list[str]:
        """Captured epochs: ["epoch_001", ..., "best"]."""
        return sorted(Path(a).stem for a in self.artifacts if a.startswith("hidden_states/"))

    def last_capture(self) -> str | None:
        epochs = [n for n in self.hidden_state_names() if n.startswith("epoch_")]
        return max(epochs) if epochs else None

    def hidden_states(self, name: str) -> dict[str, np.ndarray]:
        """One capture (see docs/training.md for its arrays), downloaded once into the cache folder."""
        return dict(np.load(self.artifact_file(f"hidden_states/{name}.npz")))

    def artifact_file(self, path: str) -> Path:
        """A local copy of the run's artifact ``path``, downloaded once into the cache folder."""
        tracker = self._store()
        if path not in self.artifacts:
            raise FileNotFoundError(f"run {self.label} ({self.run_id}) has no artifact {path}")
        local = Path(self.cache_dir if self.cache_dir is not None else _scratch_dir()) / self.run_id / path
        if not local.is_file():
            local.parent.mkdir(parents=True, exist_ok=True)
            # MLflow writes `dst/<file name>` for a file artifact; download into a scratch folder, then move.
            with tempfile.TemporaryDirectory(dir=local.parent) as tmp:
                got = tracker.download(self.run_id, path, tmp)
                os.replace(got if got.is_file() else Path(tmp) / path, local)
        return local

    def _store(self) -> Tracker:
        if self.tracker is None:
            raise RuntimeError(f"run {self.run_id} was not loaded from a store")
        return self.tracker

    def _read_history(self) -> pd.DataFrame:
        """Every epoch metric the run logged (not the system metrics, not the best/* summaries)."""
        keys = [k for k in self.metric_keys if not k.startswith(("system/", "best/"))]
        return self._store().history(self.run_id, keys)

    def _read_artifacts(self) -> list[str]:
        return self._store().list_artifacts(self.run_id)


@dataclasses.dataclass
class StoreRuns:
    """What `load_runs` found."""

    runs: list[RunRecord]  # one FINISHED run per cell, the newest; Table 1's order, then fraction, seed
    missing: list[Missing]  # one per wanted cell without a FINISHED run
    attempts: list[RunRecord]  # every run of a wanted cell, any status, newest first

    def reason(self, row: str, fraction: float) -> str | None:
        """Why (row, fraction) has no finished run (None when it has one): the most telling of its missing
        seeds' reasons (`MISSING_ORDER`), or "not run"."""
        if any(r.row == row and math.isclose(r.fraction, fraction) for r in self.runs):
            return None
        found = self.missing_at(row, fraction)
        return found.reason if found else "not run"

    def missing_at(self, row: str, fraction: float) -> Missing | None:
        """The most telling `Missing` of (row, fraction), or None."""
        at = [m for m in self.missing if m.row == row and math.isclose(m.fraction, fraction)]
        return min(at, key=lambda m: MISSING_ORDER.index(m.status)) if at else None

    def frame(
        self, finished: bool = False, reading: str | None = None, selection: str = "best", every: bool = False
    ) -> pd.DataFrame:
        """One line per attempt (per counted run with ``finished``): row, fraction, seed, condition, status,
        run id, profile, learning-rate schedule (`RunRecord.scheduler`), best metrics (accuracy in %), epochs, image size, precision, training wall time (the tag
        `train_wall_s`: the fit's seconds, its last segment for a resumed run) and error. ``acc`` is the accuracy under
        ``reading`` at ``selection`` (`repro.readings`; None: the padded final step at the best checkpoint, the
        logged `best/val/final_accuracy`); with ``every``, one column ``acc_<reading>_<selection>`` for each."""
        from repro import readings
        from repro.experiments import ACC, MSE

        def acc(r: RunRecord, name: str | None, sel: str) -> float:
            if name is None:
                return 100.0 * r.best[ACC] if ACC in r.best else math.nan
            return 100.0 * r.reading(name, sel)

        extra = [(n, s) for s in readings.SELECTIONS for n in readings.READINGS] if every else []
        lines = [
            {
                "row": r.row,
                "fraction": r.fraction,
                "seed": r.seed,
                "condition": r.condition,
                "status": r.status,
                "run_id": r.run_id,
                "profile": r.profile,
                "scheduler": r.scheduler,
                "acc": acc(r, reading, selection),
                "mse": r.best.get(MSE, math.nan),
                **{f"acc_{n}_{s}": acc(r, n, s) for n, s in extra},
                "best_epoch": r.best.get("best/epoch", math.nan),
                "epochs": int(r.params.get("trainer.max_epochs", -1)),
                "image_size": int(r.params.get("data.image_size", -1)),
                "precision": r.precision,
                "train_wall_s": _float(r.tags.get("train_wall_s")),
                "error": r.error,
            }
            for r in (self.runs if finished else self.attempts)
        ]
        columns = [
            "row",
            "fraction",
            "seed",
            "condition",
            "status",
            "run_id",
            "profile",
            "scheduler",
            "acc",
            "mse",
        ]
        columns += ["best_epoch"]
        columns += [f"acc_{n}_{s}" for n, s in extra]
        return pd.DataFrame(
            lines, columns=[*columns, "epochs", "image_size", "precision", "train_wall_s", "error"]
        )


def _float(value: str | None) -> float:
    try:
        return float(value) if value is not None else math.nan
    except ValueError:
        return math.nan


def _record(run: Any, tracker: Tracker, cache_dir: Path | None) -> RunRecord:
    tags, metrics = run.data.tags, run.data.metrics
    return RunRecord(
        run_id=run.info.run_id,
        row=tags["row"],
        fraction=float(tags.get("fraction", "nan")),
        seed=int(tags.get("seed", -1)),
        model_kind=tags.get("model_kind", ""),
        profile=tags.get("profile", ""),
        params=dict(run.data.params),
        best={k: v for k, v in metrics.items() if k.startswith("best/")},
        summary={k: v for k, v in metrics.items() if k.startswith("convergence/")},
        status=run.info.status,
        start_time=int(run.info.start_time or 0),
        tags=dict(tags),
        metric_keys=list(metrics),
        tracker=tracker,
        cache_dir=cache_dir,
    )


def _missing(row: str, fraction: float, seed: int, attempts: list[RunRecord]) -> Missing:
    if not attempts:
        return Missing(row, fraction, seed, "not run", "not run")
    latest = min(attempts, key=lambda r: MISSING_ORDER.index(r.status) if r.status in MISSING_ORDER else 3)
    status = latest.status if latest.status in MISSING_ORDER else "not run"
    reason = {"RUNNING": "running", "KILLED": "killed", "not run": "not run"}.get(status)
    return Missing(row, fraction, seed, status, reason or failure_reason(latest.error))


def _sort_key(r: RunRecord | Missing) -> tuple[int, float, int]:
    return (row_index(r.row), r.fraction, r.seed)


_SCRATCH: list[str] = []


def _scratch_dir() -> str:
    """Where a run loaded without a cache folder (e.g. by `repro table`) downloads the small artifacts it reads
    (the validation confusion matrices for the convergence diagnosis): one temporary folder per process, removed
    at exit."""
    if not _SCRATCH:
        import atexit
        import shutil

        _SCRATCH.append(tempfile.mkdtemp(prefix="repro-store-"))
        atexit.register(shutil.rmtree, _SCRATCH[0], True)
    return _SCRATCH[0]


def load_runs(
    tracker: Tracker,
    keys: Iterable[CellLike] | None = None,
    *,
    cache_dir: str | Path | None = None,
    rows: Iterable[str] | None = None,
    every_experiment: bool = False,
    wanted: Iterable[tuple[str, float, int]] | None = None,
    **choose: Any,
) -> StoreRuns:
    """The runs of ``tracker``'s experiment that count, and why each wanted cell without one has none.

    keys: the wanted cells by run key (objects with row, fraction, seed and key, e.g. `repro.grid.cells.Cell`:
        the grid's own accounting, `repro train`'s); None: the cells `repro.tracking.select.select_runs` chooses
        (filters first, then one run per cell), with ``choose`` its filters (profile, prefer, plain, dataset,
        condition, scheduler, fractions, one_profile; default: plain cells, each from one profile).
    cache_dir: where `RunRecord.artifact_file` downloads artifacts to (the figure stage's cache).
    rows: only these Table 1 rows.
    every_experiment: without keys, the runs of every experiment of the store (one per profile), not only
        ``tracker``'s: what Table 1 reads.
    wanted: without keys, the (row, fraction, seed) cells whose absence is reported (`StoreRuns.missing`, from
        the attempts that pass the filters), e.g. a profile's grid (`repro.grid.cells.grid_triples`); None: every
        cell the filters keep an attempt of.
    """
    cache = Path(cache_dir) if cache_dir is not None else None
    wanted_rows = set(rows) if rows is not None else None
    if keys is None:
        return _chosen(tracker, cache, wanted_rows, every_experiment, wanted, choose)
    cells = list(keys)
    upgrade_run_keys(tracker)
    by_key = {c.key: c for c in cells}
    groups: dict[tuple, list[RunRecord]] = {}
    attempts: list[RunRecord] = []
    for run in tracker.runs():  # newest first
        tags = run.data.tags
        if "row" not in tags or "fraction" not in tags:
            continue
        cell = by_key.get(tags.get(RUN_KEY_TAG, ""))
        if cell is None:
            continue
        where = (str(cell.row), float(cell.fraction), int(cell.seed))
        if wanted_rows is not None and where[0] not in wanted_rows:
            continue
        record = _record(run, tracker, cache)
        groups.setdefault(where, []).append(record)
        attempts.append(record)
    for c in cells:
        if wanted_rows is None or c.row in wanted_rows:
            groups.setdefault((str(c.row), float(c.fraction), int(c.seed)), [])
    runs, missing = [], []
    for where, group in groups.items():
        counted = counted_run(group, lambda r: r.status)  # `group` is newest first
        if counted is not None:
            runs.append(counted)
        else:
            missing.append(_missing(*where[:3], group))
    return StoreRuns(sorted(runs, key=_sort_key), sorted(missing, key=_sort_key), attempts)


def records(
    tracker: Tracker, cache_dir: str | Path | None = None, every_experiment: bool = False
) -> list[RunRecord]:
    """Every run with a `row` tag, any status, newest first: of ``tracker``'s experiment, or with
    ``every_experiment`` of every experiment of its store (each store upgraded first,
    `repro.tracking.migration.upgrade_run_keys`, so that every run says which cell it is)."""
    cache = Path(cache_dir) if cache_dir is not None else None
    trackers = [tracker]
    if every_experiment:
        trackers += [
            Tracker(tracker.uri, tracker.artifact_root, exp.name)
            for exp in tracker.client.search_experiments()
            if exp.name not in ("Default", tracker.experiment_name)
        ]
    out = []
    for t in trackers:
        upgrade_run_keys(t)
        out += [
            _record(run, t, cache)
            for run in t.runs()
            if "row" in run.data.tags and "fraction" in run.data.tags
        ]
    return sorted(out, key=lambda r: -r.start_time)


def _chosen(
    tracker: Tracker,
    cache: Path | None,
    rows: set[str] | None,
    every_experiment: bool,
    wanted: Iterable[tuple[str, float, int]] | None,
    choose: dict[str, Any],
) -> StoreRuns:
    """`load_runs` without keys: the runs `select_runs` chooses, and the wanted cells' absences."""
    every = records(tracker, cache, every_experiment)
    if rows is not None:
        every = [r for r in every if r.row in rows]
    runs = select_runs(every, **choose)
    # the attempts of the cells the filters keep, any status: what a missing cell's reason is read from
    attempts = filter_runs(every, **{k: v for k, v in choose.items() if k not in ("prefer", "one_profile")})
    if wanted is None:  # every cell the filters keep an attempt of
        wanted = list(dict.fromkeys((r.row, round(float(r.fraction), 6), r.seed) for r in attempts))
    missing = []
    for row, fraction, seed in wanted:
        if rows is not None and row not in rows:
            continue
        if any(r.row == row and math.isclose(r.fraction, fraction) and r.seed == seed for r in runs):
            continue
        at = [r for r in attempts if r.row == row and math.isclose(r.fraction, fraction) and r.seed == seed]
        own = choose.get("prefer") or choose.get("profile")
        at = [r for r in at if own is None or r.profile == own] or at
        missing.append(_missing(str(row), float(fraction), int(seed), at))
    return StoreRuns(sorted(runs, key=_sort_key), sorted(missing, key=_sort_key), attempts)


def select(
    runs: Iterable[RunRecord], row: str | None = None, fraction: float | None = None
) -> list[RunRecord]:
    return [
        r
        for r in runs
        if (row is None or r.row == row) and (fraction is None or math.isclose(r.fraction, fraction))
    ]
