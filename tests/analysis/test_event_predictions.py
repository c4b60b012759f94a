"""The study's SSM per event from its initial state (analysis.traffic.event_predictions).

References: the same cut-ins written as scenario files and solved one by one by
``analysis.engine.exact.evaluate`` (the path of ``cutin-acc analytic``), and the catalogue's
collision probability of ``analysis.measures.stochastic.stochastic_measures`` for the study's
aggressive case; the solve_ivp method of steps of ``tests/analysis/dde_reference.py``
for one event's minimum gap.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from acc_controller.catalogue import CATALOGUE_COLUMNS
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.engine.exact import evaluate
from analysis.measures.stochastic import stochastic_measures
from analysis.traffic.event_predictions import predict_events, prediction_scenario
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.dde_reference import reference_min_gap

STATES = [  # v_f, Δs_l, Δv_l, Δs_c, Δv_c
    (20.0, 5.0, 5.0, -5.0, -5.0),
    (25.0, 0.0, 0.0, -8.0, -3.0),
    (15.0, 10.0, -1.0, -2.0, -6.0),
    (30.0, -3.0, 2.0, -10.0, -1.0),
]


def table(states, params=EXAMPLE_CONTROLLER):
    rows = []
    for v, dsl, dvl, dsc, dvc in states:
        rows.append(
            {
                "follower_speed": v,
                "leader_spacing_deviation": dsl,
                "leader_speed_difference": dvl,
                "cutin_spacing_deviation": dsc,
                "cutin_speed_difference": dvc,
                **{c: getattr(params, c) for c in CATALOGUE_COLUMNS},
            }
        )
    return pd.DataFrame(rows)


def scenario_of(state, response):
    v, dsl, dvl, dsc, dvc = state
    mode = response.mode
    return load_scenario(
        "aggressive",
        {
            "follower.speed": v,
            "leader.spacing_deviation": dsl,
            "leader.speed_difference": dvl,
            "cutin.spacing_deviation": dsc,
            "cutin.speed_difference": dvc,
            "sensing.delay": 0.3,
            "response.mode": mode,
            "response.max_braking": response.max_braking,
        },
    )


@pytest.mark.parametrize("response", [ResponseParams(), ResponseParams("max-braking", -3.5)])
def test_each_event_is_the_study_case_of_its_initial_state(response):
    scenario = prediction_scenario(SensingParams(delay=0.3), response)
    got = predict_events(table(STATES), scenario)
    for i, state in enumerate(STATES):
        ref = evaluate(scenario_of(state, response))
        assert bool(got.predicted_collision[i]) == ref.collision
        assert got.predicted_min_gap[i] == pytest.approx(ref.min_gap, abs=1e-9)
        if ref.collision:
            assert got.predicted_ttc[i] == pytest.approx(ref.ttc, abs=1e-9)
            assert got.predicted_inverse_ttc[i] == pytest.approx(1.0 / ref.ttc, rel=1e-9)
        else:
            assert np.isnan(got.predicted_ttc[i]) and got.predicted_inverse_ttc[i] == 0.0


def test_the_min_gap_against_solve_ivp():
    scenario = prediction_scenario(SensingParams(delay=0.3), ResponseParams())
    got = predict_events(table(STATES[:1]), scenario)
    ref = reference_min_gap(scenario_of(STATES[0], ResponseParams()))
    assert got.predicted_min_gap[0] == pytest.approx(ref, abs=1e-6)


def test_catalogue_probability_is_the_studys_stochastic_measure():
    catalogue = load_catalogue().subset(np.arange(12))
    scenario = prediction_scenario(SensingParams(delay=0.3), ResponseParams())
    got = predict_events(table(STATES[:2]), scenario, catalogue)
    for i in range(2):
        ref = stochastic_measures(scenario_of(STATES[i], ResponseParams()), catalogue)
        assert got.predicted_collision_probability[i] == pytest.approx(ref.collision_probability, abs=1e-12)
        assert got.predicted_mean_inverse_ttc[i] == pytest.approx(ref.mean_inverse_ttc, rel=1e-9)


def test_followers_with_catalogue_sets_get_their_own_row():
    catalogue = load_catalogue().subset(np.arange(5))
    scenario = prediction_scenario(SensingParams(delay=0.3), ResponseParams())
    events = pd.concat([table(STATES[:1], catalogue.params(3)), table(STATES[1:2], catalogue.params(1))])
    events = events.reset_index(drop=True)
    got = predict_events(events, scenario, catalogue)
    for i, m in enumerate((3, 1)):
        ref = evaluate(replace(scenario_of(STATES[i], ResponseParams()), controller=catalogue.params(m)))
        assert got.predicted_min_gap[i] == pytest.approx(ref.min_gap, abs=1e-9)


def test_events_without_an_initial_state_are_not_predicted():
    events = table(STATES[:2])
    events.loc[1, "leader_spacing_deviation"] = np.nan
    got = predict_events(events, prediction_scenario(SensingParams(delay=0.3), ResponseParams()))
    assert got.predicted.tolist() == [True, False]
    assert np.isnan(got.predicted_min_gap[1])


def test_unknown_manoeuvre_is_refused():
    with pytest.raises(ParameterError, match="cutin_manoeuvre must be one of"):
        prediction_scenario(SensingParams(), ResponseParams(), cutin_manoeuvre="swerve")
