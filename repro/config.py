"""Where things live, and composing the Hydra configs in `conf/`.

Every command reads one primary config from `conf/` (`simulate.yaml`, `train.yaml`, ...) and
takes `key=value` overrides on the command line, the same way `repro train` does through Hydra.
Paths in configs are written with the `${runs_dir:}` and `${repo_root:}` resolvers so that a clone works
wherever it is checked out; `REPRO_RUNS_DIR` moves all generated outputs elsewhere.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from repro import experiments

PACKAGE_DIR = Path(__file__).resolve().parent


def repo_root() -> Path:
    """The clone this package runs from (the folder holding `conf/` and `pyproject.toml`)."""
    env = os.environ.get("REPRO_ROOT")
    if env:
        return Path(env).resolve()
    candidate = PACKAGE_DIR.parent
    if (candidate / "conf").is_dir():
        return candidate
    return Path.cwd().resolve()


def conf_dir() -> Path:
    path = Path(os.environ.get("REPRO_CONF_DIR", repo_root() / "conf")).resolve()
    if not path.is_dir():
        raise FileNotFoundError(
            f"config folder {path} not found; run from a clone of the repository or set REPRO_CONF_DIR"
        )
    return path


def runs_dir() -> Path:
    """Root of everything generated (datasets, caches, the MLflow store). Default: `<repo>/runs`."""
    return Path(os.environ.get("REPRO_RUNS_DIR", repo_root() / "runs")).resolve()


def menagerie_root() -> Path | None:
    """The local copy of MuJoCo Menagerie that the Panda model is read from (`repro.sim.robot`): `MENAGERIE_ROOT`
    when it is set, otherwise the copy beside the clone (`../shared/menagerie`, for offline machines) when it
    exists; None: the `mujoco-menagerie` package downloads the model on first use. The one place of this rule:
    the Makefile, CI and the tests rely on it and set nothing themselves."""
    env = os.environ.get("MENAGERIE_ROOT")
    if env:
        return Path(env)
    shared = repo_root().parent / "shared" / "menagerie"
    return shared if (shared / "franka_emika_panda").is_dir() else None


def sim_environment(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment the simulator needs (for a subprocess; `base` defaults to this process's): headless EGL
    rendering unless `MUJOCO_GL` says otherwise. (The Menagerie copy the subprocess finds itself, `menagerie_root`.)"""
    env = dict(os.environ if base is None else base)
    env.setdefault("MUJOCO_GL", "egl")
    return env


def _experiment_rows() -> list[str]:
    from repro.experiments import paper_rows

    return list(paper_rows())


def repo_relative(path: str | Path) -> str:
    """`path` as written into committed outputs (paper_figures/): relative to the clone when it is inside it
    (`runs/mlflow.db`), so that the files read the same on every clone; other paths unchanged."""
    try:
        return Path(path).resolve().relative_to(repo_root()).as_posix()
    except ValueError:
        return str(path)


def repo_relative_uri(uri: str) -> str:
    """A store URI as written into committed outputs: `sqlite:///runs/mlflow.db` for a store in the clone."""
    if uri.startswith("sqlite:///"):
        return "sqlite:///" + repo_relative(uri.removeprefix("sqlite:///"))
    return uri


def _register_resolvers() -> None:
    resolvers = {
        "runs_dir": lambda: str(runs_dir()),
        "repo_root": lambda: str(repo_root()),
        "add": lambda *xs: sum(int(x) for x in xs),
        "experiment_rows": _experiment_rows,  # the paper's Table 1 rows, from the catalogue (repro.experiments)
    }
    for name, fn in resolvers.items():
        if not OmegaConf.has_resolver(name):
            OmegaConf.register_new_resolver(name, fn)


_register_resolvers()


def register_experiments() -> None:
    """`experiment=<row>` for every row of the catalogue (repro.experiments), but for the rows that a file
    `conf/experiment/<row>.yaml` provides."""
    folder = conf_dir() / "experiment"
    experiments.register_configs(p.stem for p in folder.glob("*.yaml"))


register_experiments()  # before any composition: `compose` below, and `repro grid`'s @hydra.main job


def compose(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """Compose `conf/<config_name>.yaml` with command-line style overrides (`key=value`)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        GlobalHydra.instance().clear()
    register_experiments()  # again: the catalogue (a test's row) or the config folder may have changed
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3"):
        cfg = hydra_compose(config_name=config_name, overrides=list(overrides))
    return cfg
