# @package _global_
# Table 1, E7: embodied, ImageNet-pretrained encoder, intact joints, easy-to-hard curriculum.
defaults:
  - override /model: embodied

row: E7
model:
  pretrained: true
data:
  curriculum: easy_to_hard
  joint_shuffle: false
