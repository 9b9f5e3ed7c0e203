# @package _global_
# Table 1, V3: vision-only single image baseline, ImageNet-pretrained encoder.
defaults:
  - override /model: single_image

row: V3
model:
  pretrained: true
data:
  curriculum: random
