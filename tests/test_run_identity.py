"""The run identity: what keeps a run's key (locations, output, launch and speed options) and what changes it (the
data, a training setting, a class path, the dataset condition); and a store written under an older key scheme gets
its runs re-keyed, so that a run of the same meaning is still found."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from repro.config import compose, conf_dir
from repro.tracking.client import Tracker
from repro.tracking.identity import (
    CONDITION_TAG,
    KEY_SCHEME,
    KEY_SCHEME_TAG,
    RUN_KEY_TAG,
    run_identity,
    run_key,
    run_tags,
)
from repro.tracking.migration import upgrade_run_keys

FINGERPRINT = "manifest:" + "ab" * 32
CELL = ["profile=cpu", "experiment=E3", "data.fraction=0.1", "seed=2048"]


def key_of(overrides: list[str], fingerprint: str = FINGERPRINT) -> str:
    cfg = OmegaConf.to_container(compose("train", [*CELL, *overrides]), resolve=True)
    return run_key(cfg, fingerprint)


@pytest.fixture
def base_key(monkeypatch) -> str:
    monkeypatch.delenv("REPRO_RUNS_DIR", raising=False)
    monkeypatch.delenv("REPRO_ROOT", raising=False)
    return key_of([])


def test_moving_the_clone_or_the_runs_folder_keeps_the_key(base_key, monkeypatch, tmp_path):
    real_conf = conf_dir()
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path / "elsewhere" / "runs"))
    moved = OmegaConf.to_container(compose("train", CELL), resolve=True)
    assert moved["data"]["root"].startswith(str(tmp_path))  # the paths did move
    assert run_key(moved, FINGERPRINT) == base_key
    monkeypatch.setenv("REPRO_ROOT", str(tmp_path / "clone"))
    monkeypatch.setenv("REPRO_CONF_DIR", str(real_conf))
    assert key_of([]) == base_key


@pytest.mark.parametrize(
    "override",
    [
        "grid.parallel=7",
        "grid.threads_per_job=4",
        "grid.rows=[E3]",
        "table.out_dir=/tmp/somewhere",
        "table.paper_csv=/tmp/paper.csv",
        "run_name=my-run",
        "experiment_name=other",
        "tracking.uri=sqlite:////tmp/x.db",
        "tracking.capture_epochs=[2]",
        "trainer.enable_progress_bar=false",
        "trainer.accelerator=cpu",
        "trainer.enable_model_summary=true",
        "speed.channels_last=true",
        "speed.compile=true",
        "callbacks.hidden_states.epochs=[3]",
        "data.num_workers=3",
        "data.cache_dir=/tmp/cache",
        "dataset.out_dir=/tmp/data",
        "model.weights_path=/tmp/alexnet.pth",
        "hydra/launcher=submitit_local",
    ],
)
def test_output_launch_and_location_options_keep_the_key(base_key, override):
    assert key_of([override]) == base_key


@pytest.mark.parametrize(
    "override",
    [
        "optim.lr=0.001",
        "scheduler=cosine",
        "scheduler.factor=0.5",
        "trainer.max_epochs=7",
        "trainer.check_val_every_n_epoch=1",
        "model.joint_loss_weight=1.0",
        "model.pretrained=true",
        "data.image_size=128",
        "data.batch_size=8",
        "data.curriculum=easy_to_hard",
        "data.joint_shuffle_mode=within_sequence",
        "dataset.max_count=12",
        "data.fraction=0.5",
        "seed=4096",
        "experiment=V1",
    ],
)
def test_a_training_setting_or_cell_change_gives_a_new_key(base_key, override):
    assert key_of([override]) != base_key


@pytest.mark.parametrize(
    ("section", "other"),
    [
        ("optim", "torch.optim.SGD"),
        ("model", "repro.models.SequencePoolingClassifier"),
        ("data", "my_package.OtherDataModule"),
        ("scheduler", "torch.optim.lr_scheduler.LinearLR"),
        ("trainer", "my_package.OtherTrainer"),
    ],
)
def test_another_class_gives_a_new_key(base_key, section, other):
    """Every `_target_` the run key takes: another optimiser, network, data, schedule or trainer class is another
    experiment (the key used to leave them out, so SGD was "already finished" as Adam)."""
    cfg = OmegaConf.to_container(compose("train", CELL), resolve=True)
    assert cfg[section]["_target_"] != other
    assert key_of([f"{section}._target_={other}"]) != base_key
    assert run_identity(cfg, FINGERPRINT)[section]["_target_"] == cfg[section]["_target_"]


def test_other_data_gives_a_new_key(base_key):
    assert key_of([], "manifest:" + "cd" * 32) != base_key
    assert key_of([], "content:" + "ab" * 32) != base_key


def test_the_dataset_condition_is_a_factor_and_a_tag(base_key):
    """`dataset.conditions` (as_recorded | shuffled | fixed): as_recorded is the default and keeps the key."""
    assert key_of(["++dataset.conditions=as_recorded"]) == base_key
    keys = {key_of([f"++dataset.conditions={c}"]) for c in ("as_recorded", "shuffled", "fixed")}
    assert len(keys) == 3
    cfg = OmegaConf.to_container(compose("train", [*CELL, "++dataset.conditions=shuffled"]), resolve=True)
    tags = run_tags(cfg, FINGERPRINT)
    assert (tags["row"], tags["fraction"], tags["seed"], tags[CONDITION_TAG]) == (
        "E3",
        "0.1",
        "2048",
        "shuffled",
    )
    assert tags[KEY_SCHEME_TAG] == KEY_SCHEME
    identity = run_identity(cfg, FINGERPRINT)
    assert identity["condition"] == "shuffled" and identity["dataset"]["fingerprint"] == FINGERPRINT
    assert "/" not in json.dumps(identity["data"])  # no paths
    default = run_tags(OmegaConf.to_container(compose("train", CELL), resolve=True), FINGERPRINT)
    assert default[CONDITION_TAG] == "as_recorded"


def test_a_store_from_before_the_identity_is_rekeyed_from_each_run_config(tmp_path: Path):
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    cfg = OmegaConf.to_container(compose("train", CELL), resolve=True)
    old = tracker.create_run(
        "oldkey0123456789abcd", "E3-10pct-s2048", {"row": "E3", "dataset_fingerprint": FINGERPRINT}, {}
    )
    tracker.log_dict(old, cfg, "config.json")
    tracker.terminate(old, "FINISHED")
    bare = tracker.create_run("bare", "no-config", {"row": "E3", "dataset_fingerprint": FINGERPRINT}, {})
    assert tracker.find_runs(run_key(cfg, FINGERPRINT)) == []
    assert upgrade_run_keys(tracker) == 1
    found = tracker.find_runs(run_key(cfg, FINGERPRINT))
    assert [r.info.run_id for r in found] == [old]
    tags = found[0].data.tags
    assert tags["repro.run_key_v1"] == "oldkey0123456789abcd" and tags[CONDITION_TAG] == "as_recorded"
    assert tracker.run(bare).data.tags[RUN_KEY_TAG] == "bare"  # no config: left as it was
    assert upgrade_run_keys(Tracker(tracker.uri, tmp_path / "art", "repro-cpu")) == 0  # once only


# The cpu profile's recipe when those configs were logged: a constant rate over 300 epochs (the profile's: 250).
OLD_CPU_RECIPE = ["scheduler=constant", "trainer.max_epochs=300"]
OLD_CONFIGS = json.loads((Path(__file__).parent / "data" / "configs_key_scheme_2.json").read_text())
OLD_CELLS = {
    "cpu_E3": [*CELL, *OLD_CPU_RECIPE],
    "paper_V1": ["profile=paper", "experiment=V1", "data.fraction=0.5", "seed=4096", "scheduler=cosine"],
}


@pytest.mark.parametrize("name", sorted(OLD_CELLS))
def test_a_finished_run_of_key_scheme_2_is_rekeyed_and_found_under_todays_key(tmp_path: Path, name: str):
    """`tests/data/configs_key_scheme_2.json`: the config that key scheme 2 logged for a cell (before the class
    paths were in the key and the scheduler had its own section: `optim.scheduler: none` in the cpu profile,
    `cosine` in the paper's) and the key it had. Re-keyed, the run is found under the key that today's config of
    the same cell gives, and `repro train` skips it."""
    old = OLD_CONFIGS[name]
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    tags = {"row": old["config"]["row"], "dataset_fingerprint": FINGERPRINT, KEY_SCHEME_TAG: "2"}
    run = tracker.create_run(old["key"], name, tags, {})
    tracker.log_dict(run, old["config"], "config.json")
    tracker.terminate(run, "FINISHED")
    today = OmegaConf.to_container(compose("train", OLD_CELLS[name]), resolve=True)
    key = run_key(today, FINGERPRINT)
    assert key != old["key"] and tracker.find_runs(key) == []
    assert upgrade_run_keys(tracker) == 1
    (found,) = tracker.find_runs(key)
    assert found.info.run_id == run and found.info.status == "FINISHED"
    assert found.data.tags["repro.run_key_v2"] == old["key"] and found.data.tags[KEY_SCHEME_TAG] == KEY_SCHEME


def test_a_run_of_key_scheme_2_with_another_meaning_is_not_found_under_todays_key(tmp_path: Path):
    """Re-keying keeps meanings apart: the old cpu E3 run (constant learning rate) is not a cosine run."""
    old = OLD_CONFIGS["cpu_E3"]
    tracker = Tracker(f"sqlite:///{tmp_path / 'mlflow.db'}", tmp_path / "art", "repro-cpu")
    tags = {"row": "E3", "dataset_fingerprint": FINGERPRINT, KEY_SCHEME_TAG: "2"}
    run = tracker.create_run(old["key"], "E3", tags, {})
    tracker.log_dict(run, old["config"], "config.json")
    upgrade_run_keys(tracker)
    assert tracker.find_runs(key_of(["scheduler=cosine", "trainer.max_epochs=300"])) == []
    assert [r.info.run_id for r in tracker.find_runs(key_of(OLD_CPU_RECIPE))] == [run]


@pytest.mark.parametrize("resolved", ["bf16-mixed", "32-true"])
def test_a_run_is_tagged_with_the_precision_it_trains_in(monkeypatch, resolved):
    """`auto-bf16` becomes bf16-mixed or 32-true by the machine's CPU: the tag records which, so a table can say
    which precision each number used (the setting alone does not)."""
    import repro.tracking.settings as settings
    from repro.tracking.identity import PRECISION_TAG
    from repro.tracking.reader import RunRecord

    monkeypatch.setattr(settings, "trainer_precision", lambda settings: resolved)
    cfg = OmegaConf.to_container(compose("train", [*CELL, "trainer.precision=auto-bf16"]), resolve=True)
    tags = run_tags(cfg, FINGERPRINT)
    assert tags[PRECISION_TAG] == resolved
    assert (
        run_tags({**cfg, "trainer": {**cfg["trainer"], "precision": "32-true"}}, FINGERPRINT)[PRECISION_TAG]
        == "32-true"
    )
    params = {"trainer.precision": "auto-bf16"}
    assert RunRecord("r", "E3", 0.1, 2048, params=params, tags=tags).precision == resolved
    assert RunRecord("r", "E3", 0.1, 2048, params=params).precision == "auto-bf16 (unresolved)"
