# @package _global_
# The paper's settings (Methods "Training"): 224 px frames, 250 epochs, batch 32. Meant for a GPU.
profile_name: paper
data:
  image_size: 224
  num_workers: 4
trainer:
  max_epochs: 250
tracking:
  capture_epochs: [1, 6, 30]    # the official analysis used epochs 6, 30 and 250
grid:
  parallel: 1
