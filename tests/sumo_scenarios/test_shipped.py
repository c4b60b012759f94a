"""The configuration written around the wheel's own highway/ files."""

from __future__ import annotations

import pytest

from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from runner.sumo.plug import run_plugged
from sumo_scenarios.shipped import shipped_highway_config


def test_the_highway_configuration_runs_the_shipped_files_until_its_end(tmp_path):
    config = shipped_highway_config(tmp_path, end=20.0)
    result = run_plugged(
        config,
        params=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.0),
        response=ResponseParams(),
        driver="sumo",
        sumo_args=["--step-length", "0.1"],
    )
    # The run stops at the configuration's end, not at the routes' (90,000 s).
    assert result.end_time == pytest.approx(20.0)
    # Reference: the shipped routes' flows. The motorway's 7,500 vehicles/h depart every 0.48 s,
    # 42 of them in [0, 20) s; the ramp's depart with probability 0.167 per second, 3.3 expected
    # in 20 s (10 or more: Poisson probability below 0.002).
    assert 42 <= result.traffic["departed"] <= 51


@pytest.mark.parametrize("end", [0.0, -5.0, float("nan"), float("inf"), "300"])
def test_a_nonpositive_end_is_refused(tmp_path, end):
    with pytest.raises(ParameterError, match="end must be a finite time > 0 s"):
        shipped_highway_config(tmp_path, end=end)
    assert not (tmp_path / "highway.sumocfg").exists()
