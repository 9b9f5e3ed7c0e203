"""`repro audit-data`: how much count information simple readouts find in a dataset.

A model can only learn what its data carries. Before the paper's models are trained on a dataset, this audit asks
what a handful of simple readouts, each trained on train_10 and on train and scored on val, can already read off:

| readout | sees | method |
|---|---|---|
| `majority` | nothing | the most frequent training count |
| `recording_time` | when the recording started | the count of the nearest training recording in time |
| `duration` | how long the recording took | 5 nearest training recordings by duration, majority vote |
| `final_frame_pixels` | the last frame at 16 x 16 px, colour | logistic regression (standardised pixels) |
| `home_frame_pixels` | the first (home) frame at 16 x 16 px | logistic regression |
| `final_frame_colour` | per-channel mean / sd and the share of saturated pixels of the last frame | logistic regression |
| `final_joints` | the 7 joint angles at the last frame | logistic regression |
| `joint_change_rule` | the joint trajectory | no training: the number of steps at which joint1 or joint6 changes |

In the real data one final frame gives the paper's V1 75.4 % at 10 % data, 97.6 % at 100 %; those and V2's are
printed as reference lines. The readouts are deliberately simple (docs/simulation.md, "Data audit"): they measure
what the data offers, not what a CNN makes of it.

The maths works on `AuditData`, plain arrays (constructed directly in the tests); `load_audit_data` fills one from
a dataset on disk in the real format.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from repro.data.format import parse_collection_time
from repro.data.splits import TRAIN, TRAIN_10, VAL

PIXELS_PX = 16
JOINT_CHANGE_RAD = 1e-3  # a joint "changes" between frames when it moves by more than this
COUNTING_JOINTS = (0, 5)  # joint1 and joint6 (paper, Methods "Motor encoder")
DURATION_NEIGHBOURS = 5
LOGISTIC_C = 10.0  # weak L2: a readout should find what is there, not be regularised away from it
SATURATION_MIN = 0.45  # HSV saturation above which a pixel counts as "coloured" (balls, not table)
READOUTS = (
    "majority",
    "recording_time",
    "duration",
    "final_frame_pixels",
    "home_frame_pixels",
    "final_frame_colour",
    "final_joints",
    "joint_change_rule",
)
TRAIN_SPLITS = (TRAIN_10, TRAIN)
# The paper's vision-only rows (Table 1, random init): what one final frame (V1) or all frames (V2) give, as
# repro/reference/paper_table1.csv has them (accuracy %, by training split).
PAPER_REFERENCE_ROWS = ("V1", "V2")
PAPER_REFERENCE_SPLITS = {TRAIN_10: "acc10_mean", TRAIN: "acc100_mean"}


def paper_reference() -> dict[str, dict[str, float]]:
    """row -> training split -> the paper's Table 1 accuracy (%) of that row, read from the shipped CSV."""
    from repro.reference import REFERENCE_DIR

    table = pd.read_csv(REFERENCE_DIR / "paper_table1.csv").set_index("model")
    return {
        r: {split: float(table.loc[r, col]) for split, col in PAPER_REFERENCE_SPLITS.items()}
        for r in PAPER_REFERENCE_ROWS
    }


@dataclasses.dataclass(frozen=True)
class AuditData:
    """One row per recording; every array is indexed like `sample_ids`."""

    sample_ids: tuple[str, ...]
    ball_count: np.ndarray  # (n,) int
    start_s: np.ndarray  # (n,) POSIX-like seconds of the start
    duration_s: np.ndarray  # (n,)
    final_frame: np.ndarray  # (n, PIXELS_PX, PIXELS_PX, 3) uint8 RGB
    home_frame: np.ndarray  # (n, PIXELS_PX, PIXELS_PX, 3) uint8 RGB
    final_colour: np.ndarray  # (n, 7) colour statistics of the full-size final frame
    joints: tuple[np.ndarray, ...]  # per recording (T, 7) rad
    splits: Mapping[str, np.ndarray]  # split -> row indices

    def rows(self, split: str) -> np.ndarray:
        if split not in self.splits:
            raise KeyError(f"the dataset has no {split!r} split")
        return np.asarray(self.splits[split], dtype=np.int64)


def colour_statistics(rgb: np.ndarray) -> np.ndarray:
    """(7,) per-channel mean and sd (0..1) and the share of saturated pixels."""
    import cv2

    x = rgb.reshape(-1, 3).astype(np.float64) / 255.0
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV).reshape(-1, 3)
    saturated = np.mean(hsv[:, 1] / 255.0 > SATURATION_MIN)
    return np.concatenate([x.mean(axis=0), x.std(axis=0), [saturated]])


