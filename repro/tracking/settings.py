"""The settings of a run config in effect where the config leaves them to the machine or to a default: what a
run's key holds (`repro.tracking.identity.run_identity`) and what training applies, from one definition, so that
a run keyed with them trained with them.

- the precision (`trainer_precision`): `trainer.precision=auto-bf16` is bf16-mixed on a CPU with native bf16
  (AMX or AVX512-BF16, read from /proc/cpuinfo at run time: `native_bf16`) and 32-true elsewhere; the Trainer
  (`repro.training.build`) and the benchmark (`repro.training.bench`) resolve it here too;
- the early stop's (`early_stop_settings`, `callbacks.early_stop`, conf/callbacks/early_stop.yaml), checked: what
  `repro.training.callbacks.PlateauStop` stops by.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

BF16_FLAGS = ("amx_bf16", "avx512_bf16")
# The convergence rule's window, a fraction of the epochs (`repro.training.convergence.ConvergenceRule`): the
# early stop's patience where `callbacks.early_stop.patience_fraction` is null.
PATIENCE_FRACTION = 0.35


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags (empty where /proc/cpuinfo cannot be read)."""
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        return set()
    for line in text.splitlines():
        if line.startswith("flags"):
            return set(line.split(":", 1)[1].split())
    return set()


def native_bf16(cpuinfo: str | Path = "/proc/cpuinfo") -> bool:
    """True where the CPU computes bf16 natively (AMX tiles or AVX512-BF16)."""
    return bool(cpu_flags(cpuinfo) & set(BF16_FLAGS))


def precision_for(setting: str, accelerator: str = "cpu", cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """Lightning's precision for a setting: "auto-bf16" is bf16-mixed on a CPU with native bf16 and 32-true
    elsewhere (on a CPU without it, bf16 is emulated and slower); any other setting is returned as is."""
    if setting != "auto-bf16":
        return setting
    import torch  # here: the store's readers key runs without importing torch

    on_cpu = accelerator == "cpu" or (accelerator == "auto" and not torch.cuda.is_available())
    return "bf16-mixed" if on_cpu and native_bf16(cpuinfo) else "32-true"


def trainer_precision(trainer: Any) -> str:
    """Lightning's precision for a run config's `trainer` section (a mapping or DictConfig): `precision_for`
    of its `precision` on its `accelerator` (default cpu)."""
    return precision_for(str(trainer.get("precision", "32-true")), str(trainer.get("accelerator", "cpu")))


def early_stop_settings(
    patience_fraction: float | None = None, min_epochs: int | None = None, stop_unlearned: bool = False
) -> dict[str, Any]:
    """The early stop's settings in effect (None: the convergence rule's patience fraction, `PATIENCE_FRACTION`,
    and no minimum of epochs); a value out of range is a `ValueError` naming its key."""
    fraction = PATIENCE_FRACTION if patience_fraction is None else patience_fraction
    if not 0 < float(fraction) < 1:
        raise ValueError(f"callbacks.early_stop.patience_fraction must lie in (0, 1), not {fraction!r}")
    minimum = 0 if min_epochs is None else int(min_epochs)
    if minimum < 0:
        raise ValueError(f"callbacks.early_stop.min_epochs must be >= 0 or null, not {min_epochs!r}")
    return {
        "patience_fraction": float(fraction),
        "min_epochs": minimum,
        "stop_unlearned": bool(stop_unlearned),
    }
