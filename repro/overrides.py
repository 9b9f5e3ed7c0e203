"""Command-line overrides that cannot work, said in one line that names the key and the reason.

Hydra reports a bad override with a multi-line message (and the CLI would show a traceback); a value that
composes but cannot train (`optim.lr=-1`) would fail much later, inside a run or the grid's estimate. The CLI
(`repro.cli`) turns both into `repro: error: <key>: <reason>` and exit status 2, before anything runs:

- `explain(err, overrides)`: a Hydra or OmegaConf composition error as an `OverrideError`.
- `check_values(cfg)`: the settings whose value must be in a range or one of a set (a reading, a selection),
  checked on the composed config.
- `check_network(cfg)`: the embodied settings that the config's own network refuses (E0 with zeroed joints).
- `compose_checked(name, overrides)`: compose, then check; every failure an `OverrideError`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Sequence
from typing import Any

from omegaconf import DictConfig, OmegaConf


class OverrideError(ValueError):
    """A setting given on the command line (or composed from it) that cannot be used."""

    def __init__(self, key: str, reason: str) -> None:
        self.key, self.reason = key, reason
        super().__init__(f"{key}: {reason}")


def _first_line(text: str) -> str:
    return next((line.strip() for line in str(text).splitlines() if line.strip()), "")


def _parse_error(overrides: Sequence[str]) -> OverrideError | None:
    """The first override that Hydra's grammar rejects, with the parser's reason."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    parser = OverridesParser.create()
    for o in overrides:
        try:
            parser.parse_override(o)
        except HydraException as err:  # the grammar's errors (OverrideParseException and its parent)
            return OverrideError(o, f"not a valid override ({_first_line(str(err))})")
    return None


def explain(err: BaseException, overrides: Sequence[str] = ()) -> OverrideError:
    """`err`, raised while composing a config with `overrides`, as one `OverrideError`."""
    from hydra.errors import MissingConfigException, OverrideParseException

    if isinstance(err, OverrideError):
        return err
    if isinstance(err, OverrideParseException):
        return _parse_error(overrides) or OverrideError(" ".join(overrides), _first_line(str(err)))
    if isinstance(err, MissingConfigException):
        # "Could not find 'experiment/E99'" and the options of its group
        text = str(err)
        found = re.search(r"Could not find '([^']+)'", text)
        group, _, option = (found.group(1) if found else "").rpartition("/")
        options = re.findall(r"^\t(\S+)$", text.split("Config search path")[0], flags=re.MULTILINE)
        if group:
            return OverrideError(
                f"{group}={option}", f"no such option; choose one of {', '.join(sorted(options))}"
            )
        return OverrideError("config", _first_line(text))
    cause = err.__cause__ or err.__context__
    full_key = getattr(cause, "full_key", None) or getattr(err, "full_key", None)
    text = str(err)
    wanted = re.search(r"Could not override '([^']+)'", text)
    if wanted and "not in struct" in str(cause):
        return OverrideError(wanted.group(1), "no such setting (prefix it with + to add a new key)")
    if wanted:
        return OverrideError(wanted.group(1), _first_line(str(cause) if cause is not None else text))
    if full_key:
        return OverrideError(str(full_key), _first_line(str(cause) if cause is not None else text))
    return OverrideError("config", _first_line(text))


