# @package _global_
# Table 1, E3: embodied, randomly initialised encoder, intact joints, random curriculum.
defaults:
  - override /model: embodied

row: E3
model:
  pretrained: false
data:
  curriculum: random
  joint_shuffle: false
