# repro train [key=value ...]: one training run (one row of Table 1 at one data fraction and seed).
defaults:
  - dataset: paper
  - data: default
  - profile: cpu
  - _self_
seed: 2048
