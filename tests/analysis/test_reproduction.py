"""The study's headline experiments (analysis/measures/reproduction.py) against independent routes."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from acc_controller.validation import ParameterError
from analysis.measures.reproduction import (
    RESPONSES,
    ReproductionPlan,
    collision_curves,
    headline_table,
    severity_map,
)
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.dde_reference import reference_min_gap

#: Six sets of the shipped catalogue and the grids the headline needs, nothing more.
PLAN = ReproductionPlan(
    delays=(0.0, 0.1, 0.3),
    delay_curve_anticipations=(0.0,),
    headline_delay=0.3,
    anticipations=(0.0, 0.6, 2.0),
    severity_values=(-5.0, 0.0),
    severity_anticipations=(0.0, 0.6),
)


#: The six sets, loaded once for the fixtures and the cached reference verdicts.
SETS = load_catalogue().subset(slice(0, 6))


@pytest.fixture(scope="module")
def catalogue():
    return SETS


@pytest.fixture(scope="module")
def curves(catalogue):
    return collision_curves(load_scenario("aggressive"), catalogue, PLAN)


@functools.cache
def _reference_collides(response_index: int, delay: float, anticipation: float, m: int) -> bool:
    """Whether set ``m`` collides in the aggressive cut-in by the solve_ivp reference
    (tests/analysis/dde_reference.py, no engine code). Sets within 1 cm of the threshold would
    make the 2 ms grid's verdict ambiguous; this asserts there are none."""
    _, response = RESPONSES[response_index]
    base = load_scenario("aggressive")
    case = replace(
        base,
        controller=SETS.params(m),
        sensing=replace(base.sensing, delay=delay, anticipation=anticipation),
        response=response,
    )
    gap = reference_min_gap(case)
    assert abs(gap) > 0.01, f"set {m} is borderline ({gap:.4f} m)"
    return gap < 0


def _reference_probability(response_index: int, delay: float, anticipation: float) -> float:
    """Share of the six sets that collide by the solve_ivp reference."""
    return float(
        np.mean([_reference_collides(response_index, delay, anticipation, m) for m in range(len(SETS))])
    )


@pytest.mark.parametrize("response_index", [0, 1])
@pytest.mark.parametrize("delay, anticipation", [(0.3, 0.0), (0.3, 0.6)])
def test_collision_probability_equals_the_solve_ivp_verdicts(
    catalogue, curves, response_index, delay, anticipation
):
    """Collision probability = share of sets whose solve_ivp trajectory (tests/analysis/dde_reference.py,
    no engine code) brings the gap below 0. Sets within 1 cm of the threshold would make the
    2 ms grid's verdict ambiguous; the test asserts there are none."""
    label, _ = RESPONSES[response_index]
    row = curves[
        (curves.response == label)
        & np.isclose(curves.delay_s, delay)
        & np.isclose(curves.anticipation_s, anticipation)
    ]
    assert len(row) == 1
    assert row.collision_probability.iloc[0] == pytest.approx(
        _reference_probability(response_index, delay, anticipation), abs=1e-12
    )


#: The study's headline cases (θ, φ) in s, as the table lists them.
HEADLINE = [(0.0, 0.0), (0.1, 0.0), (0.3, 0.0), (0.3, 0.6), (0.3, 2.0)]


@pytest.mark.parametrize("response_index", range(len(RESPONSES)))
def test_headline_rows_equal_the_solve_ivp_shares(curves, response_index):
    """Every headline value is the share of the six sets that collide by the solve_ivp reference
    (φ = 2 s solved as given: the reference knows nothing of the 1.3 s rule), and the relative
    change against φ = 0 is recomputed from those shares. Exact equality: both are counts of six."""
    label, _ = RESPONSES[response_index]
    rows = headline_table(curves)
    rows = rows[rows.response == label]
    assert [(r.delay_s, r.anticipation_s) for r in rows.itertuples()] == HEADLINE
    plain = _reference_probability(response_index, 0.3, 0.0)
    # Some of the six sets collide at θ = 0.3 s, φ = 0 under every response: the change is defined.
    assert plain > 0
    for row in rows.itertuples():
        expected = _reference_probability(response_index, row.delay_s, row.anticipation_s)
        assert row.collision_probability == pytest.approx(expected, abs=1e-12), (
            row.delay_s,
            row.anticipation_s,
        )
    changes = rows[rows.anticipation_s > 0]
    expected_changes = [
        (_reference_probability(response_index, d, a) - plain) / plain for d, a in HEADLINE[3:]
    ]
    assert changes.change_vs_no_anticipation.tolist() == pytest.approx(expected_changes, abs=1e-12)
    assert rows[rows.anticipation_s == 0].change_vs_no_anticipation.isna().all()


