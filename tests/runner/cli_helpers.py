"""Helpers for tests that run the command line in a subprocess."""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["REPO", "without_display"]

#: The repository root (the working directory of ``python -m runner.cli``).
REPO = Path(__file__).resolve().parents[2]


def without_display() -> dict[str, str]:
    """This process's environment without DISPLAY and WAYLAND_DISPLAY (as on a headless server)."""
    return {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
