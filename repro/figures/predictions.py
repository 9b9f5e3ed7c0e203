"""`python -m repro.figures.predictions`: where the counts are lost, read from finished runs,
written to ``paper_figures/diagnostics/`` (``predictions.md``, ``predictions_steps.csv``,
``predictions_train_val.csv``, ``predictions.png``).

For each finished run of the rows asked for (one experiment, one data fraction, one learning-rate schedule):

- **the per-step predictions** of its best capture (`hidden_states/best.npz`, the lowest-loss validation): at
  each real step, how often the prediction is the running count, below it (a visit read as a repeat) or above
  it, and at the padded steps whether the count is held (`repro.analysis.predictions`);
- **training-set accuracy** at the best checkpoint (`checkpoints/best.pt`): the network is run over the
  training split and over the validation split through the run's own LightningModule (`forward_batch`, in the
  precision it trained in), each scored under every reading (`repro.readings.sequence_scores`). The training
  split is read as validation reads it: in its stored order, joints unshuffled (E6 trained on shuffled joints).
  The validation split re-scored this way is set beside the reading the run logged, as a check of the path.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro import readings
from repro.analysis import predictions as pa

OUT_DIR = Path("paper_figures/diagnostics")
ROWS = ("E3", "E3-joints", "E3-frames", "E6", "V1", "V2")


def run_config(record: Any) -> dict[str, Any]:
    """The run's resolved config (its `config.json` artifact)."""
    with tempfile.TemporaryDirectory() as tmp:
        return json.loads(record._store().download(record.run_id, "config.json", tmp).read_text())


def evaluate(
    record: Any, splits: Sequence[str] = ("train", "val"), which: str = "best"
) -> dict[str, dict[str, np.ndarray]]:
    """Per split, the capture arrays (`ball_count`, `sequence_length`, `final_pred`, `step_pred` ...) of the run's
    ``which`` network (`checkpoints/<which>.pt`: best | last) over that split, computed by its own
    LightningModule in the precision it trained in."""
    import torch
    from omegaconf import OmegaConf
    from torch.utils.data import DataLoader

    from repro.data.datamodule import _Collate
    from repro.training.build import datamodule_from_config, module_from_config
    from repro.training.callbacks import capture_arrays

    cfg = OmegaConf.create(run_config(record))
    cfg.model.pretrained = False  # the weights come from the checkpoint
    dm = datamodule_from_config(cfg)
    dm.setup("fit")
    module = module_from_config(cfg)
    payload = torch.load(
        record.artifact_file(f"checkpoints/{which}.pt"), map_location="cpu", weights_only=True
    )
    module.net.load_state_dict(payload["state_dict"], strict=True)
    if getattr(module, "motor_input", "raw") != "raw":
        shift, scale = motor_statistics(record, payload, len(cfg.data.joint_indices))
        module.motor_shift.copy_(torch.as_tensor(shift, dtype=module.motor_shift.dtype))
        module.motor_scale.copy_(torch.as_tensor(scale, dtype=module.motor_scale.dtype))
        module.motor_fitted.fill_(True)
    module.eval()
    cast = (
        torch.autocast("cpu", dtype=torch.bfloat16) if record.precision.startswith("bf16") else nullcontext()
    )
    out = {}
    for split in splits:
        dataset = dm.train_set if split == "train" else dm.val_set
        loader = DataLoader(dataset, batch_size=64, shuffle=False, collate_fn=_Collate(dm.max_len))
        module.capture = {}
        module.metrics["val"].reset()
        with torch.no_grad(), cast:
            for batch in loader:
                module.forward_batch(batch, "val")
        out[split] = capture_arrays(module.capture)
    return out


def motor_statistics(record: Any, payload: dict[str, Any], joints: int) -> tuple[np.ndarray, np.ndarray]:
    """The `motor_shift` / `motor_scale` a run standardised its joints with: from the exported weights where
    they hold them, else from the `motor/shift_<j>` / `motor/scale_<j>` metrics it logged."""
    if "motor_shift" in payload:
        return np.asarray(payload["motor_shift"]), np.asarray(payload["motor_scale"])
    history = record.history
    shift = [float(history[f"motor/shift_{j}"].dropna().iloc[0]) for j in range(joints)]
    scale = [float(history[f"motor/scale_{j}"].dropna().iloc[0]) for j in range(joints)]
    return np.asarray(shift), np.asarray(scale)


