"""The data's own floors and ceilings: what each reading scores from the step number alone, and at most from what
a model's input shows.

**Floors.** A network that knows only the step index t of a padded sequence (steps 0..10) and the training
split's prior over ball counts N. The embodied model is trained on the running count min(t, N) at every padded
step (`count_loss_steps: all`, the official loss), and it is causal: at step t it has not seen the frames after
t, so it cannot know whether frame t is the sequence's last real one. Its Bayes-optimal prediction at step t is
therefore

    f(t) = argmax_k P_train(min(t, N) = k)        (ties: the smaller count)

and each reading of `repro.readings` scores that one predictor:

- ``padded_final``: f(10) against N, the majority count;
- ``last_real``: f(N) against N, at the last real frame t = N;
- ``all_steps``: f(t) against min(t, N) at every padded step t = 0..10, averaged per sequence;
- ``last_real_5up`` (`repro.readings.LAST_REAL_MANY`): f(N) against N on the sequences of 5 balls and up only
  (NaN without one): 0 % wherever f(t) < t from step 5 on, as on the official split.

(A predictor told that it is scored at the last real frame would read N = t off the step index and score 100 %:
the step alone is no floor for that reading, the causal predictor above is.) On the official CSVs at train_10,
f = (0, 1, 2, 3, 4, 1, 1, ...): 33.5 %, 70.7 % and 50.4 %, the figures of the issue that asked for this module.

**Ceilings.** The simulation records, per frame, how many balls have their centre inside the frame
(`visible_balls` in each sequence's sidecar `{N}_balls/sim/<sample_id>_sim.json`; frame 0 is the home frame; the
real data has no sidecar). A Bayes oracle that sees only a feature x of the frames predicts argmax_N P_train(N | x)
(ties: the smaller count; a value of x no training sequence shows: the training majority). Per model:

- ``final_frame``: x = the final frame's visible count: the single-image baseline on its final frame (V1);
- ``every_padded_frame``: x = one padded frame's visible count, fitted on every padded frame of every training
  sequence (frames after the last real one repeat it) and scored per frame: V1 trained and scored on every
  padded frame, the official V1;
- ``max_over_frames``: x = the most balls any frame of the sequence shows: a model that sees every frame;
- ``joint_change_rule``: no oracle: the number of steps at which joint1 or joint6 moves
  (`repro.data.audit.joint_change_count`), which is the count in every recording: the embodied model's joints
  carry the count exactly, so its data ceiling is 100 %.

Each oracle is given twice: fitted on the training split (the best any learner of that split could do with x
alone, if it estimated P(N | x) perfectly from its sample), and fitted on the validation set itself (the most any
function of x can score on it, whatever the training data). A model sees more than x (partly visible balls,
colours, the lab's drift, docs/simulation.md "Data audit"), so these bound what the *count of visible balls*
allows, not every cue.

The maths works on plain arrays; `load` fills `CountingData` from a dataset folder in the real format and
`python -m repro.data.ceilings <dataset folder> [--split train_10 ...]` prints the table (docs/findings.md,
"The data's own floors and ceilings").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import types
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from repro.data.audit import joint_change_count
from repro.data.errors import DatasetError
from repro.data.format import DATA_DIR_NAME
from repro.data.splits import PAPER_COUNTS, TRAIN_10, VAL, check_split
from repro.readings import LAST_REAL_MANY, MANY_BALLS, READINGS, running_counts

PADDED_STEPS = max(PAPER_COUNTS) + 1  # steps 0..10: the home frame and one per ball, padded to the longest
FLOORS = ("padded_final", "last_real", "all_steps", LAST_REAL_MANY)
FLOOR_LABELS = {
    **{name: READINGS[name].label for name in FLOORS[:3]},
    LAST_REAL_MANY: f"last real frame on {MANY_BALLS}+ balls",
}
CEILINGS = ("final_frame", "every_padded_frame", "max_over_frames", "joint_change_rule")
CEILING_LABELS = {
    "final_frame": "V1 on its final frame: balls visible in the final frame",
    "every_padded_frame": "V1 on every padded frame (per frame): balls visible in that frame",
    "max_over_frames": "a model that sees every frame: most balls visible in any frame",
    "joint_change_rule": "the embodied model: joint1/joint6 changes (no training)",
}


def _counts(values: np.ndarray | Sequence[int], name: str) -> np.ndarray:
    out = np.asarray(values)
    if out.ndim != 1 or out.size == 0 or not np.issubdtype(out.dtype, np.integer) or (out < 0).any():
        raise ValueError(f"{name} must be a non-empty 1-D array of non-negative integers, got {values!r}")
    return out.astype(np.int64)


def _argmax_count(labels: np.ndarray) -> int:
    """The most frequent label; on a tie the smaller one (np.argmax returns the first)."""
    return int(np.bincount(labels).argmax())


# --- floors ---------------------------------------------------------------------------------------
def step_predictor(train_counts: np.ndarray | Sequence[int], steps: int = PADDED_STEPS) -> np.ndarray:
    """f(t) = argmax_k P_train(min(t, N) = k) for t = 0..steps-1: the Bayes-optimal prediction of the running
    count from the step index alone, under the training split's prior over N."""
    train = _counts(train_counts, "train_counts")
    labels = running_counts(train, steps)
    return np.array([_argmax_count(labels[:, t]) for t in range(steps)], dtype=np.int64)


