from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from repro.data.cache import FrameCache, build_cache, cache_path
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME
from repro.data.reader import read_dataset


def test_cache_holds_every_frame_resized_with_joints_labels_and_splits(fake_dataset: Path, tmp_path: Path):
    ds = read_dataset(fake_dataset / DATA_DIR_NAME)
    cache = build_cache(ds, 64, tmp_path / "cache", progress=False)
    assert cache.frames.shape == (ds.n_frames, 64, 64, 3) and cache.frames.dtype == np.uint8
    assert cache.n_sequences == len(ds.sequences)
    for i, sid in enumerate(cache.sample_ids):
        seq = ds.sequences[str(sid)]
        a, b = cache.offsets[i], cache.offsets[i + 1]
        assert b - a == seq.sequence_length and cache.ball_count[i] == seq.ball_count
        np.testing.assert_array_equal(cache.labels[a:b], seq.labels)
        np.testing.assert_allclose(cache.joints[a:b], seq.joints, rtol=1e-6)
        image = cv2.cvtColor(cv2.imread(str(seq.image_paths[0])), cv2.COLOR_BGR2RGB)
        expected = cv2.resize(image, (64, 64), interpolation=cv2.INTER_AREA)
        np.testing.assert_array_equal(cache.frames[a], expected)
    for split, ids in ds.splits.items():
        assert [str(s) for s in cache.sample_ids[cache.splits[split]]] == list(ids)


def test_cache_is_reused_and_keyed_by_size_and_content(fake_dataset: Path, tmp_path: Path):
    ds = read_dataset(fake_dataset / DATA_DIR_NAME)
    first = build_cache(ds, 64, tmp_path / "cache", progress=False)
    stamp = (first.path / "frames.npy").stat().st_mtime_ns
    again = build_cache(ds, 64, tmp_path / "cache", progress=False)
    assert again.path == first.path and (again.path / "frames.npy").stat().st_mtime_ns == stamp
    assert cache_path(ds, 72, tmp_path / "cache") != first.path
    # a changed sequence changes the key (no manifest in the fake dataset: content hash)
    json_path = next(iter(ds.sequences.values())).json_path
    json_path.write_text(json_path.read_text().replace('"timestamp": ', '"timestamp": 1', 1))
    assert cache_path(read_dataset(fake_dataset / DATA_DIR_NAME), 64, tmp_path / "cache") != first.path


def test_failed_build_leaves_nothing_behind(fake_dataset: Path, tmp_path: Path):
    ds = read_dataset(fake_dataset / DATA_DIR_NAME)
    broken = next(iter(ds.sequences.values())).image_paths[-1]
    broken.write_bytes(b"not a jpeg")
    root = tmp_path / "cache"
    with pytest.raises(DatasetError, match="cannot be read or decoded") as info:
        build_cache(ds, 64, root, progress=False)
    assert info.value.path == broken
    assert list(root.iterdir()) == []  # neither a cache nor a temporary folder


def test_load_rejects_a_folder_that_is_not_a_cache(tmp_path: Path):
    with pytest.raises(DatasetError, match="not a frame cache"):
        FrameCache.load(tmp_path)


def test_too_small_image_size_is_rejected(fake_dataset: Path, tmp_path: Path):
    with pytest.raises(ValueError, match="63 px"):
        build_cache(read_dataset(fake_dataset / DATA_DIR_NAME), 32, tmp_path)
