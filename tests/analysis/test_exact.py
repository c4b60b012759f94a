"""The exact analytic engine against closed forms, solve_ivp and physics."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.parameters import ControllerParams, ResponseParams, SensingParams
from analysis.engine.chain import solve_chain
from analysis.engine.exact import InitialConditions, evaluate, evaluate_catalogue, evaluate_many, solve
from analysis.engine.kernel import tabulate_fundamental, taylor_sum
from analysis.engine.tracks import scenario_tracks, timing_of
from sumo_scenarios.files import load_catalogue, load_scenario
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid
from tests.analysis.dde_reference import solve_reference


def _reference_for(scenario):
    """solve_ivp reference of a scenario: ``t -> [p_f, v_f, a_f]``."""
    leader, cutin = scenario_tracks(scenario)
    return solve_reference(scenario.controller, scenario.follower_speed, leader, cutin, **timing_of(scenario))


def _random_stable_sets(n: int, seed: int) -> list[ControllerParams]:
    """Stable-without-delay sets drawn around the example set (seeded)."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        c = ParameterCatalogue(
            ks=rng.uniform(0.05, 0.5, 1),
            kv=rng.uniform(0.2, 1.2, 1),
            ka=rng.uniform(-1.8, -0.6, 1),
            lag=rng.uniform(0.2, 0.6, 1),
            time_gap=rng.uniform(0.8, 1.6, 1),
            standstill=rng.uniform(3.0, 10.0, 1),
        )
        if stable_without_delay(c)[0]:
            out.append(c.params(0))
    return out


# ------------------------------------------------------------------ closed forms


def test_no_delay_matches_closed_form_ode():
    """θ = 0: x' = (A + BK) x with a constant-speed leader, x(t) = expm((A+BK)(t - t0)) x0.

    The cut-in vehicle drives exactly like the leader, so the switch changes nothing.
    Tolerance 1e-9 m: both sides are exact up to round-off on ~30 m spacings.
    """
    same = Manoeuvre(spacing_deviation=4.0, speed_difference=-2.0)
    s = replace(load_scenario("table1"), leader=same, cutin=same, sensing=SensingParams(delay=0.0))
    sol = solve(s)
    c = s.controller
    a = np.array([[0, 1, -c.time_gap], [0, 0, -1], [0, 0, -1 / c.lag]])
    bk = np.outer([0, 0, 1 / c.lag], [c.ks, c.kv, c.ka])
    x0 = np.array([4.0, -2.0, 0.0])
    for t, spacing, speed in zip(sol.t, sol.cutin_position - sol.follower_position, sol.follower_speed):
        x = expm((a + bk) * (t - s.time.start)) @ x0
        expected_spacing = x[0] + speed * c.time_gap + c.standstill
        assert abs(spacing - expected_spacing) < 1e-9


def test_scalar_delay_equation_matches_method_of_steps_closed_form():
    """x' = -a x(t - θ), x(0) = 1, zero before: x(t) = Σ_k (-a)^k (t - kθ)_+^k / k!.

    The closed form is the textbook method-of-steps solution; tolerance 1e-12
    (round-off of a series whose terms stay below 10).
    """
    a, theta = 1.3, 0.3
    derivatives, h = tabulate_fundamental(np.zeros((1, 1, 1)), np.full((1, 1, 1), -a), theta, 3.0)
    s = np.linspace(0.0, 3.0, 307)
    anchor = np.minimum(np.floor(s / h + 1e-9).astype(int), derivatives.shape[1] - 1)
    numeric = taylor_sum(derivatives[0, anchor, :, 0, 0], s - anchor * h)
    exact = [
        sum((-a) ** k * max(x - k * theta, 0.0) ** k / math.factorial(k) for k in range(int(x / theta) + 1))
        for x in s
    ]
    np.testing.assert_allclose(numeric, exact, rtol=0, atol=1e-12)


# ------------------------------------------------------------------ against solve_ivp

CASES = [
    # (delay, anticipation): φ < θ, φ = θ, φ > θ, and θ - φ before the start
    (0.3, 0.0),
    (0.3, 0.1),
    (0.3, 0.3),
    (0.2, 0.6),
    (0.3, 2.0),
    (0.15, 0.05),
]


