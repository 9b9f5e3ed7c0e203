# @package _global_
# Table 1, E6: embodied, randomly initialised encoder, shuffled joints, random curriculum.
defaults:
  - override /model: embodied

row: E6
model:
  pretrained: false
data:
  curriculum: random
  joint_shuffle: true
