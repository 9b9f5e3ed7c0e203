"""`python -m repro.figures.diagnostics`: frame diagnostics on the validation split (what the frames
carry, and how large a map the encoder keeps), written to ``paper_figures/diagnostics/`` (``frames.md``, ``frames.csv``,
``frames.png``).

Reads the simulated dataset and its training caches (the package's `build_cache`, which builds a missing cache
once under ``runs/cache/``), encodes the validation frames with each encoder at each size, and runs
`repro.analysis.frames` on the pixels and on the features. Encoders, each pooled to a 256-vector as its model pools:

- ``alexnet``: `VisualEncoder` (AlexNet ``features`` + AdaptiveAvgPool2d(1), E1-E12, V1-V4); map 1x1 at 64 px,
  6x6 at 224 px; untrained = ``torch.manual_seed(seed)`` then the constructor (ImageNet weights are not used);
- ``earlier_cnn``: `EarlierCNN` (E0, V0) in eval mode, map S/8 x S/8, global average over the map (E0's global
  path, `EarlierEmbodiedModel.encode`, before its Linear adapter, which a standardised linear probe does not need);
- ``--checkpoint PATH``: the visual encoder of a package checkpoint (``runs/checkpoints/<key>/best.ckpt`` as
  training writes it, or an exported ``best.pt``), pooled as above, at ``--checkpoint-size`` px.

At 224 px only ``--sequences-224`` validation sequences drawn at random are encoded (CPU time); the 64 px
analyses are given on all validation sequences and on that same subset.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
import time
import types
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from repro.analysis import frames as fa

DATASET = "sim-as_recorded"
SIZES = (64, 224)
ENCODERS = ("alexnet", "earlier_cnn")
PROBES = {
    "new_visit_signed": "new visit or repeat? (f(t) - f(t-1))",
    "new_visit_abs": "new visit or repeat? (|f(t) - f(t-1)|)",
    "balls_in_view": "how many balls in view? (visible_balls)",
}
LABELS = {
    "visit_consecutive": "visit vs previous frame",
    "visit_nearest_other": "visit vs nearest other visit",
    "padded_repeat": "padded repeat vs previous",
    "other_sequence": "visit vs another sequence's",
}


# --- encoders -------------------------------------------------------------------------------------
def _pooled_earlier(cnn: Any) -> Any:
    from torch import nn

    class PooledEarlierCNN(nn.Module):
        """`EarlierCNN` map -> global average (E0's global path)."""

        def __init__(self) -> None:
            super().__init__()
            self.cnn = cnn

        def forward(self, images):  # noqa: ANN001, ANN202
            return self.cnn(images).mean(dim=(2, 3))

        def feature_map(self, images):  # noqa: ANN001, ANN202
            return self.cnn(images)

    return PooledEarlierCNN()


def _with_map(encoder: Any) -> Any:
    """`VisualEncoder` with a `feature_map` (the map before its pool)."""
    encoder.feature_map = lambda images: encoder.features(encoder.normalise(images))
    return encoder


def untrained_encoder(name: str, seed: int = 0) -> Any:
    """The seeded initialisation of ``name`` (`ENCODERS`), in eval mode."""
    import torch

    from repro.models.earlier import EarlierCNN
    from repro.models.encoders import VisualEncoder

    if name not in ENCODERS:
        raise ValueError(f"name must be one of {ENCODERS}, got {name!r}")
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        enc = _with_map(VisualEncoder()) if name == "alexnet" else _pooled_earlier(EarlierCNN())
    return enc.eval()


def checkpoint_encoder(path: str | Path) -> tuple[Any, str]:
    """The visual encoder of a package checkpoint, pooled as its model pools, and its encoder name. ``path``: a
    Lightning checkpoint (``*.ckpt``: ``hyper_parameters`` and ``state_dict`` with ``net.`` keys, as
    `repro train` writes under ``runs/checkpoints/<key>/``) or an exported weights file (``*.pt``,
    `repro.training.weights`)."""
    import torch

    from repro.models.encoders import VisualEncoder
    from repro.training.modules import build_network
    from repro.training.weights import load_network

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} not found")
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if "hyper_parameters" in payload:  # Lightning
        hp = payload["hyper_parameters"]
        net = build_network(dict(hp["model"]), int(hp.get("max_count", 10)) + 1, int(hp.get("joint_dim", 2)))
        state = {k.removeprefix("net."): v for k, v in payload["state_dict"].items() if k.startswith("net.")}
        net.load_state_dict(state, strict=True)
        net.eval()
    else:
        net, _ = load_network(path)
    if isinstance(getattr(net, "visual_encoder", None), VisualEncoder):
        return _with_map(net.visual_encoder).eval(), "alexnet"
    if hasattr(net, "cnn"):  # E0 and its ablations E0-count, E0-frames (repro/models/earlier.py)
        return _pooled_earlier(net.cnn).eval(), "earlier_cnn"
    if hasattr(getattr(net, "visual_encoder", None), "cnn"):  # EarlierSingleImageClassifier (V0)
        return _pooled_earlier(net.visual_encoder.cnn).eval(), "earlier_cnn"
    raise ValueError(f"checkpoint {path}: its network ({type(net).__name__}) has no visual encoder")


