"""The study's experiments (analysis/measures/study_experiments.py) and the claims' rules (analysis/measures/study_claims.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from acc_controller.parameters import SensingParams
from analysis.measures.study_claims import CLAIMS, Claim
from analysis.measures.study_experiments import FOLLOWERS, grid_conditions, stability_pair, three_followers
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.dde_reference import reference_min_gap


@pytest.mark.parametrize("label", list(FOLLOWERS))
def test_three_followers_min_gaps_match_solve_ivp(label):
    """§3.1's minimum gaps against the solve_ivp method of steps (tests/analysis/dde_reference.py; its
    2 ms grid misses a minimum by at most closing speed × 1 ms, about 3 mm here)."""
    base = load_scenario("table1")
    delay, anticipation = FOLLOWERS[label]
    reference = reference_min_gap(
        replace(base, sensing=SensingParams(delay=delay, anticipation=anticipation))
    )
    assert three_followers(base)[label].outcome.min_gap == pytest.approx(reference, abs=5e-3)


def test_delay_shrinks_and_anticipation_restores_the_gap():
    # The physical ordering §3.1 shows: delay lowers the minimum gap, φ = 1 s raises it above θ = 0's.
    gaps = {k: v.outcome.min_gap for k, v in three_followers(load_scenario("table1")).items()}
    assert gaps["θ = 0.3 s"] < gaps["θ = 0"] < gaps["θ = 0.3 s, φ = 1 s"]


def test_grid_conditions_cover_the_studys_grids():
    base = load_scenario("aggressive")
    cutin = grid_conditions(base, "cutin", (0.0, 5.0))
    assert cutin.cutin_spacing_deviation.tolist() == [0.0, 0.0, -5.0, -5.0]
    assert cutin.cutin_speed_difference.tolist() == [0.0, -5.0, 0.0, -5.0]
    assert set(cutin.leader_spacing_deviation) == {5.0} and set(cutin.leader_speed_difference) == {5.0}
    leader = grid_conditions(base, "leader", (0.0, 5.0))
    assert leader.leader_spacing_deviation.tolist() == [0.0, 0.0, 5.0, 5.0]
    assert set(leader.cutin_spacing_deviation) == {-5.0} and set(leader.cutin_speed_difference) == {-5.0}
    with pytest.raises(ValueError, match="grid must be"):
        grid_conditions(base, "other", (0.0,))


def test_stability_pair_picks_a_loser_in_0_1_to_0_2_and_a_keeper_beyond_0_3():
    catalogue = load_catalogue().subset(slice(0, 5))
    margin = np.array([0.05, 0.12, 0.16, 0.5, 0.9])
    assert stability_pair(catalogue, margin)[0] == 2  # nearest 0.15 s among (0.1, 0.2)
    assert stability_pair(catalogue, margin)[1] in (3, 4)
    assert stability_pair(catalogue, np.array([0.5, 0.6, 0.7, 0.8, 0.9]))[0] is None


@pytest.mark.parametrize(
    "rule, value, expected",
    [
        ("near:0.1:0.8", 0.75, True),
        ("near:0.1:0.8", 0.65, False),
        ("zero", 0.0, True),
        ("zero", 0.003, False),
        ("below:0.01", 0.0099, True),
        ("below:0.01", 0.01, False),
        ("above:0", 0.001, True),
        ("near:0.5:5", np.inf, False),  # no collision where the study has one
        ("near:0.5:5", None, None),
        ("none", 1.0, None),
    ],
)
def test_claim_rules(rule, value, expected):
    claim = Claim("s", "x", lambda s, h, label: value, rule, "f", "r")
    assert claim.meets(value) is expected


def test_every_claim_of_the_issue_is_listed():
    statements = " ".join(c.statement for c in CLAIMS)
    for needle in ("Fig. 3", "stable at θ = 0.3 s", "Fig. 4", "without delay", "φ = θ", "(-5, -5)", "(-3, -3)", "Δv_c > -2",
                   "leader grid mean", "corner (5, 5)", "Fig. 10", "with the dip", "without the dip",
                   "θ = 0.1 s", "θ = 0.2 s", "Fig. 12"):  # fmt: skip
        assert needle in statements, needle
