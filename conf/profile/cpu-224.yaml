# @package _global_
# Table 1's 10 % column at the paper's image size (224 px frames, a 6x6 map before the encoder's pooling) on a
# CPU: the cpu profile's recipe in every other respect (250 epochs, LSTM dropout 0.3, Adam 1e-4, batch 32, a
# constant learning rate, validation and checkpoint selection every 5 epochs, bf16 autocast where the CPU has
# native bf16 and fp32 elsewhere, V2 in fp32), so that each cell sits beside its 64 px cell with the image size
# the only difference. Rows: the paper's E3, E6, V1 and V2, and the three nulls of the claims, the frames-only
# E3-frames, the joints-only E3-joints (no visual encoder: it never encodes a frame) and the clock-only E3-clock
# (constant frames: one frame encoded per batch, repro.training.modules.EmbodiedModule); three seeds.
# A frame-encoding run costs about 12 times its 64 px run on a CPU; the grid prints its own estimate, measured on
# the machine, before it starts, and it resumes: a finished cell is never trained again (docs/grid.md).
defaults:
  - cpu
  - _self_
profile_name: cpu-224
experiment_name: repro-cpu-224
data:
  image_size: 224
grid:
  rows: [E3, E6, V1, V2, E3-frames, E3-joints, E3-clock]
  fractions: [0.1]
  seeds: [2048, 4096, 8192]
  parallel: 2
  threads_per_job: 1
table:
  out_dir: ${repo_root:}/paper_figures/cpu-224
  against: cpu                  # vs_cpu.md: each cell beside its 64 px cell, at every reading and selection
