"""What the figure stage reads besides the store's metrics and captures: the runs' exported networks and
validation frames for Grad-CAM (Fig. 2c), a render of the simulated set-up, and the dataset's split counts."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from repro.config import repo_root, runs_dir, sim_environment
from repro.figures import compute
from repro.figures.style import pct
from repro.tracking.reader import RunRecord

FrameSource = Callable[[int], Any]  # image size (px) -> validation `SequenceDataset` over the frame cache


def provenance_path(path: str | Path) -> str | None:
    """A path as committed outputs write it, never absolute: relative to the clone (`runs/cache/...`), else
    relative to `REPRO_RUNS_DIR` (`$REPRO_RUNS_DIR/cache/...`); None for a path outside both."""
    resolved = Path(path).resolve()
    for root, prefix in ((repo_root(), ""), (runs_dir(), "$REPRO_RUNS_DIR/")):
        try:
            return prefix + resolved.relative_to(root).as_posix()
        except ValueError:
            continue
    return None


def store_provenance(uri: str) -> str:
    """The store as committed outputs name it, never by an absolute path: relative to the clone
    (`sqlite:///runs/mlflow.db`), else relative to `REPRO_RUNS_DIR` (`sqlite:///$REPRO_RUNS_DIR/mlflow.db`),
    else only as a local store elsewhere (the manifest's experiment and run ids name the runs). A server URI
    (`http://...`) is not a path of this machine and is kept."""
    scheme = next((s for s in ("sqlite:///", "file://") if uri.startswith(s)), None)
    if scheme is None:
        return uri
    path = provenance_path(uri.removeprefix(scheme))
    if path is None:
        return "a local store outside the clone and REPRO_RUNS_DIR (named by the experiment and run ids)"
    return scheme + path


def gradcam_data(
    rows: Sequence[str],
    by_row: Mapping[str, Sequence[RunRecord]],
    missing: Mapping[str, str],
    frames_source: FrameSource | None,
    options: Any,  # FigureOptions
) -> tuple[compute.GradCAMData, list[RunRecord], str]:
    """Fig. 2c's maps: Grad-CAM of the first seed of each of ``rows`` at `fraction`, from each run's exported
    network (`checkpoints/last.pt`, or `best.pt` with capture=best) on validation frames of the run's dataset.
    Returns the maps, the runs used and the footer's note."""
    from repro.training.weights import load_network

    f = options.fraction
    weights = "best" if options.capture == "best" else "last"
    models: list[compute.GradCAMModel] = []
    frames: dict[int, np.ndarray] = {}
    ids: dict[int, str] = {}
    used: list[RunRecord] = []
    frame_message = ""
    val_sets: dict[int, Any] = {}
    for row in rows:
        at = sorted([r for r in by_row.get(row, []) if math.isclose(r.fraction, f)], key=lambda r: r.seed)
        if not at:
            models.append(
                compute.GradCAMModel(
                    row, row, message=missing.get(row, f"no finished {row} runs at {pct(f)}")
                )
            )
            continue
        run = at[0]
        label = (
            f"{run.row} s{run.seed}\n{'embodied' if run.model_kind == 'embodied' else 'single image'}, "
            + ("pretrained" if run.pretrained else "random init")
        )
        model = compute.GradCAMModel(label, row)
        models.append(model)
        if options.capture == "first":
            model.message = (
                "capture=first: runs keep only best.pt and last.pt, not the first capture's weights"
            )
            continue
        if not options.gradcam or frames_source is None:
            model.message = "no validation frames given to the figure stage (frames_source)"
            continue
        size = int(run.params.get("data.image_size", "0"))
        try:
            if size not in val_sets:
                val_sets[size] = frames_source(size)
            val_set = val_sets[size]
            fingerprint = run.tags.get("dataset_fingerprint")
            cached = val_set.cache.meta.get("fingerprint")
            if fingerprint and cached and fingerprint != cached:
                model.message = (
                    f"the frame cache ({cached[:20]}) is not the run's dataset ({fingerprint[:20]})"
                )
                continue
            net, _ = load_network(run.artifact_file(f"checkpoints/{weights}.pt"))
            picks = compute.gradcam_sequences(val_set, compute.GRADCAM_COUNTS)
            overlays, preds, fr, sid = compute.compute_gradcam(net, run.model_kind, val_set, picks)
        except Exception as err:  # noqa: BLE001 - one model's failure is shown in its row
            model.message = f"{type(err).__name__}: {err}"
            continue
        model.label = f"{label}\n({weights}.pt, epoch {run.params.get('trainer.max_epochs', '?') if weights == 'last' else run.best.get('best/epoch', '?')})"
        model.overlays, model.predictions = overlays, preds
        frames.update({k: v for k, v in fr.items() if k not in frames})
        ids.update({k: v for k, v in sid.items() if k not in ids})
        used.append(run)
    if not frames:
        frame_message = "no frames (see the model rows)"
    data = compute.GradCAMData(
        compute.GRADCAM_COUNTS, compute.GRADCAM_LAYERS, frames, ids, models, frame_message
    )
    absent = [n for n in compute.GRADCAM_COUNTS if n not in frames and any(not m.message for m in models)]
    note = f"counts without a validation sequence: {absent}" if absent else ""
    return data, used, f"weights: {weights}.pt; first seed per row at {pct(f)}. {note}"


def setup_images(options: Any) -> tuple[dict[str, np.ndarray] | None, str]:
    """Render the simulated set-up with `repro.sim.gallery` in a subprocess (keeps EGL out of this process):
    view name -> image, or None and why."""
    import matplotlib.image as mpimg

    images, message = None, ""
    if not options.render_setup:
        message = "rendering switched off (FigureOptions.render_setup=False)"
    else:
        tmp = Path(tempfile.mkdtemp(prefix="repro-gallery-"))
        try:
            env = sim_environment()
            proc = subprocess.run(
                [sys.executable, "-m", "repro.sim.gallery", str(tmp), "0"],
                env=env, capture_output=True, text=True, timeout=600, cwd=repo_root(),
            )  # fmt: skip
            if proc.returncode != 0:
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                message = f"rendering failed (exit {proc.returncode}): {tail[0][:200]}"
            else:
                images = {p.name: mpimg.imread(p) for p in tmp.glob("*.png")}
        except (OSError, subprocess.SubprocessError) as err:
            message = f"rendering failed: {err}"
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return images, message


def dataset_counts(
    runs: Sequence[RunRecord], frames_source: FrameSource | None
) -> tuple[dict[str, dict[int, int]] | None, str]:
    """Sequences per count in each split (and "total"): from the frame cache's index (frames_source), else the
    manifest of the runs' dataset (`<dataset.out_dir>/manifest.json`); None when neither is found. Returns the
    counts and where they were read, in words."""

    counts: dict[str, dict[int, int]] | None = None
    source = "no frame cache and no dataset manifest found"
    if frames_source is not None:
        size = int(runs[0].params.get("data.image_size", "64")) if runs else 64
        try:
            cache = frames_source(size).cache
            counts = {
                split: dict(zip(*np.unique(cache.ball_count[rows], return_counts=True), strict=True))
                for split, rows in cache.splits.items()
            }
            everything = np.unique(
                np.concatenate([cache.splits[s] for s in ("train", "val") if s in cache.splits])
            )
            counts["total"] = dict(
                zip(*np.unique(cache.ball_count[everything], return_counts=True), strict=True)
            )
            data_root = _shown(cache.meta["data_root"]) if "data_root" in cache.meta else "?"
            source = f"frame cache index {_shown(cache.path)} (dataset {data_root})"
        except Exception as err:  # noqa: BLE001 - fall back to the manifest
            source = f"frame cache unavailable ({type(err).__name__}: {err})"
    if counts is None:
        for r in runs:
            manifest = Path(r.params.get("dataset.out_dir", "")) / "manifest.json"
            if manifest.is_file():
                data = json.loads(manifest.read_text())
                counts = {s: {int(k): v for k, v in c.items()} for s, c in data["split_counts"].items()}
                counts["total"] = {int(k): v for k, v in data["sequences_per_count"].items()}
                source = f"dataset manifest {_shown(manifest)}"
                break
    counts = {s: {int(k): int(v) for k, v in c.items()} for s, c in counts.items()} if counts else None
    return counts, source


def _shown(path: str | Path) -> str:
    """A path in a panel's message (committed in manifest.json): `provenance_path`, or its last two parts."""
    return provenance_path(path) or f".../{'/'.join(Path(path).parts[-2:])}"


def paper_table1() -> tuple[dict[tuple[str, float], float], dict[tuple[str, float], float]]:
    """The paper's Table 1: (row, fraction) -> accuracy (%) and -> joint MSE (x10^2), for the ticks on the bars."""
    from repro.reference import REFERENCE_DIR, by_fraction

    paper = list(by_fraction(REFERENCE_DIR / "paper_table1.csv"))
    acc = {(str(r["model"]), float(f)): float(r[f"acc{tag}_mean"]) for r, f, tag in paper}
    mse = {(str(r["model"]), float(f)): float(r[f"mse{tag}_mean"]) for r, f, tag in paper}
    return acc, mse


def paper_headline() -> dict[str, Any]:
    """The numbers the paper states in its text (`repro/reference/headline.json`)."""
    from repro.reference import REFERENCE_DIR

    return json.loads((REFERENCE_DIR / "headline.json").read_text())


def paper_counts_note() -> str:
    """The paper's sequences per count and split sizes, in words, from `repro.data.splits` (not restated)."""
    from repro.data.splits import PAPER_COUNTS, split_sizes

    sizes = split_sizes(PAPER_COUNTS)
    total = {
        split: sum(per_count[split] for per_count in sizes.values())
        for split in ("train", "train_50", "train_10", "val")
    }
    return (
        f"Paper: {', '.join(str(n) for n in PAPER_COUNTS.values())} sequences for 1-{max(PAPER_COUNTS)} balls; "
        f"validation {total['val']}, training {total['train']} / {total['train_50']} / {total['train_10']}."
    )
