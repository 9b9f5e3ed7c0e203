# repro train [key=value ...]: one training run (one row of Table 1 at one data fraction and seed).
#   repro train experiment=E9 data.fraction=0.1 seed=2048 profile=cpu
defaults:
  - _self_                      # first, so that experiment and profile files override the values below
  - dataset: paper
  - data: default
  - model: embodied
  - trainer: default             # the Lightning Trainer's arguments (conf/trainer/default.yaml)
  - scheduler: constant          # the learning-rate schedule: constant | cosine (conf/scheduler/; paper_figures/arms/README.md "The recipe")
  - callbacks: default           # the run's Lightning callbacks (conf/callbacks/default.yaml)
  - experiment: null
  - profile: cpu
  - override hydra/job_logging: none   # the jobs print their own lines; no second copy through logging

seed: 2048                      # the paper reports 3 seeds; the official grid used 2048 and 4096
row: custom                     # Table 1 row, set by the experiment files (E1..E12, V1..V4)
experiment_name: repro-${profile_name}   # MLflow experiment: one per profile
run_name: null                  # default: <row>-<fraction>pct-s<seed>

optim:                          # Methods "Training" and the official trainer (docs/official_code.md §5)
  _target_: torch.optim.Adam    # instantiated with the model's parameters (repro.training.modules)
  lr: 1.0e-4
  weight_decay: 1.0e-5          # L2 inside Adam (not AdamW)
  betas: [0.9, 0.999]

budget:                         # a run's length in optimizer steps instead of epochs (docs/training.md "Budget")
  steps: null                   # null: trainer.max_epochs; N: ceil(N / steps per epoch) epochs at the run's fraction
  val_every_steps: null         # null: trainer.check_val_every_n_epoch; N: every max(1, floor(N / steps per epoch)) epochs

speed:                          # speed options of the module, not Trainer arguments (repro.training.speed); measured
  channels_last: false          # in `make bench` (docs/training.md, "Benchmark"); not part of the run key
  compile: false                # torch.compile of the visual encoder

tracking:
  uri: sqlite:///${runs_dir:}/mlflow.db
  artifact_root: ${runs_dir:}/mlartifacts
  checkpoint_dir: ${runs_dir:}/checkpoints
  # The `last` checkpoint (for resuming) and the `best` one are written at the end of every n-th epoch and of the
  # last epoch. By default with validation: the best checkpoint can only change when the run validates, and at
  # 64 px on a CPU writing the 86 MB checkpoint cost more than the epoch's 3 training steps (docs/training.md
  # "Benchmark"). A run resumed after a kill repeats at most n-1 epochs (the same metrics: tests/test_training.py).
  checkpoint_every_n_epochs: ${trainer.check_val_every_n_epoch}
  capture_epochs: [1, 30]       # hidden states written at these epochs, plus best and last
  capture_best: true
  capture_last: true
  system_metrics: true
  system_metrics_interval_s: 10
  skip_finished: true           # a FINISHED run with the same run key is not trained again
  resume: true                  # an interrupted run continues from its last checkpoint
  ui_host: 127.0.0.1             # `make mlflow-ui` listens on this machine only
  ui_port: 5000
  keep_checkpoints: false       # keep the full Lightning checkpoints (runs/checkpoints/<key>) after a run finishes

table:                          # `repro table`: Table 1 from the MLflow store
  paper_csv: ${repo_root:}/repro/reference/paper_table1.csv
  out_dir: ${repo_root:}/paper_figures
  # How Table 1 reads a run's accuracy (repro/readings.py; docs/discrepancies.md "The read-out"):
  reading: last_real            # last_real: the last real frame (paper, official ranking) | padded_final | all_steps
  selection: best               # best: lowest validation loss (the kept checkpoint) | last: last epoch | late: mean of the last 20 % of validations | max (optimistic)
  against: null                # a profile whose 10 % plain cells sit beside this one's, paired (vs_<profile>.md; cpu-224: cpu)

anchor:                         # `repro anchor`: the twin against the real recordings (repro/figures/anchor.py)
  out_dir: ${repo_root:}/paper_figures/anchor

arms:                           # `repro arms`: studies of single runs beside the grid (repro/grid/arms.py)
  study: recipe                 # recipe (paper_figures/arms/README.md "The recipe") | gap (the same, "The gap decomposed") | motor | resolution
  run: false                    # true: first train the study's arms that have no finished run

grid:                           # what `repro grid` sweeps (each profile sets its own)
  rows: ${experiment_rows:}       # every Table 1 row, from the catalogue (repro/experiments.py)
  fractions: [0.1, 0.5, 1.0]
  by_row: null                  # {row: {fractions: [...], seeds: [...], by_fraction: {f: {seeds: [...]}}}}: rows at other fractions or seeds (profile cpu-curve)
  by_fraction: null             # {fraction: {seeds: [...]}}: other seeds at a fraction (a row's by_row seeds win)
  seeds: [2048, 4096, 8192]
  parallel: null                # local processes at a time; null: cores / threads_per_job
  threads_per_job: null         # torch CPU threads per process; null: torch's default
  progress_every_s: 30
  estimate_steps: 5             # training steps of the slowest cell timed for the wall-time estimate; 0: none

hydra:
  run:
    dir: ${runs_dir:}/hydra/run/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${runs_dir:}/hydra/sweep/${profile_name}/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false
