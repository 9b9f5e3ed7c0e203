"""The fast test tier's guard (`make test-fast`, REPRO_FAST_TIER=1): any process of the tier, the test session and
every subprocess it starts (this folder is on their PYTHONPATH), fails a training run at its start, so that a test
that trains and is not marked `slow` is caught by the tier it would slow down.

Lightning is not imported here (`repro table` must stay Lightning-free): a meta-path hook patches
`Trainer.fit` when, and only if, the process imports Lightning's trainer module."""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import os
import sys

TRAINER_MODULE = "lightning.pytorch.trainer.trainer"
MESSAGE = "training in the fast test tier (REPRO_FAST_TIER=1): mark the test @pytest.mark.slow"


class TrainingInFastTier(RuntimeError):
    pass


def _refuse_fit(*_args, **_kwargs):
    raise TrainingInFastTier(MESSAGE)


class _PatchTrainer(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        if fullname != TRAINER_MODULE:
            return None
        for finder in sys.meta_path:
            if finder is self:
                continue
            spec = finder.find_spec(fullname, path, target) if hasattr(finder, "find_spec") else None
            if spec is not None and spec.loader is not None:
                exec_module = spec.loader.exec_module

                def exec_and_patch(module, _exec=exec_module):
                    _exec(module)
                    module.Trainer.fit = _refuse_fit

                spec.loader.exec_module = exec_and_patch
                return spec
        return None


def install() -> None:
    if any(isinstance(f, _PatchTrainer) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _PatchTrainer())
    loaded = sys.modules.get(TRAINER_MODULE)
    if loaded is not None:
        loaded.Trainer.fit = _refuse_fit


if os.environ.get("REPRO_FAST_TIER") == "1":
    install()
