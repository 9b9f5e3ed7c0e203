# @package _global_
# Table 1, E8: embodied, ImageNet-pretrained encoder, intact joints, hard-to-easy curriculum.
defaults:
  - override /model: embodied

row: E8
model:
  pretrained: true
data:
  curriculum: hard_to_easy
  joint_shuffle: false
