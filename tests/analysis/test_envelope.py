"""Critical anticipation, critical delay and the safe region (analysis.measures.envelope).

References, independent of the root finder under test:

* the exact engine's own :func:`analysis.engine.exact.evaluate_catalogue`, one call
  per (set, φ): it solves the superposition with the switch as a breakpoint
  of its own, not as a jump added to the leader-only solution
  (:mod:`analysis.engine.anticipation_family`);
* brute force: a fine grid (step 1e-3 s) of the swept variable, then
  bisection on the exact engine to 1e-4 s (the issue's acceptance).
"""

from __future__ import annotations

import doctest
import importlib
from dataclasses import replace

import numpy as np
import pytest

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.engine.anticipation_family import AnticipationFamily
from analysis.engine.exact import InitialConditions, evaluate_catalogue
from analysis.engine.kernel import build_kernel
from analysis.measures.envelope import (
    anticipation_needed,
    bracket_roots,
    critical_anticipation,
    critical_delay,
    safe_boundary,
    study_manoeuvres,
)
from sumo_scenarios.files import load_catalogue, load_scenario

#: 20 catalogue sets spread over the shipped catalogue (every 16th).
TWENTY = np.arange(0, 320, 16)
RESPONSES = (ResponseParams(mode="linear"), ResponseParams(mode="max-braking", max_braking=-5.0))
#: Brute-force grid step and bisection tolerance (s), the issue's acceptance.
GRID_STEP, BISECT_TOL = 1e-3, 1e-4


@pytest.fixture(scope="module")
def twenty() -> ParameterCatalogue:
    return load_catalogue().subset(TWENTY)


def _harsh(response: ResponseParams):
    """The study's aggressive cut-in entering 10 m too close: φ* from 0 to about 1 s over the 20 sets."""
    s = load_scenario("aggressive")
    return replace(s, cutin=replace(s.cutin, spacing_deviation=-10.0), response=response)


# --------------------------------------------------------------------------- the per-set evaluator


@pytest.mark.parametrize("response", RESPONSES, ids=lambda r: r.mode)
@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3])
def test_family_equals_the_engine_per_set(twenty, response, delay):
    base = replace(_harsh(response), sensing=SensingParams(delay=delay))
    rng = np.random.default_rng(7)
    phi = rng.uniform(0.0, delay + 1.5, len(twenty))
    phi[:3] = [0.0, delay, delay + 1.0]  # no anticipation, a switch at t = 0, a switch at the start
    out = AnticipationFamily(base, twenty).outcomes(phi)
    for m in range(len(twenty)):
        ref = evaluate_catalogue(
            replace(base, sensing=SensingParams(delay=delay, anticipation=float(phi[m]))),
            twenty.subset(np.array([m])),
        )
        # both are exact solutions (errors ~1e-11 m against solve_ivp, README); measured 4e-14 m apart
        assert out.min_gap[m] == pytest.approx(ref.min_gap[0, 0], abs=1e-9)
        assert out.collision[m] == ref.collision[0, 0]
        if ref.collision[0, 0]:
            assert out.ttc[m] == pytest.approx(ref.ttc[0, 0], abs=1e-9)


def test_bracket_roots_closed_form():
    # x³ - x - 2 has one real root, 1.5213797068045676 (Cardano's formula)
    root = np.cbrt(1 + np.sqrt(26 / 27)) + np.cbrt(1 - np.sqrt(26 / 27))
    calls = []

    def f(x, idx):
        calls.append(idx.size)
        return x**3 - x - 2

    lo, hi = bracket_roots(
        f,
        np.array([1.0, 0.0]),
        np.array([2.0, 3.0]),
        np.array([-2.0, -2.0]),
        np.array([4.0, 22.0]),
        xtol=1e-12,
    )
    assert np.all(hi - lo <= 1e-12)
    assert np.all(np.abs(0.5 * (lo + hi) - root) <= 1e-12)
    assert len(calls) <= 40  # superlinear with the bisection safeguard: not 40 bisection steps


