# @package _global_
# Table 1, E1: embodied, randomly initialised encoder, intact joints, easy-to-hard curriculum.
defaults:
  - override /model: embodied

row: E1
model:
  pretrained: false
data:
  curriculum: easy_to_hard
  joint_shuffle: false
