"""Library log lines and warnings go to a log file, not the console.

A grid prints one line per event that a user acts on (`[grid]`, `[train]`, errors). Lightning's tips and
"GPU available" lines, its warnings (e.g. `ModelCheckpoint` not finding `val/loss` on epochs without
validation), PyTorch's deprecation warnings and MLflow's INFO lines (store creation, system metrics) are
written to a log file instead: each run's `train.log`, logged to MLflow as the artifact `logs/train.log`, and
the grid driver's `runs/logs/grid-<profile>.log`. Records at ERROR and above still reach the console.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

# The loggers that libraries write their INFO lines and warnings to (`py.warnings`: `logging.captureWarnings`).
ROUTED_LOGGERS = (
    "lightning",
    "lightning.pytorch",
    "lightning.fabric",
    "pytorch_lightning",
    "lightning_fabric",
    "mlflow",
    "alembic",
    "torch",
    "py.warnings",
)
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


@contextlib.contextmanager
def route_to_file(path: str | Path) -> Iterator[Path]:
    """Within the block, the `ROUTED_LOGGERS` and Python warnings write to `path` (appended: a resumed run
    continues its log); ERROR records also go to stderr. Handlers, levels and warning capture are restored."""
    import importlib

    for module in ("lightning.pytorch", "mlflow"):  # they add their console handlers when first imported
        try:
            importlib.import_module(module)
        except ImportError:
            pass
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    to_file = logging.FileHandler(path, encoding="utf-8")
    to_file.setFormatter(logging.Formatter(FORMAT))
    to_console = logging.StreamHandler(sys.stderr)
    to_console.setLevel(logging.ERROR)
    to_console.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    saved = []
    for name in ROUTED_LOGGERS:
        logger = logging.getLogger(name)
        saved.append((logger, logger.handlers[:], logger.propagate, logger.level))
        logger.handlers = [to_file, to_console]
        logger.propagate = False
        if logger.level == logging.NOTSET:
            logger.setLevel(logging.INFO)
    logging.captureWarnings(True)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")  # once per place, into the file
            yield path
    finally:
        logging.captureWarnings(False)
        for logger, handlers, propagate, level in saved:
            logger.handlers, logger.propagate = handlers, propagate
            logger.setLevel(level)
        to_file.close()
