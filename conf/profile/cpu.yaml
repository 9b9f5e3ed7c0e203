# @package _global_
# What 2 CPU cores can do in about an hour: the 10 % data comparison without pretraining (E1-E6, V1, V2), two
# seeds. Length from learning curves measured on the simulated twin of the real log (docs/grid.md, 2026-12-16):
# at 10 % data, 64 px and the paper's learning rate, V1 rises by epoch 45 and plateaus at about 50 % from epoch
# 60; E3 leaves its latent period at about epoch 60 (180 optimizer steps) and is still rising at epoch 95; so 300
# epochs (900 steps), validated every 5, at a constant learning rate. Whether each run converged is recorded per
# run (repro.training.convergence) and marked in every table.
profile_name: cpu
optim:
  scheduler: none
data:
  image_size: 64
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 5
tracking:
  capture_epochs: [5, 50]       # captures happen at validation epochs (multiples of 5), plus best and last
grid:
  rows: [E1, E2, E3, E4, E5, E6, V1, V2]
  fractions: [0.1]
  seeds: [2048, 4096]
  parallel: 2
  threads_per_job: 1
