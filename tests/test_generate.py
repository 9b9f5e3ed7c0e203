"""The simulated dataset generator: real format, byte-for-byte determinism across worker counts, resume
after an interruption, protection of an existing dataset."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME
from repro.data.generate import simulate
from repro.data.generate.config import SimulateConfig
from repro.data.reader import Ranges, read_dataset
from repro.data.splits import sequence_counts, split_sizes

pytestmark = pytest.mark.slow


def _cfg(out: Path, workers: int = 1, **kw) -> SimulateConfig:
    return SimulateConfig(
        out_dir=out, seed=5, workers=workers, width=96, height=72, total=20, progress=False, **kw
    )


def _tree(root: Path) -> dict[str, bytes]:
    skip = {"generation_timing.json"}  # wall time, deliberately outside the manifest
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name not in skip
    }


@pytest.fixture(scope="module")
def generated(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("gen") / "one"
    return out, simulate(_cfg(out, workers=1))


def test_generated_dataset_reads_back_with_the_planned_splits(generated):
    out, manifest = generated
    ds = read_dataset(out / DATA_DIR_NAME, ranges=Ranges.panda(10))  # the simulator's joints: within limits
    counts = sequence_counts(total=20)
    assert len(ds.sequences) == sum(counts.values()) == manifest["n_sequences"]
    sizes = split_sizes(counts)
    for split in ("train", "train_50", "train_10", "val"):
        assert ds.counts(split) == {n: sizes[n][split] for n in counts}
        assert manifest["split_counts"][split] == {str(n): sizes[n][split] for n in counts}
    seq = next(s for s in ds.sequences.values() if s.ball_count == 3)
    assert seq.joints.shape == (4, 7) and list(seq.labels) == [0, 1, 2, 3]
    assert manifest["files"] and all(len(v) == 64 for v in manifest["files"].values())
    assert manifest["packages"]["mujoco"] and manifest["settings"]["seed"] == 5


def test_same_seed_gives_the_same_bytes_with_two_workers(generated, tmp_path):
    out, manifest = generated
    parallel = simulate(_cfg(tmp_path / "two", workers=2))
    assert parallel["dataset_sha256"] == manifest["dataset_sha256"]
    assert _tree(tmp_path / "two") == _tree(out)


def test_interrupted_generation_resumes_to_the_same_dataset(generated, tmp_path):
    out, manifest = generated
    copy = tmp_path / "resumed"
    shutil.copytree(out, copy)
    # an interruption: some sequences never got their JSON, one image is missing, CSVs and manifest not written
    metas = sorted((copy / DATA_DIR_NAME).glob("*_balls/metadata/*.json"))
    for meta in metas[::3]:
        meta.unlink()
    next((copy / DATA_DIR_NAME).glob("2_balls/images/*/frame_01.jpg")).unlink()
    (copy / "manifest.json").unlink()
    shutil.rmtree(copy / "Tools_script")
    again = simulate(_cfg(copy, workers=2))
    assert again["dataset_sha256"] == manifest["dataset_sha256"]
    assert _tree(copy) == _tree(out)


def test_other_settings_in_an_existing_folder_are_refused_and_nothing_is_touched(generated, tmp_path):
    out, _ = generated
    copy = tmp_path / "kept"
    shutil.copytree(out, copy)
    before = _tree(copy)
    with pytest.raises(DatasetError, match="other settings") as info:
        simulate(SimulateConfig(out_dir=copy, seed=6, width=96, height=72, total=20, progress=False))
    assert "seed" in str(info.value)
    assert _tree(copy) == before
    assert json.loads((copy / "generation.json").read_text())["seed"] == 5


def test_a_recording_regenerated_alone_has_the_same_bytes(generated, tmp_path):
    out, _ = generated
    logged = json.loads((out / "manifest.json").read_text())["files"]
    some = sorted({p.split("/")[-1].split("_metadata")[0] for p in logged if p.endswith("_metadata.json")})[3]
    alone = tmp_path / "alone"
    result = simulate(_cfg(alone, workers=1, sample_ids=(some,)))
    assert result["missing"] > 0  # the rest of the log is not there, so no CSVs or manifest yet
    assert not (alone / "Tools_script").exists()
    written = {k: v for k, v in _tree(alone).items() if k != "generation.json"}
    assert written and all(some in k for k in written)
    original = _tree(out)
    assert all(original[k] == v for k, v in written.items())


def test_conditions_change_the_frames_but_not_the_log(generated, tmp_path):
    """Shuffled conditions plan the same log (recordings, counts, times and splits) with other recordings'
    conditions; three of those recordings, simulated with two workers, have the split CSVs' fields of the
    as-recorded ones and other frames."""
    from repro.data.collection_log import read_documents
    from repro.data.generate.plan import plan_jobs

    out, _ = generated
    other = tmp_path / "shuffled"
    recorded, shuffled = plan_jobs(_cfg(out)), plan_jobs(_cfg(other, conditions="shuffled"))
    assert [j.entry for j in shuffled] == [j.entry for j in recorded]
    moved = sorted((j for j in shuffled if j.conditions_from != j.sample_id), key=lambda j: j.ball_count)[:3]
    assert len(moved) == 3
    simulate(_cfg(other, workers=2, conditions="shuffled", sample_ids=tuple(j.sample_id for j in moved)))
    a, b = _tree(out), _tree(other)

    def csv_fields(root: Path) -> dict[str, tuple]:  # what a split CSV's row reads from a recording's JSON
        docs = read_documents(root / DATA_DIR_NAME, [j.entry for j in moved])
        return {s: (d["ball_count"], d["sequence_length"], d["collection_time"]) for s, d in docs.items()}

    assert csv_fields(other) == csv_fields(out)
    frames = [k for k in b if k.endswith(".jpg")]
    assert len(frames) == sum(j.ball_count + 1 for j in moved)
    assert sum(a[k] != b[k] for k in frames) > 0.9 * len(frames)
    name = next(k for k in b if k.endswith("_sim.json"))
    sim_a, sim_b = json.loads(a[name]), json.loads(b[name])
    assert sim_a["conditions_from"] == sim_a["sample_id"] != sim_b["conditions_from"]
    assert json.loads(b["generation.json"])["conditions"] == "shuffled"


def test_official_log_replayed_through_the_writer_gives_the_official_csvs(tmp_path):
    from repro.data.collection_log import official_csv_bytes
    from repro.data.format import SPLITS_DIR_NAME
    from repro.data.generate.plan import collection_log, plan_jobs
    from repro.data.generate.write import write_sequence, write_split_csvs
    from repro.data.splits import WRITTEN_SPLITS, split_csv_name
    from tests.conftest import fake_record

    cfg = SimulateConfig(out_dir=tmp_path, width=32, height=24)
    log = collection_log(cfg)
    assert log.source == "official"
    data_root = tmp_path / DATA_DIR_NAME
    for job in plan_jobs(cfg, log):
        write_sequence(job, fake_record(job.ball_count, job.seed, 8, 8), data_root)
    write_split_csvs(log, tmp_path / SPLITS_DIR_NAME, data_root)
    official = official_csv_bytes()
    for split in WRITTEN_SPLITS:
        assert (tmp_path / SPLITS_DIR_NAME / split_csv_name(split)).read_bytes() == official[split]
    ds = read_dataset(data_root)
    assert len(ds.sequences) == 1188