def joint_change_count(joints: np.ndarray, threshold: float = JOINT_CHANGE_RAD) -> int:
    """Steps at which joint1 or joint6 moves: one per visited ball."""
    step = np.abs(np.diff(np.asarray(joints)[:, list(COUNTING_JOINTS)], axis=0))
    return int(np.sum(step.max(axis=1) > threshold))


def _logistic(x_train, y_train, x_test):
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    if len(np.unique(y_train)) < 2:
        return np.full(len(x_test), y_train[0])
    model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=5000, C=LOGISTIC_C))
    model.fit(x_train, y_train)
    return model.predict(x_test)


def _nearest(x_train, y_train, x_test, k: int = 1):
    d = np.abs(np.asarray(x_test, dtype=np.float64)[:, None] - np.asarray(x_train, dtype=np.float64)[None, :])
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    votes = y_train[idx]
    return np.array([np.bincount(v).argmax() for v in votes])


def predict(readout: str, data: AuditData, train: np.ndarray, test: np.ndarray) -> np.ndarray:
    """Predicted counts of the `test` rows by `readout` fitted on the `train` rows."""
    y = data.ball_count
    features: dict[str, Callable[[], np.ndarray]] = {
        "final_frame_pixels": lambda: data.final_frame.reshape(len(y), -1).astype(np.float64),
        "home_frame_pixels": lambda: data.home_frame.reshape(len(y), -1).astype(np.float64),
        "final_frame_colour": lambda: data.final_colour,
        "final_joints": lambda: np.stack([j[-1] for j in data.joints]),
    }
    if readout == "majority":
        return np.full(len(test), np.bincount(y[train]).argmax())
    if readout == "recording_time":
        return _nearest(data.start_s[train], y[train], data.start_s[test], 1)
    if readout == "duration":
        return _nearest(data.duration_s[train], y[train], data.duration_s[test], DURATION_NEIGHBOURS)
    if readout == "joint_change_rule":
        return np.array([joint_change_count(data.joints[i]) for i in test])
    if readout in features:
        x = features[readout]()
        return _logistic(x[train], y[train], x[test])
    raise ValueError(f"unknown readout {readout!r}; known: {', '.join(READOUTS)}")


def audit(data: AuditData, readouts: Sequence[str] = READOUTS, train_splits=TRAIN_SPLITS) -> pd.DataFrame:
    """Validation accuracy (%) of every readout trained on each training split: rows readouts, columns splits."""
    test = data.rows(VAL)
    out = {}
    for split in train_splits:
        train = data.rows(split)
        out[split] = {
            r: 100.0 * float(np.mean(predict(r, data, train, test) == data.ball_count[test]))
            for r in readouts
        }
    return pd.DataFrame(out).loc[list(readouts)]


