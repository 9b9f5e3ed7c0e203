"""The `repro` command: `repro <command> [key=value ...]`.

Every command composes a config from `conf/` and takes Hydra-style overrides, e.g.
`repro simulate dataset=tiny workers=1` or `repro train experiment=E9 data.fraction=0.1 seed=2048`.
`repro <command> --cfg` prints the composed config and exits. An override that cannot be used is one line,
`repro: error: <key>: <reason>`, and exit status 2 (`repro.overrides`); a bad input file, a missing
resource or a full disk (`repro.diskfull`, naming the path being written) is one line `error: ...` and exit
status 1.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from repro.experiments import MSE, READ_ACC
from repro.overrides import OverrideError, compose_checked
from repro.process import SignalInterrupt


def _simulate(cfg: DictConfig) -> int:
    from repro.data.generate import simulate
    from repro.data.generate.config import simulate_config

    d = cfg.dataset
    if not d.simulated:
        print(f"dataset={d.name} is recorded data, not simulated; nothing to generate", file=sys.stderr)
        return 2
    simulate(simulate_config(d, workers=int(cfg.workers), progress=bool(cfg.progress)))
    return 0


def _audit_data(cfg: DictConfig) -> int:
    from repro.data.audit import main as audit_main

    return audit_main(cfg)


def _read(cfg: DictConfig):
    from repro.data.reader import Ranges, read_dataset

    # ball counts 1..dataset.max_count, at most max_count + 1 frames, joint angles within the Panda's limits
    return read_dataset(cfg.data.root, cfg.data.splits_dir, ranges=Ranges.panda(int(cfg.dataset.max_count)))


def _check_data(cfg: DictConfig) -> int:
    from repro.data.reader import decode_images
    from repro.data.splits import SPLITS

    dataset = _read(cfg)
    decode_images(dataset)  # an empty or corrupt JPEG is found here, not part-way through the cache build
    print(
        f"[check-data] {dataset.data_root}: {len(dataset.sequences)} sequences, {dataset.n_frames} frames, "
        f"all checked (counts 1..{cfg.dataset.max_count}, joints within the Panda's limits) and every image "
        "decoded"
    )
    for split in SPLITS:
        if split in dataset.splits:
            counts = dataset.counts(split)
            print(
                f"  {split:9s} {sum(counts.values()):5d}  per count: {' '.join(f'{k}:{v}' for k, v in counts.items())}"
            )
    return 0


def _cache(cfg: DictConfig) -> int:
    from repro.training.train import build_datamodule

    cache = build_datamodule(cfg).load_cache()
    print(f"[cache] {cache.path}: {cache.frames.shape[0]} frames at {cache.image_size}px")
    return 0


def _train(cfg: DictConfig) -> int:
    from repro.training.train import main as train_main

    return train_main(cfg)


def _bench(cfg: DictConfig) -> int:
    from repro.config import runs_dir
    from repro.training.bench import report, run_benchmark
    from repro.training.runlog import route_to_file

    out = runs_dir() / "bench"
    print(f"[bench] timing; Lightning's lines go to {out / 'bench.log'}", flush=True)
    with route_to_file(out / "bench.log"):
        result = run_benchmark(
            cfg,
            repeats=int(cfg.get("bench_repeats", 3)),
            out_path=out / "train_throughput.json",
            n_batches=int(cfg.get("bench_batches", 8)),
            options=bool(cfg.get("bench_options", True)),
            paired=int(cfg.get("bench_paired", 0)),
        )
    print(report(result))
    return 0


def _mlflow_ui(cfg: DictConfig) -> int:
    import os
    import signal
    import subprocess

    t = cfg.tracking
    # Artifacts are served by the UI from the store's own locations (file:// under runs/).
    cmd = [
        str(Path(sys.executable).with_name("mlflow")),
        "ui",
        "--backend-store-uri",
        str(t.uri),
        "--default-artifact-root",
        Path(t.artifact_root).resolve().as_uri(),
        "--host",
        str(t.ui_host),
        "--port",
        str(t.ui_port),
        "--workers",
        "1",
    ]
    Path(t.artifact_root).mkdir(parents=True, exist_ok=True)
    print(
        f"[mlflow-ui] {runs_page_url(cfg)} (the runs of experiment {cfg.experiment_name}; store {t.uri}); "
        "Ctrl-C to stop",
        flush=True,
    )
    # The server (mlflow's CLI and its web workers) in a process group of its own, stopped as a whole when this
    # process gets Ctrl-C or SIGTERM (kill <pid>, a service manager): no orphaned UI keeps the port.
    server = subprocess.Popen(cmd, env=os.environ.copy(), start_new_session=True)
    try:
        with SignalInterrupt((signal.SIGTERM,)):  # SIGTERM stops the server as Ctrl-C does
            return server.wait()
    except KeyboardInterrupt:
        for sig, wait_s in ((signal.SIGTERM, 15), (signal.SIGKILL, 5)):
            try:
                os.killpg(server.pid, sig)
                return server.wait(timeout=wait_s)
            except ProcessLookupError:
                break
            except subprocess.TimeoutExpired:
                continue
        return 130


# The MLflow UI's runs table as `make mlflow-ui` opens it: Table 1's metric columns and the cell's tags shown,
# sorted by accuracy. MLflow keeps the table's columns in the browser, not in the URL; a "shared view" is the
# one state a URL can name: an experiment tag `mlflow.sharedViewState.<key>` holding the state as JSON, opened by
# `?viewStateShareKey=<key>` (MLflow 3.18's UI, its "Share" button). `workflowType=machine_learning` switches
# the sidebar to its "Model training" side (the UI's default is GenAI), and the experiment kind tag says the
# experiment is model training, so that the UI neither asks nor guesses.
TABLE1_METRICS = (READ_ACC, MSE)  # Table 1's columns: its default reading, and the joint MSE
RUNS_TABLE_TAGS = ("row", "fraction", "seed", "condition")
EXPERIMENT_KIND_TAG, MODEL_TRAINING_KIND = "mlflow.experimentKind", "custom_model_development"
SHARED_VIEW_TAG = "mlflow.sharedViewState."
MODEL_TRAINING_WORKFLOW = "machine_learning"


def runs_view_state() -> dict[str, Any]:
    """The runs table's state that the printed URL opens (MLflow's search facets and UI state keys)."""
    return {
        "orderByKey": f"metrics.`{TABLE1_METRICS[0]}`",
        "orderByAsc": False,
        "selectedColumns": [
            *(f"metrics.`{m}`" for m in TABLE1_METRICS),
            *(f"tags.`{t}`" for t in RUNS_TABLE_TAGS),
        ],
    }


def runs_page_url(cfg: DictConfig) -> str:
    """The MLflow UI's page listing the runs of the profile's experiment (MLflow 3 opens on its GenAI overview
    otherwise) in the model-training view, with Table 1's metric columns shown and sorted by accuracy: writes
    the view state as an experiment tag (README, "Browsing runs")."""
    import hashlib
    import json
    import logging

    from repro.tracking.client import Tracker
    from repro.tracking.retry import retry

    t = cfg.tracking
    logging.getLogger("mlflow").setLevel(logging.WARNING)  # no store INFO lines before the URL
    tracker = Tracker(str(t.uri), t.artifact_root, str(cfg.experiment_name))
    state = json.dumps(runs_view_state(), sort_keys=True)
    key = "repro-" + hashlib.sha256(state.encode()).hexdigest()[:16]
    for tag, value in ((EXPERIMENT_KIND_TAG, MODEL_TRAINING_KIND), (SHARED_VIEW_TAG + key, state)):
        retry(tracker.client.set_experiment_tag, tracker.experiment_id, tag, value)
    query = f"viewStateShareKey={key}&workflowType={MODEL_TRAINING_WORKFLOW}"
    return f"http://{t.ui_host}:{t.ui_port}/#/experiments/{tracker.experiment_id}/runs?{query}"


def _table(cfg: DictConfig, overrides: Sequence[str] = ()) -> int:
    from repro.grid.cells import grid_triples
    from repro.reporting.table1.runs import condition_runs, table_arm, table_scheduler
    from repro.reporting.table1.write import write_tables
    from repro.tracking.client import Tracker
    from repro.tracking.identity import dataset_condition

    tracker = Tracker(str(cfg.tracking.uri), cfg.tracking.artifact_root, str(cfg.experiment_name))
    # Which runs count, from their tags alone (`repro.tracking.select`): every profile's plain cells on this
    # dataset, each cell from one profile (this one where it has runs of it), under the schedule the command line
    # names (`scheduler=cosine`) or else each profile's own, or the study's arm its other overrides make; this
    # profile's grid says which cells are missing.
    # The same under each other dataset condition with runs beside it.
    choose = {
        "profile": str(cfg.profile_name),
        "dataset": str(cfg.dataset.name),
        "scheduler": table_scheduler(cfg, overrides),
        "arm": table_arm(cfg, _cell_overrides(overrides)),  # `repro table data.image_size=128`: that arm
        "wanted": grid_triples(cfg.grid),
    }
    conditions = condition_runs(
        tracker, dataset_condition(OmegaConf.to_container(cfg, resolve=True)), **choose
    )
    paths = write_tables(
        tracker,
        cfg.table.paper_csv,
        cfg.table.out_dir,
        str(cfg.profile_name),
        str(cfg.dataset.name),
        found=next(iter(conditions.values())),
        conditions=conditions,
        reading=str(cfg.table.reading),
        selection=str(cfg.table.selection),
    )
    against = cfg.table.get("against")
    if against:  # the same cells under the profile this one differs from in one setting (cpu-224: cpu)
        paths["against"] = _against_table(tracker, cfg, str(against), choose)
    print(Path(paths["md"]).read_text())
    print(f"[table] wrote {', '.join(str(p) for p in paths.values())}")
    return 0


def _against_table(tracker: Any, cfg: DictConfig, against: str, choose: dict[str, Any]) -> Path:
    """`table.against=<profile>`: this profile's plain cells beside the other profile's, row by row at every
    reading and selection, paired (`repro.reporting.image_size`), written as `vs_<profile>.md`."""
    from repro.reporting.image_size import image_size_table
    from repro.tracking.reader import load_runs
    from repro.training.convergence import run_floors

    def runs_of(profile: str) -> dict[tuple[str, int], Any]:
        found = load_runs(
            tracker,
            every_experiment=True,
            profile=profile,
            plain=True,
            dataset=choose["dataset"],
            scheduler=choose["scheduler"],
            fractions=[0.1],
        )
        return {(r.row, int(r.seed)): r for r in found.runs}

    mine, theirs = runs_of(str(cfg.profile_name)), runs_of(against)
    md = image_size_table(
        {k: v for k, v in theirs.items() if k[0] in {r for r, _ in mine}},
        mine,
        small_label=f"profile {against}",
        large_label=f"profile {cfg.profile_name}",
        floors={k: run_floors(r) for k, r in mine.items()},
    )
    out = Path(cfg.table.out_dir) / f"vs_{against}.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    head = f"# Profile {cfg.profile_name} against profile {against}, 10 % data\n\n"
    out.write_text(head + md)
    return out


def _figures(cfg: DictConfig, overrides: Sequence[str] = ()) -> int:
    import torch  # noqa: F401 - before the simulator's EGL context (repro/sim/__init__.py)
    import torchvision  # noqa: F401

    from repro.figures.command import main as figures_main

    return figures_main(cfg, _cell_overrides(overrides))


def _cell_overrides(overrides: Sequence[str]) -> list[str]:
    """The command line's overrides that every grid cell is composed with (the profile is given apart)."""
    return [o for o in overrides if not o.startswith("profile=")]


