"""What the claims are judged on: one dataset condition's runs, their captures read once, and the cheap nulls.

- `Evidence.seeds`: the converged runs of a row (at least 2; a run still learning counts and is named by
  `still_learning`, which makes a verdict provisional);
- `Evidence.row_scores`: per seed, the per-validation-sequence scores of a capture under a reading
  (`repro.readings.aligned_scores`), aligned across runs by `sample_id`;
- `Evidence.step_only_scores`: the same for the step-only predictor (`repro.data.ceilings.step_predictor`) on
  a run's validation sequences, shaped as the run's own predictions: per step for a model that predicts at
  every step, the majority count for one that predicts once;
- `Evidence.floor`: each row's accuracy beside that predictor's (`rules.Floor`);
- `Evidence.finished_scores`: a row's finished runs, converged or not, on another run's sequences (what a null
  and the rows shown beside a claim are read from);
- `Evidence.null_scores`: a row as the accuracy null has it: an embodied row by the clock-only network
  (`CLOCK_ROW`, where the store has its runs) or else by the step-only predictor; any other row as trained.

Each `Evidence` reads its runs at one checkpoint selection (`selection`, `repro.readings.SELECTIONS`; `at` makes
the same evidence at another, sharing what was read). At ``best`` a run is scored per validation sequence on its
best capture; at the other selections, whose epochs have no capture (``late`` is a mean over several), on its
validation history: one value per run (`repro.readings.selected_value`), so that the intervals resample the
seeds only, and the step-only predictor by its mean on the run's validation sequences.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.aggregate import seed_stats, seed_values
from repro.data.ceilings import step_predictor
from repro.experiments import MSE
from repro.reporting.claims.rules import FRACTION, BelowFloorError, Floor, NotTestable
from repro.tracking.reader import RunRecord
from repro.tracking.select import select_runs
from repro.training.convergence import NOT_LEARNED, STILL_LEARNING, Diagnosis, run_convergence

HISTORY_ID = np.array(["history"])  # the one "sequence" of a run read from its history (`Evidence.selection`)

CLOCK_ROW = "E3-clock"  # the embodied model trained on constant inputs: it can count only the steps
FRAMES_ROW = "E3-frames"  # the embodied model without its joints: its frames alone
JOINTS_ROW = "E3-joints"  # the embodied model without its visual stream: its joints alone
SCORED = ("ball_count", "sequence_length", "final_pred", "step_pred", "frame_pred", "sample_id")


def fmt(values: np.ndarray, digits: int = 1) -> str:
    return seed_stats(values).text(digits)


def first_capture(run: RunRecord) -> str | None:
    """The run's earliest epoch capture (the near-untrained baseline, `repro.figures.untrained`)."""
    epochs = [n for n in run.hidden_state_names() if n.startswith("epoch_")]
    return min(epochs) if epochs else None


def pct(fraction: float) -> str:
    return f"{round(100 * fraction)}%"


