"""The figure stage: the paper's figures regenerated from the tracked runs (docs/figures.md), with Table 2 and
the claims written beside them through `repro.reporting`.

Layers, each importing only those before it:

- sources: `repro.tracking.reader.load_runs` (the runs), `sources` (networks, frames, the set-up render, the dataset's
  counts, the paper's values);
- compute: `compute` (runs and capture arrays -> frames, arrays, fitted analyses; no drawing) and `analyses`
  (the cache that computes each fit of a run once); `untrained` (the near-untrained baseline's headline rows);
  Table 2 and the claims are `repro.reporting`, which the stage calls;
- drawing: `style`, `plots` (panels shared by several figures), `fig2` ... `fig5`, `supplementary`;
- assembly and report: `figure_map` (which runs feed which panel), `builders` (one builder per figure file),
  `report` (README, manifest, headline, and claims.md through `repro.reporting.claims`);
- `make.make_figures` orchestrates, `command.main(cfg)` is the `repro figures` command, `options` the choices.
"""

from __future__ import annotations

from typing import Any

_WHERE = {"FigureOptions": "options", "main": "command", "make_figures": "make"}
__all__ = list(_WHERE)


def __getattr__(name: str) -> Any:
    # Lazy: `repro.figures.make` imports torch and torchvision (before any simulator import, see repro/sim).
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"repro.figures.{_WHERE[name]}"), name)
    raise AttributeError(name)
