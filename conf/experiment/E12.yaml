# @package _global_
# Table 1, E12: embodied, ImageNet-pretrained encoder, shuffled joints, random curriculum.
defaults:
  - override /model: embodied

row: E12
model:
  pretrained: true
data:
  curriculum: random
  joint_shuffle: true
