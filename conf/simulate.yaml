# repro simulate [key=value ...]: record the dataset in simulation, in the real data's format.
defaults:
  - dataset: paper
  - _self_
workers: 2        # worker processes, one renderer each; the output does not depend on it
progress: true
