# @package _global_
# What 2 CPU cores can do: smaller frames and fewer epochs (docs/profiles.md has the measurements).
data:
  image_size: 96
