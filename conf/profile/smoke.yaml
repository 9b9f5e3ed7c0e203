# @package _global_
# Tiny and fast, for CI: the tiny simulated set, small frames, 2 epochs.
defaults:
  - override /dataset: tiny
profile_name: smoke
data:
  image_size: 64
  batch_size: 8
trainer:
  max_epochs: 2
  enable_progress_bar: false
tracking:
  capture_epochs: [1]
  system_metrics_interval_s: 2
grid:
  rows: [E3, V1]
  fractions: [0.1]
  seeds: [2048, 4096]
  parallel: 2
  threads_per_job: 1
  progress_every_s: 5
table:
  out_dir: ${runs_dir:}/paper_figures_smoke   # smoke tables never overwrite paper_figures/
