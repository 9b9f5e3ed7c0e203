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


def _odd_frame(fake_dataset: Path, width: int, height: int, grayscale: bool) -> tuple[Path, str]:
    """Frame 1 of a 3-ball recording rewritten as another picture of `width` x `height`, grayscale or colour;
    returns its path and the recording's frame format in words."""
    victim = sorted((fake_dataset / DATA_DIR_NAME / "3_balls" / "images").iterdir())[0] / "frame_01.jpg"
    pixels = cv2.imread(str(victim))
    recording = f"{pixels.shape[1]}x{pixels.shape[0]} colour"
    pixels = cv2.resize(pixels, (width, height), interpolation=cv2.INTER_AREA)
    if grayscale:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2GRAY)
    assert cv2.imwrite(str(victim), pixels)
    return victim, recording


@pytest.mark.parametrize(
    ("width", "height", "grayscale", "said"),
    [(32, 24, True, "32x24 grayscale"), (32, 24, False, "32x24 colour"), (64, 48, True, "64x48 grayscale")],
)
def test_a_frame_of_another_size_or_colour_format_is_refused_by_check_data_and_the_cache(
    fake_dataset: Path, tmp_path: Path, capsys, width, height, grayscale, said
):
    from repro.cli import main
    from repro.data.cache import build_cache

    # 320x240 grayscale in a 640x480 colour recording, at the fake dataset's scale (64x48 frames).
    victim, recording = _odd_frame(fake_dataset, width, height, grayscale)
    assert recording == "64x48 colour"
    dataset = read_dataset(fake_dataset / DATA_DIR_NAME)
    with pytest.raises(
        DatasetError, match=f"frame 1 of .* is {said}; the recording's frames are {recording}"
    ) as info:
        decode_images(dataset, progress=False)
    assert info.value.path == victim
    argv = ["check-data", f"data.root={fake_dataset / DATA_DIR_NAME}",
            f"data.splits_dir={fake_dataset / 'Tools_script'}"]  # fmt: skip
    assert main(argv) == 1
    err = capsys.readouterr().err  # the decode progress bar, and one error line
    assert str(victim) in err and said in err and err.count("error:") == 1
    root = tmp_path / "cache"
    with pytest.raises(DatasetError, match=f"is {said}; the recording's frames are {recording}") as info:
        build_cache(dataset, 64, root, progress=False)
    assert info.value.path == victim
    assert list(root.iterdir()) == []  # nothing cached, not even a temporary folder


def test_a_recording_whose_frames_agree_passes_whatever_their_format(fake_dataset: Path, tmp_path: Path):
    from repro.data.cache import build_cache

    # every frame of one recording grayscale: that recording's format, so nothing is refused
    folder = sorted((fake_dataset / DATA_DIR_NAME / "2_balls" / "images").iterdir())[0]
    for path in folder.iterdir():
        assert cv2.imwrite(str(path), cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY))
    dataset = read_dataset(fake_dataset / DATA_DIR_NAME)
    assert decode_images(dataset, progress=False) == dataset.n_frames
    assert build_cache(dataset, 64, tmp_path / "cache", progress=False).frames.shape[0] == dataset.n_frames


def test_an_unknown_dataset_key_is_an_error_naming_the_file_and_the_key(capsys, tmp_path, monkeypatch):
    from repro.cli import main
    from repro.config import compose
    from repro.data.errors import DatasetConfigError
    from repro.data.generate.config import simulate_config

    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path))
    cfg = compose("simulate", ["dataset=tiny", "+dataset.jpeg_qualty=80"])
    with pytest.raises(
        DatasetConfigError, match=r"unknown key dataset\.jpeg_qualty; known keys: .*jpeg_quality"
    ):
        simulate_config(cfg.dataset)
    assert main(["simulate", "dataset=tiny", "+dataset.jpeg_qualty=80"]) == 1
    err = capsys.readouterr().err.strip()
    assert (
        err.startswith("error: conf/dataset/tiny.yaml: unknown key dataset.jpeg_qualty") and "\n" not in err
    )
    assert main(["simulate", "dataset=paper", "dataset.conditions=sunny"]) == 1
    err = capsys.readouterr().err.strip()
    assert err == (
        "error: conf/dataset/paper.yaml: dataset.conditions='sunny' is not a known condition; "
        "known: as_recorded, shuffled, fixed"
    )
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_the_generator_defaults_are_the_yaml(tmp_path, monkeypatch):
    from repro.config import compose, conf_dir
    from repro.data.generate import config

    # Every field left out of a SimulateConfig is conf/dataset/paper.yaml's (or conf/simulate.yaml's) value.
    paper = config.simulate_config(compose("simulate").dataset, workers=2, progress=True)
    assert config.SimulateConfig(out_dir=paper.out_dir) == paper
    # ... read from the YAML, not restated: a changed YAML changes the default
    conf = tmp_path / "conf"
    shutil.copytree(conf_dir(), conf)
    yaml = conf / "dataset" / "paper.yaml"
    yaml.write_text(yaml.read_text().replace("jpeg_quality: 95", "jpeg_quality: 80"))
    monkeypatch.setenv("REPRO_CONF_DIR", str(conf))
    config.yaml_defaults.cache_clear()
    try:
        assert config.SimulateConfig(out_dir=tmp_path).jpeg_quality == 80
    finally:
        monkeypatch.undo()
        config.yaml_defaults.cache_clear()
    assert config.SimulateConfig(out_dir=tmp_path).jpeg_quality == 95


def test_the_menagerie_copy_is_found_by_one_rule_that_the_panda_lookup_applies(tmp_path, monkeypatch):
    from repro.config import menagerie_root
    from repro.sim.robot import MENAGERIE_ROBOT, panda_model_path

    clone, copy = tmp_path / "clone", tmp_path / "shared" / "menagerie"
    (clone / "conf").mkdir(parents=True)
    monkeypatch.setenv("REPRO_ROOT", str(clone))
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    assert menagerie_root() is None  # no copy beside the clone: the package downloads the model
    (copy / MENAGERIE_ROBOT).mkdir(parents=True)
    assert menagerie_root() == copy  # the copy beside the clone, with nothing set (Makefile, CI, tests)
    assert panda_model_path().parent == copy / MENAGERIE_ROBOT
    mine = tmp_path / "mine"
    (mine / MENAGERIE_ROBOT).mkdir(parents=True)
    monkeypatch.setenv("MENAGERIE_ROOT", str(mine))
    assert (
        menagerie_root() == mine and panda_model_path().parent == mine / MENAGERIE_ROBOT
    )  # environment first


def test_package_versions_name_each_package_once_in_order():
    from importlib import metadata

    from repro.provenance import package_versions
    from repro.tracking.identity import TRACKED_PACKAGES
    from repro.tracking.identity import package_versions as tracked

    assert package_versions(["numpy", "no-such-distribution"]) == {
        "numpy": metadata.version("numpy"),
        "no-such-distribution": "not installed",
    }
    assert list(tracked()) == list(TRACKED_PACKAGES)
