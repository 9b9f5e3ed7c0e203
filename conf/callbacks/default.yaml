# The callbacks of a training run, in the order Lightning calls them (repro.training.callbacks,
# repro.training.convergence). `repro.training.build.callbacks_from_config` instantiates each entry; a key set to
# ??? is given at fit time: `run` (the run's `repro.tracking.lifecycle.TrackedRun`: its MLflow run and checkpoint
# folder) and `dirpath` (that checkpoint folder). An entry set to null is left out (`callbacks.rng_state=null`).
metrics:                        # every epoch's metrics, the best epoch's as best/*, the confusion matrices
  _target_: repro.training.callbacks.EpochMetricsLogger
  run: ???
early_stop: null                # off; `callbacks=early_stop` (conf/callbacks/early_stop.yaml) stops a plateaued run.
                                # Here, before hidden_states and checkpoint: they see the stop at its epoch
hidden_states:                  # LSTM hidden states and visual features at these validation epochs
  _target_: repro.training.callbacks.HiddenStateCapture
  run: ???
  epochs: ${tracking.capture_epochs}
  best: ${tracking.capture_best}
  last: ${tracking.capture_last}
rng_state:                      # the global RNGs in the checkpoint: a resumed run draws what an uninterrupted one does
  _target_: repro.training.callbacks.RNGState
validate_last_epoch:            # the last epoch is validated whatever check_val_every_n_epoch is
  _target_: repro.training.callbacks.ValidateLastEpoch
convergence:                    # after the last validation: docs/training.md "Convergence"
  _target_: repro.training.callbacks.ConvergenceDiagnostic
  run: ???
checkpoint:                     # last.ckpt (to resume) and best.ckpt (lowest validation loss)
  _target_: repro.training.callbacks.AtomicModelCheckpoint
  dirpath: ???
  filename: best
  monitor: val/loss
  mode: min
  save_top_k: 1
  save_last: true
  # Saved at the end of the training epoch, after its validation, so that a resumed run starts from a clean epoch
  # boundary. Lightning's default with `check_val_every_n_epoch` > 1 saves at validation end, mid-way through the
  # epoch's end, and a run resumed from there diverges from an uninterrupted one (tests/test_training.py).
  save_on_train_epoch_end: true
  every_n_epochs: ${tracking.checkpoint_every_n_epochs}   # and at the last epoch
  auto_insert_metric_name: false
  enable_version_counter: false
