"""The Taylor form of the event solver against solve_ivp and the stacked matrix-exponential form."""

from __future__ import annotations

import numpy as np
import pytest

import analysis.engine.chain as chain
from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import SensingParams
from analysis.engine.chain import solve_chain
from analysis.engine.tracks import scenario_tracks, timing_of
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid
from tests.analysis.dde_reference import solve_reference


def _stop_and_go(delay: float) -> Scenario:
    """A slow follower behind a cut-in vehicle making the study's dip: it stops for longer than θ and goes again."""
    return Scenario(
        time=TimeGrid(-1.0, 6.0, 0.1),
        follower_speed=2.0,
        leader=Manoeuvre(spacing_deviation=5.0),
        cutin=Manoeuvre(spacing_deviation=-4.0, speed_difference=-2.0, accel=((0.0, -2.0), (2.0, 2.0))),
        sensing=SensingParams(delay=delay),
    )


@pytest.mark.parametrize("delay", [0.1, 0.3, 0.55])
def test_stop_and_restart_match_solve_ivp(delay, monkeypatch):
    """Positions to 1e-9 m of solve_ivp with a stop event and a restart scan (an independent method),
    and to 1e-9 m of the stacked form (matrix exponentials of the augmented system)."""
    s = _stop_and_go(delay)
    leader, cutin = scenario_tracks(s)
    params = ParameterCatalogue.from_params(s.controller)
    taylor = solve_chain(params, s.follower_speed, leader, cutin, **timing_of(s))
    kinds = [seg.kind for seg in taylor.segments]
    stops = [seg for seg in taylor.segments if seg.kind == "stopped"]
    assert stops and stops[0].t_b - stops[0].t_a > delay and kinds[-1] == "feedback"  # stops, waits, goes
    times = np.linspace(s.time.start, s.time.end, 141)
    ref = solve_reference(s.controller, s.follower_speed, leader, cutin, **timing_of(s))
    expected = np.array([ref(t) for t in times])
    np.testing.assert_allclose(taylor.follower_on(times)[:, 0], expected[:, 0], rtol=0, atol=1e-9)
    monkeypatch.setattr(chain, "MAX_DELAY_S", -1.0)  # the stacked form
    stacked = solve_chain(params, s.follower_speed, leader, cutin, **timing_of(s))
    assert not hasattr(stacked.segments[-1], "coeffs")
    np.testing.assert_allclose(taylor.follower_on(times), stacked.follower_on(times), rtol=0, atol=1e-9)
