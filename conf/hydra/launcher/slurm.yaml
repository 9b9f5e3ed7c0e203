# SLURM through hydra-submitit-launcher: one job per cell, `array_parallelism` at a time.
# Adjust partition / account / time to your cluster, e.g.
#   repro grid profile=paper launcher=slurm hydra.launcher.partition=gpu hydra.launcher.account=myproj
defaults:
  - submitit_slurm

timeout_min: 240          # 250 epochs of one cell at 224 px on one GPU fit well within this
nodes: 1
tasks_per_node: 1
gpus_per_node: 1
cpus_per_task: 8
mem_gb: 32
partition: null
account: null
array_parallelism: 32
setup: []                 # e.g. ["source ~/.bashrc", "conda activate repro"]
