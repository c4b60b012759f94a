"""The bounded law in the exact engine: against solve_ivp with events, and unchanged without bounds."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.validation import ParameterError
from analysis.engine.bounded import solve_bounded
from analysis.engine.chain import solve_chain
from analysis.engine.exact import evaluate_catalogue, solve
from analysis.engine.tracks import scenario_tracks, timing_of
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.bounded_reference import solve_bounded_reference

ISO = (-3.5, 2.0)  # ISO 15622 envelope (m/s²)
#: Catalogue sets drawn (seeded) for the random-set acceptance.
RANDOM_SETS = np.random.default_rng(13).choice(334, 8, replace=False).tolist()


def _case(scenario, m):
    """One catalogue set on ``scenario``: its params, the tracks and the solver timing."""
    s = replace(scenario, controller=load_catalogue().params(m))
    leader, cutin = scenario_tracks(s)
    return s, leader, cutin, timing_of(s)


def _errors(s, leader, cutin, timing, **law):
    sets = ParameterCatalogue.from_params(s.controller)
    sol = solve_bounded(sets, s.follower_speed, leader, cutin, **timing, **law)
    ref = solve_bounded_reference(s.controller, s.follower_speed, leader, cutin, **timing, **law)
    times = np.linspace(s.time.start, s.time.end, 1201)
    ours = sol.follower_on(times)
    theirs = np.array([ref(t) for t in times])
    return sol, np.abs(ours - theirs).max(axis=0)


@pytest.mark.parametrize("m", RANDOM_SETS)
@pytest.mark.parametrize("mode", ["linear", "max-braking"])
def test_both_bounds_hit_matches_solve_ivp_with_events(m, mode):
    """Issue 13 acceptance: random catalogue sets, ISO bounds, both hit: ≤ 1e-6 m.

    Reference: solve_ivp (DOP853, rtol = atol = 1e-12) with terminal events at
    the bound crossings and stops (tests/analysis/bounded_reference.py).
    Measured errors are ~1e-9 m; 1e-6 m is the acceptance figure.
    The aggressive cut-in with φ = 0.3 s: the follower speeds up to the
    original leader (demand above +2) and brakes for the cut-in (below -3.5;
    under max-braking u_b = -5 is clipped to -3.5).
    """
    s, leader, cutin, timing = _case(load_scenario("aggressive", {"sensing.anticipation": 0.3}), m)
    timing = {**timing, "mode": mode}
    sol, err = _errors(s, leader, cutin, timing, demand_bounds=ISO)
    kinds = {seg.kind for seg in sol.segments}
    assert "high" in kinds and ("low" in kinds or mode == "max-braking")
    assert err[0] <= 1e-6 and err[1] <= 1e-6


@pytest.mark.parametrize(
    ("name", "overrides", "law"),
    [
        ("set speed", {}, {"desired_speed": 21.0}),
        ("no delay", {"sensing.delay": 0.0}, {}),
        ("no delay, set speed", {"sensing.delay": 0.0}, {"desired_speed": 21.0}),
        ("stop", {"follower.speed": 8.0, "cutin.accel": [[0.0, -4.0]], "time.end": 8.0}, {}),
        (
            "stop, restart, set speed",
            {"follower.speed": 8.0, "cutin.accel": [[0.0, -4.0], [3.0, 2.0]], "time.end": 8.0},
            {"desired_speed": 9.0},
        ),
    ],
)
def test_events_of_every_kind_match_solve_ivp(name, overrides, law):
    """Stops, restarts and the set-speed law with the bounds; reference and tolerance as above."""
    for m in (11, 169):
        s, leader, cutin, timing = _case(load_scenario("aggressive", overrides), m)
        _, err = _errors(s, leader, cutin, timing, demand_bounds=ISO, **law)
        assert err[0] <= 1e-6 and err[1] <= 1e-6, (name, m, err)


def test_without_bounds_it_is_the_chain_solver():
    """Reference: analysis.engine.chain.solve_chain (itself held against solve_ivp to 1e-9 m)."""
    s, leader, cutin, timing = _case(load_scenario("aggressive"), 42)
    sets = ParameterCatalogue.from_params(s.controller)
    times = np.linspace(s.time.start, s.time.end, 301)
    ours = solve_bounded(sets, s.follower_speed, leader, cutin, **timing).follower_on(times)
    chain = solve_chain(sets, s.follower_speed, leader, cutin, **timing).follower_on(times)
    np.testing.assert_allclose(ours, chain, rtol=0, atol=1e-9)


def test_exact_api_unbounded_is_unchanged_and_bounded_matches_the_reference():
    """``demand_bounds`` omitted or (-inf, inf): bit-for-bit today's outcomes; bounded: the reference's min gap.

    The reference min gap is the minimum over [0, end] of the solve_ivp gap,
    refined by a bounded scalar minimisation (xatol 1e-10 s); 1e-6 m as above.
    """
    base = load_scenario("aggressive", {"sensing.anticipation": 0.3})
    sets = load_catalogue().subset(np.array(RANDOM_SETS[:4]))
    today = evaluate_catalogue(base, sets)
    explicit = evaluate_catalogue(base, sets, demand_bounds=(-math.inf, math.inf))
    for field in ("collision", "ttc", "min_gap", "t_min_gap", "used_events"):
        np.testing.assert_array_equal(getattr(today, field), getattr(explicit, field))
    bounded = evaluate_catalogue(base, sets, demand_bounds=ISO)
    assert bounded.used_events.all()
    for row, m in enumerate(RANDOM_SETS[:4]):
        s, leader, cutin, timing = _case(base, m)
        ref = solve_bounded_reference(
            s.controller, s.follower_speed, leader, cutin, **timing, demand_bounds=ISO
        )

        def gap(t, ref=ref, cutin=cutin, length=s.vehicle.length):  # fronts; the follower at 0 at the start
            return cutin.state(np.array([t]))[0][0] - ref(t)[0] - length

        grid = np.linspace(0.0, s.time.end, 601)
        k = int(np.argmin([gap(t) for t in grid]))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best = minimize_scalar(gap, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10})
        assert bounded.min_gap[row, 0] == pytest.approx(min(best.fun, gap(grid[k])), abs=1e-6)


def test_solve_with_bounds_follows_the_bounded_solution():
    """``solve(..., demand_bounds=...)``: the follower's acceleration never leaves the bounds (the lag
    smooths a bounded demand, so ``a_f`` stays within them), and it reaches both ends."""
    s = load_scenario("aggressive", {"sensing.anticipation": 0.3})
    sol = solve(s, np.linspace(s.time.start, s.time.end, 601), demand_bounds=ISO)
    assert sol.follower_accel.max() <= ISO[1] + 1e-12 and sol.follower_accel.min() >= ISO[0] - 1e-12
    assert sol.follower_accel.max() > 1.5 and sol.follower_accel.min() < -3.0


@pytest.mark.parametrize(
    ("bounds", "match"),
    [
        ((2.0, -3.5), r"low < 0 < high"),
        ((0.5, 2.0), r"low < 0 < high"),
        ((-3.5, math.nan), r"low < 0 < high"),
        ("iso", r"demand_bounds must be \(low, high\)"),
    ],
)
def test_bad_bounds_are_refused(bounds, match):
    base = load_scenario("aggressive")
    with pytest.raises(ParameterError, match=match):
        evaluate_catalogue(base, ParameterCatalogue.from_params(base.controller), demand_bounds=bounds)


@pytest.mark.parametrize(
    "module", ["analysis.engine.bounded", "analysis.engine.replay", "analysis.engine.exact"]
)
def test_docstring_examples_run(module):
    import doctest
    import importlib

    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0 and result.attempted > 0
