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


def test_rows_added_reordered_or_dropped_keep_every_rows_avoidance():
    """The avoidance estimates the sensed vehicle's deceleration from its last two delayed speeds.
    Reference: each vehicle alone in a controller whose rows never change. Vehicles a and b close
    on a leader braking at 4 m/s²; c joins at step 4 behind its own braking leader, the rows are
    reordered (c, a, b) at step 8 and a leaves at step 10: every row's demand must stay its own
    (a change of rows used to reset every row's estimate to 0 for one step)."""
    profile = NetworkProfile()

    def controller(speed):
        ctrl = AccController(
            0.1, SensingParams(delay=0.3), demand_bounds=profile.demand_bounds, cap_at_desired_speed=True,
            avoidance_spacing=profile.avoidance_spacing, takeover=True,
        )  # fmt: skip
        ctrl.add(np.array([speed]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
        ctrl.set_desired_speed(np.array([30.0]))
        return ctrl

    def reading(vehicle, k):
        start, code, gap = {"a": (0, 7, 40.0), "b": (0, 8, 60.0), "c": (4, 9, 35.0)}[vehicle]
        leader_speed = max(15.0 - 0.4 * (k - start), 0.0)
        return gap - (k - start) * (SPEED - leader_speed) * 0.1, leader_speed, code

    alone = {v: controller(SPEED) for v in "abc"}
    shared = controller(SPEED)
    shared.add(np.array([SPEED]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
    order = ["a", "b"]
    avoided = set()
    for k in range(14):
        if k == 4:
            shared.add(np.array([SPEED]), EXAMPLE_CONTROLLER, takeover_decel=9.0)
            order.append("c")
        if k == 8:
            shared.keep(np.array([2, 0, 1]))
            order = ["c", "a", "b"]
        if k == 10:
            shared.keep(np.array([0, 2]))
            order = ["c", "b"]
        shared.set_desired_speed(np.full(len(order), 30.0))
        rows = [reading(v, k) for v in order]
        shared.step(
            SensorReadings(
                np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                np.array([r[2] for r in rows]), np.zeros(len(rows), dtype=np.int64),
            )
        )  # fmt: skip
        for i, v in enumerate(order):
            spacing, speed, code = reading(v, k)
            alone[v].step(
                SensorReadings(
                    np.array([spacing]), np.array([speed]), np.array([code]), np.zeros(1, dtype=np.int64)
                )
            )
            # one row against a matrix-vector product of several: equal to round-off
            assert shared.demand[i] == pytest.approx(alone[v].demand[0], rel=1e-12, abs=1e-12), (k, v)
            if alone[v].avoiding[0]:
                avoided.add(v)
    assert avoided == {"a", "b", "c"}  # the avoidance set every vehicle's demand at some step
