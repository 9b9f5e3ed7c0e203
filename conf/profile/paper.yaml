# @package _global_
# The paper's settings (Methods "Training"): 224 px frames, 250 epochs, batch 32. Meant for a GPU.
data:
  image_size: 224
