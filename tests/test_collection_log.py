"""The collection log: the official CSVs replayed byte for byte, the synthetic log's protocol, the conditions."""

from __future__ import annotations

import datetime as dt
import hashlib
from pathlib import Path

import numpy as np
import pytest

from repro.data.collection_log import (
    csv_text,
    official_csv_bytes,
    official_log,
    parse_sample_id,
    synthetic_log,
)
from repro.data.format import sequence_document
from repro.data.generate.config import SimulateConfig
from repro.data.generate.plan import frame_timestamps, plan_jobs, recording_seed
from repro.data.splits import (
    PAPER_COUNTS,
    TRAIN,
    TRAIN_5,
    TRAIN_10,
    TRAIN_50,
    VAL,
    WRITTEN_SPLITS,
    sequence_counts,
)

SHARED_SPLITS = Path(__file__).resolve().parents[2] / "shared" / "reference" / "official_splits"


def _documents(log):
    return {
        e.sample_id: sequence_document(
            e.sample_id,
            e.ball_count,
            e.end,
            ["x"] * (e.ball_count + 1),
            [[0.0] * 7] * (e.ball_count + 1),
            list(range(e.ball_count + 1)),
            [0.0] * (e.ball_count + 1),
        )
        for e in log.entries
    }


def test_the_shipped_official_csvs_are_the_published_bytes():
    from importlib import resources

    sums_file = resources.files("repro.reference") / "official_splits" / "SHA256SUMS"
    sums = dict(line.split()[::-1] for line in sums_file.read_text().splitlines())
    shipped = official_csv_bytes()
    for split, data in shipped.items():
        assert hashlib.sha256(data).hexdigest() == sums[f"ball_counting_dataset_{split}.csv"]
    assert b"\r\n" in shipped[TRAIN_10] and b"\r\n" not in shipped[TRAIN]
    if SHARED_SPLITS.is_dir():  # and they are the reference copies beside the clone
        assert sums_file.read_bytes() == (SHARED_SPLITS / "SHA256SUMS").read_bytes()


def test_official_log_holds_every_real_recording_once_in_time_order():
    log = official_log()
    assert len(log.entries) == 1188
    assert log.counts() == PAPER_COUNTS
    starts = [e.start for e in log.entries]
    assert starts == sorted(starts)
    assert all(e.end > e.start for e in log.entries)
    by_split = {s: sum(s in e.splits for e in log.entries) for s in WRITTEN_SPLITS}
    assert by_split == {TRAIN: 946, TRAIN_50: 472, TRAIN_10: 94, TRAIN_5: 46, VAL: 242}
    assert not any(VAL in e.splits and TRAIN in e.splits for e in log.entries)


def test_split_csvs_written_from_the_twins_documents_are_byte_identical_to_the_official_ones():
    log = official_log()
    docs = _documents(log)
    official = official_csv_bytes()
    for split in WRITTEN_SPLITS:
        assert csv_text(log, split, docs) == official[split], split


def test_a_changed_document_changes_the_csv():
    log = official_log()
    docs = _documents(log)
    first = log.layout.rows[VAL][0]
    docs[first]["collection_time"] = "2025-06-21T00:00:00.000001"
    assert csv_text(log, VAL, docs) != official_csv_bytes()[VAL]


def test_placement_epochs_follow_the_count_blocks_and_the_strays():
    log = official_log()
    epochs = log.epochs()
    assert epochs[0] == 0 and epochs == sorted(epochs)
    # Ten count blocks, the 3-ball block split by the stray 4-ball recording, plus the stray 1-ball one.
    assert max(epochs) + 1 == 13
    for e, k, prev in zip(log.entries[1:], epochs[1:], log.entries, strict=False):
        assert (k != epochs[log.entries.index(prev)]) == (e.ball_count != prev.ball_count)