def test_prediction_accuracy_mixes_anticipated_and_unanticipated(catalogue, curves):
    """p = 0.5: the exact mixture 0.5·P(φ) + 0.5·P(φ = 0) (docs/design.md §2.1), per response."""
    base = load_scenario("aggressive", {"sensing.prediction_accuracy": 0.5})
    mixed = collision_curves(base, catalogue, PLAN)
    for label, _ in RESPONSES:
        mine = curves[(curves.response == label) & np.isclose(curves.delay_s, 0.3)].set_index(
            "anticipation_s"
        )
        theirs = mixed[(mixed.response == label) & np.isclose(mixed.delay_s, 0.3)].set_index("anticipation_s")
        expected = 0.5 * mine.collision_probability[0.6] + 0.5 * mine.collision_probability[0.0]
        assert theirs.collision_probability[0.6] == pytest.approx(expected, abs=1e-12)


def test_severity_cell_of_the_base_case_equals_its_curve_value(catalogue, curves):
    """The map's cell (Δs_c, Δv_c) = (-5, -5) is the aggressive case itself: same value as the curve."""
    severity = severity_map(load_scenario("aggressive"), catalogue, PLAN)
    assert len(severity) == len(RESPONSES) * 2 * 4
    for label, _ in RESPONSES:
        for phi in (0.0, 0.6):
            cell = severity[
                (severity.response == label)
                & np.isclose(severity.anticipation_s, phi)
                & (severity.cutin_spacing_deviation_m == -5.0)
                & (severity.cutin_speed_difference_mps == -5.0)
            ]
            curve = curves[
                (curves.response == label)
                & np.isclose(curves.delay_s, 0.3)
                & np.isclose(curves.anticipation_s, phi)
            ]
            assert cell.collision_probability.iloc[0] == pytest.approx(
                curve.collision_probability.iloc[0], abs=1e-12
            )


@pytest.mark.parametrize(
    "change, message",
    [
        ({"delays": (0.0, 0.3)}, "θ=0.1 s, φ=0 s"),
        ({"anticipations": (0.0, 0.6)}, "θ=0.3 s, φ=2 s"),
        ({"headline_delay": 0.2}, "θ=0.3 s, φ=0.6 s"),
        ({"n_sets": 0}, "n_sets must be >= 1"),
        ({"delay_curve_anticipations": (0.6,)}, "must include φ = 0"),
    ],
)
def test_a_plan_without_the_headline_cases_is_refused(change, message):
    with pytest.raises(ParameterError, match=message):
        replace(PLAN, **change)


def test_anticipation_beyond_the_runs_start_acts_as_theta_minus_start(catalogue, curves):
    """A switch θ - φ before t_start acts at t_start (Scenario.effective_anticipation): with
    t_start = -1 s and θ = 0.3 s, φ = 2 s is the run of φ = 1.3 s, evaluated here directly."""
    from analysis.measures.stochastic import stochastic_measures

    base = load_scenario("aggressive")
    for label, response in RESPONSES:
        row = curves[(curves.response == label) & np.isclose(curves.anticipation_s, 2.0)]
        assert row.effective_anticipation_s.iloc[0] == pytest.approx(1.3)
        at_1_3 = stochastic_measures(
            replace(base, sensing=replace(base.sensing, anticipation=1.3), response=response), catalogue
        )
        assert row.collision_probability.iloc[0] == pytest.approx(at_1_3.collision_probability, abs=1e-12)
        assert row.mean_inverse_ttc_per_s.iloc[0] == pytest.approx(at_1_3.mean_inverse_ttc, abs=1e-12)
