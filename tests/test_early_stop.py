"""The early stop on plateau (`callbacks=early_stop`, `repro.training.callbacks.PlateauStop`): it stops where the
convergence rule's patience says the run has plateaued, no sooner, not at chance unless asked, records the stop
in the run, and enters the run key only when it is on."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
import torch
from mlflow.tracking import MlflowClient
from omegaconf import OmegaConf

from repro.config import compose
from repro.tracking.identity import run_key
from repro.training import convergence
from repro.training.callbacks import PlateauStop
from tests.conftest import tiny_lightning_fit, write_fake_dataset

VAL_COUNTS = np.repeat(
    np.arange(1, 11), [40, 20, 14, 10, 8, 7, 6, 5, 4, 3]
)  # majority class: 40 of 117 = 34 %


def _stop(**settings) -> PlateauStop:
    return PlateauStop(SimpleNamespace(tracker=None, run_id="r"), **settings)


def _history(epochs: int, best: int, every: int = 5, acc: float = 0.8) -> pd.DataFrame:
    """Validations every `every` epochs: the loss falls to its lowest at `best`, then rises a little."""
    index = [e for e in range(every, epochs + 1, every)]
    loss = [1.0 - 0.5 * min(e, best) / best + 0.001 * max(0, e - best) for e in index]
    return pd.DataFrame({"val/loss": loss, "val/true_final_accuracy": [acc] * len(index)}, index=index)


def test_it_stops_at_the_first_validation_where_patience_holds():
    """Best epoch 50, validated every 5 epochs: at epoch E the window is the last ceil(0.35 E) epochs, and the
    rule asks that the best precede it and that it hold 6 validations. E = 75: window 49-75, best inside;
    E = 80: window 53-80 (validations 55..80: six), best before it: the first stop."""
    stop = _stop()
    stops = [e for e in range(55, 120, 5) if stop.plateau(_history(e, best=50), VAL_COUNTS) is not None]
    assert stops[0] == 80
    reason = stop.plateau(_history(80, best=50), VAL_COUNTS)
    assert (
        "best epoch 50 and highest val/true_final_accuracy (epoch 5) have stood through the last 35 %"
        in reason
    )
    # the rule read after the run agrees: a run stopped there is a plateau by patience
    d = convergence.diagnose(_history(80, best=50), VAL_COUNTS)
    assert d.status == convergence.CONVERGED and d.best_epoch == 50


def test_its_fraction_and_minimum_are_config_values_with_the_rules_defaults():
    assert _stop().patience_fraction == convergence.ConvergenceRule().patience_fraction
    assert _stop(min_epochs=100).plateau(_history(95, best=50), VAL_COUNTS) is None
    assert _stop(min_epochs=100).plateau(_history(100, best=50), VAL_COUNTS) is not None
    # a longer patience waits longer: at 50 %, best 50 needs E - 50 >= E / 2
    half = _stop(patience_fraction=0.5)
    assert [e for e in (95, 100, 105) if half.plateau(_history(e, best=50), VAL_COUNTS)] == [100, 105]
    with pytest.raises(ValueError, match="patience_fraction"):
        _stop(patience_fraction=1.5)


def test_a_recent_best_or_a_plateau_at_chance_does_not_stop_it():
    assert _stop().plateau(_history(200, best=195), VAL_COUNTS) is None  # the trend test's case: not patience
    # an old best with a recent peak: not patience either
    late_peak = _history(200, best=50)
    late_peak.loc[190, "val/true_final_accuracy"] = 0.9
    assert convergence.diagnose(late_peak, VAL_COUNTS).status == convergence.CONVERGED  # no significant rise
    assert _stop().plateau(late_peak, VAL_COUNTS) is None
    at_chance = _history(200, best=50, acc=0.35)  # the majority class: still in the latent period
    assert _stop().plateau(at_chance, VAL_COUNTS) is None
    assert _stop(stop_unlearned=True).plateau(at_chance, VAL_COUNTS).startswith("not learned")


def test_the_key_changes_only_when_it_is_on(monkeypatch, tmp_path):
    monkeypatch.setenv("REPRO_RUNS_DIR", str(tmp_path))
    cell = ["profile=cpu", "experiment=E3", "data.fraction=0.1", "seed=2048", "trainer.precision=32-true"]

    def key(*overrides: str) -> str:
        return run_key(OmegaConf.to_container(compose("train", [*cell, *overrides]), resolve=True), "fp")

    off, on = key(), key("callbacks=early_stop")
    assert on != off
    assert (
        key("callbacks=early_stop", "callbacks.early_stop.patience_fraction=0.35") == on
    )  # the rule's value
    assert key("callbacks=early_stop", "callbacks.early_stop.patience_fraction=0.5") != on
    assert key("callbacks=early_stop", "callbacks.early_stop.min_epochs=100") != on
    assert key("callbacks=early_stop", "callbacks.early_stop=null") == off


@pytest.mark.slow
def test_a_tiny_run_on_a_constructed_plateau_stops_early_and_records_it(tmp_path, monkeypatch):
    """A learning rate of 0 keeps the network, so the validation loss is the same at every epoch and its best
    is epoch 1. Validated every epoch at 80 % patience, the first stop is the first epoch E with the best before
    the window (E - 1 >= 0.8 E) and 6 validations in it (ceil(0.8 E) >= 6): epoch 7 of 12."""
    from repro.training.train import train

    runs = tmp_path / "runs"
    monkeypatch.setenv("REPRO_RUNS_DIR", str(runs))
    data = write_fake_dataset(tmp_path / "fake", total=24)
    overrides = [
            "profile=smoke", f"dataset.out_dir={data}", "experiment=V1", "tracking.system_metrics=false",
            "callbacks=early_stop", "callbacks.early_stop.patience_fraction=0.8",
            "callbacks.early_stop.stop_unlearned=true", "optim.lr=0", "trainer.max_epochs=12",
            "trainer.check_val_every_n_epoch=1", "tracking.capture_epochs=[]", "tracking.keep_checkpoints=true",
    ]  # fmt: skip
    cfg = compose("train", overrides)  # fmt: skip
    expected = next(e for e in range(2, 13) if e - 1 >= 0.8 * e and math.ceil(0.8 * e) >= 6)
    assert expected == 7
    result = train(cfg)
    client = MlflowClient(f"sqlite:///{runs / 'mlflow.db'}")
    run = client.get_run(result.run_id)
    assert run.info.status == "FINISHED"
    tags = run.data.tags
    assert (tags["early_stop"], tags["early_stop_epoch"]) == ("plateau", str(expected))
    assert "best epoch 1 and highest" in tags["early_stop_reason"]
    assert "have stood through the last 80 %" in tags["early_stop_reason"]
    assert run.data.params["callbacks.early_stop.patience_fraction"] == "0.8"
    assert (
        max(m.step for m in client.get_metric_history(result.run_id, "val/loss")) == expected
    )  # no epoch after
    last = torch.load(Path(cfg.tracking.checkpoint_dir) / result.run_key / "last.ckpt", weights_only=False)
    assert last["epoch"] == expected - 1  # 0-based: the stop's epoch was checkpointed as the last
    arts = [a.path for a in client.list_artifacts(result.run_id, "hidden_states")]
    assert f"hidden_states/epoch_{expected:03d}.npz" in arts  # captured as the last epoch
    # The end-of-run diagnosis keeps the rule's 35 %: its window (epochs 5-7) holds 3 validations, too few to call
    # a plateau. With the rule's own fraction (the default) a stopped run is one the diagnosis calls a plateau.
    assert tags["convergence"] == convergence.STILL_LEARNING


@pytest.mark.slow  # it trains (the fast tier refuses that)
def test_the_last_checkpoint_holds_the_stop_epoch_and_follows_a_plateau(tmp_path):
    """`last.ckpt` (the resume point, `last.pt`) is written at every checkpoint epoch and at a stop, also when the
    validation loss did not improve (Lightning writes `last` only beside a new best checkpoint)."""
    import lightning as L

    from repro.training.callbacks import AtomicModelCheckpoint

    class StopAt5(L.Callback):
        def on_validation_end(self, trainer, pl_module):
            trainer.should_stop = trainer.current_epoch + 1 == 5

    saved: list[tuple[int, str]] = []

    class Recording(AtomicModelCheckpoint):
        def _save_checkpoint(self, trainer, filepath):
            saved.append((trainer.current_epoch + 1, Path(filepath).name))
            super()._save_checkpoint(trainer, filepath)

    ckpt = Recording(
        dirpath=tmp_path, filename="best", monitor="val/loss", mode="min", save_top_k=1, save_last=True,
        save_on_train_epoch_end=True, every_n_epochs=2, auto_insert_metric_name=False, enable_version_counter=False,
    )  # fmt: skip
    # the validation loss rises every epoch: the best stays epoch 1
    tiny_lightning_fit(
        [StopAt5(), ckpt], val_loss=lambda module, _: float(module.current_epoch), max_epochs=9
    )
    assert [e for e, name in saved if name == "last.ckpt"] == [2, 4, 5]  # every 2nd epoch, and the stop's
    assert [e for e, name in saved if name == "best.ckpt"] == [2]  # the first checkpoint epoch; never better
    assert torch.load(tmp_path / "last.ckpt", weights_only=False)["epoch"] == 4  # 0-based: the 5th
