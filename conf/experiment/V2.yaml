# @package _global_
# Table 1, V2: vision-only sequence pooling baseline, randomly initialised encoder.
defaults:
  - override /model: sequence_pooling

row: V2
model:
  pretrained: false
data:
  curriculum: random
