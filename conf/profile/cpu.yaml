# @package _global_
# The 10 % data comparison on a 2-core CPU, from nothing: without pretraining, three seeds (as the paper), rows E3 (random order), E6 (shuffled joints), V1 (single image) and V2
# (sequence pooling), and beside them five catalogue variants: the official code's baselines V1-allframes and
# E6-within, the joints-only E3-joints, the frames-only E3-frames and the clock-only E3-clock (constant inputs:
# the claims' null) (repro/experiments.py). The recipe is the paper's where the paper says
# it (250 epochs, LSTM dropout 0.3, Adam 1e-4, batch 32, no gate, a constant learning rate as the authors' own
# real-data runs; the official trainer's cosine is `scheduler=cosine`); the one departure is validation (and best-checkpoint selection)
# every 5 epochs instead of every epoch: within one run validated every epoch, selecting among every fifth
# validation changed the reported accuracy by 0.0 points, at 1.6x less wall time. The runs that decided each
# choice are in paper_figures/arms/README.md "The recipe" (`repro arms arms.study=recipe`). 64 px frames (the paper: 224).
# Wall time: two runs at a time, each with one thread. An embodied run took 10-11 minutes on a 2-core AMD EPYC
# with AVX2 only (fp32), 17-24 on a slower AVX2 machine, 7 minutes for 300 epochs on one with AMX (bf16) and
# about 5 minutes on an AMD EPYC with AVX512-BF16 (bf16), so the whole grid (27 runs) takes from about 70 minutes
# to 4 hours; 'grid.rows=[E3,E6,V1,V2]' (the paper's rows, no variants) takes under half of it. The grid prints
# its own estimate, measured on the machine, before it starts (docs/grid.md).
# The sorted curricula (E1, E2, and E4, E5 with shuffled joints) are left out: the hour does not hold them;
# profile cpu-curve runs E1 and E2 at 10 % beside the 50 and 100 % columns (conf/profile/cpu-curve.yaml). bf16 autocast on CPUs with
# native bf16 (AMX / AVX512-BF16), fp32 elsewhere, except for the sequence-pooling model (V2), which stays in fp32:
# over full runs against fp32, bf16 kept E3 and V1 (mean paired differences -0.3 and +1.3 points) but put V2
# 2.1 points lower in 4 of 4 paired runs, enough to move the E3 - V2 comparison (docs/training.md "Benchmark").
# Whether each run converged is recorded per run (repro.training.convergence) and marked in every table.
profile_name: cpu
data:
  image_size: 64
trainer:
  max_epochs: 250
  check_val_every_n_epoch: 5
  precision: ${oc.select:"cpu_precision_by_model.${model.kind}",auto-bf16}
cpu_precision_by_model:         # model kinds that keep another precision than auto-bf16 (see above)
  sequence_pooling: 32-true
tracking:
  capture_epochs: [5, 50]       # captures happen at validation epochs (multiples of 5), plus best and last
grid:
  rows: [E3, E6, V1, V2, E6-within, V1-allframes, E3-joints, E3-frames, E3-clock]
  fractions: [0.1]
  seeds: [2048, 4096, 8192]
  parallel: 2
  threads_per_job: 1
