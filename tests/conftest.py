"""Shared fixtures."""

from __future__ import annotations

import pytest

from sumo_scenarios.files import load_scenario


@pytest.fixture
def table1():
    """The shipped Table 1 scenario."""
    return load_scenario("table1")


@pytest.fixture
def aggressive():
    """The shipped aggressive scenario."""
    return load_scenario("aggressive")