def floors(
    train_counts: np.ndarray | Sequence[int],
    val_counts: np.ndarray | Sequence[int],
    steps: int = PADDED_STEPS,
) -> dict[str, float]:
    """Accuracy (fraction) on the validation counts of the step-only predictor `step_predictor`, per reading."""
    val = _counts(val_counts, "val_counts")
    if val.max() >= steps:
        raise ValueError(f"a validation sequence has {val.max()} balls: more than {steps} padded steps hold")
    f = step_predictor(train_counts, steps)
    many = val[val >= MANY_BALLS]
    return {
        "padded_final": float(np.mean(f[steps - 1] == val)),
        "last_real": float(np.mean(f[val] == val)),
        "all_steps": float(np.mean(f[None, :] == running_counts(val, steps))),
        LAST_REAL_MANY: float(np.mean(f[many] == many)) if many.size else math.nan,
    }


# --- ceilings -------------------------------------------------------------------------------------
def oracle_predict(
    train_x: np.ndarray | Sequence[int], train_y: np.ndarray | Sequence[int], x: np.ndarray | Sequence[int]
) -> np.ndarray:
    """argmax_y P_train(y | x) for each value of ``x`` (ties: the smaller y); a value no training pair has gets the
    training majority of y."""
    tx = _counts(train_x, "train_x")
    ty = _counts(train_y, "train_y")
    if tx.shape != ty.shape:
        raise ValueError(f"train_x has {tx.size} values but train_y {ty.size}")
    majority = _argmax_count(ty)
    table = {int(v): _argmax_count(ty[tx == v]) for v in np.unique(tx)}
    return np.array([table.get(int(v), majority) for v in np.asarray(x).ravel()], dtype=np.int64)


def oracle_accuracy(
    train_x: np.ndarray | Sequence[int],
    train_y: np.ndarray | Sequence[int],
    val_x: np.ndarray | Sequence[int],
    val_y: np.ndarray | Sequence[int],
) -> float:
    """Accuracy of `oracle_predict` fitted on the training pairs, on the validation pairs."""
    y = _counts(val_y, "val_y")
    return float(np.mean(oracle_predict(train_x, train_y, val_x) == y))


def padded_visible(visible: Sequence[np.ndarray | Sequence[int]], steps: int = PADDED_STEPS) -> np.ndarray:
    """``[n, steps]`` visible counts per padded step, the last real frame repeated (as the DataModule pads)."""
    out = np.empty((len(visible), steps), dtype=np.int64)
    for i, v in enumerate(visible):
        v = _counts(v, f"visible_balls of sequence {i}")
        if v.size > steps:
            raise ValueError(f"sequence {i} has {v.size} frames: more than {steps} padded steps hold")
        out[i, : v.size] = v
        out[i, v.size :] = v[-1]
    return out