def encode(encoder: Any, images: np.ndarray, batch: int = 32) -> tuple[np.ndarray, str]:
    """``images (n, S, S, 3)`` uint8 -> pooled features ``(n, 256)`` and the map size ``"HxW"``."""
    import torch

    out = []
    with torch.no_grad():
        shape = encoder.feature_map(
            torch.from_numpy(np.ascontiguousarray(images[:1])).permute(0, 3, 1, 2)
        ).shape
        for i in range(0, len(images), batch):
            x = torch.from_numpy(np.ascontiguousarray(images[i : i + batch])).permute(0, 3, 1, 2)
            out.append(encoder(x).numpy())
    return np.concatenate(out), f"{shape[-2]}x{shape[-1]}"


# --- data -----------------------------------------------------------------------------------------
def visible_balls(data_root: Path, ball_count: int, sample_id: str) -> np.ndarray:
    from repro.data.ceilings import _read_visible
    from repro.data.generate.write import sim_relpath

    ns = types.SimpleNamespace(ball_count=ball_count, sample_id=sample_id)
    return _read_visible(data_root / sim_relpath(ns), ball_count)


def val_frames(cache: Any, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real frames of cache rows ``rows`` one after another, and their lengths (N + 1)."""
    parts = [np.asarray(cache.frames[cache.offsets[r] : cache.offsets[r + 1]]) for r in rows]
    return np.concatenate(parts), np.array([len(p) for p in parts], dtype=np.int64)


def machine() -> str:
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"CPU {cpu} ({os.cpu_count()} cores, torch {torch.__version__}, {torch.get_num_threads()} thread)"


# --- analyses -------------------------------------------------------------------------------------
def _rows_for(
    X: np.ndarray, lengths: np.ndarray, visible: np.ndarray | None, base: dict, probes: bool, seed: int
) -> list[dict]:
    rows = []
    for kind in fa.DISTANCES if base["encoder"] == "pixels" else ("normalised_l2",):
        d = fa.distinctness(X, lengths, kind, seed=seed)
        for q in fa.DISTINCTNESS:
            mean, low, high = fa.bootstrap_interval(d[q], seed=seed)
            n = int(np.sum(~np.isnan(d[q])))
            rows.append(base | {"section": "distinctness", "quantity": q, "distance": kind, "value": mean,
                                "low": low, "high": high, "n_sequences": n})  # fmt: skip
    if not probes:
        return rows
    for form in ("signed", "abs"):
        Z, y, groups = fa.new_visit_pairs(X, lengths, form)
        p = fa.HeldOutProbe(seed=seed).fit(Z, y, groups)
        rows.append(_probe_row(base, f"new_visit_{form}", p))
    if visible is not None:
        groups = np.repeat(np.arange(lengths.size), lengths)
        p = fa.HeldOutProbe(seed=seed).fit(X, visible, groups)
        rows.append(_probe_row(base, "balls_in_view", p))
    return rows


def _probe_row(base: dict, name: str, p: fa.HeldOutProbe) -> dict:
    return base | {
        "section": "probe", "quantity": name, "distance": "", "value": p.accuracy_[0], "low": p.accuracy_[1],
        "high": p.accuracy_[2], "majority": p.majority_accuracy_[0], "majority_low": p.majority_accuracy_[1],
        "majority_high": p.majority_accuracy_[2], "n_sequences": p.n_sequences_, "n_samples": p.n_samples_,
    }  # fmt: skip


def run(
    runs_dir: Path,
    checkpoints: Sequence[Path] = (),
    checkpoint_size: int = 64,
    sequences_224: int = 48,
    seed: int = 0,
    sequences_64: int = 0,
    sizes: Sequence[int] = SIZES,
    log=print,  # noqa: ANN001
    dataset_dir: str = DATASET,
) -> tuple[pd.DataFrame, dict]:
    """Every row of ``frames.csv`` and the run's facts (machine, dataset, subsets, time); ``dataset_dir`` the
    simulated dataset's folder under ``runs_dir/data`` (`sim-closeup-as_recorded` for the close-up control)."""
    import torch

    from repro.data.cache import build_cache
    from repro.data.reader import read_dataset
    from repro.data.splits import VAL

    start = time.monotonic()
    root = runs_dir / "data" / dataset_dir
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: no simulated dataset there (`repro simulate` writes it)")
    dataset = read_dataset(root / "ball_data_collection", root / "Tools_script")
    caches = {s: build_cache(dataset, s, runs_dir / "cache", progress=False) for s in sorted({64, *sizes})}
    val = caches[64].splits[VAL]
    for s in caches:
        if not np.array_equal(caches[s].sample_ids[caches[s].splits[VAL]], caches[64].sample_ids[val]):
            raise ValueError(f"the {s} px cache's validation split is not the 64 px cache's")
    ids, counts = caches[64].sample_ids[val], caches[64].ball_count[val]
    vis = [visible_balls(dataset.data_root, int(n), str(s)) for s, n in zip(ids, counts, strict=True)]
    rng = np.random.default_rng(seed)
    everything = np.arange(val.size)
    if sequences_64:  # a smaller run (checks of the command itself)
        everything = np.sort(rng.choice(val.size, size=min(sequences_64, val.size), replace=False))
    subset = np.sort(rng.choice(everything, size=min(sequences_224, everything.size), replace=False))
    sets = {"all": everything, "subset": subset}
    facts = {"machine": machine(), "dataset": str(root), "n_val": int(everything.size), "subset": subset,
             "caches": {s: str(c.path) for s, c in caches.items()}, "seed": seed}  # fmt: skip
    rows: list[dict] = []

    def analyse(
        X: np.ndarray, lengths: np.ndarray, seqs: np.ndarray, base: dict, which: Sequence[str]
    ) -> None:
        """``X``, ``lengths``: the frames of validation sequences ``seqs``; ``which``: the sets to score."""
        offsets = np.concatenate([[0], np.cumsum(lengths)])
        where = {int(q): i for i, q in enumerate(seqs)}
        for name in which:
            pick = [where[int(q)] for q in sets[name]]
            Xs = np.concatenate([X[offsets[i] : offsets[i + 1]] for i in pick])
            v = np.concatenate([vis[seqs[i]] for i in pick])
            info = base | {"sequences": f"{name} ({len(pick)})", "frames": int(lengths[pick].sum())}
            rows.extend(_rows_for(Xs, lengths[pick], v, info, base["encoder"] != "pixels", seed))

    for size in sorted(caches):
        seqs = sets["all"] if size == 64 else subset
        images, lengths = val_frames(caches[size], val[seqs])
        which = ("all", "subset") if size == 64 else ("subset",)
        facts[f"frames_{size}"] = int(images.shape[0])
        log(f"[diagnostics] {size} px: {lengths.size} sequences, {images.shape[0]} frames")
        base = {"encoder": "pixels", "weights": "-", "image_size_px": size, "map": f"{size}x{size}",
                "pooling": "none (flattened RGB)"}  # fmt: skip
        analyse(images.reshape(images.shape[0], -1), lengths, seqs, base, which)
        encoders = [(n, untrained_encoder(n, seed), f"init (seed {seed})") for n in ENCODERS]
        if size == checkpoint_size:
            for path in checkpoints:
                enc, name = checkpoint_encoder(path)
                encoders.append((name, enc, f"checkpoint {path}"))
        for name, enc, weights in encoders:
            t = time.monotonic()
            feats, fmap = encode(enc, images)
            log(f"[diagnostics] {size} px {name} {weights}: map {fmap}, {time.monotonic() - t:.0f} s")
            pooling = "AdaptiveAvgPool2d(1)" if name == "alexnet" else "global average over the map"
            analyse(feats, lengths, seqs, {"encoder": name, "weights": weights, "image_size_px": size, "map": fmap,
                                           "pooling": pooling}, which)  # fmt: skip
    facts["seconds"] = time.monotonic() - start
    facts["threads"] = torch.get_num_threads()
    table = pd.DataFrame(rows)
    table.insert(0, "machine", facts["machine"])
    return table, facts


# --- report ---------------------------------------------------------------------------------------
def _cell(v: float, lo: float, hi: float, pct: bool) -> str:
    if pct:
        return f"{100 * v:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"
    return f"{v:.3g} [{lo:.3g}, {hi:.3g}]"


def render_markdown(table: pd.DataFrame, facts: dict) -> str:
    sub = facts["subset"]
    lines = [
        "# Frame diagnostics: what the frames and the visual encoders carry",
        "",
        "Written by `python -m repro.figures.diagnostics` (repro/figures/diagnostics.py; maths in "
        'repro/analysis/frames.py; docs/analysis.md "Frame diagnostics").',
        "",
        f"- machine: {facts['machine']}; the command took {facts['seconds'] / 60:.1f} min",
        f"- dataset: `{facts['dataset']}` (simulated, as recorded), validation split: {facts['n_val']} sequences",
        f"- 224 px: {len(sub)} validation sequences drawn at random (seed {facts['seed']}), "
        f"{facts.get('frames_224', 0)} real frames; 64 px on all of them and on that subset",
        "- untrained encoders: seeded init (seed above), eval mode, no ImageNet weights; intervals: 95 % "
        "bootstrap over sequences",
        "",
        "How to read: a padded repeat is an exact copy of the frame before it, so its distance is 0 and the "
        "`|f(t) - f(t-1)|` probe only checks that a visit changes the features at all. Whether a new visit *looks* "
        "new is the nearest-other-visit column set against the other-sequence column (two unrelated views). The "
        "signed-difference probe is what a linear readout of the change can do; the balls-in-view probe asks "
        "whether the pooled vector keeps the number of balls in the frame (the data's visible-ball ceilings: "
        "`python -m repro.data.ceilings`).",
        "",
        "## Distinctness (mean per sequence, then over sequences)",
        "",
        "Normalised L2 = ||a - b|| / sqrt((||a||^2 + ||b||^2)/2); pixel mean |a - b| in grey levels (0..255). "
        "Padded repeats are exact copies of the last real frame.",
        "",
        "| encoder | weights | px | map | sequences | distance | " + " | ".join(LABELS.values()) + " |",
        "|---|---|---|---|---|---|" + "---|" * len(LABELS),
    ]
    d = table[table.section == "distinctness"]
    for key, g in d.groupby(
        ["encoder", "weights", "image_size_px", "map", "sequences", "distance"], sort=False
    ):
        by = g.set_index("quantity")
        cells = [_cell(by.at[q, "value"], by.at[q, "low"], by.at[q, "high"], False) for q in LABELS]
        lines.append("| " + " | ".join(str(k) for k in key) + " | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Linear probes (held-out sequences, 5 folds; accuracy %, majority class of the fit folds beside it)",
        "",
        "| encoder | weights | px | map | sequences | probe | samples | accuracy | majority |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for _, r in table[table.section == "probe"].iterrows():
        lines.append(
            f"| {r.encoder} | {r.weights} | {r.image_size_px} | {r['map']} | {r.sequences} | {PROBES[r.quantity]} | "
            f"{int(r.n_samples)} | {_cell(r.value, r.low, r.high, True)} | "
            f"{_cell(r.majority, r.majority_low, r.majority_high, True)} |"
        )
    return "\n".join(lines) + "\n"


def plot(table: pd.DataFrame, path: Path) -> None:
    """Top: normalised L2 distances per encoder (64 px on every validation sequence, 224 px on the subset);
    bottom: the probes' held-out accuracies with the majority class (dashed)."""
    from repro.figures.style import DPI_PNG, plt

    quantities = list(LABELS)
    colours = {"visit_consecutive": "#1f77b4", "visit_nearest_other": "#ff7f0e", "padded_repeat": "#7f7f7f",
               "other_sequence": "#2ca02c"}  # fmt: skip
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.8), constrained_layout=True)
    d = table[(table.section == "distinctness") & (table.distance == "normalised_l2")]
    d = d[(d.image_size_px != 64) | d.sequences.str.startswith("all")]
    width = 0.8 / len(quantities)
    for ax, enc in zip(axes[0], ("pixels", *ENCODERS), strict=True):
        g = d[d.encoder == enc]
        groups = list(dict.fromkeys(zip(g.weights, g.image_size_px, g.sequences, strict=True)))
        top = 0.0
        for j, q in enumerate(quantities):
            for i, (w, s, n) in enumerate(groups):
                r = g[
                    (g.weights == w) & (g.image_size_px == s) & (g.sequences == n) & (g.quantity == q)
                ].iloc[0]
                x = i + (j - 1.5) * width
                ax.bar(x, r.value, width, color=colours[q], label=LABELS[q] if i == 0 else None,
                       yerr=[[r.value - r.low], [r.high - r.value]], capsize=2)  # fmt: skip
                if q == "padded_repeat":
                    ax.text(x, 0, f"{r.value:.0f}", ha="center", va="bottom", fontsize=7, color="#555555")
                top = max(top, r.high)
        ax.set_ylim(0, 1.35 * top)
        ax.set_xticks(range(len(groups)), [_group_label(w, s, n) for w, s, n in groups], fontsize=8)
        ax.set_title(f"{enc}: distance between frames" if enc != "pixels" else "pixels (RGB): distance between frames",
                     fontsize=10)  # fmt: skip
        ax.set_ylabel("normalised L2 distance")
    axes[0, 0].legend(fontsize=7.5, loc="upper left", ncol=2, frameon=False)
    p = table[
        (table.section == "probe") & ((table.image_size_px != 64) | table.sequences.str.startswith("all"))
    ]
    for ax, probe in zip(axes[1], PROBES, strict=True):
        g = p[p.quantity == probe].reset_index(drop=True)
        for i, r in g.iterrows():
            colour = "#1f77b4" if r.encoder == "alexnet" else "#d62728"
            ax.bar(i, 100 * r.value, 0.7, color=colour, alpha=0.5 if r.weights.startswith("init") else 1.0,
                   yerr=[[100 * (r.value - r.low)], [100 * (r.high - r.value)]], capsize=2)  # fmt: skip
            ax.hlines(100 * r.majority, i - 0.4, i + 0.4, color="black", linestyles="--",
                      label="majority class" if i == 0 else None)  # fmt: skip
        labels = [
            f"{r.encoder}\n{r.image_size_px} px\nmap {r['map']}\n" + weights_label(r.weights)
            for _, r in g.iterrows()
        ]
        ax.set_xticks(range(len(g)), labels, fontsize=7)
        ax.set_ylim(0, 105)
        ax.set_ylabel("held-out accuracy (%)")
        ax.set_title(PROBES[probe], fontsize=10)
    axes[1, 2].legend(fontsize=8, loc="upper right")
    fig.suptitle("Frame diagnostics on the validation split: 95 % intervals from a bootstrap over sequences; "
                 "light bars: untrained (seeded init), dark: a checkpoint\n64 px on every validation sequence, 224 px on "
                 "a random subset (seq = sequences)", fontsize=10)  # fmt: skip
    fig.savefig(path, dpi=DPI_PNG)
    plt.close(fig)


