# @package _global_
# Tiny and fast, for CI: the tiny simulated set, small frames, 2 epochs.
defaults:
  - override /dataset: tiny
data:
  image_size: 64
