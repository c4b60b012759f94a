"""The N-vehicle ACC controller: law, delay, exact lag, max braking, never reversing."""

from __future__ import annotations

import math

import numpy as np
import pytest

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.controller import NO_TARGET, AccController, SensorReadings, constant_speed_history
from acc_controller.parameters import EXAMPLE_CONTROLLER, ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError

P = EXAMPLE_CONTROLLER


def readings(spacing, target_speed, target=0, cutins=0, n=1) -> SensorReadings:
    return SensorReadings(
        np.full(n, float(spacing)),
        np.full(n, float(target_speed)),
        np.full(n, target, dtype=np.int64),
        np.full(n, cutins, dtype=np.int64),
    )


def test_demand_is_the_feedback_law_on_the_readings():
    # Reference: u = ks·(s - v·τ - l0) + kv·(v_t - v) + ka·a by hand, θ = 0, a = 0.
    ctrl = AccController(0.1)
    ctrl.add(np.array([20.0]), P)
    ctrl.step(readings(28.74, 17.5))
    expected = P.ks * (28.74 - 20.0 * P.time_gap - P.standstill) + P.kv * (17.5 - 20.0)
    assert ctrl.demand[0] == pytest.approx(expected, rel=1e-14)


def test_zero_order_hold_lag_is_exact_for_a_constant_demand():
    # Reference: the closed-form solution of da/dt = (u - a)/T_L with constant u:
    # a(t) = u + (a0 - u)e^{-t/T}, v(t) = v0 + u·t + (a0 - u)·T·(1 - e^{-t/T}).
    # The max-braking response holds u = u_b, so after the cut-in event the
    # discrete speeds must equal the closed form at every step (to round-off).
    h, u_b, v0 = 0.05, -3.0, 20.0
    ctrl = AccController(h, SensingParams(delay=0.0), ResponseParams("max-braking", u_b))
    ctrl.add(np.array([v0]), P)
    ctrl.step(readings(1000.0, v0))  # far ahead: sets a nonzero a0
    a0, v_start = ctrl.accel[0], ctrl.speed[0]
    speeds = [ctrl.step(readings(30.0, v0, target=1, cutins=1))[0] for _ in range(40)]
    t = h * np.arange(1, 41)
    T = P.lag
    closed = v_start + u_b * t + (a0 - u_b) * T * (1 - np.exp(-t / T))
    np.testing.assert_allclose(speeds, closed, rtol=0, atol=1e-11)


def _demands_after_a_spacing_step(hold: str) -> np.ndarray:
    """θ = 0.3 s = 3 steps; the spacing reading jumps by 10 m at step 5 (same target)."""
    ctrl = AccController(0.1, SensingParams(delay=0.3), hold=hold)
    ctrl.add(np.array([20.0]), P)
    s_eq = 20.0 * P.time_gap + P.standstill
    demands = []
    for k in range(12):
        spacing = s_eq if k < 5 else s_eq + 10.0
        ctrl.step(readings(spacing, ctrl.speed[0]))
        demands.append(ctrl.demand[0])
    return np.array(demands)


def test_the_demand_reacts_exactly_delay_later():
    # Reference: with the plain hold the demand of step k is the law on sample k - 3,
    # so a step in the spacing at step 5 changes the demand first at step 8.
    demands = _demands_after_a_spacing_step("start")
    first_change = next(k for k, u in enumerate(demands) if abs(u) > 1.0)
    assert first_change == 8


def test_the_midpoint_hold_reads_half_a_step_later():
    # Reference: the midpoint hold evaluates the law at t + h/2 - θ, the mean of the
    # samples k - 2 and k - 3 (the line interpolates linearly): half the jump at step 7,
    # all of it from step 8, nothing before. ks·10 m = 2.6 m/s².
    demands = _demands_after_a_spacing_step("midpoint")
    start = _demands_after_a_spacing_step("start")
    np.testing.assert_allclose(demands[:7], start[:7], rtol=0, atol=1e-12)  # both ~0: equilibrium
    jump = P.ks * 10.0
    assert demands[7] - start[7] == pytest.approx(jump / 2, rel=1e-12)
    assert abs(demands[8]) > jump / 2


