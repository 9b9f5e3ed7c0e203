"""Library log lines and warnings go to a log file, not the console.

A grid prints one line per event that a user acts on (`[grid]`, `[train]`, errors). Lightning's tips and
"GPU available" lines, its warnings (e.g. `ModelCheckpoint` not finding `val/loss` on epochs without
validation), PyTorch's deprecation warnings and MLflow's INFO lines (store creation, system metrics) are
written to a log file instead: each run's `train.log`, logged to MLflow as the artifact `logs/train.log`, and
the grid driver's `runs/logs/grid-<profile>.log`. Records at ERROR and above still reach the console, but for
those of a full disk (MLflow's "database or disk is full"): the one line `repro` prints for a full disk
(`repro.diskfull`) says it. A log file on a full disk stops taking lines, without a "Logging error" traceback
for each.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

from repro.diskfull import SQLITE_FULL, is_disk_full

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


class _LogFile(logging.FileHandler):
    """A log file that, once its disk is full, drops its records instead of printing a traceback for each."""

    full = False

    def emit(self, record: logging.LogRecord) -> None:
        if not self.full:
            super().emit(record)

    def handleError(self, record: logging.LogRecord) -> None:
        if is_disk_full(sys.exc_info()[1]):
            self.full = True
            return
        super().handleError(record)


def _not_disk_full(record: logging.LogRecord) -> bool:
    """False for a record about a full disk (its exception, or its text), which `repro` reports in one line."""
    if record.exc_info and is_disk_full(record.exc_info[1]):
        return False
    try:
        text = record.getMessage().lower()
    except Exception:  # noqa: BLE001 - a record whose arguments do not format: shown as logging shows it
        return True
    return "no space left on device" not in text and SQLITE_FULL not in text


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
    to_file = _LogFile(path, encoding="utf-8")
    to_file.setFormatter(logging.Formatter(FORMAT))
    to_console = logging.StreamHandler(sys.stderr)
    to_console.setLevel(logging.ERROR)
    to_console.addFilter(_not_disk_full)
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
