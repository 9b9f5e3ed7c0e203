"""`repro figures`: the command around `repro.figures.make.make_figures` (a composed `train` config in, an exit
status out)."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from repro.figures.make import make_figures
from repro.figures.options import options_from_config


def main(cfg: Any, overrides: Sequence[str] = ()) -> int:
    """`repro figures [profile=...] [figures.capture=best ...]`: the figure stage from a composed train config.

    Uses `cfg.tracking.uri`, `cfg.tracking.artifact_root`, `cfg.experiment_name` (the store and experiment),
    `cfg.profile_name`, `cfg.table.out_dir` (the output folder) and, for Grad-CAM frames and the dataset
    distribution, `datamodule_from_config(cfg)` with `data.image_size` set to each run's size. Exit status 1 when a
    figure failed with an error (its file still says so), 0 otherwise (missing runs are not errors).
    """
    from omegaconf import OmegaConf, open_dict

    from repro.data.datamodule import datamodule_from_config
    from repro.grid.cells import grid_triples
    from repro.reporting.table1.runs import condition_runs, table_arm, table_scheduler
    from repro.tracking.client import Tracker
    from repro.tracking.identity import dataset_condition

    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))

    def frames_source(image_size: int) -> Any:
        local = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        with open_dict(local):
            local.data.image_size = int(image_size)
        dm = datamodule_from_config(local)
        dm.setup("fit")
        return dm.val_set

    out_dir = Path(str(cfg.table.out_dir))
    cache_dir = Path(str(cfg.tracking.artifact_root)).parent / "figure_cache" / str(cfg.experiment_name)
    # The profile's own plain cells, chosen by the store's one selector as `repro table` chooses (on this
    # experiment's runs alone: the figures draw this profile), under each dataset condition with runs.
    configured = dataset_condition(OmegaConf.to_container(cfg, resolve=True))
    conditions = condition_runs(
        tracker, configured, cache_dir, profile=str(cfg.profile_name), dataset=str(cfg.dataset.name),
        scheduler=table_scheduler(cfg, overrides), arm=table_arm(cfg, overrides), wanted=grid_triples(cfg.grid),
        every_experiment=False,
    )  # fmt: skip
    files = make_figures(
        tracker, out_dir, cache_dir, frames_source, str(cfg.profile_name), options_from_config(cfg),
        conditions={c: f.runs for c, f in conditions.items()}, found=conditions[configured],
    )  # fmt: skip
    manifest = json.loads(files["manifest.json"].read_text())
    failed = {k: v for k, v in manifest["panels"].items() if v["status"] == "failed"}
    for key, panel in manifest["panels"].items():
        if panel["status"] != "ok":
            print(f"[figures] {key}: {panel['status']}: {panel['message']}")
    print(f"[figures] wrote {len(files)} files to {out_dir}")
    if failed:
        print(f"[figures] {len(failed)} panel(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
