# @package _global_
# What 2 CPU cores can do in an hour: the 10 % data comparison without pretraining (E1-E6, V1, V2), two seeds.
# Chosen from measurements (docs/grid.md): at 10 % data and the paper's learning rate the embodied model leaves its
# latent period after about 450 optimizer steps (150 epochs) on the simulated data, so 180 epochs at 64 px,
# validated every 5 epochs, at a constant learning rate (a cosine over 180 epochs anneals it before then).
profile_name: cpu
optim:
  scheduler: none
data:
  image_size: 64
trainer:
  max_epochs: 180
  check_val_every_n_epoch: 5
tracking:
  capture_epochs: [5, 50]       # captures happen at validation epochs (multiples of 5), plus best and last
grid:
  rows: [E1, E2, E3, E4, E5, E6, V1, V2]
  fractions: [0.1]
  seeds: [2048, 4096]
  parallel: 2
  threads_per_job: 1
