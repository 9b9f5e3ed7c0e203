"""The figure stage's analysis cache: each analysis of a run's hidden states computed once.

    cache = AnalysisCache("last")
    cache.fit(run, "official", layer="hidden_layer2", step="true_final")   # a fitted jPCA (official variant)
    cache.fit(run, "units", layer="hidden_layer2", step="true_final")      # compute.unit_analysis
    cache.fit(run, "geometry", layer="hidden_layer1", step="true_final")   # compute.geometry_analysis
    cache.fit(run, "visual_pca", step="final")                             # analysis.visual_pca (step: pca_frames)

A fit is keyed by (run, capture, layer, step, method) and kept, so a run that feeds several panels (Fig. 5h-k
and the supplementary jPCA grid, say) is fitted once. An analysis that cannot run on the capture raises its
`ValueError` (kept too); a run without the capture gives None. New analyses (a jPCA variant, a baseline) are
added with `register(method, fn)`: ``fn(arrays, layer, step, method)``.
"""

from __future__ import annotations

import sys
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np

from repro.analysis import JPCA_VARIANTS, fit_jpca, visual_pca
from repro.figures import compute
from repro.tracking.reader import RunRecord

CAPTURES = ("last", "best", "first")  # which hidden-state capture of each run the figures analyse
Capture = dict[str, np.ndarray]
Analysis = Callable[[Capture, str | None, str | None, str], Any]  # (arrays, layer, step, method) -> fit


class Captures:
    """Hidden-state captures of the runs, loaded once (``capture`` "last", "best" or "first")."""

    def __init__(self, capture: str) -> None:
        self.capture = capture
        self._cache: dict[str, Capture | None] = {}

    def name(self, run: RunRecord) -> str | None:
        if self.capture == "best":
            return "best" if "best" in run.hidden_state_names() else None
        if self.capture == "first":
            epochs = [n for n in run.hidden_state_names() if n.startswith("epoch_")]
            return min(epochs) if epochs else None
        return run.last_capture()

    def get(self, run: RunRecord) -> Capture | None:
        """The capture's arrays, or None when the run has none or it cannot be read (said on stderr)."""
        if run.run_id not in self._cache:
            name = self.name(run)
            arrays = None
            if name is not None:
                try:
                    arrays = run.hidden_states(name)
                except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
                    print(
                        f"[figures] {run.label}: cannot read hidden_states/{name}.npz: {err}", file=sys.stderr
                    )
            self._cache[run.run_id] = arrays
        return self._cache[run.run_id]


def _jpca(arrays: Capture, layer: str | None, step: str | None, method: str) -> Any:
    return fit_jpca(arrays, str(layer), method, str(step))


def _units(arrays: Capture, layer: str | None, step: str | None, method: str) -> Any:
    return compute.unit_analysis(arrays, str(layer), str(step))


def _geometry(arrays: Capture, layer: str | None, step: str | None, method: str) -> Any:
    return compute.geometry_analysis(arrays, str(layer), str(step))


def _visual_pca(arrays: Capture, layer: str | None, step: str | None, method: str) -> Any:
    return visual_pca(arrays, str(step))


ANALYSES: dict[str, Analysis] = {"units": _units, "geometry": _geometry, "visual_pca": _visual_pca}


def register(method: str, fn: Analysis) -> None:
    """Make ``method`` available to `AnalysisCache.fit` (e.g. a new jPCA variant or a baseline analysis)."""
    ANALYSES[method] = fn


def _analysis(method: str) -> Analysis:
    if method in ANALYSES:
        return ANALYSES[method]
    if method in JPCA_VARIANTS:
        return _jpca
    known = sorted([*ANALYSES, *JPCA_VARIANTS])
    raise KeyError(f"unknown analysis {method!r}; known: {', '.join(known)}")


class AnalysisCache:
    """Captures and fits of the runs, each computed once (module docstring)."""

    def __init__(self, capture: str = "last") -> None:
        if capture not in CAPTURES:
            raise ValueError(f"capture must be one of {CAPTURES}; got {capture!r}")
        self.capture = capture
        self._captures: dict[str, Captures] = {}
        self._fits: dict[tuple[str, str | None, str | None, str | None, str], Any] = {}
        self.computed = 0  # fits actually computed (the rest were reused)

    def captures(self, capture: str | None = None) -> Captures:
        """The `Captures` of ``capture`` (default: the stage's), shared by every caller."""
        name = capture or self.capture
        if name not in self._captures:
            self._captures[name] = Captures(name)
        return self._captures[name]

    def fit(
        self,
        run: RunRecord,
        method: str,
        layer: str | None = None,
        step: str | None = None,
        capture: str | None = None,
    ) -> Any:
        """The analysis ``method`` of ``run``'s capture at ``layer`` and ``step``: None when the run has no
        such capture; the analysis's ValueError when it cannot run (raised again on every call)."""
        caps = self.captures(capture)
        arrays = caps.get(run)
        if arrays is None:
            return None
        key = (run.run_id, caps.name(run), layer, step, method)
        if key not in self._fits:
            fn = _analysis(method)
            self.computed += 1
            try:
                self._fits[key] = fn(arrays, layer, step, method)
            except ValueError as err:
                self._fits[key] = err
        value = self._fits[key]
        if isinstance(value, ValueError):
            raise value
        return value
