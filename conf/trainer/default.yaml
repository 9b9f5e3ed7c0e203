# The Lightning Trainer: every key is an argument of `_target_`, instantiated as it is by
# `repro.training.build.trainer_from_config` (with the run's callbacks and checkpoint folder). One value is ours:
# `precision: auto-bf16` is resolved there to bf16-mixed on a CPU with native bf16 (AMX / AVX512-BF16), else 32-true.
# Speed options that are not Trainer arguments live in `speed:` (conf/train.yaml).
_target_: lightning.pytorch.Trainer
max_epochs: 250
gradient_clip_val: 1.0
accelerator: auto
devices: 1
precision: 32-true
enable_progress_bar: true
deterministic: false
check_val_every_n_epoch: 1      # validation (and best-checkpoint selection) every n epochs
num_sanity_val_steps: 0
logger: false                   # metrics go to MLflow through the callbacks (conf/callbacks/default.yaml)
enable_model_summary: false
