"""The real recordings' learning curves: a reader of the authors' earlier SLURM training logs.

The authors' earlier repository (`mrsgzg/Ball_counting_CNN`, commit 088cdd7) holds the logs of training runs on
the real recordings (`Runing_Script/<model>/slurm-<job>.out`), from an earlier pipeline than the paper's
(docs/anchor.md). They are the only public measurements of learning on the real data. Each log prints its
configuration (the training CSV names the data fraction) and, every epoch, the validation loss and accuracies,
measured on the same 242-sequence validation split as the package's:

- the embodied model (`Main.py`, printed from epoch 0 as `Epoch [e]`): `Val Count Acc` (every padded step
  against its running count: the package's `all_steps` reading), `Final Count Acc` (padded step 10:
  `padded_final`), `True Final Count Acc` (the first step whose label is the sequence's count, i.e. the last real
  frame: `last_real`) and `Joint MSE` (next-step joints, z-scored units);
- the single-image CNN (`Main_single_image.py`, printed from epoch 1 as `Epoch [e/E]`): `Val Acc`, over every
  real frame of every validation sequence, each labelled with its sequence's count (the package's `all_steps`
  reading of a model trained on every real frame; the logs have no last-frame accuracy).

Every accuracy in these logs is a mean of per-batch means (batch 16; the last, shorter batch weighs as much as a
full one), not a per-sample mean as the package logs; they are kept as printed and compared as they are.

`REAL_CURVES_CSV` (`repro/reference/real_curves.csv`) holds one row per log and epoch, made by

    python -m repro.reference.real_logs <checkout of Ball_counting_CNN> [-o repro/reference/real_curves.csv]

from the logs of `LOGS` only: the full embodied model at lambda 0.3 (`Embodiment_full`) and the single-image CNN
(`Visual_CNN_only`), at every fraction. The ablations (`Embodiment_Visual_only`, `Embodiment_Count_only`) and the
lambda 0.5 / 0.8 logs are left out on purpose: they are a later check, and nothing here is tuned to them.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Iterable
from pathlib import Path

import pandas as pd

SOURCE_REPO = "mrsgzg/Ball_counting_CNN"
SOURCE_COMMIT = "088cdd7"
REAL_CURVES_CSV = Path(__file__).with_name("real_curves.csv")
# The logs read (model folder -> the package's family and the embodied loss weight lambda).
LOGS = {
    "Embodiment_full": ("embodied", 0.3),
    "Visual_CNN_only": ("single_image", None),
}
# The training CSV a log names -> the data fraction (the official split files).
SPLIT_FRACTIONS = {"train_5": 0.05, "train_10": 0.1, "train_20": 0.2, "train_50": 0.5, "train": 1.0}
BATCH_SIZE = 16  # every log's `--batch_size`
COLUMNS = (
    "source",
    "model",
    "family",
    "joint_loss_weight",
    "fraction",
    "train_samples",
    "steps_per_epoch",
    "epoch",
    "step",
    "train_loss",
    "val_loss",
    "last_real",
    "padded_final",
    "all_steps",
    "joint_mse",
)

_NUM = r"([-+0-9.eE]+|nan|inf)"
_EMBODIED_EPOCH = re.compile(r"^Epoch \[(\d+)\] - Time:")
_SINGLE_EPOCH = re.compile(r"^Epoch \[(\d+)/(\d+)\] - Time:")
_TRAIN_CSV = re.compile(r"train_csv:\s*\S*ball_counting_dataset_(train(?:_\d+)?)\.csv")
_EMBODIED_SAMPLES = re.compile(r"^Training data: (\d+) samples")
_SINGLE_SAMPLES = re.compile(r"^\s*Training samples: ([\d,]+)")
_FIELDS = {
    "losses": re.compile(rf"^Train Loss: {_NUM} \| Val Loss: {_NUM}"),
    "count_acc": re.compile(rf"^Train Count Acc: {_NUM} \| Val Count Acc: {_NUM}"),
    "final": re.compile(rf"^Final Count Acc: {_NUM}"),
    "true_final": re.compile(rf"^True Final Count Acc: {_NUM}"),
    "joint_mse": re.compile(rf"^Joint MSE: {_NUM}"),
    "acc": re.compile(rf"^Train Acc: {_NUM} \| Val Acc: {_NUM}"),
}


class LogFormatError(ValueError):
    """A log that is not one of the earlier pipeline's training logs, or is cut inside an epoch's block."""


def _fraction(text: str, name: str) -> float:
    match = _TRAIN_CSV.search(text)
    if not match or match.group(1) not in SPLIT_FRACTIONS:
        raise LogFormatError(f"{name}: no `train_csv: ...ball_counting_dataset_train[_N].csv` line")
    return SPLIT_FRACTIONS[match.group(1)]


def _samples(lines: list[str], pattern: re.Pattern[str], name: str) -> int:
    for line in lines:
        if match := pattern.match(line.strip()):
            return int(match.group(1).replace(",", ""))
    raise LogFormatError(f"{name}: no line giving the number of training samples")


def parse_log(text: str, name: str = "<log>", family: str | None = None) -> pd.DataFrame:
    """The per-epoch rows of one log (``COLUMNS`` less source/model/family/lambda, which `read_logs` adds).

    ``epoch`` counts completed training epochs (1 = after the first; the embodied trainer prints from 0, the
    single-image one from 1), ``step`` the optimizer steps by then (``epoch * steps_per_epoch``). Accuracies are
    percentages. ``family``: "embodied" or "single_image" (default: told by the log's epoch lines). An epoch
    printed twice (a resumed job) keeps its last block."""
    lines = text.splitlines()
    fraction = _fraction(text, name)
    if family is None:
        family = "single_image" if any(_SINGLE_EPOCH.match(x) for x in lines) else "embodied"
    if family not in ("embodied", "single_image"):
        raise LogFormatError(f"{name}: unknown family {family!r}")
    embodied = family == "embodied"
    samples_line = _EMBODIED_SAMPLES if embodied else _SINGLE_SAMPLES
    train_samples = _samples(lines, samples_line, name)
    per_epoch = math.ceil(train_samples / BATCH_SIZE)
    epoch_line = _EMBODIED_EPOCH if embodied else _SINGLE_EPOCH
    needed = ("losses", "count_acc", "final", "true_final", "joint_mse") if embodied else ("losses", "acc")
    rows: dict[int, dict[str, float]] = {}
    for i, line in enumerate(lines):
        match = epoch_line.match(line.strip())
        if not match:
            continue
        epoch = int(match.group(1)) + (1 if embodied else 0)
        block: dict[str, tuple[float, ...]] = {}
        for follow in lines[i + 1 : i + 8]:
            for key in needed:
                if key not in block and (m := _FIELDS[key].match(follow.strip())):
                    block[key] = tuple(float(g) for g in m.groups())
        if missing := [k for k in needed if k not in block]:
            raise LogFormatError(f"{name}: epoch {epoch} has no {', '.join(missing)} line")
        row = {
            "fraction": fraction,
            "train_samples": train_samples,
            "steps_per_epoch": per_epoch,
            "epoch": epoch,
            "step": epoch * per_epoch,
            "train_loss": block["losses"][0],
            "val_loss": block["losses"][1],
        }
        if embodied:
            row.update(
                last_real=100 * block["true_final"][0],
                padded_final=100 * block["final"][0],
                all_steps=100 * block["count_acc"][1],
                joint_mse=block["joint_mse"][0],
            )
        else:
            row.update(last_real=math.nan, padded_final=math.nan, all_steps=100 * block["acc"][1])
            row["joint_mse"] = math.nan
        rows[epoch] = row
    if not rows:
        raise LogFormatError(f"{name}: no epoch lines")
    return pd.DataFrame([rows[e] for e in sorted(rows)])


def read_logs(checkout: Path, models: Iterable[str] = tuple(LOGS)) -> pd.DataFrame:
    """Every log of ``models`` under ``checkout/Runing_Script`` as one frame of ``COLUMNS``."""
    frames = []
    for model in models:
        if model not in LOGS:
            raise ValueError(f"unknown log folder {model!r}; the curves are read from {', '.join(LOGS)}")
        family, weight = LOGS[model]
        folder = checkout / "Runing_Script" / model
        logs = sorted(folder.glob("slurm-*.out"))
        if not logs:
            raise FileNotFoundError(f"{folder}: no slurm-*.out logs")
        for log in logs:
            frame = parse_log(log.read_text(errors="replace"), str(log), family)
            frame.insert(0, "joint_loss_weight", math.nan if weight is None else weight)
            frame.insert(0, "family", family)
            frame.insert(0, "model", model)
            frame.insert(0, "source", f"{SOURCE_REPO}@{SOURCE_COMMIT}:Runing_Script/{model}/{log.name}")
            frames.append(frame)
    out = pd.concat(frames, ignore_index=True)[list(COLUMNS)]
    return out.sort_values(["family", "fraction", "epoch"], kind="stable").reset_index(drop=True)


def load_real_curves(path: Path = REAL_CURVES_CSV) -> pd.DataFrame:
    """The committed real curves (`REAL_CURVES_CSV`), checked to hold ``COLUMNS``."""
    frame = pd.read_csv(path)
    if missing := [c for c in COLUMNS if c not in frame.columns]:
        raise ValueError(f"{path}: missing columns {', '.join(missing)}")
    return frame


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkout", type=Path, help="a checkout of the authors' Ball_counting_CNN repository")
    parser.add_argument("-o", "--out", type=Path, default=REAL_CURVES_CSV)
    args = parser.parse_args(argv)
    try:
        frame = read_logs(args.checkout)
    except (LogFormatError, FileNotFoundError, ValueError) as err:
        print(f"real_logs: error: {err}", file=sys.stderr)
        return 1
    frame.to_csv(args.out, index=False, float_format="%.6g")
    per_log = frame.groupby(["model", "fraction"]).epoch.max()
    print(f"[real_logs] {len(frame)} epochs from {len(per_log)} logs -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
