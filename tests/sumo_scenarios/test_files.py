"""Scenario files, --set overrides and catalogues: valid input loads, bad input names itself."""

from __future__ import annotations

import pytest

from acc_controller.catalogue import stable_without_delay
from sumo_scenarios.files import (
    ScenarioError,
    example_names,
    load_catalogue,
    load_scenario,
    parse_catalogue_csv,
    parse_overrides,
    scenario_from_dict,
    scenario_to_dict,
)

HEADER = "ks,kv,ka,lag,time_gap,standstill\n"
ROW = "0.26,0.71,-1.31,0.37,1.18,7.64\n"


def test_examples_ship_with_the_package():
    assert {"table1", "aggressive"} <= set(example_names())


def test_aggressive_example_has_the_study_values(aggressive):
    assert aggressive.cutin.spacing_deviation == -5.0
    assert aggressive.cutin.speed_difference == -5.0
    assert aggressive.leader.spacing_deviation == 5.0
    assert aggressive.leader.speed_difference == 5.0


def test_round_trip_through_dict(table1):
    assert scenario_from_dict(scenario_to_dict(table1)) == table1


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        ("sensing.delay=0.3", 0.3),
        ("response.mode=max-braking", "max-braking"),
        ("cutin.accel=[[0.0,-2.0]]", [[0.0, -2.0]]),
        ("cutin.lane_change=instant", "instant"),
    ],
)
def test_overrides_parse_as_toml_or_string(item, expected):
    assert list(parse_overrides([item]).values()) == [expected]


def test_override_is_applied():
    s = load_scenario("table1", parse_overrides(["sensing.delay=0.2", "response.max_braking=-3.5"]))
    assert s.sensing.delay == 0.2
    assert s.response.max_braking == -3.5


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"sensing.dealy": 0.3}, r"unknown key 'sensing\.dealy'"),
        ({"sensing.delay": -0.1}, r"sensing\.delay must be >= 0 s, got -0\.1"),
        ({"sensing.delay": "fast"}, r"sensing\.delay must be a number, got 'fast'"),
        ({"sensing.delay": float("nan")}, r"sensing\.delay must be finite"),
        ({"time.step": 0.0}, r"time\.step must be > 0 s, got 0\.0"),
        ({"time.end": -2.0}, r"time\.end must be > start"),
        ({"time.start": 0.0}, r"time\.start must be < 0 and end > 0 \(the cut-in happens at t = 0\)"),
        ({"time.end": 1e6}, r"time\.end - start must be <= 300 s"),
        ({"time.step": 1e-6}, r"time\.step 1e-06 s gives 6e\+06 steps"),
        ({"cutin.spacing_deviation": -40.0}, r"cutin\.spacing_deviation -40\.0 m gives a gap of -11\.7\d* m"),
        ({"controller.lag": 0.0}, r"controller\.lag must be > 0 s, got 0\.0"),
        ({"controller.lag": True}, r"controller\.lag must be a number"),
        ({"sensing.prediction_accuracy": 1.5}, r"prediction_accuracy must be in \[0\.0, 1\.0\]"),
        ({"response.mode": "panic"}, r"response\.mode must be one of 'linear', 'max-braking'"),
        ({"response.max_braking": 2.0}, r"response\.max_braking must be < 0"),
        ({"cutin.accel": [[0.0]]}, r"cutin\.accel\[0\] must be a pair"),
        ({"cutin.accel": [[1.0, -2.0], [0.5, 1.0]]}, r"cutin\.accel times must increase"),
        ({"cutin.accel": "brake"}, r"cutin\.accel must be a list"),
        ({"cutin.accel": [[0.0, "x"]]}, r"cutin\.accel\[0\]\[1\] \(a\) must be a number"),
        ({"cutin.lane_change": "slow"}, r"cutin\.lane_change must be 'instant' or a duration"),
        ({"cutin.lane_change": 30.0}, r"cutin\.lane_change of 30\.0 s does not fit the horizon"),
        ({"follower.speed": -1.0}, r"follower\.speed must be > 0"),
        ({"cutin.speed_difference": -25.0}, r"cutin\.speed_difference gives a negative"),
        ({"vehicle.length": 0.0}, r"vehicle\.length must be > 0 m"),
    ],
)
def test_bad_values_name_the_key(overrides, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario("table1", overrides)


def test_unknown_section_in_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[sensor]\ndelay = 0.3\n")
    with pytest.raises(ScenarioError, match=r"bad\.toml: unknown key 'sensor'"):
        load_scenario(path)


def test_malformed_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[time\nstart = -1\n")
    with pytest.raises(ScenarioError, match=r"broken\.toml: not valid TOML"):
        load_scenario(path)


def test_missing_scenario_names_examples():
    with pytest.raises(ScenarioError, match=r"neither a file nor a shipped example"):
        load_scenario("no-such-scenario")


def test_default_catalogue_is_stable_without_delay():
    catalogue = load_catalogue()
    assert len(catalogue) == 334
    assert stable_without_delay(catalogue).all()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", r"catalogue is empty"),
        (HEADER, r"header but no parameter sets"),
        ("ks,kv\n0.1,0.2\n", r"catalogue header must be"),
        (HEADER + "0.26,0.71,-1.31,0.37,1.18\n", r"line 2: expected 6 values, got 5"),
        (HEADER + "0.26,0.71,-1.31,nan,1.18,7.64\n", r"line 2: lag must be finite"),
        (HEADER + "0.26,0.71,-1.31,abc,1.18,7.64\n", r"line 2: lag must be a number, got 'abc'"),
        (HEADER + "0.26,0.71,-1.31,0.0,1.18,7.64\n", r"lag must be > 0"),
    ],
)
def test_bad_catalogue(text, message):
    with pytest.raises(ScenarioError, match=message):
        parse_catalogue_csv(text)


def test_catalogue_file_error_names_the_file(tmp_path):
    path = tmp_path / "sets.csv"
    path.write_text(HEADER)
    with pytest.raises(ScenarioError, match=r"sets\.csv: catalogue has a header but no"):
        load_catalogue(path)


def test_catalogue_parses(tmp_path):
    catalogue = parse_catalogue_csv(HEADER + ROW + ROW)
    assert len(catalogue) == 2
    assert catalogue.params(1).ka == -1.31
