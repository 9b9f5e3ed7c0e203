"""Which versions of which packages made an output: the manifest of a simulated dataset, the tags of a run."""

from __future__ import annotations

from collections.abc import Iterable
from importlib import metadata


def package_versions(names: Iterable[str]) -> dict[str, str]:
    """The installed version of each distribution in `names` (`not installed` where it is absent), in order."""
    out = {}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