@pytest.mark.parametrize("delay", [0.0, 0.05, 0.3])
def test_follower_rows_stepped_alone_equal_the_full_six_by_six_chain(delay):
    """The kernel steps only rows 0-2 of Ŷ, with rows 3-5 (the generator) as known forcing.

    Reference: the full 6×6 chain (:func:`analysis.engine.kernel.tabulate_fundamental`'s
    route, itself held to the scalar closed form above) on the same anchors; 1e-13 relative.
    """
    from analysis.engine.kernel import _anchor_values, _augmented, _follower_anchor_values

    sets = load_catalogue().subset(np.arange(0, 334, 41))
    m_hat, n_hat = _augmented(sets)
    full, h, _ = _anchor_values(m_hat, n_hat, delay, 4.0)
    top, h_top, _ = _follower_anchor_values(m_hat, n_hat, delay, 4.0)
    assert h_top == h
    np.testing.assert_allclose(top, full[:, :, :3], rtol=0, atol=1e-13 * np.abs(full[:, :, :3]).max())
    np.testing.assert_allclose(
        full[:, :, 3:, 3:],
        np.broadcast_to(
            expm(np.arange(full.shape[1])[:, None, None] * h * np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])),
            full[:, :, 3:, 3:].shape,
        ),
        atol=1e-12,
    )


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
@pytest.mark.parametrize(("delay", "anticipation"), CASES)
@pytest.mark.parametrize("seed", [1, 2])
def test_random_stable_sets_match_solve_ivp(mode, delay, anticipation, seed):
    """Random stable sets vs a DOP853 method-of-steps reference at rtol = atol = 1e-12.

    Requirement: spacing error < 1e-6 m over the horizon (the reference is good to ~1e-9).
    """
    (params,) = _random_stable_sets(1, seed)
    s = load_scenario("aggressive")
    s = replace(
        s,
        controller=params,
        sensing=SensingParams(delay=delay, anticipation=anticipation),
        response=replace(s.response, mode=mode),
    )
    sol = solve(s, np.linspace(s.time.start, s.time.end, 241))
    ref = _reference_for(s)
    expected = np.array([ref(t) for t in sol.t])
    assert np.abs(sol.follower_position - expected[:, 0]).max() < 1e-6
    assert np.abs(sol.follower_speed - expected[:, 1]).max() < 1e-6


def test_vectorized_equals_single_evaluations():
    """M × G in one call equals one evaluate() per case (the same engine, grouped or not)."""
    base = load_scenario("aggressive")
    catalogue = load_catalogue().subset(slice(0, 4))
    conditions = InitialConditions(20.0, 5.0, 5.0, np.array([-5.0, -2.0, 0.0]), np.array([-5.0, -3.0, -1.0]))
    out = evaluate_catalogue(base, catalogue, conditions)
    for m in range(4):
        for g in range(3):
            one = evaluate(replace(conditions.apply(base, g), controller=catalogue.params(m)))
            assert one.collision == bool(out.collision[m, g])
            assert abs(one.min_gap - out.min_gap[m, g]) < 1e-9
    many = evaluate_many([replace(base, controller=catalogue.params(m)) for m in range(4)])
    for m in range(4):
        assert abs(many[m].min_gap - evaluate(replace(base, controller=catalogue.params(m))).min_gap) < 1e-9


# ------------------------------------------------------------------ events


def _stopping_scenario(mode="linear"):
    """The cut-in vehicle brakes to a standstill: the follower must stop behind it."""
    s = load_scenario("table1")
    return replace(
        s,
        time=replace(s.time, end=9.0),
        follower_speed=10.0,
        cutin=replace(s.cutin, speed_difference=-2.0, accel=((0.0, -4.0),)),
        response=replace(s.response, mode=mode),
    )


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
def test_standstill_event_matches_solve_ivp_with_events(mode):
    """The follower stops (and may creep again); reference: solve_ivp with a terminal stop event.

    Speeds never go negative; positions agree to 1e-6 m.
    """
    s = _stopping_scenario(mode)
    sol = solve(s, np.linspace(s.time.start, s.time.end, 361))
    assert sol.follower_speed.min() >= 0.0
    assert sol.follower_speed[-1] == pytest.approx(0.0, abs=1e-9)
    ref = _reference_for(s)
    expected = np.array([ref(t) for t in sol.t])
    assert np.abs(sol.follower_position - expected[:, 0]).max() < 1e-6


def test_standstill_is_handled_by_the_event_solver():
    s = _stopping_scenario("linear")
    out = evaluate_catalogue(s, ParameterCatalogue.from_params(s.controller))
    assert out.used_events[0, 0]


#: Delays and anticipations whose segment starts (sums of θ-steps from the
#: start) fall a hair before the switch θ - φ.
_ROUND_OFF_SWITCHES = [(0.1, 0.0), (0.1, 0.3), (0.2, 0.6)]


