"""What a user meets with data paths: the missing-root message, check-data decoding every image, the cache
key following an image edited in place, and the dataset tag describing the data actually read."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from repro.data.cache import cache_key
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME
from repro.data.reader import dataset_label, decode_images, read_dataset


def test_missing_real_data_root_names_the_environment_variable_and_the_config_key(
    tmp_path, capsys, monkeypatch
):
    from repro.cli import main

    monkeypatch.setenv("REPRO_REAL_DATA", str(tmp_path / "nowhere"))
    assert main(["check-data", "dataset=real"]) == 1
    err = capsys.readouterr().err
    assert str(tmp_path / "nowhere" / DATA_DIR_NAME) in err and "data root folder not found" in err
    assert "REPRO_REAL_DATA" in err and "dataset.out_dir" in err and len(err.strip().splitlines()) == 1


def test_check_data_decodes_every_image_and_names_a_corrupt_one(fake_dataset: Path, capsys):
    from repro.cli import main

    dataset = read_dataset(fake_dataset / DATA_DIR_NAME)
    assert decode_images(dataset, progress=False) == dataset.n_frames
    victim = dataset.image_paths()[len(dataset.image_paths()) // 3]
    victim.write_bytes(b"\xff\xd8\xff" + b"\x00" * 200)  # a JPEG header and nothing decodable
    with pytest.raises(DatasetError, match=victim.name):
        decode_images(dataset, progress=False)
    argv = ["check-data", f"data.root={fake_dataset / DATA_DIR_NAME}",
            f"data.splits_dir={fake_dataset / 'Tools_script'}"]  # fmt: skip
    assert main(argv) == 1
    assert str(victim) in capsys.readouterr().err
    victim.write_bytes(b"")
    with pytest.raises(DatasetError, match="empty file"):
        decode_images(dataset, progress=False)


def test_image_edited_in_place_with_the_same_size_changes_cache_key_and_fingerprint(fake_dataset: Path):
    root = fake_dataset / DATA_DIR_NAME
    before = read_dataset(root)
    key, fingerprint = cache_key(before, 64), before.fingerprint()
    assert cache_key(read_dataset(root), 64) == key  # stable when nothing changed
    image = before.image_paths()[0]
    pixels = cv2.imread(str(image))
    size = image.stat().st_size
    for shift in range(1, 50):  # another picture whose JPEG has exactly the old size
        data = cv2.imencode(".jpg", np.roll(pixels, shift, axis=1))[1].tobytes()
        if len(data) == size:
            break
    else:
        data = bytes([image.read_bytes()[0]]) + bytes(255 - b for b in image.read_bytes()[1:])  # same size
    stat = image.stat()
    image.write_bytes(data)
    assert image.stat().st_size == size
    after = read_dataset(root)
    assert after.fingerprint() != fingerprint  # content hash: the run key changes too
    assert cache_key(after, 64) != key
    # the same bytes written back with the old modification time give the old fingerprint (content, not time)
    image.write_bytes(data)
    os.utime(image, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert read_dataset(root).fingerprint() == after.fingerprint()


def test_dataset_tag_is_the_data_actually_read(tmp_path: Path, fake_dataset: Path, monkeypatch):
    configured = tmp_path / "runs" / "data" / "sim" / DATA_DIR_NAME
    assert dataset_label(configured, "paper", configured) == "paper"
    assert dataset_label(fake_dataset / DATA_DIR_NAME, "paper", configured) == "custom"
    (fake_dataset / "manifest.json").write_text('{"generator": "repro simulate", "dataset_sha256": "x"}')
    assert dataset_label(fake_dataset / DATA_DIR_NAME, "paper", configured) == "simulated"


@pytest.mark.slow
def test_a_run_on_data_root_elsewhere_is_not_tagged_as_the_paper_dataset(tmp_path: Path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from repro.config import compose
    from repro.training.train import train
    from tests.conftest import write_fake_dataset

    data = write_fake_dataset(tmp_path / "mine", total=40)
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "runs"))
    cfg = compose(
        "train",
        [
            "profile=smoke",
            "dataset=paper",
            f"data.root={data / DATA_DIR_NAME}",
            f"data.splits_dir={data / 'Tools_script'}",
            "experiment=V1",
            "trainer.max_epochs=1",
            "tracking.system_metrics=false",
        ],  # fmt: skip
    )
    result = train(cfg)
    tags = MlflowClient(str(cfg.tracking.uri)).get_run(result.run_id).data.tags
    assert tags["dataset"] == "custom" and tags["data_root"] == str((data / DATA_DIR_NAME).resolve())
    shutil.rmtree(tmp_path / "runs", ignore_errors=True)
