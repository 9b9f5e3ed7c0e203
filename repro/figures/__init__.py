"""The figure stage: the paper's figures and Table 2 regenerated from the tracked runs (docs/figures.md).

`repro.figures.make.make_figures` (and `main(cfg)` for the `repro figures` command) orchestrates the three
parts: `panels` (which runs feed which panel), `analyses` (the analysis cache) and `report` (README, manifest,
headline); `sources` reads the networks, frames and renders; the runs come from `repro.store.load_runs`
(`runs` re-exports `RunRecord`); `fig2` ... `fig5`, `supplementary` and `table2` hold the data preparation
(through `repro.analysis`) and the panel functions; `style` the colours, footers and file saving.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FigureOptions", "main", "make_figures"]


def __getattr__(name: str) -> Any:
    # Lazy: `repro.figures.make` imports torch and torchvision (before any simulator import, see repro/sim).
    if name in __all__:
        from repro.figures import make

        return getattr(make, name)
    raise AttributeError(name)
