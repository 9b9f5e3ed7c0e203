"""The one error type for bad dataset input: it names the file and what is wrong with it."""

from __future__ import annotations

from pathlib import Path


class DatasetError(ValueError):
    """A dataset file is missing, unreadable or inconsistent.

    The official research code substitutes zero tensors for such files (docs/official_code.md §1.3, §2); this
    package stops instead and says which file is wrong.
    """

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class DatasetConfigError(DatasetError):
    """A dataset config (conf/dataset/<name>.yaml, with the command line's overrides) has a key the generator
    does not know, or a value it refuses; the message names the file and the key."""
