"""The recordings `repro simulate` makes: one `Job` per entry of the collection log, with its own seed, the lab
conditions it takes (its own time's, another recording's, or one for all) and its frames' timestamps."""

from __future__ import annotations

import dataclasses
import datetime as dt
from typing import Any

import numpy as np

from repro.data.collection_log import CollectionLog, LogEntry, official_log, select, synthetic_log
from repro.data.generate.config import SimulateConfig, check_conditions
from repro.data.splits import sequence_counts

# The real log's clock is the lab's local time, British Summer Time; frame timestamps are POSIX seconds of it.
LAB_TIMEZONE = dt.timezone(dt.timedelta(hours=1), "BST")
FRAME_TAIL_S = 0.5  # from the last frame to the end of a recording (the log's collection_time), at most


@dataclasses.dataclass(frozen=True)
class Job:
    """One recording to make: the log entry and whose time (and placement epoch) its lab conditions come from."""

    entry: LogEntry
    seed: tuple[int, ...]
    conditions_from: str  # sample_id of the recording whose time gives the conditions
    conditions_time: dt.datetime
    epoch: int
    epoch_start: dt.datetime

    @property
    def sample_id(self) -> str:
        return self.entry.sample_id

    @property
    def ball_count(self) -> int:
        return self.entry.ball_count

    @property
    def splits(self) -> tuple[str, ...]:
        return self.entry.splits

    @property
    def start(self) -> dt.datetime:
        return self.entry.start


def collection_log(cfg: SimulateConfig) -> CollectionLog:
    if cfg.uses_official_log:
        return official_log()
    return synthetic_log(sequence_counts(cfg.distribution, cfg.max_count, cfg.total), cfg.seed)


def recording_seed(seed: int, sample_id: str) -> tuple[int, ...]:
    """A recording's seed from its sample_id alone (date, time, microseconds), so it can be regenerated alone."""
    day, clock, micro = sample_id.split("_")
    return (int(seed), int(day), int(clock), int(micro))


def plan_jobs(cfg: SimulateConfig, log: CollectionLog | None = None) -> list[Job]:
    """One job per log entry (time order). `as_recorded`: the conditions of its own time and placement epoch;
    `shuffled`: those of another recording, by a random permutation of the log (same variety, no relation to the
    count); `fixed`: those of one recording for all."""
    log = log or collection_log(cfg)
    entries = log.entries
    epochs, epoch_starts = log.epochs(), log.epoch_starts()
    n = len(entries)
    if cfg.conditions == "as_recorded":
        donors = np.arange(n)
    elif cfg.conditions == "shuffled":
        donors = np.random.default_rng([cfg.seed, 49157]).permutation(n)
    elif cfg.conditions == "fixed":
        ids = [e.sample_id for e in entries]
        if cfg.fixed_sample_id is None:
            k = n // 2
        elif cfg.fixed_sample_id in ids:
            k = ids.index(cfg.fixed_sample_id)
        else:
            raise ValueError(
                f"dataset.fixed_sample_id={cfg.fixed_sample_id!r} is not in the {log.source} log"
            )
        donors = np.full(n, k)
    else:  # a name that no rule above handles is refused, never taken for one of them
        check_conditions(cfg.conditions)
        raise ValueError(f"dataset.conditions={cfg.conditions!r} has no rule in plan_jobs")
    jobs = [
        Job(
            entry=e,
            seed=recording_seed(cfg.seed, e.sample_id),
            conditions_from=entries[d].sample_id,
            conditions_time=entries[d].start,
            epoch=epochs[d],
            epoch_start=epoch_starts[d],
        )
        for e, d in zip(entries, donors, strict=True)
    ]
    if cfg.sample_ids:
        wanted = {e.sample_id for e in select(log, cfg.sample_ids)}
        jobs = [j for j in jobs if j.sample_id in wanted]
    return jobs


def frame_timestamps(job: Job) -> list[float]:
    """POSIX seconds of the N + 1 frames, spread over the recording's real duration: the home frame at the start,
    the visits at random intervals (each about the same length), the last one shortly before the end."""
    n = job.ball_count
    rng = np.random.default_rng([*job.seed, 15485863])
    duration = job.entry.duration_s
    tail = min(FRAME_TAIL_S, 0.05 * duration)
    steps = rng.gamma(6.0, 1.0, size=n)
    offsets = np.concatenate([[0.0], np.cumsum(steps) / steps.sum() * (duration - tail)])
    t0 = job.start.replace(tzinfo=LAB_TIMEZONE).timestamp()
    return [round(t0 + float(t), 6) for t in offsets]


def lab_conditions(job: Job, lab: Any) -> Any:
    """The job's `repro.sim.lab.LabConditions`: the lab at its donor's time, in its donor's placement epoch."""
    return lab.conditions(
        job.conditions_time.replace(tzinfo=None),
        job.epoch,
        job.epoch_start.replace(tzinfo=LAB_TIMEZONE),
    )
