"""The plugin on a real SUMO highway: exact speeds, one read and one write per vehicle, both backends."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams
from runner.sumo.plugin import DEFAULT_SPEED_MODE, SPEED_MODE, AccPlugin, PluginError
from runner.sumo.session import Session
from sumo_scenarios.network import HighwaySpec, highway_network

N_ACC = 4


@pytest.fixture(scope="module")
def fleet_args(tmp_path_factory):
    """A 2-lane highway: a human leader that brakes, and ACC vehicles departing one per second."""
    folder = tmp_path_factory.mktemp("fleet")
    net = highway_network(HighwaySpec(length=3000.0))
    lines = [
        "<routes>",
        '  <vType id="acc" length="5" minGap="2.5" sigma="0" speedDev="0"/>',
        '  <vType id="human" length="4" minGap="2.5" sigma="0" speedDev="0"/>',
        '  <route id="r" edges="highway"/>',
        '  <vehicle id="lead" type="human" route="r" depart="0" departPos="300" departSpeed="20" '
        'departLane="0"/>',
    ]
    for i in range(N_ACC):
        lines.append(
            f'  <vehicle id="acc{i}" type="acc" route="r" depart="{i}" departPos="0" departSpeed="20" '
            'departLane="0"/>'
        )
    lines.append("</routes>")
    routes = folder / "fleet.rou.xml"
    routes.write_text("\n".join(lines))
    return ["-n", str(net), "-r", str(routes), "--step-length", "0.1", "--no-step-log", "true",
            "--step-method.ballistic", "true", "--no-warnings", "true"]  # fmt: skip


def _drive(conn, plugin, n_steps):
    """Step SUMO and the plugin; return the largest |SUMO speed - commanded speed| seen."""
    worst = 0.0
    commanded: dict[str, float] = {}
    for k in range(n_steps):
        conn.simulationStep()
        for v, s in commanded.items():
            worst = max(worst, abs(conn.vehicle.getSpeed(v) - s))
        if k == 30:
            conn.vehicle.slowDown("lead", 10.0, 3.0)  # the human leader brakes
        speeds = plugin.step()
        commanded = dict(zip(plugin.vehicle_ids, speeds.tolist()))
    return worst, commanded


def test_sumo_realises_every_commanded_speed_exactly(fleet_args):
    with Session(fleet_args) as s:
        plugin = AccPlugin(s, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), vtypes=["acc"])
        worst, commanded = _drive(s.conn, plugin, 120)
        # Reference: SUMO's own getSpeed one step later. Speed mode 32 must make
        # SUMO apply the command unchanged, so they agree to the last bit.
        assert worst == 0.0
        assert sorted(commanded) == [f"acc{i}" for i in range(N_ACC)]  # vType attach picked up departures
        assert all(s.conn.vehicle.getSpeedMode(v) == SPEED_MODE for v in commanded)


def test_spacing_is_front_to_front(fleet_args):
    # Reference: lane positions (fronts) on the one edge; SUMO's getLeader gap
    # (front + minGap to back) is converted by adding minGap and the leader's length.
    with Session(fleet_args) as s:
        conn = s.conn
        for _ in range(25):
            conn.simulationStep()
        plugin = AccPlugin(s, vehicles=["acc0", "acc1"])
        readings, _ = plugin.read()
        pos = {v: conn.vehicle.getLanePosition(v) for v in ("lead", "acc0", "acc1")}
        np.testing.assert_allclose(
            readings.spacing, [pos["lead"] - pos["acc0"], pos["acc0"] - pos["acc1"]], rtol=0, atol=1e-9
        )
        np.testing.assert_allclose(
            readings.target_speed, [conn.vehicle.getSpeed("lead"), conn.vehicle.getSpeed("acc0")], atol=1e-12
        )


class _Counting:
    """Forwards to a real SUMO connection and counts the calls per domain and method."""

    def __init__(self, conn, counts):
        self._conn, self._counts = conn, counts

    def isLibsumo(self):  # noqa: N802 - SUMO's name; makes the plugin use the counted public API
        return False

    def __getattr__(self, name):
        target = getattr(self._conn, name)
        if name in ("vehicle", "simulation", "vehicletype", "lane"):
            return _Counting(target, self._counts)
        if callable(target):

            def call(*args, **kwargs):
                self._counts[name] += 1
                return target(*args, **kwargs)

            return call
        return target


def test_one_read_and_one_write_per_vehicle_and_step(fleet_args):
    # Bound on the work done (SciPy style): per step, for n controlled vehicles,
    # n getLeader and n setSpeed calls, plus one getSpeed for the one uncontrolled
    # leader, plus a constant number of per-step calls (time, arrivals, teleports,
    # departures): no per-vehicle call beyond one read and one write.
    with Session(fleet_args) as s:
        conn = s.conn
        for _ in range(45):
            conn.simulationStep()
        counts = Counter()
        plugin = AccPlugin(_Counting(conn, counts), vtypes=["acc"])
        n = len(plugin.vehicle_ids)
        assert n == N_ACC
        counts.clear()
        steps = 10
        for _ in range(steps):
            conn.simulationStep()
            plugin.step()
        per_step = {k: v / steps for k, v in counts.items()}
        assert per_step.pop("getLeader") == n
        assert per_step.pop("setSpeed") == n
        assert per_step.pop("getSpeed") == 1
        assert sum(per_step.values()) <= 5, per_step


def test_libsumo_and_traci_give_the_same_speeds(fleet_args):
    # Second method: the same run over the socket API must give identical numbers.
    results = []
    for backend in ("libsumo", "traci"):
        with Session(fleet_args, backend=backend) as s:
            plugin = AccPlugin(s, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), vtypes=["acc"])
            results.append(_drive(s.conn, plugin, 60)[1])
    assert results[0].keys() == results[1].keys()
    for v in results[0]:
        assert results[0][v] == pytest.approx(results[1][v], rel=1e-12)


def test_detach_hands_the_vehicle_back_to_sumo(fleet_args):
    with Session(fleet_args) as s:
        for _ in range(15):
            s.conn.simulationStep()
        plugin = AccPlugin(s, vehicles=["acc0"])
        s.conn.simulationStep()
        plugin.step()
        plugin.detach(["acc0"])
        assert plugin.vehicle_ids == ()
        assert s.conn.vehicle.getSpeedMode("acc0") == DEFAULT_SPEED_MODE


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"vehicles": ["ghost"]}, r"unknown vehicle 'ghost': neither in the network nor loaded"),
        ({"vtypes": ["truck"]}, r"unknown vType 'truck': not defined in the simulation"),
        ({"sensor_range": 0.0}, r"sensor_range must be > 0 m"),
        ({"sensing": SensingParams(delay=0.05)}, r"delay must be 0 or at least one step \(0.1 s\)"),
        ({"params": "example"}, r"params must be ControllerParams or a ParameterCatalogue"),
    ],
)
def test_bad_plugin_input(fleet_args, kwargs, match):
    with Session(fleet_args) as s:
        s.conn.simulationStep()
        with pytest.raises(PluginError if "params" in kwargs or "vehicles" in kwargs or "vtypes" in kwargs
                           else ValueError, match=match):  # fmt: skip
            AccPlugin(s, **kwargs)


def test_stepping_twice_without_simulation_step_is_refused(fleet_args):
    with Session(fleet_args) as s:
        s.conn.simulationStep()
        plugin = AccPlugin(s, vehicles=["acc0"])
        plugin.step()
        with pytest.raises(PluginError, match=r"step\(\) called twice at SUMO time"):
            plugin.step()


def test_resync_reads_back_a_speed_changed_behind_the_plugins_back(fleet_args):
    with Session(fleet_args) as s:
        conn = s.conn
        for _ in range(15):
            conn.simulationStep()
        plugin = AccPlugin(s, vehicles=["acc0"])
        conn.vehicle.setSpeed("acc0", 12.5)  # someone else commands the vehicle
        conn.simulationStep()
        plugin.resync()
        assert plugin.speeds[0] == conn.vehicle.getSpeed("acc0") == 12.5
