# @package _global_
# Table 1, E10: embodied, ImageNet-pretrained encoder, shuffled joints, easy-to-hard curriculum.
defaults:
  - override /model: embodied

row: E10
model:
  pretrained: true
data:
  curriculum: easy_to_hard
  joint_shuffle: true
