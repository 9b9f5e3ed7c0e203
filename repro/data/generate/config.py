"""What `repro simulate` records: `SimulateConfig`, its defaults read from the YAML (conf/dataset/paper.yaml,
conf/simulate.yaml), one built from a composed dataset config with its keys and values checked, and the settings
that make a dataset's identity."""

from __future__ import annotations

import copy
import dataclasses
import functools
from pathlib import Path
from typing import Any

from repro.data.errors import DatasetConfigError
from repro.data.format import CONDITIONS

# Version of the simulated lab (scene, lab model, camera response, layouts). Part of a dataset's identity, so a
# dataset made by another version is never mistaken for this one.
SIM_VERSION = 2


def _from_yaml(name: str) -> Any:
    """A `SimulateConfig` field whose default is the YAML's (`yaml_defaults`)."""
    return dataclasses.field(default_factory=lambda: copy.deepcopy(yaml_defaults()[name]))


@dataclasses.dataclass(frozen=True)
class SimulateConfig:
    """What `repro simulate` records. A field left out takes its value from conf/dataset/paper.yaml (the
    dataset) or conf/simulate.yaml (`workers`, `progress`): the YAML is the one place of every default."""

    out_dir: Path
    seed: int = _from_yaml("seed")
    workers: int = _from_yaml("workers")
    width: int = _from_yaml("width")
    height: int = _from_yaml("height")
    distribution: str = _from_yaml("distribution")
    max_count: int = _from_yaml("max_count")
    total: int | None = _from_yaml("total")
    jpeg_quality: int = _from_yaml("jpeg_quality")
    progress: bool = _from_yaml("progress")
    # One of CONDITIONS (docs/simulation.md, "The lab over the week"); `fixed`: every recording gets the
    # conditions of `fixed_sample_id` (None: the log's middle recording).
    conditions: str = _from_yaml("conditions")
    fixed_sample_id: str | None = _from_yaml("fixed_sample_id")
    # None: the simulator's defaults (repro.sim.task.VIEW_DISTANCE_RANGE_M, every layout family equally likely).
    view_distance_m: tuple[float, float] | None = _from_yaml("view_distance_m")
    layouts: tuple[tuple[str, float], ...] | None = _from_yaml("layouts")
    sample_ids: tuple[str, ...] = _from_yaml("sample_ids")  # record only these recordings of the log

    def __post_init__(self) -> None:
        check_conditions(self.conditions)
        if self.view_distance_m is not None:
            object.__setattr__(self, "view_distance_m", tuple(float(v) for v in self.view_distance_m))
        if self.layouts is not None:
            layouts = self.layouts.items() if hasattr(self.layouts, "items") else self.layouts
            object.__setattr__(self, "layouts", tuple((str(k), float(v)) for k, v in layouts))
        object.__setattr__(self, "sample_ids", tuple(normalise_sample_id(v) for v in self.sample_ids))

    @property
    def uses_official_log(self) -> bool:
        """The paper's dataset replays the real log; any other setting gets a synthetic log."""
        return self.distribution == "zipf" and self.max_count == 10 and self.total in (None, 1188)

    def identity(self) -> dict[str, Any]:
        """What determines the bytes written (not how many workers write them, nor which of them are asked for)."""
        return {
            "seed": self.seed,
            "width": self.width,
            "height": self.height,
            "distribution": self.distribution,
            "max_count": self.max_count,
            "total": self.total,
            "jpeg_quality": self.jpeg_quality,
            "image_format": "jpg",
            "log": "official" if self.uses_official_log else "synthetic",
            "conditions": self.conditions,
            "fixed_sample_id": self.fixed_sample_id if self.conditions == "fixed" else None,
            "view_distance_m": None if self.view_distance_m is None else list(self.view_distance_m),
            "layouts": None if self.layouts is None else dict(self.layouts),
            "sim_version": SIM_VERSION,
        }


def normalise_sample_id(value: Any) -> str:
    """A sample_id as given on the command line: Hydra reads `20250620_185247_695732` as the integer
    20250620185247695732 (underscores are digit separators there), so 20 digits are split back into the id."""
    text = str(value)
    if isinstance(value, int) and text.isdigit() and len(text) == 20:
        return f"{text[:8]}_{text[8:14]}_{text[14:]}"
    return text


# The run-time options of `repro simulate` (conf/simulate.yaml), not keys of a dataset.
RUNTIME_FIELDS = ("workers", "progress")
# Keys of a dataset config that say what the dataset is (run tags, `repro check-data`), not how to record it.
DESCRIPTIVE_KEYS = ("name", "simulated")


@functools.cache
def yaml_defaults() -> dict[str, Any]:
    """`SimulateConfig`'s defaults: the keys of conf/dataset/paper.yaml and conf/simulate.yaml that name a field
    (all but `out_dir`, which the YAML writes with the `${runs_dir:}` resolver)."""
    from omegaconf import OmegaConf

    from repro.config import conf_dir

    fields = {f.name for f in dataclasses.fields(SimulateConfig)} - {"out_dir"}
    values: dict[str, Any] = {}
    for path in (conf_dir() / "dataset" / "paper.yaml", conf_dir() / "simulate.yaml"):
        values |= {k: v for k, v in OmegaConf.to_container(OmegaConf.load(path)).items() if k in fields}
    missing = sorted(fields - set(values))
    if missing:
        raise DatasetConfigError(
            conf_dir() / "dataset" / "paper.yaml",
            f"no default for {', '.join(missing)} (nor in simulate.yaml)",
        )
    return values


def _config_source(values: dict[str, Any]) -> Path | str:
    """Where a dataset config comes from, for messages: conf/dataset/<name>.yaml (with any overrides)."""
    from repro.config import conf_dir, repo_relative

    path = conf_dir() / "dataset" / f"{values.get('name')}.yaml"
    return repo_relative(path) if path.is_file() else "the dataset config"


def simulate_config(dataset: Any, **runtime: Any) -> SimulateConfig:
    """A `SimulateConfig` from a dataset config (conf/dataset/*.yaml, composed with the command line's
    overrides) plus run-time options (workers, progress). A key the generator does not know (a typo) and a
    value it refuses are a `DatasetConfigError` naming the file and the key."""
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(dataset, resolve=True) if OmegaConf.is_config(dataset) else dict(dataset)
    source = _config_source(values)
    known = {f.name for f in dataclasses.fields(SimulateConfig)} - set(RUNTIME_FIELDS)
    unknown = sorted(set(values) - known - set(DESCRIPTIVE_KEYS))
    if unknown:
        raise DatasetConfigError(
            source,
            f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(f'dataset.{k}' for k in unknown)}; "
            f"known keys: {', '.join(sorted(known | set(DESCRIPTIVE_KEYS)))}",
        )
    if values.get("out_dir") is None:
        raise DatasetConfigError(source, "dataset.out_dir is not set")
    kwargs = {k: v for k, v in values.items() if k in known}
    kwargs["out_dir"] = Path(kwargs["out_dir"])
    try:
        return SimulateConfig(**kwargs, **runtime)
    except ValueError as err:
        raise DatasetConfigError(source, str(err)) from err


def check_conditions(conditions: str) -> str:
    if conditions not in CONDITIONS:
        raise ValueError(
            f"dataset.conditions={conditions!r} is not a known condition; known: {', '.join(CONDITIONS)}"
        )
    return conditions