def _small_frames(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        from repro.data.errors import DatasetError

        raise DatasetError(path, "image cannot be decoded")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    small = cv2.resize(rgb, (PIXELS_PX, PIXELS_PX), interpolation=cv2.INTER_AREA)
    return small, rgb


def _seconds(time_text: str) -> float:
    return parse_collection_time(time_text).replace(tzinfo=dt.UTC).timestamp()


def load_audit_data(data_root: Path, splits_dir: Path | None = None, workers: int = 4) -> AuditData:
    """Reads a dataset in the real format (every split CSV present) into `AuditData`."""
    from repro.data.collection_log import parse_sample_id
    from repro.data.reader import default_splits_dir, read_dataset
    from repro.data.splits import WRITTEN_SPLITS, split_csv_name

    splits_dir = Path(splits_dir) if splits_dir else default_splits_dir(Path(data_root))
    present = [s for s in WRITTEN_SPLITS if (splits_dir / split_csv_name(s)).is_file()]
    dataset = read_dataset(data_root, splits_dir, splits=present, check_images=False)
    ids = tuple(sorted(dataset.sequences))
    seqs = [dataset.sequences[s] for s in ids]

    def frames(seq):
        final_small, final_full = _small_frames(seq.image_paths[-1])
        home_small, _ = _small_frames(seq.image_paths[0])
        return final_small, home_small, colour_statistics(final_full)

    with ThreadPoolExecutor(workers) as pool:
        decoded = list(pool.map(frames, seqs))
    start = np.array([parse_sample_id(s).replace(tzinfo=dt.UTC).timestamp() for s in ids])
    end = np.array([_seconds(seq.collection_time) for seq in seqs])
    row = {s: i for i, s in enumerate(ids)}
    return AuditData(
        sample_ids=ids,
        ball_count=np.array([seq.ball_count for seq in seqs], dtype=np.int64),
        start_s=start,
        duration_s=end - start,
        final_frame=np.stack([d[0] for d in decoded]),
        home_frame=np.stack([d[1] for d in decoded]),
        final_colour=np.stack([d[2] for d in decoded]),
        joints=tuple(np.asarray(seq.joints, dtype=np.float64) for seq in seqs),
        splits={s: np.array([row[i] for i in members]) for s, members in dataset.splits.items()},
    )


def audit_table(results: Mapping[str, pd.DataFrame], majority_note: bool = True) -> pd.DataFrame:
    """Long-to-wide: one row per readout, one column per (condition, training split), plus the paper's lines."""
    frames = []
    for condition, frame in results.items():
        f = frame.copy()
        f.columns = [f"{condition} {split}" for split in f.columns]
        frames.append(f)
    table = pd.concat(frames, axis=1)
    for row, values in paper_reference().items():
        ref = {}
        for condition in results:
            for split in TRAIN_SPLITS:
                ref[f"{condition} {split}"] = values[split]
        table.loc[f"paper {row} (reference)"] = pd.Series(ref)
    return table


def render_markdown(table: pd.DataFrame, sources: Mapping[str, str]) -> str:
    lines = [
        "# Data audit: count information that simple readouts find",
        "",
        "Validation accuracy (%) of each readout trained on `train_10` or `train` and scored on `val`",
        "(`repro audit-data`; the readouts are defined in `repro/data/audit.py` and docs/simulation.md).",
        "The last rows are the paper's vision-only models on the real data (Table 1), for reference.",
        "",
        "| readout | " + " | ".join(table.columns) + " |",
        "|---|" + "---|" * len(table.columns),
    ]
    for name, row in table.iterrows():
        cells = ["-" if pd.isna(v) else f"{v:.1f}" for v in row]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    lines += ["", "Datasets:", ""]
    lines += [f"- `{c}`: {src}" for c, src in sources.items()]
    return "\n".join(lines) + "\n"


def main(cfg) -> int:
    """`repro audit-data`: audit the dataset (each condition of a simulated one), print the table, write
    `data_audit.{md,csv}` into `cfg.out_dir`."""
    from omegaconf import OmegaConf

    from repro.data.format import DATA_DIR_NAME, SPLITS_DIR_NAME

    results: dict[str, pd.DataFrame] = {}
    sources: dict[str, str] = {}
    if cfg.dataset.simulated:
        from repro.data.generate import simulate
        from repro.data.generate.config import simulate_config

        for condition in cfg.conditions:
            d = OmegaConf.create(OmegaConf.to_container(cfg.dataset, resolve=False))
            d.conditions = str(condition)
            d = OmegaConf.create(
                OmegaConf.to_container(OmegaConf.merge(cfg, {"dataset": d}).dataset, resolve=True)
            )
            out = Path(d.out_dir)
            if not (out / "manifest.json").is_file():
                if not cfg.simulate_missing:
                    raise FileNotFoundError(
                        f"{out}: no simulated dataset (run `repro simulate dataset.conditions={condition}`)"
                    )
                simulate(simulate_config(d, workers=int(cfg.workers), progress=bool(cfg.progress)))
            results[str(condition)] = _audit_root(out / DATA_DIR_NAME, out / SPLITS_DIR_NAME, str(condition))
            sources[str(condition)] = f"dataset={cfg.dataset.name}, conditions={condition}, {_relative(out)}"
    else:
        out = Path(cfg.dataset.out_dir)
        results[cfg.dataset.name] = _audit_root(out / DATA_DIR_NAME, out / SPLITS_DIR_NAME, cfg.dataset.name)
        sources[cfg.dataset.name] = f"dataset={cfg.dataset.name}, {_relative(out)}"
    table = audit_table(results)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(table.round(1).to_string())
    out_dir = Path(cfg.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    table.round(2).to_csv(out_dir / "data_audit.csv", index_label="readout")
    (out_dir / "data_audit.md").write_text(render_markdown(table, sources))
    print(f"[audit-data] wrote {out_dir / 'data_audit.md'} and data_audit.csv")
    return 0


def _audit_root(data_root: Path, splits_dir: Path, name: str) -> pd.DataFrame:
    import time

    t0 = time.perf_counter()
    data = load_audit_data(data_root, splits_dir)
    frame = audit(data)
    print(
        f"[audit-data] {name}: {len(data.sample_ids)} recordings audited in {time.perf_counter() - t0:.1f} s"
    )
    return frame


def _relative(path: Path) -> str:
    try:
        return Path(path).resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return Path(path).as_posix()