@dataclasses.dataclass
class Evidence:
    """What one dataset condition offers: its finished runs and its headline quantities (may be None)."""

    condition: str
    runs: Sequence[RunRecord]
    headline: Mapping[str, Any] | None = None  # quantity -> repro.reporting.claims.kept.QuantityBaselines
    # claim 10's visited-ball shares (`kept.SHARE_COLUMNS`), or why there are none (None: not computed for this
    # condition)
    attention: pd.DataFrame | str | None = None
    selection: str = readings.DEFAULT_SELECTION  # the checkpoint selection its runs are read at
    _cache: dict[tuple, Any] = dataclasses.field(default_factory=dict, repr=False)

    def at_selection(self, selection: str) -> Evidence:
        """The same evidence read at ``selection``, sharing the captures and diagnoses read so far."""
        readings.check(readings.DEFAULT_READING, selection)
        return dataclasses.replace(self, selection=selection, _cache=self._cache)

    @property
    def per_sequence(self) -> bool:
        """Whether runs are scored per validation sequence (on the best capture), not one value per run."""
        return self.selection == readings.DEFAULT_SELECTION

    def _once(self, key: tuple, make: Any) -> Any:
        if key not in self._cache:
            self._cache[key] = make()
        return self._cache[key]

    # --- runs ---------------------------------------------------------------------------------------------
    def at(self, row: str, fraction: float | None = None) -> list[RunRecord]:
        """The finished runs of (row, fraction) among this condition's, as the store's one selector chooses
        them (`repro.tracking.select.select_runs`: one run per seed, one profile per cell); the runs given are
        already chosen, so this is the cell's runs as Table 1 reads them."""
        fractions = None if fraction is None else [fraction]
        return select_runs(self.runs, rows=[row], fractions=fractions, plain=None)

    def diagnosis(self, run: RunRecord) -> Diagnosis:
        return self._once(("diagnosis", run.run_id), lambda: run_convergence(run))

    def seeds(self, row: str, fraction: float = FRACTION, unlearned: bool = False) -> list[RunRecord]:
        """The runs of (row, fraction); `NotTestable` when there are fewer than 2 or one cannot be diagnosed or
        has not converged (a run whose convergence cannot be told is not a result), `BelowFloorError` when one
        has not learned (unless ``unlearned``: the floor gate judges them, `floor`). A run still learning when
        its training ended counts, as in Table 1 (`still_learning` names it)."""
        at = self.at(row, fraction)
        if len(at) < 2:
            raise NotTestable(f"{row} {pct(fraction)}: {len(at)} finished seed(s), 2 needed")
        bad, not_learned = [], []
        for r in at:
            d = self.diagnosis(r)  # a diagnosis that failed is not converged, and says why
            if d.status == NOT_LEARNED and not d.failed:
                not_learned.append(f"s{r.seed}")
            elif not d.converged and not (d.status == STILL_LEARNING and not d.failed):
                bad.append(f"s{r.seed} {d.status}" + (f": {d.reason}" if d.failed else ""))
        if bad:
            raise NotTestable(f"{row} {pct(fraction)} not converged ({', '.join(bad)})")
        if not_learned and not unlearned:
            try:
                m, acc, floor, _ = self.row_floor(row, fraction, at, readings.DEFAULT_READING)
                label = readings.READINGS[readings.DEFAULT_READING].label
                where = (
                    f"{m} {acc:.1f} % vs its step-only floor {floor:.1f} % at the {label}, "
                    f"{self.selection_label} ({acc - floor:+.1f})"
                )
            except NotTestable:
                where = f"{row} {pct(fraction)}"
            raise BelowFloorError(
                f"{where}; not learned: {', '.join(not_learned)} (the convergence rule, diagnosed once per run at "
                "the last real frame over its whole history: its best accuracy is not above the step-only floor by "
                "its margin; it gates every reading and selection)"
            )
        return at

    def still_learning(self, runs: Sequence[RunRecord]) -> list[str]:
        """The labels of ``runs`` that were still learning when their training ended, once each."""
        out = []
        for r in runs:
            d = self.diagnosis(r)
            if d.status == STILL_LEARNING and not d.failed and r.label not in out:
                out.append(r.label)
        return out

    def values(self, row: str, metric: str = MSE, scale: float = 1.0) -> np.ndarray:
        """A `best/*` metric of ``row``'s converged runs (`seeds`), at least 2 of them; at another selection,
        the same validation metric of their history at the selected epoch (`readings.selected_epoch` on the
        default reading; for ``late`` the mean over `readings.late_epochs`)."""
        if self.per_sequence:
            values = seed_values(self.seeds(row), metric, scale)
        else:
            values = np.array([self.history_value(r, metric.removeprefix("best/")) for r in self.seeds(row)])
            values = scale * values[np.isfinite(values)]
        if values.size < 2:
            raise NotTestable(
                f"{row}: {metric} logged by {values.size} seed(s) (at the {self.selection_label})"
            )
        return values

    @property
    def selection_label(self) -> str:
        return readings.SELECTIONS[self.selection]

    def history_value(self, run: RunRecord, key: str) -> float:
        """The validation metric ``key`` of ``run``'s history at this selection (NaN: not logged there)."""
        history = run.history
        if key not in history or not len(history):
            return float("nan")
        if self.selection == "late":
            window = readings.late_epochs(history)
            return float(history.loc[window, key].astype(float).mean()) if window else float("nan")
        epoch = readings.selected_epoch(history, self.selection)
        return float("nan") if epoch is None else float(history.loc[epoch, key])

    # --- captures and scores ------------------------------------------------------------------------------
    def capture(self, run: RunRecord, name: str) -> dict[str, np.ndarray]:
        """The arrays of a run's capture that score it (read once; the hidden states are left out)."""

        def read() -> dict[str, np.ndarray]:
            if f"hidden_states/{name}.npz" not in run.artifacts:
                raise NotTestable(f"{run.label}: no {name} capture")
            cap = run.hidden_states(name)
            return {k: np.asarray(cap[k]) for k in SCORED if k in cap}

        return self._once(("capture", run.run_id, name), read)

    def run_scores(
        self, run: RunRecord, reading: str, capture: str = "best"
    ) -> tuple[np.ndarray, np.ndarray]:
        """(sample ids, per-sequence scores) of one run's capture under ``reading``, sorted by sample id;
        ``capture`` "first" is the earliest epoch capture. At a selection other than ``best``, "best" stands
        for the selected checkpoint, which has no capture: (`HISTORY_ID`, [the run's value at the selection]),
        from its validation history (`repro.readings.selected_value`)."""
        if capture == "best" and not self.per_sequence:
            return self._once(
                ("selected", run.run_id, reading, self.selection), lambda: self._selected(run, reading)
            )
        return self.capture_scores(run, reading, capture)

    def _selected(self, run: RunRecord, reading: str) -> tuple[np.ndarray, np.ndarray]:
        value = readings.selected_value(run.history, self.selection, reading) if len(run.history) else None
        if value is None:
            raise NotTestable(
                f"{run.label}: no {readings.READINGS[reading].label} accuracy in its validation history at the "
                f"{self.selection_label}"
            )
        return HISTORY_ID, np.array([value])

    def capture_scores(
        self, run: RunRecord, reading: str, capture: str = "best"
    ) -> tuple[np.ndarray, np.ndarray]:
        """`run_scores` of a capture itself, at any selection."""

        def score() -> tuple[np.ndarray, np.ndarray]:
            name = capture if capture != "first" else first_capture(run)
            if name is None:
                raise NotTestable(f"{run.label}: no earliest capture")
            cap = self.capture(run, name)
            if "sample_id" not in cap:
                raise NotTestable(f"{run.label}: its {name} capture has no sample_id to align sequences by")
            try:
                return readings.aligned_scores(cap, reading)
            except KeyError as err:
                raise NotTestable(f"{run.label}: its {name} capture lacks {err}") from None

        return self._once(("scores", run.run_id, reading, capture), score)

    def aligned(
        self, rows: Sequence[str], reading: str, capture: str = "best", fraction: float = FRACTION
    ) -> dict[str, list[RunRecord]]:
        """The converged runs of ``rows``; `NotTestable` when they were scored on different validation sets."""
        at = {row: self.seeds(row, fraction) for row in rows}
        ref: tuple[str, np.ndarray] | None = None
        for runs in at.values():
            for r in runs:
                ids = self.run_scores(r, reading, capture)[0]
                if capture == "best" and not self.per_sequence:  # the validation set is the best capture's
                    ids = self.capture_scores(r, reading)[0]
                if ref is None:
                    ref = (r.label, ids)
                elif len(ids) != len(ref[1]) or not np.array_equal(ids, ref[1]):
                    raise NotTestable(f"{r.label} and {ref[0]} were scored on different validation sets")
        return at

    def row_scores(
        self, row: str, reading: str, capture: str = "best", fraction: float = FRACTION
    ) -> list[np.ndarray]:
        """Per converged seed of ``row``, its per-sequence scores under ``reading`` (aligned by sample id)."""
        runs = self.aligned([row], reading, capture, fraction)[row]
        return [self.run_scores(r, reading, capture)[1] for r in runs]

    # --- the step-only predictor, the floor and the nulls ---------------------------------------------------
    def step_only_capture(self, run: RunRecord) -> dict[str, np.ndarray]:
        """The step-only predictor's predictions on ``run``'s validation sequences, in the keys of the run's
        best capture: f(t) at every step for a model with per-step predictions, f(10), the majority count,
        for one that predicts once (or per frame). The prior over counts is the validation set's own (the
        splits share their distribution)."""
        cap = self.capture(run, "best")
        counts = cap["ball_count"].astype(np.int64)
        f = step_predictor(counts)
        n = len(counts)
        out = {k: cap[k] for k in ("ball_count", "sequence_length", "sample_id") if k in cap}
        out["final_pred"] = np.full(n, f[-1])
        if "step_pred" in cap:
            out["step_pred"] = np.tile(f, (n, 1))
        elif "frame_pred" in cap:
            out["frame_pred"] = np.full(np.shape(cap["frame_pred"]), f[-1])
        return out

    def step_only_scores(self, run: RunRecord, reading: str) -> np.ndarray:
        """The step-only predictor's per-sequence scores on ``run``'s validation sequences; at a selection read
        from the history (`per_sequence` false), their mean as the one value (`HISTORY_ID`)."""

        def score() -> np.ndarray:
            try:
                got = readings.aligned_scores(self.step_only_capture(run), reading)[1]
            except KeyError as err:
                raise NotTestable(f"{run.label}: its best capture lacks {err}") from None
            return got if self.per_sequence else np.array([got.mean()])

        return self._once(("step_only", run.run_id, reading, self.per_sequence), score)

    def floor(
        self, rows: Sequence[str], reading: str, fraction: float = FRACTION, shown: Sequence[str] = ()
    ) -> Floor:
        """Each row's seed-mean accuracy beside the step-only predictor's, in %, on its best captures, with its
        runs; ``shown``: rows printed beside them where they have finished runs, converged or not (`Floor.shown`)."""

        def model(row: str, needed: bool = True) -> tuple[str, float, float, str]:
            # a run that has not learned is the gate's to judge: below its floor, with the distance shown
            runs = self.seeds(row, fraction, unlearned=True) if needed else self.at(row, fraction)
            return self.row_floor(row, fraction, runs, reading)

        beside = []
        for row in shown:
            try:
                beside.append(model(row, needed=False))
            except NotTestable:
                continue
        at = "" if self.per_sequence else f" at the {self.selection_label}"
        return Floor(readings.READINGS[reading].label, tuple(model(r) for r in rows), tuple(beside), at)

    def row_floor(
        self, row: str, fraction: float, runs: Sequence[RunRecord], reading: str
    ) -> tuple[str, float, float, str]:
        """(name, seed-mean accuracy %, the step-only predictor's %, seeds) of ``runs`` on their best captures."""
        if not runs:
            raise NotTestable(f"{row} {pct(fraction)}: no finished runs")
        acc = np.mean([self.run_scores(r, reading)[1].mean() for r in runs])
        floor = np.mean([self.step_only_scores(r, reading).mean() for r in runs])
        seeds = ", ".join(f"s{r.seed}" for r in runs)
        return f"{row} {pct(fraction)}", 100 * float(acc), 100 * float(floor), seeds

    def clock_runs(self, fraction: float = FRACTION) -> list[RunRecord]:
        """The finished runs of the clock-only network at ``fraction`` (none where the store has none)."""
        return self.at(CLOCK_ROW, fraction)

    def embodied(self, row: str) -> bool:
        return any(r.model_kind == "embodied" for r in self.at(row))

    def null_name(self, fraction: float = FRACTION) -> str:
        clock = self.clock_runs(fraction)
        if clock:
            return f"clock-only network ({CLOCK_ROW}, {len(clock)} seed(s)) in place of the embodied rows"
        return "step-only predictor in place of the embodied rows"

    def finished_scores(
        self, row: str, like: RunRecord, reading: str, fraction: float = FRACTION
    ) -> list[np.ndarray]:
        """Per finished run of ``row``, converged or not (a null need not have learned), its per-sequence
        scores, on ``like``'s validation sequences; `NotTestable` without runs or on other sequences."""
        runs = self.at(row, fraction)
        if not runs:
            raise NotTestable(f"{row} {pct(fraction)}: no finished runs")
        ids = self.capture_scores(like, reading)[0]
        out = []
        for r in runs:
            got, scores = self.capture_scores(r, reading)
            if not self.per_sequence:
                scores = self.run_scores(r, reading)[1]
            if not np.array_equal(got, ids):
                raise NotTestable(f"{r.label} and {like.label} were scored on different validation sets")
            out.append(scores)
        return out

    def null_scores(self, row: str, reading: str, fraction: float = FRACTION) -> list[np.ndarray]:
        """``row`` as the accuracy null has it (module docstring), aligned with its trained scores."""
        runs = self.aligned([row], reading, fraction=fraction)[row]
        if not self.embodied(row):
            return [self.run_scores(r, reading)[1] for r in runs]
        if not self.clock_runs(fraction):
            return [self.step_only_scores(runs[0], reading)]
        return self.finished_scores(CLOCK_ROW, runs[0], reading, fraction)