def test_the_midpoint_hold_keeps_events_on_their_sample():
    # An event (the cut-in count and the new target) flagged at sample 2 with θ = 0.3 s
    # starts max braking at step 5 under both holds, and the continuous readings of
    # the step before never blend the two vehicles.
    flags = {}
    for hold in ("midpoint", "start"):
        ctrl = AccController(0.1, SensingParams(delay=0.3), ResponseParams("max-braking", -4.0), hold=hold)
        ctrl.add(np.array([20.0]), P)
        braking = []
        for k in range(8):
            cut = k >= 2
            ctrl.step(
                readings(25.0 if cut else 31.24, 17.5 if cut else 20.0, target=int(cut), cutins=int(cut))
            )
            braking.append(bool(ctrl.braking[0]))
        flags[hold] = braking
    assert flags["midpoint"] == flags["start"] == [False] * 5 + [True] * 3


@pytest.mark.parametrize(("hold", "age"), [("start", 0.2), ("midpoint", 0.15)])
def test_history_is_used_before_the_first_reading(hold, age):
    # Constant-speed history (docs/design.md §2.3): the spacing at age a is s0 - Δv·a.
    ages = np.array([0.1, 0.2, 0.3])
    hist = constant_speed_history(ages, [30.0], [15.0], [20.0])
    np.testing.assert_allclose(hist[:, 0, 0], 30.0 + 5.0 * ages)
    np.testing.assert_allclose(hist[:, 0, 3], 0.0)
    # With θ = 0.2 s the first demand uses the reading 0.2 s before the start (0.15 s with
    # the midpoint hold: the middle of the first step, interpolated, exact for this linear history).
    ctrl = AccController(0.1, SensingParams(delay=0.2), hold=hold)
    n_slots = ctrl.delay_line.n_slots
    ages = 0.1 * (1 + np.arange(n_slots))
    held = np.zeros((n_slots, 1, 2), dtype=np.int64)
    ctrl.add(np.array([20.0]), P, history=(constant_speed_history(ages, [30.0], [15.0], [20.0]), held))
    ctrl.step(readings(30.0, 15.0))
    s_then = 30.0 + 5.0 * age
    expected = P.ks * (s_then - 20.0 * P.time_gap - P.standstill) + P.kv * (15.0 - 20.0)
    assert ctrl.demand[0] == pytest.approx(expected, rel=1e-13)


def test_max_braking_starts_when_the_delayed_reading_shows_the_cut_in():
    # θ = 0.3 s: the sensor flags the cut-in at step 2, the demand is u_b from step 5.
    ctrl = AccController(0.1, SensingParams(delay=0.3), ResponseParams("max-braking", -4.0), hold="start")
    ctrl.add(np.array([20.0]), P)
    braking = []
    for k in range(8):
        cut = k >= 2
        ctrl.step(readings(25.0 if cut else 31.24, 17.5 if cut else 20.0, target=int(cut), cutins=int(cut)))
        braking.append(bool(ctrl.braking[0]))
    assert braking == [False] * 5 + [True] * 3
    assert ctrl.demand[0] == -4.0


def test_max_braking_hold_releases_after_its_duration():
    ctrl = AccController(0.1, response=ResponseParams("max-braking", -4.0), max_braking_hold=0.3)
    ctrl.add(np.array([20.0]), P)
    ctrl.step(readings(31.24, 20.0))
    flags = []
    for _ in range(6):
        ctrl.step(readings(25.0, 20.0, target=1, cutins=1))
        flags.append(bool(ctrl.braking[0]))
    assert flags == [True, True, True, False, False, False]


def test_never_reverses_and_restarts_when_the_demand_turns_positive():
    # Physical outcome: braking hard from 1 m/s stops the vehicle at speed 0 with
    # a_f = 0 and it stays there; a positive demand moves it forward again.
    ctrl = AccController(0.1, response=ResponseParams("max-braking", -8.0))
    ctrl.add(np.array([1.0]), P)
    ctrl.step(readings(50.0, 1.0))
    speeds = [ctrl.step(readings(5.0, 0.0, target=1, cutins=1))[0] for _ in range(20)]
    assert min(speeds) == 0.0
    assert speeds[-1] == 0.0 and ctrl.accel[0] == 0.0
    lin = AccController(0.1)
    lin.add(np.array([0.0]), P)
    v = [lin.step(readings(60.0, 5.0))[0] for _ in range(5)]
    assert all(x > 0 for x in v) and v == sorted(v)


