"""SUMO with the plugin against the exact analytic engine (issue 4 acceptance)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.engine.exact import evaluate
from analysis.measures.comparison import observed_order
from runner.sumo.simulation import run_cutin
from sumo_scenarios.files import load_scenario, parse_overrides


def _scenario(name, step, mode="linear", delay=0.3, anticipation=0.0):
    overrides = [
        f"time.step={step}",
        f"response.mode={mode}",
        f"sensing.delay={delay}",
        f"sensing.anticipation={anticipation}",
    ]
    return load_scenario(name, parse_overrides(overrides))


@pytest.mark.parametrize("name", ["table1", "aggressive"])
@pytest.mark.parametrize("mode", ["linear", "max-braking"])
@pytest.mark.parametrize("delay", [0.0, 0.3])
@pytest.mark.parametrize("anticipation", [0.0, 0.3, 0.6])
def test_min_gap_within_a_quarter_metre_of_the_analytic_engine(name, mode, delay, anticipation):
    # Independent reference: analysis.engine.exact (exact solution of the delay
    # differential equation). Tolerance 0.25 m is the acceptance figure;
    # at step 0.01 s the measured differences are <= 0.05 m: the plugin holds the
    # demand over each step at the law's midpoint value, a second-order error (see
    # the convergence test below), plus the sampling of the minimum on the grid.
    sc = _scenario(name, 0.01, mode, delay, anticipation)
    exact = evaluate(sc)
    sumo = run_cutin(sc).outcome
    assert abs(sumo.min_gap - exact.min_gap) <= 0.25
    assert sumo.collision == exact.collision


@pytest.mark.parametrize("name", ["table1", "aggressive"])
def test_the_microsim_converges_to_the_analytic_engine_at_second_order(name):
    # Second check of the same discrepancy: holding the demand over a step at the
    # law's value at the step's midpoint (hold="midpoint") is a second-order scheme,
    # so |min_gap_sumo - min_gap_exact| ≈ C·step² with an observed order near 2
    # (measured 2.07 for table1; bounds 1.7..2.3). The plain hold (hold="start")
    # measured 1.04 for both cases.
    steps = np.array([0.1, 0.05, 0.02, 0.01])
    errors = np.array([abs(run_cutin(_scenario(name, h)).outcome.min_gap - evaluate(_scenario(name, h)).min_gap)
                       for h in steps])  # fmt: skip
    assert 1.7 <= observed_order(steps, errors) <= 2.3
    assert errors[-1] < errors[0]


def test_collision_verdicts_and_ttc_agree_on_a_colliding_cut_in():
    # A cut-in that collides: both engines must say so. SUMO's TTC is the zero
    # crossing inside the first overlapping step, linearly interpolated: its
    # interpolation error is about step²·|gap''|/(8·|gap'|) ≈ 1e-5 s here (closing
    # at ~8 m/s), so 1e-3 s leaves room for the zero-order-hold difference
    # (measured difference: 9e-6 s).
    overrides = ["time.step=0.01", "cutin.spacing_deviation=-15.24", "cutin.speed_difference=-8.0",
                 "cutin.accel=[[0.0, -4.0]]"]  # fmt: skip
    sc = load_scenario("table1", parse_overrides(overrides))
    exact = evaluate(sc)
    sumo = run_cutin(sc).outcome
    assert exact.collision and sumo.collision
    assert abs(sumo.ttc - exact.ttc) <= 1e-3
