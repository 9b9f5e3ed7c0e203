# @package _global_
# What 2 CPU cores can do in under an hour, from nothing: the 10 % data comparison without pretraining, two seeds,
# rows E3 (random order), E6 (shuffled joints), V1 (single image) and V2 (sequence pooling). Chosen from learning
# curves measured on the simulated twin of the real log (docs/grid.md, 2026-12-16): at 10 % data, 64 px and the
# paper's learning rate, V1 and V2 reach their lowest validation loss by epoch 45-95 and E3 by epoch 140-190 (it
# leaves its latent period at about epoch 60), after which the validation loss rises (overfitting); so 300
# epochs (900 optimizer steps), validated every 5, at a constant learning rate. The sorted curricula (E1, E2, and
# E4, E5 with shuffled joints) are left out: E1 leaves its latent period only at about epoch 150 and was still
# rising at epoch 300 (best epochs 265 and 290), so they need more epochs than the hour holds; run them with
# `repro grid profile=cpu 'grid.rows=[E1,E2]' trainer.max_epochs=...` (docs/grid.md). bf16 autocast on CPUs with
# native bf16 (AMX / AVX512-BF16), fp32 elsewhere, except for the sequence-pooling model (V2), which stays in fp32:
# over full runs against fp32, bf16 kept E3 and V1 (mean paired differences -0.3 and +1.3 points) but put V2
# 2.1 points lower in 4 of 4 paired runs, enough to move the E3 - V2 comparison (docs/training.md "Benchmark").
# Whether each run converged is recorded per run (repro.training.convergence) and marked in every table.
defaults:
  - override /scheduler: constant
profile_name: cpu
data:
  image_size: 64
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 5
  precision: ${oc.select:"cpu_precision_by_model.${model.kind}",auto-bf16}
cpu_precision_by_model:         # model kinds that keep another precision than auto-bf16 (see above)
  sequence_pooling: 32-true
tracking:
  capture_epochs: [5, 50]       # captures happen at validation epochs (multiples of 5), plus best and last
grid:
  rows: [E3, E6, V1, V2]
  fractions: [0.1]
  seeds: [2048, 4096]
  parallel: 2
  threads_per_job: 1