def test_no_target_holds_speed_and_a_desired_speed_caps_the_demand():
    ctrl = AccController(0.1)
    ctrl.add(np.array([20.0, 20.0]), P, desired_speed=np.array([math.inf, 25.0]))
    r = SensorReadings(np.zeros(2), np.zeros(2), np.full(2, NO_TARGET), np.zeros(2, dtype=np.int64))
    ctrl.step(r)
    # Reference: u = 0 without a target and no set speed; u = kv·(v_des - v) with one.
    np.testing.assert_allclose(ctrl.demand, [0.0, P.kv * 5.0])


def test_n_vehicles_in_one_call_equal_n_single_vehicle_controllers():
    # Second method: the batched update must equal running each vehicle alone.
    cat = ParameterCatalogue(
        ks=[0.26, 0.1, 0.4], kv=[0.71, 0.5, 0.9], ka=[-1.31, -0.5, 0.0],
        lag=[0.37, 0.2, 0.6], time_gap=[1.18, 1.5, 0.9], standstill=[7.64, 5.0, 3.0],
    )  # fmt: skip
    v0 = np.array([20.0, 15.0, 25.0])
    batch = AccController(0.1, SensingParams(delay=0.25))
    batch.add(v0, cat)
    singles = []
    for i in range(3):
        c = AccController(0.1, SensingParams(delay=0.25))
        c.add(v0[i : i + 1], cat.params(i))
        singles.append(c)
    rng = np.random.default_rng(3)
    for _ in range(30):
        s, vt = rng.uniform(10, 60, 3), rng.uniform(10, 30, 3)
        got = batch.step(SensorReadings(s, vt, np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)))
        for i, c in enumerate(singles):
            zero = np.zeros(1, np.int64)
            one = c.step(SensorReadings(s[i : i + 1], vt[i : i + 1], zero, zero))
            assert got[i] == pytest.approx(one[0], rel=1e-13)


def test_rows_can_be_dropped_and_added():
    ctrl = AccController(0.1, SensingParams(delay=0.2))
    ctrl.add(np.array([10.0, 20.0, 30.0]), P)
    ctrl.step(readings(40.0, 20.0, n=3))
    ctrl.keep(np.array([2, 0]))
    np.testing.assert_array_equal(ctrl.speed.round(6) > 0, [True, True])
    ctrl.add(np.array([5.0]), ControllerParams(0.2, 0.5, 0.0, 1.0, 5.0, 0.5))
    assert ctrl.n_vehicles == 3
    assert ctrl.step(readings(40.0, 20.0, n=3)).shape == (3,)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"step": 0.0}, r"step must be > 0 s, got 0.0"),
        ({"step": 0.1, "sensing": SensingParams(delay=0.05)}, r"delay must be 0 or at least one step"),
        ({"step": 0.1, "demand_bounds": (2.0, -2.0)}, r"demand_bounds must be \(low, high\)"),
        ({"step": 0.1, "max_braking_hold": 0.0}, r"max_braking_hold must be > 0 s"),
        ({"step": 0.1, "sensing": "fast"}, r"sensing must be SensingParams"),
        ({"step": 0.1, "hold": "end"}, r"hold must be one of midpoint, start, got 'end'"),
    ],
)
def test_bad_configuration_is_refused(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        AccController(**kwargs)


def test_bad_rows_are_refused():
    ctrl = AccController(0.1)
    with pytest.raises(ParameterError, match=r"speed must be >= 0 m/s"):
        ctrl.add(np.array([-1.0]), P)
    with pytest.raises(ParameterError, match=r"params must be ControllerParams or a ParameterCatalogue"):
        ctrl.add(np.array([1.0]), {"ks": 1})
    ctrl.add(np.array([1.0]), P)
    with pytest.raises(ParameterError, match=r"readings must have shape \(1,\)"):
        ctrl.step(readings(30.0, 20.0, n=2))
