"""Stochastic measures: definitions checked against direct counts of per-set outcomes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acc_controller.parameters import SensingParams
from analysis.engine.exact import evaluate
from analysis.measures.stochastic import StochasticMeasures, inverse_ttc, stochastic_measures
from sumo_scenarios.files import load_catalogue, load_scenario


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue().subset(slice(0, 40))


def test_measures_equal_direct_counts(catalogue):
    """Reference: one evaluate() per set, counted by hand."""
    s = load_scenario("aggressive")
    m = stochastic_measures(s, catalogue)
    outcomes = [evaluate(replace(s, controller=catalogue.params(i))) for i in range(len(catalogue))]
    inv = np.array([0.0 if o.ttc is None else 1.0 / o.ttc for o in outcomes])
    assert m.collision_probability == pytest.approx(np.mean([o.collision for o in outcomes]))
    assert m.mean_inverse_ttc == pytest.approx(inv.mean())
    gamma = np.array([0.0, 0.3, 0.6])
    np.testing.assert_allclose(m.cdf(gamma), [(inv <= g).mean() for g in gamma])


def test_prediction_accuracy_mixes_the_two_outcomes(catalogue):
    """p = 0.5: exactly halfway between the anticipated and the unanticipated measures."""
    s = load_scenario("aggressive")
    with_phi = replace(s, sensing=SensingParams(delay=0.3, anticipation=0.6))
    half = replace(s, sensing=SensingParams(delay=0.3, anticipation=0.6, prediction_accuracy=0.5))
    p_a = stochastic_measures(with_phi, catalogue).collision_probability
    p_u = stochastic_measures(s, catalogue).collision_probability
    assert stochastic_measures(half, catalogue).collision_probability == pytest.approx(0.5 * (p_a + p_u))


def test_anticipation_reduces_collision_probability(catalogue):
    """The study's qualitative headline: anticipating the cut-in removes most of the risk."""
    s = load_scenario("aggressive")
    base = stochastic_measures(s, catalogue).collision_probability
    anticipated = stochastic_measures(
        replace(s, sensing=SensingParams(delay=0.3, anticipation=2.0)), catalogue
    ).collision_probability
    assert base > 0
    assert anticipated < base


@pytest.mark.parametrize(
    "p, expected",
    [(1.0, 10.0), (0.5, np.inf), (0.0, np.inf)],
)
def test_a_collision_at_the_cutin_instant_weighs_only_with_its_branch(p, expected):
    """1/t* = inf for t* = 0 (a collision when the cut-in happens) counts only where its branch has weight.

    Reference: the definition E[1/t*] = p·E_anticipated + (1-p)·E_unanticipated
    with the weight-0 branch absent (0·inf is no number, not a mean).
    """
    measures = StochasticMeasures(
        inverse_ttc_anticipated=np.array([10.0, 10.0]),
        inverse_ttc_unanticipated=inverse_ttc(np.array([0.0, 0.1])),
        min_gap_anticipated=np.array([-1.0, -1.0]),
        min_gap_unanticipated=np.array([-2.0, -2.0]),
        prediction_accuracy=p,
    )
    assert measures.mean_inverse_ttc == expected
    assert measures.collision_probability == 1.0
    gamma, c = measures.cdf_grid()
    assert np.all(np.isfinite(gamma)) and c[-1] == pytest.approx(p + (1 - p) * 0.5)
