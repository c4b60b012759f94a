"""The session guard: one libsumo simulation per process, clear errors, any thread."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from runner.sumo.session import Session, SessionError, SumoError, import_libsumo
from sumo_scenarios.network import HighwaySpec, highway_network


@pytest.fixture(scope="module")
def net_args():
    return ["-n", str(highway_network(HighwaySpec(length=1000.0))), "--no-step-log", "true"]


def test_a_second_libsumo_start_is_refused_and_the_first_keeps_running(net_args):
    with Session(net_args) as first:
        first.conn.simulationStep()
        with pytest.raises(SessionError, match=r"already running in this process .*silently discard"):
            Session(net_args)
        first.conn.simulationStep()
        assert first.conn.simulation.getTime() == pytest.approx(2.0)
    with Session(net_args) as again:  # after close a new one starts
        again.conn.simulationStep()


def test_a_libsumo_simulation_started_elsewhere_is_not_replaced(net_args):
    libsumo = import_libsumo()
    libsumo.start(["sumo", *net_args])
    try:
        with pytest.raises(SessionError, match=r"started outside cutin-acc"):
            Session(net_args)
    finally:
        libsumo.close()


def test_runs_from_a_non_main_thread(net_args):
    result = {}

    def work():
        with Session(net_args) as s:
            for _ in range(3):
                s.conn.simulationStep()
            result["time"] = s.conn.simulation.getTime()

    thread = threading.Thread(target=work, name="sumo-worker")
    thread.start()
    thread.join(timeout=60)
    assert result == {"time": pytest.approx(3.0)}


def test_bad_inputs_raise_with_sumos_own_message(tmp_path):
    with pytest.raises(SumoError, match=r"SUMO did not start: .*missing.net.xml"):
        Session(["-n", str(tmp_path / "missing.net.xml")])


def test_traci_and_libsumo_sessions_coexist(net_args):
    with Session(net_args) as lib, Session(net_args, backend="traci") as tra:
        lib.conn.simulationStep()
        tra.conn.simulationStep()
        assert tra.conn.simulation.getTime() == lib.conn.simulation.getTime()
        assert not tra.is_libsumo


def test_runs_in_a_fresh_process(net_args):
    code = (
        "from runner.sumo.session import Session\n"
        f"with Session({net_args!r}) as s:\n"
        "    s.conn.simulationStep()\n"
        "    print(s.version())\n"
    )
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout.strip() == "SUMO 1.28.0"  # and nothing else: libsumo's pyarrow print is captured


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"backend": "socket"}, r"backend must be 'libsumo' or 'traci'"),
        ({"gui": True}, r"gui=True needs backend='traci'"),
    ],
)
def test_bad_backends(net_args, kwargs, match):
    with pytest.raises(SessionError, match=match):
        Session(net_args, **kwargs)
