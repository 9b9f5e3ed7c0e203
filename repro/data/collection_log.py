"""The collection log: which recordings were made, when, of which count, and in which splits.

`dataset=paper` replays the real log, read from the official split CSVs shipped as package data
(`repro/reference/official_splits/`, byte-exact copies of the official research code's `data/Tools_script/`):
every real recording gets a simulated twin with the same `sample_id` (its start time), ball count, end time and
splits, and the split CSVs written for the twins are byte-identical to the official ones (same rows, order,
`json_path` prefix and line endings).

Settings the real log does not cover (another distribution, counts above 10, another total) get a synthetic log
made the way the real one was (docs/official_code.md §10): one block of recordings per count, in
order 1 -> max_count, each recording lasting about 11.6 s per ball, with the real log's pauses between
recordings and between blocks.

A *placement epoch* is a run of consecutive recordings (in time) of the same count: the experimenter lays out
another set of balls when the count changes, so that is when the lab is re-placed (`repro.sim.lab`).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime as dt
import io
import math
from collections.abc import Iterable, Sequence
from importlib import resources
from pathlib import Path, PurePosixPath

import numpy as np

from repro.data.format import DATA_DIR_NAME, metadata_relpath, parse_collection_time, sample_id_for
from repro.data.splits import (
    TRAIN,
    TRAIN_5,
    TRAIN_10,
    TRAIN_50,
    VAL,
    WRITTEN_SPLITS,
    plan_splits,
    split_csv_name,
)

OFFICIAL_JSON_PREFIX = "scratch/Ball_counting_CNN/"  # the cluster path in the official CSVs' json_path
SAMPLE_ID_FORMAT = "%Y%m%d_%H%M%S_%f"

# The synthetic log's pace, measured on the real one (docs/official_code.md §10): median duration about 11.6 s per ball
# with a spread of about +-20 %; pauses between recordings of a block: median 21 s, long-tailed (95th percentile
# 213 s), with an occasional break of hours (10 breaks over one hour in 1175 gaps); 1-4 minutes between blocks.
SYNTHETIC_START = dt.datetime(2025, 6, 20, 17, 55, 0)
SECONDS_PER_BALL = 11.6
DURATION_SD_LOG = 0.2
MIN_DURATION_S = 1.5
PAUSE_MEDIAN_S = 21.0
PAUSE_SD_LOG = 1.3
LONG_BREAK_P = 10 / 1175
LONG_BREAK_H = (1.0, 9.0)
BLOCK_GAP_S = (60.0, 240.0)


@dataclasses.dataclass(frozen=True)
class LogEntry:
    """One recording of the log."""

    sample_id: str
    ball_count: int
    start: dt.datetime
    end: dt.datetime
    splits: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        return (self.end - self.start).total_seconds()


@dataclasses.dataclass(frozen=True)
class CsvLayout:
    """How a log's split CSVs are written: each split's rows in order, the json_path prefix, the line ending."""

    rows: dict[str, tuple[str, ...]]  # split -> sample ids in file order
    json_prefix: str = ""
    line_endings: dict[str, str] = dataclasses.field(default_factory=dict)  # split -> "\n" or "\r\n"


@dataclasses.dataclass(frozen=True)
class CollectionLog:
    entries: tuple[LogEntry, ...]  # in time order
    layout: CsvLayout
    source: str  # "official" or "synthetic"

    def __post_init__(self) -> None:
        ids = [e.sample_id for e in self.entries]
        if len(set(ids)) != len(ids):
            raise ValueError("the log lists a sample_id twice")

    def by_id(self) -> dict[str, LogEntry]:
        return {e.sample_id: e for e in self.entries}

    def counts(self) -> dict[int, int]:
        out: dict[int, int] = {}
        for e in self.entries:
            out[e.ball_count] = out.get(e.ball_count, 0) + 1
        return dict(sorted(out.items()))

    def epochs(self) -> list[int]:
        """Placement epoch of each entry: a new epoch starts whenever the count differs from the previous
        recording's (time order)."""
        out, epoch = [], -1
        previous = None
        for e in self.entries:
            if e.ball_count != previous:
                epoch += 1
                previous = e.ball_count
            out.append(epoch)
        return out

    def epoch_starts(self) -> list[dt.datetime]:
        """Start time of each entry's placement epoch."""
        starts: dict[int, dt.datetime] = {}
        epochs = self.epochs()
        for e, k in zip(self.entries, epochs, strict=True):
            starts.setdefault(k, e.start)
        return [starts[k] for k in epochs]


def parse_sample_id(sample_id: str) -> dt.datetime:
    try:
        return dt.datetime.strptime(sample_id, SAMPLE_ID_FORMAT)
    except ValueError as err:
        raise ValueError(f"sample_id {sample_id!r} is not a start time YYYYMMDD_HHMMSS_micro") from err


def official_csv_bytes() -> dict[str, bytes]:
    """The official split CSVs as shipped (split -> file bytes)."""
    folder = resources.files("repro.reference") / "official_splits"
    return {s: (folder / split_csv_name(s)).read_bytes() for s in WRITTEN_SPLITS}