# --------------------------------------------------------------------------- against brute force


def _brute_force_anticipation(base, catalogue):
    """φ* by a 1e-3 s grid (every set × grid point, exact engine) and bisection to 1e-4 s."""
    largest = base.sensing.delay - base.time.start
    grid = np.arange(0.0, largest + 0.5 * GRID_STEP, GRID_STEP)
    family = AnticipationFamily(base, catalogue)
    n = len(catalogue)
    rows = np.repeat(np.arange(n), grid.size)
    gaps = np.concatenate(
        [
            family.outcomes(np.tile(grid, n)[i : i + 4000], rows[i : i + 4000]).min_gap
            for i in range(0, rows.size, 4000)
        ]
    ).reshape(n, grid.size)
    safe = gaps > 0
    phi = np.full(n, np.nan)
    for m in range(n):
        if safe[m, 0]:
            phi[m] = 0.0
            continue
        k = np.flatnonzero(safe[m])
        if k.size == 0:
            continue
        lo, hi = grid[k[0] - 1], grid[k[0]]
        while hi - lo > BISECT_TOL:  # bisection on the engine's own solve (independent path)
            mid = 0.5 * (lo + hi)
            s = replace(base, sensing=SensingParams(delay=base.sensing.delay, anticipation=mid))
            if evaluate_catalogue(s, catalogue.subset(np.array([m]))).min_gap[0, 0] > 0:
                hi = mid
            else:
                lo = mid
        phi[m] = hi
    return phi, gaps


@pytest.mark.parametrize("response", RESPONSES, ids=lambda r: r.mode)
def test_critical_anticipation_against_brute_force(twenty, response):
    base = _harsh(response)
    mine = critical_anticipation(base, twenty)
    brute, gaps = _brute_force_anticipation(base, twenty)
    assert np.array_equal(np.isnan(mine.value), np.isnan(brute))
    ok = ~np.isnan(brute)
    # both are within their tolerance of the same root: 1e-4 (bisection) + 1e-5 (ours)
    assert np.allclose(mine.value[ok], brute[ok], rtol=0, atol=BISECT_TOL + 1e-5)
    assert (mine.value > 0).sum() >= 10  # the case is not trivial: most sets need anticipation
    # every sign change on the fine grid is one of ours (no crossing missed, none invented)
    changes = np.bincount(np.nonzero(np.diff(gaps > 0, axis=1))[0], minlength=len(twenty))
    assert np.array_equal(changes, np.bincount(mine.crossings.owner, minlength=len(twenty)))


def _brute_force_delay(base, catalogue, max_delay):
    """θ* (both responses) by a 1e-3 s grid of delays (one kernel each) and bisection to 1e-4 s."""
    grid = np.arange(0.0, max_delay + 0.5 * GRID_STEP, GRID_STEP)
    horizon = base.time.end - base.time.start
    phi = base.sensing.anticipation
    out = {}
    gaps = {r.mode: [] for r in RESPONSES}
    for theta in grid:
        kernel = build_kernel(catalogue, theta, horizon)
        for r in RESPONSES:
            s = replace(base, sensing=SensingParams(delay=theta, anticipation=phi), response=r)
            gaps[r.mode].append(evaluate_catalogue(s, catalogue, kernel=kernel).min_gap[:, 0])
    for r in RESPONSES:
        g = np.stack(gaps[r.mode], axis=1)
        value = np.full(len(catalogue), np.nan)
        for m in range(len(catalogue)):
            unsafe = np.flatnonzero(~(g[m] > 0))
            if unsafe.size == 0 or unsafe[0] == 0:
                continue
            lo, hi = grid[unsafe[0] - 1], grid[unsafe[0]]
            while hi - lo > BISECT_TOL:
                mid = 0.5 * (lo + hi)
                s = replace(base, sensing=SensingParams(delay=mid, anticipation=phi), response=r)
                if evaluate_catalogue(s, catalogue.subset(np.array([m]))).min_gap[0, 0] > 0:
                    lo = mid
                else:
                    hi = mid
            value[m] = lo
        out[r.mode] = (value, g)
    return out


