"""Fixtures for tests that run real SUMO."""

from __future__ import annotations

import pytest

from runner.sumo.session import libsumo_busy


@pytest.fixture(autouse=True)
def no_libsumo_left_running():
    """Every test must leave no libsumo simulation running (one per process)."""
    yield
    assert not libsumo_busy(), "a test left a libsumo simulation running"
