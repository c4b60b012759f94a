"""The outcome rules shared by single and packed SUMO runs, on hand-made gaps (no SUMO needed)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from runner.sumo.outcome_rules import pair_collision_times, sumo_outcome
from runner.sumo.simulation import SumoCollision
from sumo_scenarios.files import load_scenario
from sumo_scenarios.sumo_inputs import scenario_layout


@pytest.fixture(scope="module")
def layout():
    return scenario_layout(load_scenario("table1"))  # time grid -1 .. 5 s, step 0.1 s


def test_only_follower_cutin_collisions_at_t_ge_0_count():
    collisions = [
        SumoCollision(-0.1, "follower", "cutin", "collision"),  # before the cut-in
        SumoCollision(0.4, "leader", "cutin", "collision"),  # another pair
        SumoCollision(0.7, "cutin", "follower", "collision"),  # either vehicle may be the collider
        SumoCollision(0.8, "follower", "cutin", "collision"),
    ]
    assert pair_collision_times(collisions, "follower", "cutin") == [0.7, 0.8]


def test_ttc_interpolates_the_zero_crossing_within_the_collision_step(layout):
    # Reference: closed form. The gap falls linearly by 1 m/s from 2.05 m at t = 0, so it crosses
    # 0 at t = 2.05 s, inside the step (2.0, 2.1]; linear interpolation of a linear gap is exact
    # up to rounding (rel 1e-12).
    gap = 2.05 - np.maximum(layout.times, 0.0)
    outcome, t_hit = sumo_outcome(layout, gap, [2.1, 2.2])
    assert t_hit == 2.1
    assert outcome.collision and outcome.engine == "sumo"
    assert outcome.ttc == pytest.approx(2.05, rel=1e-12)
    assert outcome.min_gap == pytest.approx(2.05 - 5.0, rel=1e-12) and outcome.t_min_gap == pytest.approx(5.0)


def test_without_a_collision_the_minimum_gap_is_over_t_ge_0(layout):
    # Reference: the hand-made gap, smallest (0.5 m) at t = 1 s after t = 0; the smaller values
    # before the cut-in (t < 0) do not count.
    gap = np.where(layout.times < 0, -1.0, 0.5 + (layout.times - 1.0) ** 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        outcome, t_hit = sumo_outcome(layout, gap, [])
    assert t_hit is None and not outcome.collision and outcome.ttc is None
    assert outcome.min_gap == pytest.approx(0.5) and outcome.t_min_gap == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("gap_value", "hit_times", "match"),
    [
        (-0.2, [], "SUMO reported no collision"),
        (0.3, [1.0], "with a gap of 0.3 m"),
    ],
)
def test_disagreements_with_sumos_verdict_warn(layout, gap_value, hit_times, match):
    gap = np.full(layout.times.shape, gap_value)
    with pytest.warns(RuntimeWarning, match=match):
        sumo_outcome(layout, gap, hit_times)
