"""Versions of this software and of what it runs on, for results manifests and rows."""

from __future__ import annotations

import functools
import importlib.metadata
import platform
import re
from pathlib import Path

__all__ = ["software_version", "software_versions"]

_DISTRIBUTIONS = ("numpy", "scipy", "pandas", "pyarrow", "dask", "distributed", "eclipse-sumo", "libsumo")


@functools.lru_cache(maxsize=1)
def software_version() -> str:
    """The cutin-acc version: from the source tree's ``pyproject.toml``, else the installed metadata."""
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    if pyproject.is_file():
        match = re.search(r'^version\s*=\s*"([^"]+)"', pyproject.read_text(encoding="utf-8"), re.M)
        if match:
            return match.group(1)
    try:
        return importlib.metadata.version("cutin-acc")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def software_versions() -> dict[str, str | None]:
    """cutin-acc, Python and the versions of the main dependencies (``None`` if not installed)."""
    versions: dict[str, str | None] = {"cutin-acc": software_version(), "python": platform.python_version()}
    for name in _DISTRIBUTIONS:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return versions
