"""Analytic engine against SUMO: agreement at a fine step, convergence order, verdicts, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.engine.exact import InitialConditions
from runner.cli import main
from runner.sumo.compare import PREDICTED_ORDER, compare_scenario, convergence_study, ensemble_comparison
from sumo_scenarios.files import load_catalogue, load_scenario


@pytest.mark.parametrize("mode", ["linear", "max-braking"])
@pytest.mark.parametrize("delay", [0.0, 0.3])
@pytest.mark.parametrize("anticipation", [0.0, 0.3, 0.6])
def test_fine_step_spacing_matches_the_exact_solution(mode, delay, anticipation):
    """Table 1 manoeuvre, example parameters, step 0.01 s: max spacing difference <= 0.05 m.

    Reference: the exact analytic engine (itself checked against solve_ivp to 1e-9 m).
    """
    s = load_scenario(
        "table1",
        {
            "time.step": 0.01,
            "response.mode": mode,
            "sensing.delay": delay,
            "sensing.anticipation": anticipation,
        },
    )
    c = compare_scenario(s)
    assert c.figures.max_spacing_difference <= 0.05
    assert c.figures.verdicts_agree


def test_observed_order_matches_the_zero_order_hold():
    """Aggressive case: the spacing error falls with the order the discretisation predicts (±0.3)."""
    study = convergence_study(load_scenario("aggressive"))
    assert abs(study.observed_order - PREDICTED_ORDER) <= 0.3
    errors = [r.figures.max_spacing_difference for r in study.runs]
    assert errors == sorted(errors, reverse=True)


@pytest.mark.parametrize(("step", "bound"), [(0.1, 0.3), (0.01, 0.05)])
def test_max_braking_with_anticipation_agrees_at_both_steps(step, bound):
    """Issue 13's case: aggressive, max-braking u_b = -4, φ = 0.6 s (switch at θ - φ = -0.3 s, on a sample).

    Reference: the exact analytic engine. Bounds are the issue's acceptance figures; measured
    0.20 m and 0.0014 m with the midpoint hold (1.05 m and 0.098 m with the plain hold, whose
    extra half step of delay max braking freezes into the state at the switch).
    """
    overrides = {
        "response.mode": "max-braking",
        "response.max_braking": -4.0,
        "sensing.anticipation": 0.6,
        "time.step": step,
    }
    c = compare_scenario(load_scenario("aggressive", overrides))
    assert c.figures.max_spacing_difference <= bound
    assert c.figures.verdicts_agree


@pytest.mark.parametrize("anticipation", [1.0, 1.1])
def test_a_switch_on_the_start_sample_acts_there(anticipation):
    """φ = 1 s = -time.start puts the sensor's switch on the first sample (θ = 0.3 s, max-braking).

    Reference: the exact analytic engine, whose minimum gap is smooth across φ = 1 s. The
    switch must be counted on the start sample like any later one: before the fix the
    follower never left its linear law there (max spacing difference 27.7 m; 0.032 m after,
    0.031 m at φ = 1.1 s, a switch inside the history). Bound: issue 13's 0.3 m at step 0.1 s.
    """
    overrides = {
        "cutin.spacing_deviation": -10.0,
        "response.mode": "max-braking",
        "sensing.anticipation": anticipation,
    }
    c = compare_scenario(load_scenario("aggressive", overrides))
    assert c.figures.max_spacing_difference <= 0.3


def test_small_ensemble_verdicts_agree_outside_the_band():
    base = load_scenario("aggressive", {"response.mode": "max-braking", "response.max_braking": -3.5})
    catalogue = load_catalogue().subset(slice(0, 3))
    conditions = InitialConditions(20.0, 5.0, 5.0, np.array([-5.0, -2.5, 0.0]), np.array([-5.0, -2.5, 0.0]))
    result = ensemble_comparison(base, catalogue, conditions, band=0.5)
    assert len(result.cases) == 9
    outside = result.confusion(near_boundary=False)
    assert outside.analytic_only == 0 and outside.sumo_only == 0


def test_cli_json_keys(capsys, tmp_path):
    code = main(["compare", "table1", "--json", "--out", str(tmp_path)])
    data = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in (
        "analytic",
        "sumo",
        "max_spacing_difference",
        "time_of_max_difference",
        "min_gap_difference",
        "ttc_difference",
        "verdicts_agree",
    ):
        assert key in data
    assert data["ttc_difference"] is None
    assert (tmp_path / "compare.png").stat().st_size > 0
    assert (tmp_path / "compare.csv").stat().st_size > 0


def test_both_engines_get_the_same_prediction_draw(capsys):
    """p = 0: no run anticipates; before, the analytic side used φ and differed from SUMO by 4.4 m."""
    argv = [
        "compare",
        "aggressive",
        "--set",
        "sensing.prediction_accuracy=0",
        "--set",
        "sensing.anticipation=0.6",
    ]
    code = main([*argv, "--json"])
    data = json.loads(capsys.readouterr().out)
    assert code == 0 and data["predicted"] is False
    assert abs(data["min_gap_difference"]) < 0.5


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--ensemble", "--convergence"], "two different studies"),
        (["--band", "1"], "--band applies to --ensemble only"),
        (["--ensemble", "--band", "-1"], "--band must be > 0"),
        (["--ensemble", "--set", "controller.ka=5"], "the catalogue gives the controller parameters"),
        (["--ensemble", "--set", "cutin.speed_difference=-1"], "the grid (--grid) gives the cut-in"),
        (["--ensemble", "--n-sets", "1000"], "the catalogue has 334 sets"),
    ],
)
def test_options_that_would_be_ignored_are_refused(capsys, extra, message):
    code = main(["compare", "aggressive", *extra])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
