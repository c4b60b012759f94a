"""Comparison figures on constructed inputs with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.engine.outcome import CutInOutcome
from analysis.measures.comparison import compare_engines, observed_order, verdict_confusion


def _outcome(collision, ttc, min_gap, engine):
    return CutInOutcome(collision, ttc, min_gap, 1.0, engine)


def test_compare_engines_known_difference():
    t = np.linspace(0, 1, 11)
    a = np.zeros(11)
    s = 0.01 * np.sin(np.pi * t)  # largest difference 0.01 m at t = 0.5
    c = compare_engines(t, a, s, _outcome(True, 1.2, -0.1, "analytic"), _outcome(True, 1.25, -0.05, "sumo"))
    assert c.max_spacing_difference == pytest.approx(0.01)
    assert c.time_of_max_difference == pytest.approx(0.5)
    assert c.ttc_difference == pytest.approx(0.05)
    assert c.min_gap_difference == pytest.approx(0.05)
    assert c.verdicts_agree


def test_ttc_difference_is_null_unless_both_collide():
    t = np.zeros(1)
    c = compare_engines(t, t, t, _outcome(True, 1.0, -1, "analytic"), _outcome(False, None, 0.2, "sumo"))
    assert c.ttc_difference is None and not c.verdicts_agree


@pytest.mark.parametrize("order", [1.0, 2.0])
def test_observed_order_recovers_a_power_law(order):
    """e = 3 h^p exactly: the fitted slope is p."""
    h = np.array([0.1, 0.05, 0.02, 0.01])
    assert observed_order(h, 3 * h**order) == pytest.approx(order)


def test_confusion_counts():
    a = np.array([True, True, False, False, True])
    s = np.array([True, False, True, False, True])
    c = verdict_confusion(a, s)
    assert (c.both, c.analytic_only, c.sumo_only, c.neither) == (2, 1, 1, 1)
    assert c.agreement == pytest.approx(0.6)
