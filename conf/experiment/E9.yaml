# @package _global_
# Table 1, E9: embodied, ImageNet-pretrained encoder, intact joints, random curriculum.
defaults:
  - override /model: embodied

row: E9
model:
  pretrained: true
data:
  curriculum: random
  joint_shuffle: false