def weights_label(weights: str) -> str:
    """``init`` or ``ckpt <first 6 of the run key or id in the path>`` (the path's parent folder without one)."""
    if not weights.startswith("checkpoint "):
        return "init"
    parts = Path(weights.removeprefix("checkpoint ")).parts
    keys = [p for p in parts if re.fullmatch(r"[0-9a-f]{16,32}", p)]
    return "ckpt " + (keys[-1] if keys else parts[-2] if len(parts) > 1 else parts[-1])[:6]


def _group_label(weights: str, size: int, sequences: str) -> str:
    n = sequences.split("(")[-1].rstrip(")")
    w = "" if weights == "-" else weights_label(weights)
    return f"{size} px, {n} seq" + (f"\n{w}" if w else "")


def main(argv: Sequence[str] | None = None) -> int:
    from repro.config import repo_root, runs_dir

    parser = argparse.ArgumentParser(
        prog="python -m repro.figures.diagnostics", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--checkpoint", type=Path, action="append", default=[], help="a *.ckpt or *.pt, repeatable"
    )
    parser.add_argument(
        "--checkpoint-size", type=int, default=64, help="image size the checkpoints run at (px)"
    )
    parser.add_argument(
        "--sequences-224", type=int, default=48, help="validation sequences encoded at 224 px"
    )
    parser.add_argument("--sequences-64", type=int, default=0, help="validation sequences at 64 px (0: all)")
    parser.add_argument(
        "--size", type=int, action="append", help="image sizes (px), repeatable (default: 64, 224)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--dataset", default=DATASET, help=f"simulated dataset folder under runs/data/ (default {DATASET})"
    )
    parser.add_argument("--out-dir", type=Path, default=None, help="default: paper_figures/diagnostics/")
    args = parser.parse_args(argv)
    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    out = args.out_dir or repo_root() / "paper_figures" / "diagnostics"
    try:
        table, facts = run(
            runs_dir(),
            args.checkpoint,
            args.checkpoint_size,
            args.sequences_224,
            args.seed,
            args.sequences_64,
            args.size or SIZES,
            dataset_dir=args.dataset,
        )
    except (FileNotFoundError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "frames.csv", index=False, float_format="%.5g")
    (out / "frames.md").write_text(render_markdown(table, facts))
    plot(table, out / "frames.png")
    print(f"[diagnostics] wrote {out}/frames.{{md,csv,png}} in {facts['seconds'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
