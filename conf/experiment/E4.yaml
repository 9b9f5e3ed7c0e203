# @package _global_
# Table 1, E4: embodied, randomly initialised encoder, shuffled joints, easy-to-hard curriculum.
defaults:
  - override /model: embodied

row: E4
model:
  pretrained: false
data:
  curriculum: easy_to_hard
  joint_shuffle: true
