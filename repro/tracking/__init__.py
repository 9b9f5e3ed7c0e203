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
- `migration`: the key schemes, and runs of an older one re-keyed (`current_layout`, `upgrade_run_keys`);
- `lifecycle`: one training run's MLflow run from the decision to train to its end status (`TrackedRun`);
- `reader`: the one reader of the store (`load_runs`, `RunRecord`, `StoreRuns`, `Missing`, `select`).

The layer sits below training (`repro.training` writes through it: `repro train`, the callbacks, the run key of
`repro.training.build.cell_key`) and above the data and models; it imports neither training nor anything above.
"""
