# @package _global_
# What 2 CPU cores can do: smaller frames and fewer epochs (docs/profiles.md has the measurements).
profile_name: cpu
data:
  image_size: 96
trainer:
  max_epochs: 40
tracking:
  capture_epochs: [1, 10]