def _slow_stopping_cutin(delay, anticipation, mode):
    """The cut-in vehicle brakes to a stop at -4 m/s² in front of a follower at 8 m/s."""
    return Scenario(
        time=TimeGrid(-1.0, 3.5, 0.1),
        follower_speed=8.0,
        leader=Manoeuvre(spacing_deviation=5.0),
        cutin=Manoeuvre(spacing_deviation=-8.0, speed_difference=-3.0, accel=((0.0, -4.0),)),
        sensing=SensingParams(delay, anticipation),
        response=ResponseParams(mode=mode),
    )


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
@pytest.mark.parametrize("delay, anticipation", _ROUND_OFF_SWITCHES)
def test_event_solver_switches_at_the_switch_time(delay, anticipation, mode):
    """The event solver's trajectory equals solve_ivp's to 1e-9 m where round-off meets the switch.

    A segment starting a hair before the switch must act on the cut-in vehicle
    (and, under max-braking, brake), not one segment of θ later (that error
    was 0.9-1.8 m). Reference: solve_ivp with the switch and stop as events.
    """
    s = _slow_stopping_cutin(delay, anticipation, mode)
    leader, cutin = scenario_tracks(s)
    chain = solve_chain(ParameterCatalogue.from_params(s.controller), 8.0, leader, cutin, **timing_of(s))
    follower = _reference_for(s)
    times = np.linspace(s.time.start, s.time.end, 91)
    expected = np.array([follower(t)[0] for t in times])
    np.testing.assert_allclose(chain.follower_on(times)[:, 0], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("delay, anticipation", _ROUND_OFF_SWITCHES)
def test_ttc_of_a_stopping_case_is_that_of_solve_ivp(delay, anticipation):
    """A linear case that stops goes through the event solver; its TTC is solve_ivp's to 1e-8 s."""
    s = _slow_stopping_cutin(delay, anticipation, "linear")
    out = evaluate_catalogue(s, ParameterCatalogue.from_params(s.controller))
    assert out.used_events[0, 0] and out.collision[0, 0]
    _, cutin = scenario_tracks(s)
    follower = _reference_for(s)

    def gap(t: float) -> float:
        return cutin.state(np.array([t]))[0][0] - follower(t)[0] - s.vehicle.length

    times = np.linspace(1e-6, s.time.end, 2001)
    first = np.argmax(np.array([gap(t) for t in times]) <= 0)
    assert first > 0
    assert out.ttc[0, 0] == pytest.approx(brentq(gap, times[first - 1], times[first], xtol=1e-13), abs=1e-8)


def test_chain_solver_agrees_with_superposition():
    """Two exact methods of this package (segment-wise expm vs tabulated superposition)."""
    s = load_scenario("aggressive", {"sensing.anticipation": 0.45})
    sol = solve(s)
    leader, cutin = scenario_tracks(s)
    chain = solve_chain(
        ParameterCatalogue.from_params(s.controller), s.follower_speed, leader, cutin, **timing_of(s)
    )
    np.testing.assert_allclose(chain.follower_on(sol.t)[:, 0], sol.follower_position, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ TTC and min gap


def test_ttc_is_a_root_of_the_gap_to_1e_9_s():
    """TTC located by root finding: the gap at TTC is 0 (|gap| <= |closing speed|·1e-9)."""
    s = load_scenario("aggressive", {"response.mode": "max-braking", "response.max_braking": -2.0})
    out = evaluate(s)
    assert out.collision
    sol = solve(s, np.array([out.ttc - 1e-3, out.ttc, out.ttc + 1e-3]))
    closing = abs(sol.cutin_speed[1] - sol.follower_speed[1])
    assert abs(sol.gap[1]) <= closing * 1e-9 + 1e-12
    assert sol.gap[0] > 0 > sol.gap[2]
    # the reference's own root agrees
    ref = _reference_for(s)
    from scipy.optimize import brentq

    _, track = scenario_tracks(s)

    def gap(t):
        return track.state(np.array([t]))[0][0] - ref(t)[0] - s.vehicle.length

    assert abs(brentq(gap, out.ttc - 1e-2, out.ttc + 1e-2, xtol=1e-13) - out.ttc) < 1e-9


def test_min_gap_is_the_minimum_of_a_dense_evaluation():
    """Min gap vs the minimum over a 1 ms grid of the solution (second-order close, 1e-5 m)."""
    s = load_scenario("aggressive")
    out = evaluate(s)
    sol = solve(s, np.linspace(0.0, s.time.end, 5001))
    assert out.min_gap <= sol.gap.min() + 1e-12
    assert out.min_gap > sol.gap.min() - 1e-5
    assert abs(out.t_min_gap - sol.t[np.argmin(sol.gap)]) < 2e-3


# ------------------------------------------------------------------ physics


def test_equilibrium_stays_at_equilibrium():
    """Δs = Δv = 0, nobody accelerates: the follower's speed and spacing never change."""
    eq = Manoeuvre()
    s = replace(load_scenario("table1"), leader=eq, cutin=eq)
    sol = solve(s)
    assert np.abs(sol.follower_speed - s.follower_speed).max() < 1e-10
    assert np.abs(sol.follower_accel).max() < 1e-10


def test_stable_set_spacing_error_decays():
    """A stable set at θ = 0.3 s: the spacing error to a steady leader decays (< 1 % after 60 s)."""
    same = Manoeuvre(spacing_deviation=5.0, speed_difference=0.0)
    base = load_scenario("table1")
    s = replace(base, time=replace(base.time, end=60.0), leader=same, cutin=same)
    sol = solve(s)
    c = s.controller
    deviation = sol.cutin_position - sol.follower_position - sol.follower_speed * c.time_gap - c.standstill
    assert abs(deviation[0]) == pytest.approx(5.0)
    assert abs(deviation[-1]) < 0.05


def test_anticipation_equal_to_delay_reacts_to_the_cutin_from_zero():
    """φ = θ: the controller uses the cut-in vehicle exactly from t = 0.

    Two cut-in vehicles that differ only in their state give identical follower
    motion up to t = 0 and different motion right after.
    """
    s1 = load_scenario("aggressive", {"sensing.delay": 0.3, "sensing.anticipation": 0.3})
    s2 = replace(s1, cutin=replace(s1.cutin, spacing_deviation=-1.0))
    times = np.array([-0.5, -0.01, 0.0, 0.05, 0.2])
    a1, a2 = solve(s1, times), solve(s2, times)
    np.testing.assert_allclose(a1.follower_accel[:3], a2.follower_accel[:3], rtol=0, atol=1e-12)
    assert abs(a1.follower_accel[3] - a2.follower_accel[3]) > 1e-4
    # For 0 < t < θ the two demands differ by the step Δu = ks·(-4 m) (the delayed
    # follower states are still identical), so through the lag the accelerations
    # differ by Δu (1 - exp(-t/T_L)) exactly (closed form of a' = (u - a)/T_L).
    c = s1.controller
    du = c.ks * (-5.0 - (-1.0))
    expected = du * (1.0 - np.exp(-0.05 / c.lag))
    assert a1.follower_accel[3] - a2.follower_accel[3] == pytest.approx(expected, abs=1e-9)


def test_times_outside_the_horizon_are_refused():
    """The kernel is tabulated for the horizon only: a time beyond it is an error, not an extrapolation."""
    from acc_controller.validation import ParameterError

    s = load_scenario("aggressive")
    for t in (s.time.end + 1.0, s.time.start - 0.5):
        with pytest.raises(ParameterError, match=r"times must lie in the scenario's horizon \[-1.0, 5.0\] s"):
            solve(s, np.array([0.0, t]))
    assert solve(s, np.array([s.time.start, s.time.end])).t.size == 2


def test_max_braking_ttc_in_the_scan_interval_that_holds_the_switch():
    """θ = 0.3, φ = 0.25: the switch (t = 0.05 s) lies inside a scan interval, and so does the TTC.

    The braking law must hold from the switch on inside that interval (the
    pre-switch polynomial there gave 7.5e-8 s). Reference: solve_ivp.
    """
    base = load_scenario("aggressive")
    s = replace(
        base,
        cutin=replace(base.cutin, spacing_deviation=-11.25, speed_difference=-15.0),
        sensing=SensingParams(0.3, 0.25),
        response=ResponseParams("max-braking", -5.0),
    )
    out = evaluate(s)
    leader, cutin = scenario_tracks(s)
    follower = _reference_for(s)

    def gap(t: float) -> float:
        return cutin.state(np.array([t]))[0][0] - follower(t)[0] - s.vehicle.length

    assert s.sensing.switch_time < out.ttc < 0.1
    assert out.ttc == pytest.approx(brentq(gap, 1e-6, 0.2, xtol=1e-14), abs=1e-9)
