"""MLflow tracking: what training writes to the store and what the tables and figures read from it, one module
per job (imported from the module that does it; this package re-exports nothing):

- `retry`: every store call retried while SQLite says the store is locked; an interrupted write lets go of its
  connection (`release_interrupted_writes`);
- `client`: the store (`open_store`, `sqlite_uri`) and `Tracker`, the retrying layer over `MlflowClient` for one
  experiment, with a copied store's artifacts re-pointed at the copy (`repoint_artifacts`);
- `settings`: the settings of a run config in effect (the precision on this machine, the early stop's), which
  a run's key holds and training applies;
- `identity`: what a run is: `run_identity`, `run_key`, `run_tags`, `flatten`, its provenance (`git_state`,
  `package_versions`) and which run of a key counts (`counted_run`);
- `cells`: a run's cell from its config alone (no torch, no Lightning): its length under a step budget
  (`epoch_plan`, `apply_budget`), the fingerprint its key holds with the split CSVs (`key_fingerprint`) and its
  profile's plain cell (`plain_cell_config`, `cell_tags`: the tags `cell_key` and `arm_overrides`);
- `migration`: the key schemes, runs of an older one re-keyed with the precision they ran in, and runs without
  their cell tags given them (`current_layout`, `upgrade_run_keys`);
- `lifecycle`: one training run's MLflow run from the decision to train to its end status (`TrackedRun`);
- `select`: the one choice of runs (`select_runs`: filter, then one run per cell, one profile per cell), read
  from the tags alone;
- `reader`: the one reader of the store (`load_runs`, `records`, `RunRecord`, `StoreRuns`, `Missing`,
  `select`).

The layer sits below training (`repro.training` writes through it: `repro train`, the callbacks, the run key of
`repro.training.build.cell_key`) and above the data and models; it imports neither training nor anything above.
"""