def split_readings(arrays: dict[str, np.ndarray]) -> dict[str, float]:
    """Accuracy (%) of one split's arrays under every reading, and on counts of 5 and up at the last real frame."""
    out = {r: 100.0 * float(readings.sequence_scores(arrays, r).mean()) for r in readings.READINGS}
    many = np.asarray(arrays["ball_count"]) >= readings.MANY_BALLS
    last = readings.sequence_scores(arrays, "last_real")
    out[readings.LAST_REAL_MANY] = 100.0 * float(last[many].mean()) if many.any() else math.nan
    return out


def run_lines(record: Any, which: str = "best") -> tuple[list[dict], pd.DataFrame]:
    """(train/val accuracy lines, per-step profile of the ``which`` capture: best | last) of one run."""
    meta = {"row": record.row, "seed": record.seed, "scheduler": record.scheduler, "run_id": record.run_id}
    splits = evaluate(record, which=which)
    lines = []
    for split, arrays in splits.items():
        lines.append(
            {**meta, "split": split, "sequences": len(arrays["ball_count"]), **split_readings(arrays)}
        )
    lines.append(
        {
            **meta,
            "split": "val (logged)",
            "sequences": math.nan,
            **{r: 100.0 * record.reading(r, which) for r in readings.READINGS},
            readings.LAST_REAL_MANY: 100.0 * logged_many(record, which),
        }
    )
    capture = record.hidden_states("best" if which == "best" else record.last_capture())
    if "step_pred" in capture:
        profile = pa.step_profile(capture["step_pred"], capture["ball_count"], capture["sequence_length"])
        profile.insert(0, "row", record.row)
        profile.insert(1, "seed", record.seed)
    else:
        profile = pd.DataFrame()
    return lines, profile


def logged_many(record: Any, which: str) -> float:
    """The logged accuracy on 5+ balls at the last real frame, at the best validation or the last epoch."""
    if which == "best":
        return record.best.get(f"best/{readings.LAST_REAL_MANY_KEY}", math.nan)
    column = record.history.get(readings.LAST_REAL_MANY_KEY)
    return float(column.dropna().iloc[-1]) if column is not None and column.notna().any() else math.nan


def render_markdown(acc: pd.DataFrame, steps: pd.DataFrame, facts: dict[str, str]) -> str:
    cols = [*readings.READINGS, readings.LAST_REAL_MANY]
    labels = [readings.READINGS[r].label for r in readings.READINGS] + ["last real frame, 5+ balls"]
    out = [
        "# Where the count is lost: per-step predictions and training-set accuracy",
        "",
        f"Runs: experiment `{facts['experiment']}`, {facts['fraction']} % data, schedule {facts['scheduler']}, "
        f"rows {facts['rows']}; {facts['checkpoint']}. Machine: {facts['machine']}. "
        "Written by `python -m repro.figures.predictions` (module docstring: what is computed).",
        "",
        f"## Training-set against validation accuracy at the {facts['which']} checkpoint",
        "",
        "Mean (sd) over seeds, in %. `train`: the training split read as validation reads it; `val`: the "
        "validation split re-scored through the same path; `val (logged)`: what the run logged at that "
        "validation.",
        "",
        "| row | split | seeds | " + " | ".join(labels) + " |",
        "|---|---|---|" + "---|" * len(cols),
    ]
    for (row, split), group in acc.groupby(["row", "split"], sort=False):
        cells = []
        for c in cols:
            v = group[c].dropna()
            cells.append(
                "-" if v.empty else f"{v.mean():.1f}" + (f" ({v.std(ddof=1):.1f})" if len(v) > 1 else "")
            )
        out.append(f"| {row} | {split} | {group['seed'].nunique()} | " + " | ".join(cells) + " |")
    if not steps.empty:
        out += [
            "",
            f"## Per-step predictions of the {facts['which']} capture (validation)",
            "",
            "Share of predictions at each step, mean over seeds, in %: at real step t the label is t (`below`: the "
            "count did not advance, a visit read as a repeat); at padded steps the label is the sequence's count "
            "(`below`: the count dropped, `above`: a repeat counted).",
            "",
            "| row | phase | step | sequences | correct | below | above |",
            "|---|---|---|---|---|---|---|",
        ]
        mean = steps.groupby(["row", "phase", "step"], sort=False)[["n", "correct", "below", "above"]].mean()
        for (row, phase, step), v in mean.iterrows():
            out.append(
                f"| {row} | {phase} | {step} | {v.n:.0f} | {100 * v.correct:.1f} | {100 * v.below:.1f} | "
                f"{100 * v.above:.1f} |"
            )
    return "\n".join(out) + "\n"


