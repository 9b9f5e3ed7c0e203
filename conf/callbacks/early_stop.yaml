# The default callbacks and an early stop on plateau (repro.training.callbacks.PlateauStop; docs/training.md
# "Early stop"): `repro train callbacks=early_stop ...`, or `override /callbacks: early_stop` in a profile's
# defaults. At each validation the run's history so far goes through the convergence rule; the run stops when its
# best validation loss has stood through the last `patience_fraction` of the epochs so far (with the rule's
# 6 validations in that window). It changes where runs end, so its settings are in the run key; off, the keys
# are those of runs without it. The stop is recorded as tags early_stop, early_stop_epoch, early_stop_reason.
defaults:
  - default
  - _self_

early_stop:
  _target_: repro.training.callbacks.PlateauStop
  run: ???
  patience_fraction: null       # null: the convergence rule's (repro.training.convergence.ConvergenceRule, 35 %)
  min_epochs: null              # null: no minimum but the rule's own (6 validations in the window)
  stop_unlearned: false         # a plateau at chance (latent period, "not learned") does not stop the run
