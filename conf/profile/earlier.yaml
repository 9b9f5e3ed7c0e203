# @package _global_
# The recipe of the authors' earlier pipeline, whose real-data training logs are the package's anchor
# (repro/reference/real_curves.csv, docs/anchor.md): rows E0 (the earlier embodied model, 7 z-scored joints,
# batch 16) and V0 (its single-image CNN on every real frame, batch 4 sequences = about 17 frames, where the
# earlier trainer drew 16 frames), Adam 1e-4 with weight decay 1e-5 (conf/train.yaml), a constant learning rate,
# 350 epochs, validation every epoch, gradient clipping at 1.0 (conf/trainer/default.yaml). Frames at 64 px on a
# CPU; the earlier pipeline's 224 px is one override away (`data.image_size=224`, the GPU path).
# Beside them its two ablations (`Model_embodiment_ablation.py`): E0-count (E0 without its joint head, lambda 0)
# and E0-frames (frames only: no joints read, nothing fed back), on E0's recipe; the ablation script's own
# defaults are cosine annealing over 300 epochs (`scheduler=cosine trainer.max_epochs=300`; docs/models.md).
# The grid trains the 10 and 50 % cells (the real logs' 5 and 20 % are not splits of this package).
defaults:
  - cpu
  - override /scheduler: constant
  - _self_
profile_name: earlier
trainer:
  max_epochs: 350
  check_val_every_n_epoch: 1
tracking:
  capture_epochs: [1, 50]
grid:
  rows: [E0, V0, E0-count, E0-frames]
  fractions: [0.1, 0.5]
  seeds: [2048]
table:
  out_dir: ${repo_root:}/paper_figures/earlier
