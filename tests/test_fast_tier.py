"""The fast tier's guard (tests/fast_tier/sitecustomize.py): under REPRO_FAST_TIER=1 a process that trains fails
at `Trainer.fit`, one that only reads the store never imports Lightning for it, and without the variable nothing
is patched."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

FAST_TIER_DIR = Path(__file__).resolve().parent / "fast_tier"

FIT = (
    "import lightning.pytorch as L\n"
    "try:\n"
    "    L.Trainer.fit(None, None)\n"
    "except Exception as e:\n"
    "    print(type(e).__name__)\n"
)


def _python(code: str, fast: bool) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("REPRO_FAST_TIER", "PYTHONPATH")}
    env["PYTHONPATH"] = str(FAST_TIER_DIR)
    if fast:
        env["REPRO_FAST_TIER"] = "1"
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)


def test_a_subprocess_of_the_fast_tier_cannot_train_and_one_outside_it_can_start_to():
    assert _python(FIT, fast=True).stdout.strip() == "TrainingInFastTier"
    outside = _python(FIT, fast=False)  # the real fit, which fails on its own on no trainer and no model
    assert outside.stdout.strip() not in ("TrainingInFastTier", ""), outside.stderr


def test_the_guard_imports_no_lightning_by_itself():
    out = _python("import sys, repro.readings; print('lightning' in sys.modules)", fast=True)
    assert out.stdout.strip() == "False", out.stderr
