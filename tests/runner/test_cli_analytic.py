"""``cutin-acc analytic`` end to end: output contract, stochastic mode, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from runner.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_has_the_contract_keys(capsys):
    code, out, _ = _run(capsys, "analytic", "aggressive", "--json")
    assert code == 0
    data = json.loads(out)
    assert {"collision", "ttc", "min_gap", "t_min_gap"} <= set(data)
    assert data["collision"] is False and data["ttc"] is None


def test_set_max_braking_with_another_bound_collides(capsys):
    code, out, _ = _run(
        capsys,
        "analytic",
        "aggressive",
        "--set",
        "response.mode=max-braking",
        "--set",
        "response.max_braking=-2.0",
        "--json",
    )
    data = json.loads(out)
    assert code == 0 and data["collision"] is True and 0 < data["ttc"] < 5


def test_set_accepts_toml_lists(capsys):
    code, out, _ = _run(capsys, "analytic", "table1", "--set", "cutin.accel=[[0.0,-2.0]]", "--json")
    assert code == 0 and "min_gap" in json.loads(out)


def test_params_reports_stochastic_measures(capsys, tmp_path):
    csv = tmp_path / "sets.csv"
    csv.write_text(
        "ks,kv,ka,lag,time_gap,standstill\n0.26,0.71,-1.31,0.37,1.18,7.64\n0.1,0.3,-1.0,0.5,1.0,5.0\n"
    )
    code, out, _ = _run(capsys, "analytic", "aggressive", "--params", str(csv), "--json")
    data = json.loads(out)
    assert code == 0 and data["n_sets"] == 2
    assert 0.0 <= data["collision_probability"] <= 1.0


def test_readable_output(capsys):
    code, out, _ = _run(capsys, "analytic", "table1")
    assert code == 0 and "min gap" in out and "collision" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["analytic", "nothere"], "neither a file nor a shipped example"),
        (["analytic", "table1", "--set", "sensing.dealy=0.3"], "unknown key 'sensing.dealy'"),
        (["analytic", "table1", "--set", "sensing.delay=-1"], "sensing.delay must be >= 0"),
        (["analytic", "table1", "--set", "time.step=0"], "time.step must be > 0"),
        (["analytic", "table1", "--set", "controller.lag=nan"], "controller.lag must be finite"),
        (["analytic", "table1", "--set", "novalue"], "--set expects KEY=VALUE"),
        (["analytic", "table1", "--params", "/no/such.csv"], "cannot read catalogue"),
        (
            ["analytic", "table1", "--params", "--set", "controller.ka=5"],
            "the catalogue gives the controller",
        ),
    ],
)
def test_user_errors_exit_2_with_one_line(capsys, argv, message):
    code, out, err = _run(capsys, *argv)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert "Traceback" not in err


def test_console_entry_point_in_a_fresh_process():
    """The module runs as a program; a user error is exit code 2 without a traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "runner.cli", "analytic", "table1", "--set", "vehicle.length=-3"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    assert "vehicle.length must be > 0" in proc.stderr and "Traceback" not in proc.stderr


def test_a_single_run_draws_its_prediction_as_sumo_does(capsys):
    """p < 1: the analytic run anticipates its cut-in exactly when SUMO's run with the same seed does.

    Reference: the plugin's scheduled draw in a real SUMO run (runner.sumo.simulation.run_cutin).
    With the draw resolved the engines agree; before, the analytic engine ignored p.
    """
    from runner.sumo.simulation import run_cutin
    from sumo_scenarios.files import load_scenario

    overrides = ["--set", "sensing.prediction_accuracy=0.5", "--set", "sensing.anticipation=0.6"]
    scenario = load_scenario("aggressive", {"sensing.prediction_accuracy": 0.5, "sensing.anticipation": 0.6})
    seen = set()
    for seed in range(6):
        code, out, _ = _run(capsys, "analytic", "aggressive", *overrides, "--seed", str(seed), "--json")
        data = json.loads(out)
        sumo = run_cutin(scenario, seed=seed)
        assert code == 0 and data["seed"] == seed
        assert data["predicted"] == sumo.anticipated
        assert abs(data["min_gap"] - sumo.outcome.min_gap) < 0.5  # 4.4 m apart when p was ignored
        seen.add(data["predicted"])
    assert seen == {True, False}  # both outcomes of the draw are exercised


def test_single_run_engine_refuses_an_undrawn_prediction():
    from acc_controller.validation import ParameterError
    from analysis.engine.exact import evaluate
    from sumo_scenarios.files import load_scenario

    scenario = load_scenario("aggressive", {"sensing.prediction_accuracy": 0.5, "sensing.anticipation": 0.6})
    with pytest.raises(ParameterError, match="resolve_prediction"):
        evaluate(scenario)


@pytest.mark.parametrize(
    "argv",
    [
        ["analytic", "table1", "--bogus"],
        ["analytic", "table1", "--seed", "x"],
        ["analytic", "table1", "--seed", "-1"],
        ["run", "table1", "--seed", "-1"],
        ["nosuch"],
    ],
)
def test_argument_errors_are_one_line_and_exit_2(capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2
    assert len(err.strip().splitlines()) == 1 and "error:" in err and "--help" in err