def log_from_csvs(files: dict[str, bytes]) -> CollectionLog:
    """A log from split CSVs in the official format (split -> bytes)."""
    entries: dict[str, LogEntry] = {}
    splits_of: dict[str, list[str]] = {}
    rows: dict[str, tuple[str, ...]] = {}
    endings: dict[str, str] = {}
    prefixes = set()
    for split, data in files.items():
        text = data.decode()
        endings[split] = "\r\n" if "\r\n" in text else "\n"
        ids = []
        for row in csv.DictReader(io.StringIO(text, newline="")):
            sid = row["sample_id"]
            ids.append(sid)
            splits_of.setdefault(sid, []).append(split)
            json_path = row["json_path"]
            prefixes.add(json_path[: json_path.index(DATA_DIR_NAME)] if DATA_DIR_NAME in json_path else "")
            if sid not in entries:
                entries[sid] = LogEntry(
                    sample_id=sid,
                    ball_count=int(row["ball_count"]),
                    start=parse_sample_id(sid),
                    end=parse_collection_time(row["collection_time"]),
                    splits=(),
                )
        rows[split] = tuple(ids)
    if len(prefixes) > 1:
        raise ValueError(f"the split CSVs use several json_path prefixes: {sorted(prefixes)}")
    order = {s: i for i, s in enumerate(WRITTEN_SPLITS)}
    full = [
        dataclasses.replace(e, splits=tuple(sorted(splits_of[sid], key=order.__getitem__)))
        for sid, e in entries.items()
    ]
    full.sort(key=lambda e: e.start)
    layout = CsvLayout(rows=rows, json_prefix=prefixes.pop() if prefixes else "", line_endings=endings)
    return CollectionLog(entries=tuple(full), layout=layout, source="official")


def official_log() -> CollectionLog:
    """The real collection log (1188 recordings, 20-26 June 2025)."""
    return log_from_csvs(official_csv_bytes())


def synthetic_log(counts: dict[int, int], seed: int) -> CollectionLog:
    """A log that follows the real protocol: blocks of one count each, in order, at the real pace; splits from
    `repro.data.splits.plan_splits` (val drawn from the same block as training, as in the real log)."""
    rng = np.random.default_rng([seed, 104729])
    planned = plan_splits(counts, seed)
    entries: list[LogEntry] = []
    clock = SYNTHETIC_START
    for n in sorted(counts):
        block = [p for p in planned if p.ball_count == n]
        for k, p in enumerate(block):
            if k == 0 and entries:
                clock += dt.timedelta(seconds=float(rng.uniform(*BLOCK_GAP_S)))
            elif k > 0:
                pause = PAUSE_MEDIAN_S * math.exp(PAUSE_SD_LOG * rng.standard_normal())
                if rng.random() < LONG_BREAK_P:
                    pause += 3600.0 * rng.uniform(*LONG_BREAK_H)
                clock += dt.timedelta(seconds=pause)
            start = clock.replace(microsecond=int(rng.integers(1, 1_000_000)))
            duration = max(
                MIN_DURATION_S, SECONDS_PER_BALL * n * math.exp(DURATION_SD_LOG * rng.standard_normal())
            )
            end = start + dt.timedelta(seconds=round(duration, 6))
            if end.microsecond == 0:  # keep isoformat's microseconds, as in the real log
                end += dt.timedelta(microseconds=1)
            entries.append(LogEntry(sample_id_for(start), n, start, end, _with_train_5(p.splits, p, block)))
            clock = end
    rows: dict[str, list[str]] = {s: [] for s in WRITTEN_SPLITS}
    for e in sorted(entries, key=lambda e: (e.ball_count, e.sample_id)):
        for s in e.splits:
            rows[s].append(e.sample_id)
    layout = CsvLayout(
        rows={s: tuple(v) for s, v in rows.items()}, line_endings=dict.fromkeys(WRITTEN_SPLITS, "\n")
    )
    return CollectionLog(entries=tuple(entries), layout=layout, source="synthetic")


def _with_train_5(splits: tuple[str, ...], planned, block) -> tuple[str, ...]:
    """train_5: per count, the first half (at least one) of train_10, as in the official files."""
    if TRAIN_10 not in splits:
        return splits
    t10 = [p.index for p in block if TRAIN_10 in p.splits]
    if planned.index in t10[: max(1, len(t10) // 2)]:
        return (*splits, TRAIN_5)
    return splits


def csv_text(log: CollectionLog, split: str, documents: dict[str, dict]) -> bytes:
    """One split CSV of `log`, its rows built from the written sequence documents (sample_id -> JSON)."""
    ending = log.layout.line_endings.get(split, "\n")
    lines = ["json_path,sample_id,ball_count,sequence_length,collection_time,folder_name,relative_path"]
    for sid in log.layout.rows.get(split, ()):
        doc = documents[sid]
        rel = metadata_relpath(doc["ball_count"], sid)
        lines.append(
            ",".join(
                [
                    f"{log.layout.json_prefix}{PurePosixPath(DATA_DIR_NAME) / rel}",
                    sid,
                    str(doc["ball_count"]),
                    str(doc["sequence_length"]),
                    str(doc["collection_time"]),
                    rel.parts[0],
                    str(rel),
                ]
            )
        )
    return (ending.join(lines) + ending).encode()


def read_documents(data_root: Path, entries: Iterable[LogEntry]) -> dict[str, dict]:
    import json

    return {
        e.sample_id: json.loads((data_root / str(metadata_relpath(e.ball_count, e.sample_id))).read_text())
        for e in entries
    }


def select(log: CollectionLog, sample_ids: Sequence[str]) -> list[LogEntry]:
    """The entries named by `sample_ids`, with a clear error for an unknown one."""
    table = log.by_id()
    missing = [s for s in sample_ids if s not in table]
    if missing:
        raise ValueError(f"sample_id(s) not in the {log.source} log: {', '.join(missing[:5])}")
    return [table[s] for s in sample_ids]


__all__ = [
    "TRAIN",
    "TRAIN_10",
    "TRAIN_50",
    "VAL",
    "CollectionLog",
    "CsvLayout",
    "LogEntry",
    "csv_text",
    "log_from_csvs",
    "official_log",
    "synthetic_log",
]
