# @package _global_
# Table 1, E2: embodied, randomly initialised encoder, intact joints, hard-to-easy curriculum.
defaults:
  - override /model: embodied

row: E2
model:
  pretrained: false
data:
  curriculum: hard_to_easy
  joint_shuffle: false
