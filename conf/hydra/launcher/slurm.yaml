# SLURM through hydra-submitit-launcher: one job per cell, `array_parallelism` at a time.
# Adjust partition / account to your cluster, e.g.
#   repro grid profile=paper launcher=slurm hydra.launcher.partition=gpu hydra.launcher.account=myproj
# Time and memory: `repro grid launcher=slurm` sets timeout_min and mem_gb of every job from its wall-time
# estimate of the slowest cell (repro.grid.launch.slurm_requests: 1.5 x its run time + 10 min; 1.5 x the measured
# peak host memory, at least 4 GB) and prints them. The two values below stand only where no estimate is made
# (grid.estimate_steps=0); `hydra.launcher.timeout_min=...` / `hydra.launcher.mem_gb=...` on the command line
# override the estimate's.
defaults:
  - submitit_slurm

timeout_min: 240          # without an estimate only (see above)
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32                # without an estimate only (see above)
partition: null
account: null
array_parallelism: 32
setup: []                 # e.g. ["source ~/.bashrc", "conda activate repro"]