def plot(steps: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(dict.fromkeys(steps["row"]))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, phase in zip(axes, ("real", "padded"), strict=True):
        part = steps[steps.phase == phase]
        for row in rows:
            m = part[part.row == row].groupby("step")[["correct", "below"]].mean()
            (line,) = ax.plot(m.index, 100 * m.correct, marker="o", label=f"{row} correct")
            ax.plot(m.index, 100 * m.below, ls="--", color=line.get_color(), label=f"{row} below")
        ax.set_title({"real": "real steps (label t)", "padded": "padded steps (label N)"}[phase])
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share of predictions (%)")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    from repro.config import runs_dir
    from repro.figures.anchor import schedule_runs
    from repro.figures.diagnostics import machine
    from repro.tracking.client import Tracker, sqlite_uri
    from repro.tracking.reader import records

    p = argparse.ArgumentParser(
        prog="python -m repro.figures.predictions", description=__doc__.split("\n")[0]
    )
    p.add_argument("--experiment", default="repro-cpu")
    p.add_argument("--rows", default=",".join(ROWS))
    p.add_argument("--fraction", type=float, default=0.1)
    p.add_argument("--scheduler", default="constant", help="constant | cosine")
    p.add_argument(
        "--dataset",
        default="paper",
        help="the runs' dataset, its conf/dataset name (paper, closeup, tiny, real)",
    )
    p.add_argument(
        "--any-run",
        action="store_true",
        help="read the newest finished run of each row and seed whatever its overrides (default: only the "
        "profile's own cells, not a study's arms: repro.tracking.select)",
    )
    p.add_argument("--out", type=Path, default=OUT_DIR)
    p.add_argument(
        "--checkpoint", choices=("best", "last"), default="best", help="best: lowest validation loss"
    )
    p.add_argument(
        "--name", default=None, help="file stem of the outputs (default: predictions, predictions_last)"
    )
    args = p.parse_args(argv)
    rows = [r for r in args.rows.split(",") if r]
    root = runs_dir()
    tracker = Tracker(sqlite_uri(root / "mlflow.db"), root / "mlartifacts", args.experiment)
    runs = schedule_runs(
        records(tracker), rows, args.fraction, dataset=args.dataset, plain=None if args.any_run else True
    ).get(args.scheduler, [])
    if not runs:
        print(
            f"error: no finished run of rows {','.join(rows)} at {args.fraction:g} under {args.scheduler} in "
            f"experiment {args.experiment} ({root / 'mlflow.db'})",
            file=sys.stderr,
        )
        return 1
    acc_lines, profiles = [], []
    for record in runs:
        print(f"[predictions] {record.label} ({record.scheduler})", flush=True)
        lines, profile = run_lines(record, args.checkpoint)
        acc_lines += lines
        profiles.append(profile)
    acc = pd.DataFrame(acc_lines)
    steps = pd.concat([p for p in profiles if not p.empty], ignore_index=True) if profiles else pd.DataFrame()
    args.out.mkdir(parents=True, exist_ok=True)
    stem = args.out / (args.name or ("predictions" if args.checkpoint == "best" else "predictions_last"))
    acc.to_csv(f"{stem}_train_val.csv", index=False, float_format="%.2f")
    steps.to_csv(f"{stem}_steps.csv", index=False, float_format="%.4f")
    facts = {
        "experiment": args.experiment,
        "fraction": f"{100 * args.fraction:g}",
        "scheduler": args.scheduler,
        "rows": ", ".join(dict.fromkeys(r.row for r in runs)),
        "machine": machine(),
        "which": args.checkpoint,
        "checkpoint": "best checkpoint (lowest validation loss)"
        if args.checkpoint == "best"
        else "last epoch",
    }
    Path(f"{stem}.md").write_text(render_markdown(acc, steps, facts))
    written = [f"{stem}.md", f"{stem}_train_val.csv", f"{stem}_steps.csv"]
    if not steps.empty:
        written.append(str(plot(steps, Path(f"{stem}.png"))))
    print(f"[predictions] wrote {', '.join(written)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