# Commands that read a grid's runs: they compose its cells with the command line's overrides.
_GRID_READERS = ("table", "figures", "arms")


def _arms(cfg: DictConfig, overrides: Sequence[str] = ()) -> int:
    from repro.grid.arms import main as arms_main

    return arms_main(cfg, [o for o in overrides if not o.startswith("arms.")])


def _anchor(cfg: DictConfig) -> int:
    from repro.figures.anchor import main as anchor_main

    return anchor_main(cfg)


def _grid(overrides: list[str]) -> int:
    from repro.grid.sweep import run_grid

    return run_grid(overrides)


# command -> (primary config, handler, one-line help); a None config: the handler takes the overrides
COMMANDS: dict[str, tuple[str | None, Callable[[Any], int], str]] = {
    "simulate": ("simulate", _simulate, "record the simulated dataset in the real data's format"),
    "audit-data": ("audit", _audit_data, "count information simple readouts find in a dataset"),
    "check-data": (
        "train",
        _check_data,
        "read and check every file of a dataset and decode every image (data.root, data.splits_dir)",
    ),
    "cache": ("train", _cache, "build the training cache (uint8 frames at data.image_size)"),
    "mlflow-ui": ("train", _mlflow_ui, "serve the MLflow UI on 127.0.0.1 (tracking.ui_port, default 5000)"),
    "bench": ("train", _bench, "training throughput: package step vs reference-style step (experiment=E3)"),
    "train": (
        "train",
        _train,
        "train one model (e.g. experiment=E9 data.fraction=0.1 seed=2048 profile=cpu)",
    ),
    "table": ("train", _table, "Table 1 and the paper's comparisons from MLflow -> paper_figures/"),
    "figures": ("train", _figures, "every figure and Table 2 from the tracked runs -> paper_figures/"),
    "arms": (
        "train",
        _arms,
        "the recipe and gap studies: single runs beside the grid, every reading (arms.study=recipe|gap)",
    ),
    "anchor": (
        "train",
        _anchor,
        "the twin against the real recordings: E0/V0 over the real curves, the schedules -> paper_figures/anchor/",
    ),
    "grid": (
        None,
        _grid,
        "the profile's Table 1 grid via Hydra multirun (launcher=local|slurm|submitit_local)",
    ),
}


