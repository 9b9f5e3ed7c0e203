"""The figure stage's input: run records read from the MLflow store by `repro.store.load_runs`, the one
reader of the store (the tables and the grid read it the same way). Plotting and analysis code receives
plain `RunRecord`s and arrays."""

from repro.store import RunRecord, select

__all__ = ["RunRecord", "select"]
