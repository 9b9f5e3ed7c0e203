"""The early stop's settings in effect (`callbacks.early_stop`, conf/callbacks/early_stop.yaml), checked: what
`repro.training.callbacks.PlateauStop` stops by and what a run's key holds (`repro.training.tracking.run_identity`),
so that a run keyed with them trained with them."""

from __future__ import annotations

from typing import Any


def early_stop_settings(
    patience_fraction: float | None = None, min_epochs: int | None = None, stop_unlearned: bool = False
) -> dict[str, Any]:
    """The settings in effect (None: the convergence rule's patience fraction, and no minimum of epochs); a value
    out of range is a `ValueError` naming its key."""
    if (
        patience_fraction is None
    ):  # imported here: the rule's module brings Lightning, the store's readers do not
        from repro.training.convergence import ConvergenceRule

        patience_fraction = ConvergenceRule().patience_fraction
    fraction = patience_fraction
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
