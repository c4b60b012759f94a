"""The plugin counts an unscheduled cut-in from SUMO's own leader search, once, at the right step."""

from __future__ import annotations

import numpy as np
import pytest

from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams
from runner.sumo.plugin import AccPlugin
from runner.sumo.session import Session
from sumo_scenarios.network import HighwaySpec, highway_network

LANE_CHANGE_STEP = 40
N_STEPS = 80


@pytest.fixture(scope="module")
def cutin_args(tmp_path_factory):
    """A leader and an ACC vehicle in lane 0; a human vehicle in lane 1 between them."""
    folder = tmp_path_factory.mktemp("cutin-count")
    net = highway_network(HighwaySpec(length=3000.0))
    routes = folder / "cutin.rou.xml"
    routes.write_text(
        "\n".join(
            [
                "<routes>",
                '  <vType id="car" length="5" minGap="2.5" sigma="0" speedDev="0"/>',
                '  <route id="r" edges="highway"/>',
                '  <vehicle id="lead" type="car" route="r" depart="0" departPos="200" departSpeed="20" '
                'departLane="0" insertionChecks="none"/>',
                '  <vehicle id="cutter" type="car" route="r" depart="0" departPos="60" departSpeed="20" '
                'departLane="1" insertionChecks="none"/>',
                '  <vehicle id="acc" type="car" route="r" depart="0" departPos="10" departSpeed="20" '
                'departLane="0" insertionChecks="none"/>',
                "</routes>",
            ]
        )
    )
    return ["-n", str(net), "-r", str(routes), "--step-length", "0.1", "--no-step-log", "true",
            "--step-method.ballistic", "true", "--no-warnings", "true"]  # fmt: skip


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_unscheduled_cutin_is_counted_once_when_sumos_leader_changes(cutin_args, backend):
    # Reference: SUMO's getLeader for the ACC vehicle, queried independently every
    # step, and the definition of a cut-in (the sensed vehicle changes to a closer
    # one): the count must rise from 0 to 1 exactly at the step SUMO's leader
    # becomes "cutter", and stay there through the many steady steps around it.
    with Session(cutin_args, backend=backend) as s:
        conn = s.conn
        conn.simulationStep()
        for v in ("lead", "cutter", "acc"):
            conn.vehicle.setLaneChangeMode(v, 0)
        for v in ("lead", "cutter"):
            conn.vehicle.setSpeed(v, 20.0)  # steady: all three keep 20 m/s until the cut-in
        plugin = AccPlugin(
            s, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), vehicles=["acc"], desired_speed=20.0
        )
        counts, leaders = [], []
        for k in range(N_STEPS):
            if k == LANE_CHANGE_STEP:
                conn.vehicle.changeLane("cutter", 0, 100.0)
            conn.simulationStep()
            leader = conn.vehicle.getLeader("acc", plugin.sensor_range)
            leaders.append(leader[0] if leader else "")
            readings, _ = plugin.read()
            counts.append(int(readings.cutins[0]))
            assert plugin.sensed() == {"acc": leaders[-1]}
            conn.vehicle.setSpeed("acc", float(plugin.controller.step(readings)[0]))
        switch = leaders.index("cutter")
        assert set(leaders[:switch]) == {"lead"} and set(leaders[switch:]) == {"cutter"}
        assert LANE_CHANGE_STEP <= switch < N_STEPS - 10
        assert counts == [0] * switch + [1] * (N_STEPS - switch)


def test_shared_target_codes_are_read_only(cutin_args):
    # The plugin hands the same cached target-code array to every step whose
    # leaders did not change; a caller writing into it must not corrupt later steps.
    with Session(cutin_args) as s:
        conn = s.conn
        conn.simulationStep()
        plugin = AccPlugin(s, vehicles=["acc"])
        conn.simulationStep()
        plugin.step()
        conn.simulationStep()
        readings, _ = plugin.read()
        with pytest.raises(ValueError, match="read-only"):
            readings.target[0] = 99
        assert np.array_equal(readings.target, [plugin.target_code("lead")])
