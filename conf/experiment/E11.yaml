# @package _global_
# Table 1, E11: embodied, ImageNet-pretrained encoder, shuffled joints, hard-to-easy curriculum.
defaults:
  - override /model: embodied

row: E11
model:
  pretrained: true
data:
  curriculum: hard_to_easy
  joint_shuffle: true
