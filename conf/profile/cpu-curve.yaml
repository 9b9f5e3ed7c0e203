# @package _global_
# The rest of Table 1 on a 2-core CPU: the data-efficiency curve (E3, E6, V1, V2 at 10, 50 and 100 % data) and
# the sorted curricula (E1 easy-to-hard, E2 hard-to-easy) at 10 % with two seeds; the 50 and 100 % cells with one
# seed (E3: two), the 10 % cells with the cpu profile's three. Everything else is the cpu profile (its recipe, 64 px,
# precision), and the budget is the cpu profile's 10 % cell in optimizer steps: 750 steps at every fraction (250
# epochs at 10 %, 50 at 50 %, 25 at 100 %), validated every 15 steps (every 5 epochs at 10 %, every epoch at 50
# and 100 %: 50, 50 and 25 validations, enough for the convergence rule, which cannot judge 5), so the 10 % cells
# of E3, E6, V1 and V2 are the cpu profile's own runs (one run key) and only the new cells train.
# Equal steps, not the paper's equal epochs: the paper's 250 epochs at 100 % data are 7500 steps, ten times this
# budget (paper_figures/cpu-curve/README.md, with its measured wall time; paper_figures/arms/README.md "The gap
# decomposed"). One seed at 50 and 100 % (2048) for E6, V1 and V2: three would triple its hours on two cores; E3
# has a second (4096) there, because claim 9 reads E3's jPCA at every fraction and a claim needs two seeds. Early stop
# (callbacks=early_stop) stays off: at 750 steps the 10 % runs are still learning when the budget ends, and
# enabling it would give every cell a new run key. Outputs in paper_figures/cpu-curve/.
defaults:
  - cpu
  - _self_
profile_name: cpu-curve
experiment_name: repro-cpu   # the cpu profile's MLflow experiment: a cell both profiles hold is one run
budget:
  steps: 750
  val_every_steps: 15
grid:
  rows: [E3, E6, V1, V2, E1, E2]
  fractions: [0.1, 0.5, 1.0]
  seeds: [2048, 4096, 8192]     # at 10 %: the cpu profile's cells, its three seeds
  by_fraction:                  # at 50 and 100 %: one seed
    0.5: {seeds: [2048]}
    1.0: {seeds: [2048]}
  by_row:                       # the curricula: 10 % only, two seeds (the claims need two)
    E3: {by_fraction: {0.5: {seeds: [2048, 4096]}, 1.0: {seeds: [2048, 4096]}}}   # claim 9 at 50 and 100 %
    E1: {fractions: [0.1], seeds: [2048, 4096]}
    E2: {fractions: [0.1], seeds: [2048, 4096]}
table:
  out_dir: ${repo_root:}/paper_figures/cpu-curve
