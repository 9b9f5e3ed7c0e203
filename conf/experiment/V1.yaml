# @package _global_
# Table 1, V1: vision-only single image baseline, randomly initialised encoder.
defaults:
  - override /model: single_image

row: V1
model:
  pretrained: false
data:
  curriculum: random