def composition_errors() -> tuple[type[BaseException], ...]:
    """The errors that composing or resolving a config raises for a bad override."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    return (OverrideError, HydraException, OmegaConfBaseException)


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def _positive(v: float) -> bool:
    return v > 0


def _fraction(v: float) -> bool:
    return 0 < v <= 1


def _probability(v: float) -> bool:
    return 0 <= v < 1


def _non_negative(v: float) -> bool:
    return v >= 0


# key -> (test, what it must be, integer only). Keys a config lacks (another command's, another model's) are skipped.
VALUE_RULES: dict[str, tuple[Callable[[float], bool], str, bool]] = {
    "optim.lr": (_positive, "a positive number", False),
    "optim.weight_decay": (_non_negative, "a number >= 0", False),
    "data.fraction": (_fraction, "a number in (0, 1]", False),
    "data.batch_size": (_positive, "a positive integer", True),
    "data.image_size": (_positive, "a positive integer", True),
    "trainer.max_epochs": (_positive, "a positive integer", True),
    "trainer.check_val_every_n_epoch": (_positive, "a positive integer", True),
    "trainer.gradient_clip_val": (_non_negative, "a number >= 0", False),
    "model.hidden_size": (_positive, "a positive integer", True),
    "model.num_layers": (_positive, "a positive integer", True),
    "model.lstm_dropout": (_probability, "a number in [0, 1)", False),
    "model.mlp_dropout": (_probability, "a number in [0, 1)", False),
    "model.joint_loss_weight": (_non_negative, "a number >= 0", False),
    "seed": (_non_negative, "an integer >= 0", True),
}


def _choices() -> dict[str, tuple[str, tuple[str, ...]]]:
    """key -> (what its value names, the values it may take): the settings that name one of a fixed set."""
    from repro import readings

    return {
        "table.reading": ("reading", tuple(readings.READINGS)),
        "table.selection": ("selection", tuple(readings.SELECTIONS)),
    }


def check_values(cfg: DictConfig) -> None:
    """Raise an `OverrideError` for the first setting of `VALUE_RULES` whose value cannot train, or of
    `_choices` that names none of its values."""
    for key, (what, values) in _choices().items():
        value = OmegaConf.select(cfg, key, default=None)
        if value is not None and str(value) not in values:
            raise OverrideError(key, f"unknown {what} {value!r}; choose one of {', '.join(values)}")
    for key, (ok, what, integer) in VALUE_RULES.items():
        value = OmegaConf.select(cfg, key, default=None)
        if value is None:
            continue
        number = _number(value)
        if (
            number is None
            or not math.isfinite(number)
            or (integer and not isinstance(value, int))
            or not ok(number)
        ):
            raise OverrideError(key, f"must be {what}, not {value!r}")
    fraction = OmegaConf.select(cfg, "data.fraction", default=None)
    if fraction is not None:
        from repro.data.splits import FRACTION_TO_SPLIT, split_for_fraction

        try:
            split_for_fraction(float(fraction))
        except ValueError:
            raise OverrideError(
                "data.fraction", f"{fraction!r} has no split; choose one of {sorted(FRACTION_TO_SPLIT)}"
            ) from None


def refused_setting(network: type, zero_inputs: str, joint_loss_weight: float) -> tuple[str, str] | None:
    """``(key, reason)`` of the first embodied-module setting that ``network`` (a class) cannot train with, or None.

    - ``model.zero_inputs`` on a network that reads its own joint predictions back in (E0, closed loop:
      `reads_own_predictions`): zeroed joints would leave it reading its predictions, not frames only. Its
      frames-only model is a row of its own (`frames_only_row`, E0-frames).
    - ``model.joint_loss_weight`` other than 0 on a network without a joint head (`predicts_joints = False`)."""
    if str(zero_inputs) != "none" and getattr(network, "reads_own_predictions", False):
        row = getattr(network, "frames_only_row", None)
        instead = f"; the frames-only model is experiment={row}" if row else ""
        return (
            "model.zero_inputs",
            f"{network.__name__} feeds its own joint predictions back in (closed loop), so zeroed joints do not "
            f"make it frames only{instead}",
        )
    if float(joint_loss_weight) != 0 and not getattr(network, "predicts_joints", True):
        return (
            "model.joint_loss_weight",
            f"{network.__name__} has no joint head: must be 0, not {joint_loss_weight}",
        )
    return None


def check_network(cfg: DictConfig) -> None:
    """Raise an `OverrideError` for an embodied setting that the config's own network cannot train with
    (`refused_setting`: `model.zero_inputs` on E0, which feeds its joint predictions back in;
    a `model.joint_loss_weight` for a network without a joint head). Only a `model._target_` other than the kind's
    network is looked at (the earlier pipeline's rows), so other configs import no model code here."""
    from repro.kinds import KINDS

    model = OmegaConf.select(cfg, "model", default=None)
    if model is None or model.get("kind") != "embodied":
        return
    target = model.get("_target_")
    if not target or target == KINDS["embodied"].network:
        return
    from hydra.utils import get_class

    try:
        network = get_class(str(target))
    except Exception:  # an unknown target fails where the network is built, with its own message
        return
    refused = refused_setting(
        network, str(model.get("zero_inputs", "none")), float(model.get("joint_loss_weight", 0.0))
    )
    if refused is not None:
        raise OverrideError(*refused)


def compose_checked(config_name: str, overrides: Sequence[str] = ()) -> DictConfig:
    """`repro.config.compose`, with its errors and the values of `check_values` as one `OverrideError`."""
    from repro.config import compose

    try:
        cfg = compose(config_name, overrides)
        check_values(cfg)
        check_network(cfg)
    except composition_errors() as err:
        raise explain(err, overrides) from err
    return cfg