def test_synthetic_log_follows_the_protocol():
    counts = sequence_counts("balanced", 12, 240)
    log = synthetic_log(counts, seed=3)
    assert log.counts() == counts
    # One block per count, in order.
    assert [e.ball_count for e in log.entries] == sorted(e.ball_count for e in log.entries)
    assert max(log.epochs()) + 1 == 12
    per_ball = np.array([e.duration_s / e.ball_count for e in log.entries])
    assert 9 < np.median(per_ball) < 14
    assert all(b.start >= a.end for a, b in zip(log.entries, log.entries[1:], strict=False))
    assert synthetic_log(counts, seed=3) == log
    assert synthetic_log(counts, seed=4) != log


def test_sample_id_is_the_start_time():
    assert parse_sample_id("20250620_185247_695732") == dt.datetime(2025, 6, 20, 18, 52, 47, 695732)
    with pytest.raises(ValueError, match="20250620-1852"):
        parse_sample_id("20250620-1852")


@pytest.mark.parametrize("conditions", ["as_recorded", "shuffled", "fixed"])
def test_conditions_assign_donor_times_without_looking_at_the_count(conditions, tmp_path):
    jobs = plan_jobs(SimulateConfig(out_dir=tmp_path, conditions=conditions))
    own = [j.sample_id for j in jobs]
    donors = [j.conditions_from for j in jobs]
    if conditions == "as_recorded":
        assert donors == own
    elif conditions == "shuffled":
        assert sorted(donors) == sorted(own)  # the same variety
        assert np.mean([d != s for d, s in zip(donors, own, strict=True)]) > 0.99
        # No relation to the count: a donor's count predicts the recording's count at chance level only.
        count = {j.sample_id: j.ball_count for j in jobs}
        agree = np.mean([count[d] == j.ball_count for d, j in zip(donors, jobs, strict=True)])
        expected = sum((n / len(jobs)) ** 2 for n in PAPER_COUNTS.values())
        assert abs(agree - expected) < 0.05
    else:
        assert len(set(donors)) == 1
    # Seeds come from the recording's own sample_id whatever the conditions.
    assert all(j.seed == recording_seed(0, j.sample_id) for j in jobs)


def test_frame_timestamps_span_the_real_duration(tmp_path):
    jobs = plan_jobs(SimulateConfig(out_dir=tmp_path))
    for job in jobs[::97]:
        ts = frame_timestamps(job)
        assert len(ts) == job.ball_count + 1
        assert np.all(np.diff(ts) > 0)
        assert 0 < job.entry.duration_s - (ts[-1] - ts[0]) <= 0.5 + 1e-6


def test_unknown_sample_ids_and_conditions_are_refused(tmp_path):
    with pytest.raises(ValueError, match="not in the official log: 20990101_000000_000001"):
        plan_jobs(SimulateConfig(out_dir=tmp_path, sample_ids=("20990101_000000_000001",)))
    with pytest.raises(ValueError, match="dataset.conditions='sunny'"):
        SimulateConfig(out_dir=tmp_path, conditions="sunny")


def test_the_week_gallery_shows_one_recording_per_count_from_its_main_block(tmp_path):
    from repro.data.week_gallery import block_examples

    jobs = plan_jobs(SimulateConfig(out_dir=tmp_path))
    examples = block_examples(jobs)
    assert [j.ball_count for j in examples] == list(range(1, 11))
    # The 1-ball stray recorded on 25 June is not the example of its count; each example lies in its count's
    # largest placement epoch.
    for job in examples:
        epochs = [j.epoch for j in jobs if j.ball_count == job.ball_count]
        assert epochs.count(job.epoch) == max(epochs.count(e) for e in set(epochs))


def test_sample_ids_read_as_integers_by_the_command_line_are_restored(tmp_path):
    # `dataset.sample_ids=[20250620_185247_695732]` reaches the config as an int (Hydra's digit separators).
    cfg = SimulateConfig(out_dir=tmp_path, sample_ids=(20250620185247695732, "20250620_191938_135966"))
    assert cfg.sample_ids == ("20250620_185247_695732", "20250620_191938_135966")
    assert [j.sample_id for j in plan_jobs(cfg)] == ["20250620_185247_695732", "20250620_191938_135966"]
