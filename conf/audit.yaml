# repro audit-data [dataset=...]: count information that simple readouts find in a dataset (docs/simulation.md).
defaults:
  - dataset: paper
  - _self_
# For a simulated dataset: the lab conditions to audit side by side, one column each (missing ones are simulated
# first). A recorded dataset (dataset=real) is audited as it is.
conditions: [as_recorded, shuffled, fixed]
simulate_missing: true
workers: 2        # simulation workers, for conditions not yet simulated
progress: true
out_dir: paper_figures   # data_audit.md and data_audit.csv
