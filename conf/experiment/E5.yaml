# @package _global_
# Table 1, E5: embodied, randomly initialised encoder, shuffled joints, hard-to-easy curriculum.
defaults:
  - override /model: embodied

row: E5
model:
  pretrained: false
data:
  curriculum: hard_to_easy
  joint_shuffle: true
