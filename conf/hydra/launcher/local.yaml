# Local processes in parallel (joblib/loky). `repro grid` sets n_jobs from grid.parallel or the core count.
defaults:
  - joblib

n_jobs: 2
prefer: processes
