"""The study's headline experiments (analysis/reproduction.py) against independent routes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acc_controller.validation import ParameterError
from analysis.reproduction import RESPONSES, ReproductionPlan, collision_curves, headline_table, severity_map
from analysis.tracks import scenario_tracks, timing_of
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.dde_reference import solve_reference

#: Six sets of the shipped catalogue and the grids the headline needs, nothing more.
PLAN = ReproductionPlan(
    delays=(0.0, 0.1, 0.3),
    delay_curve_anticipations=(0.0,),
    headline_delay=0.3,
    anticipations=(0.0, 0.6, 2.0),
    severity_values=(-5.0, 0.0),
    severity_anticipations=(0.0, 0.6),
)


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue().subset(slice(0, 6))


@pytest.fixture(scope="module")
def curves(catalogue):
    return collision_curves(load_scenario("aggressive"), catalogue, PLAN)


def _reference_min_gap(scenario) -> float:
    """Minimum gap (m) over t > 0 of the solve_ivp method of steps, on a 2 ms grid."""
    leader, cutin = scenario_tracks(scenario)
    follower = solve_reference(
        scenario.controller, scenario.follower_speed, leader, cutin, **timing_of(scenario)
    )
    times = np.linspace(1e-9, scenario.time.end, 2501)
    cutin_position = cutin.state(times)[0]
    follower_position = np.array([follower(t)[0] for t in times])
    return float((cutin_position - follower_position - scenario.vehicle.length).min())


@pytest.mark.parametrize("response_index", [0, 1])
@pytest.mark.parametrize("delay, anticipation", [(0.3, 0.0), (0.3, 0.6)])
def test_collision_probability_equals_the_solve_ivp_verdicts(
    catalogue, curves, response_index, delay, anticipation
):
    """Collision probability = share of sets whose solve_ivp trajectory (tests/analysis/dde_reference.py,
    no engine code) brings the gap below 0. Sets within 1 cm of the threshold would make the
    2 ms grid's verdict ambiguous; the test asserts there are none."""
    label, response = RESPONSES[response_index]
    base = load_scenario("aggressive")
    verdicts = []
    for m in range(len(catalogue)):
        case = replace(
            base,
            controller=catalogue.params(m),
            sensing=replace(base.sensing, delay=delay, anticipation=anticipation),
            response=response,
        )
        gap = _reference_min_gap(case)
        assert abs(gap) > 0.01, f"set {m} is borderline ({gap:.4f} m)"
        verdicts.append(gap < 0)
    row = curves[
        (curves.response == label)
        & np.isclose(curves.delay_s, delay)
        & np.isclose(curves.anticipation_s, anticipation)
    ]
    assert len(row) == 1
    assert row.collision_probability.iloc[0] == pytest.approx(np.mean(verdicts), abs=1e-12)


def test_headline_has_every_case_and_the_study_claims(curves):
    headline = headline_table(curves)
    assert len(headline) == 5 * len(RESPONSES)
    at_2 = headline[np.isclose(headline.anticipation_s, 2.0)]
    assert set(at_2.study_reports) == {"safe"} and (at_2.study_collision_probability == 0).all()
    # The relative change is computed against φ = 0 at the same delay, from the same table.
    for _, row in headline[np.isclose(headline.anticipation_s, 0.6)].iterrows():
        plain = headline[
            (headline.response == row.response)
            & np.isclose(headline.delay_s, 0.3)
            & (headline.anticipation_s == 0)
        ].collision_probability.iloc[0]
        if plain > 0:
            assert row.change_vs_no_anticipation == pytest.approx((row.collision_probability - plain) / plain)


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
    from analysis.stochastic import stochastic_measures

    base = load_scenario("aggressive")
    for label, response in RESPONSES:
        row = curves[(curves.response == label) & np.isclose(curves.anticipation_s, 2.0)]
        assert row.effective_anticipation_s.iloc[0] == pytest.approx(1.3)
        at_1_3 = stochastic_measures(
            replace(base, sensing=replace(base.sensing, anticipation=1.3), response=response), catalogue
        )
        assert row.collision_probability.iloc[0] == pytest.approx(at_1_3.collision_probability, abs=1e-12)
        assert row.mean_inverse_ttc_per_s.iloc[0] == pytest.approx(at_1_3.mean_inverse_ttc, abs=1e-12)
