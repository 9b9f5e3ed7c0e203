# @package _global_
# Table 1, V4: vision-only sequence pooling baseline, ImageNet-pretrained encoder.
defaults:
  - override /model: sequence_pooling

row: V4
model:
  pretrained: true
data:
  curriculum: random
