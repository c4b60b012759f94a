"""SUMO inputs of a scenario: the three vehicles start exactly at the scenario's states."""

from __future__ import annotations

from dataclasses import replace

import pytest

from acc_controller.validation import ParameterError
from runner.sumo.session import Session
from sumo_scenarios.scenario import Manoeuvre, TimeGrid
from sumo_scenarios.sumo_inputs import CUTIN_LANE, FOLLOWER_LANE, scenario_layout, write_sumo_inputs


def test_layout_places_the_vehicles_at_the_scenario_spacings(aggressive):
    layout = scenario_layout(aggressive)
    x0 = layout.follower_position
    # Reference: Scenario.initial_spacing (front-to-front, docs/design.md §2.1).
    assert layout.positions["leader"] - x0 == pytest.approx(aggressive.initial_spacing("leader"), abs=1e-12)
    assert layout.positions["cutin"] - x0 == pytest.approx(aggressive.initial_spacing("cutin"), abs=1e-12)
    assert layout.speeds == {"follower": 20.0, "leader": 25.0, "cutin": 15.0}
    assert layout.lanes == {"follower": FOLLOWER_LANE, "leader": FOLLOWER_LANE, "cutin": CUTIN_LANE}
    assert layout.times[layout.cutin_index] == pytest.approx(0.0, abs=1e-12)


def test_sumo_inserts_the_three_vehicles_exactly_at_their_start_states(aggressive, tmp_path):
    inputs = write_sumo_inputs(aggressive, tmp_path)
    layout = inputs.layout
    with Session(inputs.sumo_args()) as session:
        conn = session.conn
        conn.simulationStep()
        for role in ("follower", "leader", "cutin"):
            # Reference: the layout (the scenario's states); SUMO must not move or slow
            # anyone at insertion, so equality is exact.
            assert conn.vehicle.getLanePosition(role) == layout.positions[role]
            assert conn.vehicle.getSpeed(role) == layout.speeds[role]
            assert conn.vehicle.getLaneIndex(role) == layout.lanes[role]
            assert conn.vehicle.getLength(role) == aggressive.vehicle.length
        # SUMO's gap to the leader is the study's gap: spacing minus l' (minGap = 0).
        leader, gap = conn.vehicle.getLeader("follower", 500.0)
        assert leader == "leader"
        expected = aggressive.initial_spacing("leader") - aggressive.vehicle.length
        assert gap == pytest.approx(expected, abs=1e-9)


def test_files_are_a_runnable_record(table1, tmp_path):
    inputs = write_sumo_inputs(table1, tmp_path, fcd=True, ssm=True, collisions=True, copy_network=True)
    text = inputs.config.read_text()
    for option in ("step-method.ballistic", "collision.mingap-factor", "fcd-output", "device.ssm.file"):
        assert option in text
    assert inputs.network.parent == tmp_path
    assert 'insertionChecks="none"' in inputs.routes.read_text()
    assert 'minGap="0"' in inputs.routes.read_text()


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (
            {"time": TimeGrid(-1.0, 5.0, 0.3)},
            r"time.start \(-1.0 s\) must be a whole number of steps \(0.3 s\)",
        ),
        (
            {"time": TimeGrid(-1.0, 5.0, 0.1), "cutin": Manoeuvre(-2.5, -2.5, (), 0.25)},
            r"cutin.lane_change duration/2 \(0.125 s\) must be a whole number of steps",
        ),
        ({"follower_speed": 150.0}, r"follower speed 150.0 m/s exceeds the supported 100.0 m/s"),
    ],
)
def test_scenarios_sumo_cannot_represent_are_refused(table1, change, match):
    with pytest.raises(ParameterError, match=match):
        scenario_layout(replace(table1, **change))
