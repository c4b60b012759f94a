"""Scheduled and intent-based anticipation of cut-ins."""

from __future__ import annotations

import numpy as np
import pytest

from acc_controller.anticipation import IntentPredictor, ScheduledPredictor
from acc_controller.validation import ParameterError


@pytest.mark.parametrize(("p", "expected"), [(1.0, True), (0.0, False)])
def test_certain_accuracies_predict_all_or_nothing(p, expected):
    predictor = ScheduledPredictor(0.5, p, np.random.default_rng(0))
    switch, predicted = predictor.switch_times(np.array([0.0, 3.0, 7.5]))
    assert predicted.tolist() == [expected] * 3
    np.testing.assert_allclose(switch, np.array([0.0, 3.0, 7.5]) - (0.5 if expected else 0.0))


def test_missed_fraction_matches_the_accuracy_and_the_seed_reproduces_it():
    # Reference: the number of predicted events out of n is Binomial(n, p); the
    # observed fraction must lie within 5 standard deviations of p.
    n, p = 20000, 0.7
    a = ScheduledPredictor(0.3, p, np.random.default_rng(42)).draw(n)
    b = ScheduledPredictor(0.3, p, np.random.default_rng(42)).draw(n)
    np.testing.assert_array_equal(a, b)
    sigma = np.sqrt(p * (1 - p) / n)
    assert abs(a.mean() - p) < 5 * sigma


def test_intent_time_to_boundary_is_distance_over_lateral_speed():
    intent = IntentPredictor(0.6)
    t = intent.time_to_boundary(np.array([1.28, 0.0, 1.0, 1.0]), np.array([3.2, 3.2, 0.05, -1.0]))
    np.testing.assert_allclose(t, [0.4, 0.0, np.inf, np.inf])


@pytest.mark.parametrize(
    ("spacing", "distance", "lateral", "signal", "current", "require_signal", "expected"),
    [
        (20.0, 1.28, 3.2, True, 30.0, False, True),  # crosses in 0.4 s <= 0.6 s
        (20.0, 3.2, 3.2, True, 30.0, False, False),  # crosses in 1.0 s > 0.6 s
        (20.0, 1.28, 3.2, True, 15.0, False, False),  # behind the current target
        (-2.0, 1.28, 3.2, True, 30.0, False, False),  # not in front of the follower
        (20.0, 1.28, 0.0, True, 30.0, False, False),  # signal without lateral motion: no timing
        (20.0, 1.28, 3.2, False, 30.0, True, False),  # signal required but off
        (20.0, 1.28, 3.2, True, np.inf, True, True),  # no current target
    ],
)
def test_intent_predictions(spacing, distance, lateral, signal, current, require_signal, expected):
    intent = IntentPredictor(0.6, require_signal=require_signal)
    arrays = (np.array([x]) for x in (spacing, distance, lateral, signal, current))
    got = intent.predict(*arrays)
    assert got.tolist() == [expected]


def test_zero_horizon_never_predicts():
    got = IntentPredictor(0.0).predict(np.array([20.0]), np.array([0.1]), np.array([3.0]), [True], [30.0])
    assert not got.any()


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: ScheduledPredictor(-0.1, 1.0, np.random.default_rng()), r"anticipation must be >= 0 s"),
        (lambda: ScheduledPredictor(0.1, 1.5, np.random.default_rng()), r"prediction_accuracy must be in"),
        (lambda: ScheduledPredictor(0.1, 1.0, 42), r"rng must be a numpy.random.Generator"),
        (lambda: IntentPredictor(0.3, min_lateral_speed=0.0), r"min_lateral_speed must be > 0 m/s"),
        (lambda: IntentPredictor(-1.0), r"horizon must be >= 0 s"),
    ],
)
def test_bad_predictor_parameters(factory, match):
    with pytest.raises(ParameterError, match=match):
        factory()