def test_critical_delay_against_brute_force(twenty):
    max_delay = 0.3
    base = _harsh(RESPONSES[0])
    brute = _brute_force_delay(base, twenty, max_delay)
    found = 0
    for r in RESPONSES:
        mine = critical_delay(replace(base, response=r), twenty, max_delay=max_delay)
        value, g = brute[r.mode]
        assert np.array_equal(np.isnan(mine.value), np.isnan(value))
        ok = ~np.isnan(value)
        found += ok.sum()
        assert np.allclose(mine.value[ok], value[ok], rtol=0, atol=BISECT_TOL + 1e-5)
        changes = np.bincount(np.nonzero(np.diff(g > 0, axis=1))[0], minlength=len(twenty))
        assert np.array_equal(changes, np.bincount(mine.crossings.owner, minlength=len(twenty)))
        assert np.array_equal(mine.safe_to_limit, (g > 0).all(axis=1))
    assert found >= 5  # the case is not trivial: sets lose safety inside the range (9 do)


# --------------------------------------------------------------------------- semantics


def test_saturated_anticipation_and_safe_at_zero():
    s = load_scenario("aggressive")  # the example set is collision-free at φ = 0 (min gap 2.29 m)
    r = critical_anticipation(s)
    assert r.value[0] == 0.0 and r.min_gap_at_zero[0] > 0
    assert r.largest_acting == pytest.approx(s.sensing.delay - s.time.start)
    assert r.scan[-1] == pytest.approx(r.largest_acting)


def test_no_anticipation_is_enough_gives_nan():
    # starting 20 m too close and 10 m/s slower, even the largest acting φ collides (min gap -6 m)
    s = load_scenario("aggressive", {"cutin.spacing_deviation": -20.0, "cutin.speed_difference": -10.0})
    r = critical_anticipation(s)
    assert np.isnan(r.value[0])
    assert r.scan_min_gap[0, -1] <= 0


def test_anticipation_needed_is_the_step_function_of_the_crossings(twenty):
    base = _harsh(RESPONSES[0])
    out = anticipation_needed(base, twenty, [0.1, 0.3], risk=0.1, prediction_accuracies=(1.0, 0.95))
    for j, theta in enumerate([0.1, 0.3]):
        phi = out.needed[0, j]
        r = out.per_delay[j]
        # reference: the engine at φ_needed and just below it, every set
        at = AnticipationFamily(replace(base, sensing=SensingParams(delay=theta)), twenty).outcomes(
            np.full(len(twenty), phi)
        )
        assert at.collision.mean() <= 0.1
        if phi > 0:
            below = AnticipationFamily(replace(base, sensing=SensingParams(delay=theta)), twenty).outcomes(
                np.full(len(twenty), phi - 2e-5)
            )
            assert below.collision.mean() > 0.1
        # mixture: p·P(φ) + (1 - p)·P(0) ≤ ε, so p = 0.95 needs at least as much anticipation
        p0 = out.probability_without[j]
        if np.isfinite(out.needed[1, j]):
            assert out.needed[1, j] >= phi
            assert 0.95 * np.mean(r.unsafe_at(out.needed[1, j])) + 0.05 * p0 <= 0.1
        else:
            assert 0.95 * np.mean(r.unsafe_at(r.largest_acting)) + 0.05 * p0 > 0.1 or 0.05 * p0 > 0.1


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"delays": []}, "delay grid is empty"),
        ({"delays": [0.1], "risk": 0.0}, "risk"),
        ({"delays": [0.1], "risk": 1.0}, "risk"),
        ({"delays": [0.1], "risk": float("nan")}, "risk"),
        ({"delays": [-0.1]}, "delays must be >= 0"),
        ({"delays": [0.1], "prediction_accuracies": (0.0,)}, "prediction accuracies"),
    ],
)
def test_anticipation_needed_refuses(kwargs, match):
    s = load_scenario("aggressive")
    with pytest.raises(ParameterError, match=match):
        anticipation_needed(s, ParameterCatalogue.from_params(s.controller), **kwargs)