def ceilings(
    train_visible: Sequence[np.ndarray | Sequence[int]],
    train_counts: np.ndarray | Sequence[int],
    val_visible: Sequence[np.ndarray | Sequence[int]],
    val_counts: np.ndarray | Sequence[int],
    steps: int = PADDED_STEPS,
) -> dict[str, float]:
    """Accuracy (fraction) on validation of the Bayes oracles on the visible-ball counts (module docstring):
    ``final_frame``, ``every_padded_frame`` (per frame, against N) and ``max_over_frames``."""
    ty = _counts(train_counts, "train_counts")
    vy = _counts(val_counts, "val_counts")
    if len(train_visible) != ty.size or len(val_visible) != vy.size:
        raise ValueError("one visible_balls array per sequence is needed, as many as counts")
    tp, vp = padded_visible(train_visible, steps), padded_visible(val_visible, steps)
    return {
        "final_frame": oracle_accuracy(tp[:, -1], ty, vp[:, -1], vy),
        "every_padded_frame": oracle_accuracy(
            tp.ravel(), np.repeat(ty, steps), vp.ravel(), np.repeat(vy, steps)
        ),
        "max_over_frames": oracle_accuracy(tp.max(axis=1), ty, vp.max(axis=1), vy),
    }


# --- a dataset on disk ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class CountingData:
    """One row per recording of the splits read; arrays are indexed like ``sample_ids``."""

    sample_ids: tuple[str, ...]
    ball_count: np.ndarray  # (n,) int
    joint_count: np.ndarray  # (n,) int: `joint_change_count` of each recording's joints
    visible_balls: (
        tuple[np.ndarray, ...] | None
    )  # per recording (N+1,); None: no simulation sidecars (real data)
    splits: Mapping[str, np.ndarray]  # split -> row indices

    def rows(self, split: str) -> np.ndarray:
        if split not in self.splits:
            raise KeyError(f"the dataset has no {split!r} split")
        return np.asarray(self.splits[split], dtype=np.int64)


def _sim_path(data_root: Path, ball_count: int, sample_id: str) -> Path:
    from repro.data.generate.write import sim_relpath

    # sim_relpath reads only these two fields of a generation job: the one place that names the sidecar.
    return data_root / sim_relpath(types.SimpleNamespace(ball_count=ball_count, sample_id=sample_id))


def _read_visible(path: Path, ball_count: int) -> np.ndarray:
    try:
        visible = json.loads(path.read_text())["visible_balls"]
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise DatasetError(path, f"unreadable simulation sidecar ({err})") from err
    except (KeyError, TypeError) as err:
        raise DatasetError(path, "simulation sidecar has no visible_balls") from err
    out = np.asarray(visible)
    if out.shape != (ball_count + 1,) or not np.issubdtype(out.dtype, np.integer):
        raise DatasetError(path, f"visible_balls {visible!r} is not {ball_count + 1} integers (frames 0..N)")
    return out.astype(np.int64)


def load(
    dataset_dir: str | Path, splits: Sequence[str] = (TRAIN_10,), splits_dir: str | Path | None = None
) -> CountingData:
    """Read ``splits`` and val of a dataset folder in the real format (the folder holding ``ball_data_collection``
    and, unless ``splits_dir`` says otherwise, ``Tools_script``), with each recording's simulation sidecar where
    the dataset has them (all or none)."""
    from repro.data.reader import read_dataset

    for split in splits:
        check_split(split)
    data_root = Path(dataset_dir) / DATA_DIR_NAME
    dataset = read_dataset(data_root, splits_dir, splits=(*dict.fromkeys(splits), VAL), check_images=False)
    ids = tuple(sorted(dataset.sequences))
    seqs = [dataset.sequences[s] for s in ids]
    sims = [_sim_path(dataset.data_root, seq.ball_count, seq.sample_id) for seq in seqs]
    present = [p.is_file() for p in sims]
    if any(present) and not all(present):
        missing = sims[present.index(False)]
        raise DatasetError(missing, f"simulation sidecar missing ({present.count(False)} of {len(sims)} are)")
    visible = (
        tuple(_read_visible(p, seq.ball_count) for p, seq in zip(sims, seqs, strict=True))
        if all(present)
        else None
    )
    row = {s: i for i, s in enumerate(ids)}
    return CountingData(
        sample_ids=ids,
        ball_count=np.array([seq.ball_count for seq in seqs], dtype=np.int64),
        joint_count=np.array([joint_change_count(seq.joints) for seq in seqs], dtype=np.int64),
        visible_balls=visible,
        splits={
            s: np.array([row[i] for i in members], dtype=np.int64) for s, members in dataset.splits.items()
        },
    )


