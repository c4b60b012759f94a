"""Scripted leader and cut-in vehicle: exact speeds and positions in SUMO, lane changes on time."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from runner.sumo.manoeuvres import scripted_speeds
from runner.sumo.simulation import run_cutin
from sumo_scenarios.scenario import Manoeuvre


@pytest.mark.parametrize(
    ("v0", "accel", "times", "expected"),
    [
        # Closed forms v(t) = max(0, v0 + ∫a), held at 0 until a > 0.
        (20.0, (), [0.0, 1.0, 2.0], [20.0, 20.0, 20.0]),
        (17.5, ((0.0, -2.0), (2.0, 2.0), (5.0, 0.0)), [-1.0, 0.0, 1.0, 2.0, 3.5, 5.0, 6.0],
         [17.5, 17.5, 15.5, 13.5, 16.5, 19.5, 19.5]),
        (3.0, ((0.0, -2.0), (4.0, 1.0)), [0.0, 1.0, 1.5, 2.0, 4.0, 5.0], [3.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
        # entries before the start apply at once
        (10.0, ((-5.0, 1.0),), [-1.0, 0.0, 1.0], [10.0, 11.0, 12.0]),
        (10.0, ((0.05, 1.0),), [0.0, 0.1, 0.2], [10.0, 10.05, 10.15]),  # a switch between steps
    ],
)  # fmt: skip
def test_scripted_speeds_follow_the_closed_form(v0, accel, times, expected):
    np.testing.assert_allclose(scripted_speeds(v0, accel, np.array(times)), expected, rtol=0, atol=1e-12)


def _role(run, role):
    tr = run.trajectories
    return tr[tr.vehicle == role].reset_index(drop=True)


def test_sumo_positions_of_scripted_vehicles_are_exact(table1):
    # Reference: the closed-form position of the cut-in vehicle under its
    # piecewise-constant acceleration (switches at 0 and 2 s, on the grid):
    # x(t) = x0 + ∫v. SUMO's ballistic update integrates such speeds exactly,
    # so only round-off (1e-9 m over ~60 additions) remains.
    run = run_cutin(table1)
    c = _role(run, "cutin")
    t = c.time.to_numpy()
    v0, x0 = 17.5, table1.initial_spacing("cutin")
    # Segments: constant speed before 0; a = -2 on [0, 2]; a = +2 from 13.5 m/s on [2, 5]; then 19.5 m/s.
    tau1 = np.clip(t, 0.0, 2.0)
    tau2 = np.clip(t - 2.0, 0.0, 3.0)
    tau3 = np.clip(t - 5.0, 0.0, None)
    x = x0 + v0 * (np.minimum(t, 0.0) - t[0]) + (v0 * tau1 - tau1**2) + (13.5 * tau2 + tau2**2) + 19.5 * tau3
    np.testing.assert_allclose(c.position, x, rtol=0, atol=1e-9)
    lead = _role(run, "leader")
    np.testing.assert_allclose(lead.position, table1.initial_spacing("leader") + 20.0 * (t - t[0]), atol=1e-9)


def test_instant_lane_change_puts_the_cut_in_vehicle_in_the_lane_at_t0(table1):
    c = _role(run_cutin(table1), "cutin")
    k0 = int(np.argmin(abs(c.time)))
    assert c.lane[k0 - 1] == 1 and c.lane[k0] == 0
    assert c.lateral_position[k0 - 1] == pytest.approx(3.2) and c.lateral_position[k0] == pytest.approx(0.0)


def test_gradual_lane_change_is_centred_on_t0(table1):
    # Reference: a lateral manoeuvre of 1 s centred on t = 0 moves the centre
    # linearly from lane 1 (y = 3.2 m) to lane 0 (y = 0), through the boundary
    # (y = 1.6 m) at t = 0, and SUMO switches the lane index there.
    sc = replace(table1, cutin=Manoeuvre(-2.5, -2.5, table1.cutin.accel, 1.0))
    c = _role(run_cutin(sc), "cutin")
    t = c.time.to_numpy()
    y = np.clip(1.6 - 3.2 * t, 0.0, 3.2)
    np.testing.assert_allclose(c.lateral_position, y, atol=1e-9)
    assert (c.lane[t < -1e-9] == 1).all() and (c.lane[t > -1e-9] == 0).all()
