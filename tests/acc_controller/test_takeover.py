"""The network profile's take-over braking beyond the comfort bound (pure numpy, closed forms)."""

from __future__ import annotations

import numpy as np
import pytest

from acc_controller.controller import AccController, SensorReadings
from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams
from acc_controller.validation import ParameterError

SPEED = 20.0  # m/s, closing on a standing vehicle


def _demand_behind_a_standing_vehicle(spacing, *, takeover, takeover_decel=9.0, delay=0.0, steps=1):
    profile = NetworkProfile()
    ctrl = AccController(
        0.1, SensingParams(delay=delay), demand_bounds=profile.demand_bounds, cap_at_desired_speed=True,
        avoidance_spacing=profile.avoidance_spacing, takeover=takeover,
    )  # fmt: skip
    ctrl.add(np.array([SPEED]), EXAMPLE_CONTROLLER, takeover_decel=takeover_decel)
    ctrl.set_desired_speed(np.array([30.0]))
    readings = SensorReadings(np.array([spacing]), np.zeros(1), np.array([7]), np.zeros(1, dtype=np.int64))
    for _ in range(steps):
        ctrl.step(readings)
    return ctrl, profile


def _closed_form_need(spacing, profile):
    # avoidance_demand's case (a) with a leader at rest: -(v_f)²/(2·(room - v_f·T_L)),
    # room = spacing - stop_gap - reference_length.
    room = spacing - profile.avoidance_spacing
    return -(SPEED**2) / (2.0 * (room - SPEED * EXAMPLE_CONTROLLER.lag))


@pytest.mark.parametrize("spacing", [45.0, 60.0])
def test_take_over_brakes_as_the_avoidance_needs_beyond_the_bound(spacing):
    ctrl, profile = _demand_behind_a_standing_vehicle(spacing, takeover=True)
    need = _closed_form_need(spacing, profile)
    assert need < profile.min_accel  # both cases need more than the comfort bound
    assert ctrl.demand[0] == pytest.approx(need, rel=1e-12)
    assert ctrl.taking_over[0] and not ctrl.limited[0]


def test_without_take_over_the_bound_holds():
    ctrl, profile = _demand_behind_a_standing_vehicle(45.0, takeover=False)
    assert ctrl.demand[0] == profile.min_accel and not ctrl.taking_over.any()


def test_take_over_is_capped_by_the_vehicles_deceleration():
    ctrl, profile = _demand_behind_a_standing_vehicle(45.0, takeover=True, takeover_decel=5.0)
    assert _closed_form_need(45.0, profile) < -5.0
    assert ctrl.demand[0] == -5.0


def test_take_over_acts_on_the_delayed_readings():
    """With θ = 0.3 s the controller primes its delay line with the first readings; a vehicle that
    appears at a close spacing afterwards is braked for only 3 steps (θ/h) later."""
    profile = NetworkProfile()
    ctrl = AccController(
        0.1, SensingParams(delay=0.3), demand_bounds=profile.demand_bounds, cap_at_desired_speed=True,
        avoidance_spacing=profile.avoidance_spacing, takeover=True, hold="start",
    )  # fmt: skip
    ctrl.add(np.array([SPEED]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
    ctrl.set_desired_speed(np.array([SPEED]))
    free = SensorReadings(np.zeros(1), np.zeros(1), np.array([-1]), np.zeros(1, dtype=np.int64))
    close = SensorReadings(np.array([45.0]), np.zeros(1), np.array([7]), np.zeros(1, dtype=np.int64))
    ctrl.step(free)
    taking = []
    for _ in range(5):
        ctrl.step(close)
        taking.append(bool(ctrl.taking_over[0]))
    assert taking == [False, False, False, True, True]


def test_takeover_needs_the_avoidance_and_a_positive_deceleration():
    with pytest.raises(ParameterError, match="takeover needs"):
        AccController(0.1, takeover=True)
    with pytest.raises(ParameterError, match="takeover_decel"):
        NetworkProfile(takeover_decel=0.0)


def test_rows_added_or_dropped_leave_the_others_avoidance_unchanged():
    """The avoidance estimates the sensed vehicle's deceleration from its last two delayed speeds.
    Reference: the same two vehicles in a controller whose rows never change; a third vehicle
    joining and leaving must not reset the two's estimate (it did: the step after any change
    assumed every sensed vehicle kept its speed)."""
    profile = NetworkProfile()

    def controller():
        ctrl = AccController(
            0.1, SensingParams(delay=0.3), demand_bounds=profile.demand_bounds, cap_at_desired_speed=True,
            avoidance_spacing=profile.avoidance_spacing, takeover=True,
        )  # fmt: skip
        ctrl.add(np.array([SPEED, SPEED]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
        ctrl.set_desired_speed(np.array([30.0, 30.0]))
        return ctrl

    steady, changing = controller(), controller()
    demands = {"steady": [], "changing": []}
    for k in range(12):
        # Both vehicles close on a leader braking at 4 m/s² from 15 m/s, 40 and 60 m ahead.
        leader_speed = max(15.0 - 0.4 * k, 0.0)
        spacing = np.array([40.0, 60.0]) - k * (SPEED - leader_speed) * 0.1
        readings = SensorReadings(
            spacing, np.full(2, leader_speed), np.array([7, 8]), np.zeros(2, dtype=np.int64)
        )
        if k == 4:
            changing.add(np.array([10.0]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
            changing.set_desired_speed(np.array([30.0, 30.0, 30.0]))
        if k == 8:
            changing.keep(np.array([0, 1]))
        extra = changing.speed.shape[0] - 2
        steady.step(readings)
        changing.step(
            SensorReadings(
                np.concatenate([readings.spacing, np.full(extra, 80.0)]),
                np.concatenate([readings.target_speed, np.full(extra, 10.0)]),
                np.concatenate([readings.target, np.full(extra, 9)]),
                np.zeros(2 + extra, dtype=np.int64),
            )
        )
        demands["steady"].append(steady.demand[:2].copy())
        demands["changing"].append(changing.demand[:2].copy())
    assert np.array(demands["steady"]).min() < profile.min_accel  # the avoidance acted
    np.testing.assert_array_equal(demands["changing"], demands["steady"])