def split_counts(splits_dir: str | Path, split: str) -> np.ndarray:
    """The ball counts a split CSV lists (no sequence files needed: the floors need only these)."""
    from repro.data.reader import read_split_csv
    from repro.data.splits import split_csv_name

    path = Path(splits_dir) / split_csv_name(split)
    frame = read_split_csv(path)
    try:
        return _counts(frame["ball_count"].to_numpy(), "ball_count")
    except ValueError as err:
        raise DatasetError(path, f"ball_count column is not non-negative integers ({err})") from err


def table(data: CountingData, splits: Sequence[str] = (TRAIN_10,), steps: int | None = None) -> list[dict]:
    """Rows ``{"kind", "name", "label", <split>: accuracy %, "val itself": accuracy %}``: the floors of each
    reading and the ceilings, each fitted on every training split and (ceilings only) on val itself."""
    steps = int(data.ball_count.max()) + 1 if steps is None else int(steps)
    val = data.rows(VAL)
    vy = data.ball_count[val]
    rows: list[dict] = []
    per_split = {s: floors(data.ball_count[data.rows(s)], vy, steps) for s in splits}
    for name in FLOORS:
        rows.append(
            {"kind": "floor", "name": name, "label": f"step number only, {FLOOR_LABELS[name]}"}
            | {s: 100 * per_split[s][name] for s in splits}
        )
    if data.visible_balls is not None:
        vv = [data.visible_balls[i] for i in val]
        ceil = {}
        for s in splits:
            rows_s = data.rows(s)
            ceil[s] = ceilings(
                [data.visible_balls[i] for i in rows_s], data.ball_count[rows_s], vv, vy, steps
            )
        itself = ceilings(vv, vy, vv, vy, steps)
        for name in CEILINGS[:3]:
            rows.append(
                {"kind": "ceiling", "name": name, "label": CEILING_LABELS[name]}
                | {s: 100 * ceil[s][name] for s in splits}
                | {"val itself": 100 * itself[name]}
            )
    rule = 100 * float(np.mean(data.joint_count[val] == vy))
    rows.append(
        {"kind": "ceiling", "name": "joint_change_rule", "label": CEILING_LABELS["joint_change_rule"]}
        | dict.fromkeys(splits, rule)
        | {"val itself": rule}
    )
    return rows


def render_markdown(rows: list[dict], splits: Sequence[str]) -> str:
    """The table as markdown, accuracies in % on the validation set."""
    columns = [*splits, "val itself"]
    lines = [
        "| | " + " | ".join(f"fitted on {c}" for c in columns) + " |",
        "|---|" + "---|" * len(columns),
    ]
    for r in rows:
        cells = [f"{r[c]:.1f}" if c in r and not math.isnan(r[c]) else "-" for c in columns]
        lines.append(f"| {r['kind']}: {r['label']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m repro.data.ceilings",
        description="Floors (step number only) and ceilings (visible balls, joints) of a counting dataset.",
    )
    parser.add_argument("dataset", type=Path, help="folder holding ball_data_collection/ (and Tools_script/)")
    parser.add_argument("--split", action="append", help="training split, repeatable (default: train_10)")
    parser.add_argument("--splits-dir", type=Path, default=None, help="folder of the split CSVs")
    args = parser.parse_args(argv)
    splits = list(dict.fromkeys(args.split or [TRAIN_10]))
    try:
        for split in splits:
            check_split(split)
        data = load(args.dataset, splits, args.splits_dir)
    except (DatasetError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    rows = table(data, splits)
    print(f"{args.dataset}: {len(data.rows(VAL))} validation sequences; accuracy %")
    print()
    print(render_markdown(rows, splits))
    if data.visible_balls is None:
        print("\n(no simulation sidecars: the visible-ball ceilings need a simulated dataset)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
