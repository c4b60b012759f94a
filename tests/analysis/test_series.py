"""The series over characteristic roots against the exact engine and a solve_ivp reference."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams
from acc_controller.validation import ParameterError
from analysis.engine.acc_dde import delay_system
from analysis.engine.exact import solve
from analysis.engine.tracks import build_track
from analysis.spectrum.series import root_residues, series_roots, series_solution
from sumo_scenarios.files import load_scenario
from tests.analysis.dde_reference import solve_reference

#: Acceptance target of issue 3: max spacing error for t >= θ.
TARGET_M = 1e-3


def _with_sensing(name: str, delay: float, anticipation: float):
    s = load_scenario(name)
    return replace(s, sensing=SensingParams(delay=delay, anticipation=anticipation))


def _spacing_error(scenario, n_terms, t_from):
    """Max |spacing_series - spacing_exact| (m) over a fine grid with t >= t_from."""
    t = np.linspace(t_from, scenario.time.end, 601)
    exact = solve(scenario, t)
    series = series_solution(scenario, t, n_terms)
    return float(np.abs(series.spacing - (exact.cutin_position - exact.follower_position)).max())


@pytest.mark.parametrize(("n_terms", "bound"), [(4, 1e-3), (10, 1e-5), (20, 1e-6)])
def test_series_converges_to_the_exact_engine(table1, n_terms, bound):
    # Reference: analysis.engine.exact (method of steps, exact on every piece, ~1e-12).
    # Table 1 at θ = 0.3 s: errors measured 1.1e-4 / 1.6e-6 / 1.4e-7 m; each
    # bound is the next power of ten above the measurement.
    err = _spacing_error(table1, n_terms, table1.sensing.delay)
    assert err <= bound and err <= TARGET_M


@pytest.mark.parametrize(
    ("name", "delay", "anticipation"),
    [
        ("aggressive", 0.3, 0.0),
        ("aggressive", 0.3, 0.2),
        ("table1", 0.1, 0.5),
        ("table1", 0.3, 1.5),
        ("aggressive", 0.6, 0.2),
    ],
)
def test_series_meets_the_target_across_sensing_cases(name, delay, anticipation):
    # φ < θ (switch after the cut-in), φ > θ (before it) and φ > -t_start (the
    # sensor switches inside the history window); 20 roots, t >= θ.
    scenario = _with_sensing(name, delay, anticipation)
    assert _spacing_error(scenario, 20, delay) <= TARGET_M


def test_series_error_decreases_with_the_number_of_terms(table1):
    errors = [_spacing_error(table1, n, table1.sensing.delay) for n in (4, 8, 16, 32)]
    assert all(b < a for a, b in zip(errors, errors[1:]))


def test_series_matches_an_independent_solve_ivp_reference():
    # Second, independent reference (DOP853 method of steps at rtol = atol =
    # 1e-12, tests/analysis/dde_reference.py): follower speed and position.
    s = _with_sensing("aggressive", 0.3, 0.2)
    v0, t0, t1 = s.follower_speed, s.time.start, s.time.end
    leader = build_track(s.initial_spacing("leader"), v0 + s.leader.speed_difference, s.leader.accel, t0, t1)
    cutin = build_track(s.initial_spacing("cutin"), v0 + s.cutin.speed_difference, s.cutin.accel, t0, t1)
    ref = solve_reference(
        s.controller,
        v0,
        leader,
        cutin,
        t_start=t0,
        t_end=t1,
        delay=0.3,
        switch_time=0.1,
        mode="linear",
        max_braking=-5.0,
    )
    t = np.linspace(0.3, t1, 40)
    y = np.array([ref(x) for x in t])
    series = series_solution(s, t, 30)
    assert np.abs(series.follower_position - y[:, 0]).max() <= 1e-5
    assert np.abs(series.follower_speed - y[:, 1]).max() <= 1e-5


def test_zero_delay_series_is_the_exact_modal_solution(table1):
    # θ = 0: an ODE with exactly three roots; the residue sum is exact.
    s = replace(table1, sensing=SensingParams(delay=0.0))
    t = np.linspace(-1.0, 5.0, 121)
    series = series_solution(s, t, 10)
    exact = solve(s, t)
    assert series.n_terms == 3
    assert np.abs(series.spacing - (exact.cutin_position - exact.follower_position)).max() <= 1e-9


def test_residues_are_the_limit_of_the_resolvent():
    # R_λ = lim_{s→λ} (s - λ) Δ(s)⁻¹: compare at s = λ + ε (error O(ε)).
    sy = delay_system(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER))
    A, Ad = sy.A[0], sy.Ad[0]
    roots = series_roots(EXAMPLE_CONTROLLER, 0.3, 6)
    R = root_residues(A, Ad, 0.3, roots)
    eps = 1e-7
    for lam, r in zip(roots, R):
        s = lam + eps
        limit = eps * np.linalg.inv(s * np.eye(3) - A - Ad * np.exp(-0.3 * s))
        assert np.abs(limit - r).max() <= 1e-5 * np.abs(r).max()


def test_series_roots_keep_conjugate_pairs_whole():
    roots = series_roots(EXAMPLE_CONTROLLER, 0.3, 3)
    assert len(roots) == 4  # the third root has a partner
    assert np.abs(np.sort_complex(roots) - np.sort_complex(np.conj(roots))).max() <= 1e-10


def test_max_braking_is_refused(table1):
    s = load_scenario("table1", {"response.mode": "max-braking"})
    with pytest.raises(ParameterError, match="needs response.mode = 'linear'"):
        series_solution(s)


def test_bad_number_of_terms_is_refused():
    with pytest.raises(ParameterError, match="n_terms must be an integer >= 1"):
        series_roots(EXAMPLE_CONTROLLER, 0.3, 0)