def test_study_manoeuvres():
    base = load_scenario("aggressive")
    m = study_manoeuvres(base)
    assert list(m) == [
        "Δs_c=-5 m, with dip",
        "Δs_c=-5 m, without dip",
        "Δs_c=-10 m, with dip",
        "Δs_c=-10 m, without dip",
    ]
    assert m["Δs_c=-10 m, with dip"].cutin.accel == base.cutin.accel
    assert m["Δs_c=-10 m, without dip"].cutin.accel == ()
    assert {s.cutin.speed_difference for s in m.values()} == {-5.0}


# --------------------------------------------------------------------------- safe boundary


def test_safe_boundary_points_have_zero_min_gap():
    s = load_scenario("aggressive")
    b = safe_boundary(s, [-8.0, -5.0, -3.0])
    pts = b.points()
    assert pts.shape[0] >= 3
    catalogue = ParameterCatalogue.from_params(s.controller)
    # reference: the engine on both sides of each boundary point (bracket width 1e-5 m)
    for ds, dv, becomes_safe in pts:
        before = ds - 2e-5
        c = InitialConditions(s.follower_speed, 5.0, 5.0, np.array([before, ds]), np.array([dv, dv]))
        gaps = evaluate_catalogue(s, catalogue, c).min_gap[0]
        assert (gaps[1] > 0) == bool(becomes_safe)
        assert (gaps[0] > 0) != bool(becomes_safe)
        assert abs(gaps[1]) < 1e-3  # |∂ min gap/∂Δs_c| ≤ ~1, bracket 1e-5 m


@pytest.mark.parametrize("module", ["analysis.measures.envelope", "analysis.engine.anticipation_family"])
def test_docstring_examples(module):
    result = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0


def test_non_monotone_delay_every_crossing_reported():
    """Found by scanning the shipped catalogue: sets 200, 201 and 225 on the aggressive cut-in
    (linear law, φ = 0) lose safety, regain it and (200, 225) lose it again as θ grows."""
    s = load_scenario("aggressive")
    catalogue = load_catalogue().subset(np.array([200, 201, 225]))
    r = critical_delay(s, catalogue, max_delay=1.0, scan_step=0.05)
    counts = np.bincount(r.crossings.owner, minlength=3)
    assert counts.tolist() == [3, 2, 3]
    # θ* is the first loss, not the last
    assert np.allclose(r.value, [r.crossings.of(i)[0][0] for i in range(3)], atol=1e-5)

    def gap(theta: float, i: int) -> float:
        sensing = SensingParams(delay=theta)
        return evaluate_catalogue(replace(s, sensing=sensing), catalogue.subset(np.array([i]))).min_gap[0, 0]

    for i in range(3):
        crossings = r.crossings.of(i)
        assert [safe for _, safe in crossings] == [k % 2 == 1 for k in range(len(crossings))]
        for at, becomes_safe in crossings:
            # reference: the engine itself on both sides of each reported crossing (bracket 1e-5 s)
            assert (gap(at, i) > 0) == becomes_safe
            assert (gap(at - 2e-5, i) > 0) != becomes_safe
    # brute force around the crossings of set 200: a 1e-3 s grid finds the same three sign changes
    grid = np.arange(0.70, 1.0, GRID_STEP)
    signs = np.array([gap(t, 0) > 0 for t in grid])
    changes = grid[1:][signs[1:] != signs[:-1]]
    assert np.allclose(changes, [at for at, _ in r.crossings.of(0)], atol=GRID_STEP)