def _user_errors() -> tuple[type[BaseException], ...]:
    """Errors about the user's input or machine: reported in one line, exit status 1, no traceback.

    Only modules already imported can have raised, so nothing new is imported here (importing torchvision
    after the simulator's EGL context crashes the process, see repro/sim/__init__.py)."""
    from repro.data.errors import DatasetError
    from repro.diskfull import DiskFull

    errors: list[type[BaseException]] = [DatasetError, DiskFull]
    for module, names in (
        ("repro.menagerie", ("MenagerieModelError",)),
        ("repro.models.encoders", ("PretrainedWeightsMissing", "PretrainedWeightsInvalid")),
    ):
        if module in sys.modules:
            errors += [getattr(sys.modules[module], n) for n in names]
    return tuple(errors)


def usage() -> str:
    lines = ["usage: repro <command> [key=value ...] [--cfg]", "", "commands:"]
    lines += [f"  {name:12s} {help_}" for name, (_, _, help_) in COMMANDS.items()]
    return "\n".join(lines)


def resolve_profile(overrides: list[str]) -> list[str]:
    """`profile=auto`: the paper profile where CUDA is present, the cpu profile otherwise (said aloud)."""
    if "profile=auto" not in overrides:
        return overrides
    import torch

    chosen = "paper" if torch.cuda.is_available() else "cpu"
    why = "CUDA is available" if chosen == "paper" else "no CUDA device"
    print(f"[repro] profile={chosen} ({why}; set PROFILE=... / profile=... to choose)", flush=True)
    return [f"profile={chosen}" if o == "profile=auto" else o for o in overrides]


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, overrides = argv[0], resolve_profile(argv[1:])
    if name not in COMMANDS:
        print(f"unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    config_name, handler, _ = COMMANDS[name]
    if config_name is None:  # composes its own configs (one per grid cell) and hands them to Hydra
        return _guard(lambda: handler(overrides))
    show = "--cfg" in overrides
    overrides = [o for o in overrides if o != "--cfg"]
    try:
        cfg = compose_checked(config_name, overrides)
    except OverrideError as err:
        return _override_error(err)
    if show:
        print(OmegaConf.to_yaml(cfg, resolve=True))
        return 0
    if name in _GRID_READERS:
        return _guard(lambda: handler(cfg, overrides))
    return _guard(lambda: handler(cfg))


def _override_error(err: OverrideError) -> int:
    """A setting that cannot be used: one line naming the key and the reason, the usage error's status."""
    print(f"repro: error: {err}", file=sys.stderr)
    return 2


def _guard(fn: Callable[[], int]) -> int:
    try:
        return fn()
    except OverrideError as err:  # found while composing a grid's cells
        return _override_error(err)
    except _user_errors() as err:
        print(f"error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
