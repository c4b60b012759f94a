"""``cutin-acc plug``: a user's SUMO configuration driven by the external ACC (real SUMO)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from runner.cli import main
from sumo_scenarios.network import HighwaySpec, highway_network
from tests.runner.cli_helpers import REPO, without_display

LEAD_SPEED = 15.0  # m/s
N_ACC = 4
START_SPACING = 40.0  # m front to front, more than the equilibrium 25.34 m at 15 m/s


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    """A 1-lane 3 km road: a SUMO-driven lead vehicle at 15 m/s, then four vehicles of vType ``acc``."""
    folder = tmp_path_factory.mktemp("plug")
    net = highway_network(HighwaySpec(length=3000.0, lanes=1, speed_limit=33.33))
    vehicles = [
        f'    <vehicle id="lead" type="lead" route="r" depart="0" departPos="{10 + START_SPACING * N_ACC}" '
        f'departSpeed="{LEAD_SPEED}"/>'
    ]
    for i in range(N_ACC):
        pos = 10 + START_SPACING * (N_ACC - 1 - i)
        vehicles.append(
            f'    <vehicle id="acc{i}" type="acc" route="r" depart="0" departPos="{pos}" '
            f'departSpeed="{LEAD_SPEED}"/>'
        )
    routes = folder / "platoon.rou.xml"
    routes.write_text(
        "<routes>\n"
        f'    <vType id="lead" length="5" minGap="2.5" maxSpeed="{LEAD_SPEED}" speedDev="0" sigma="0"/>\n'
        '    <vType id="acc" length="5" minGap="2.5" speedDev="0" sigma="0"/>\n'
        '    <route id="r" edges="highway"/>\n' + "\n".join(vehicles) + "\n</routes>\n"
    )
    cfg = folder / "platoon.sumocfg"
    cfg.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{net}"/><route-files value="{routes}"/></input>\n'
        '  <time><step-length value="0.1"/><end value="80"/></time>\n'
        '  <processing><collision.action value="warn"/></processing>\n'
        "</configuration>\n"
    )
    return cfg


def test_platoon_settles_at_the_constant_time_gap_spacing(config, tmp_path, capsys):
    """Physical outcome: behind a lead at constant speed the first ACC vehicle settles at the
    law's equilibrium spacing s* = l0 + τ·v (closed form: u = 0 with Δv = 0 and a_f = 0)."""
    out = tmp_path / "out"
    code = main(["plug", str(config), "--vtype", "acc", "--out", str(out), "--end", "60", "--json"])
    stdout, _ = capsys.readouterr()
    assert code == 0
    summary = json.loads(stdout)
    assert summary["controlled_vehicles"] == N_ACC and summary["collisions"] == 0
    assert summary["end_time"] == pytest.approx(60.0)
    for name in ("states.parquet", "collisions.csv", "overview.png", "summary.json"):
        assert (out / name).is_file()
    states = pd.read_parquet(out / "states.parquet")
    assert set(states.vehicle) == {f"acc{i}" for i in range(N_ACC)}
    assert len(states) == N_ACC * summary["steps"]
    first = states[states.vehicle == "acc0"].sort_values("time")
    assert (first.target == "lead").all()
    s_star = EXAMPLE_CONTROLLER.standstill + EXAMPLE_CONTROLLER.time_gap * LEAD_SPEED
    # 55 s after a 15 m spacing error decaying with the closed loop's slowest mode: within 5 cm
    assert first.spacing_m.iloc[-1] == pytest.approx(s_star, abs=0.05)
    assert first.speed_mps.iloc[-1] == pytest.approx(LEAD_SPEED, abs=0.01)
    # the followers behind sense the ACC vehicle in front of them
    second = states[states.vehicle == "acc1"]
    assert (second.target == "acc0").all()


def test_record_every_thins_the_states(config, tmp_path, capsys):
    code = main(
        ["plug", str(config), "--vtype", "acc", "--out", str(tmp_path), "--end", "5", "--record-every", "10"]
    )
    capsys.readouterr()
    assert code == 0
    states = pd.read_parquet(tmp_path / "states.parquet")
    times = np.unique(states.time)
    assert len(times) == 5 and np.allclose(np.diff(times), 1.0)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--vtype", "truck"], "unknown vType 'truck'"),
        (["--vehicle", "nobody"], "unknown vehicle 'nobody'"),
        (["--penetration", "1.5"], "--penetration must be a share in [0, 1]"),
        (["--penetration", "-0.1"], "--penetration must be a share in [0, 1]"),
        (["--min-accel", "1"], "min_accel must be"),
        (["--profile", "study", "--min-accel", "-5"], "--min-accel belongs to the network profile"),
        (["--profile", "study", "--no-takeover"], "--no-takeover belongs to the network profile"),
        (["--profile", "study", "--no-pull-out"], "--no-pull-out belongs to the network profile"),
        (["--takeover-decel", "0"], "takeover_decel must be"),
        (["--", "--no-such-sumo-option", "1"], "SUMO did not start"),
        (["--set", "sensing.delay=0.05"], "-- --step-length"),
        (["--vtype", "acc", "--set", "time.step=0.2"], "time.step"),
        (["--vtype", "acc", "--set", "sensing.delay=-1"], "delay"),
        (["--vtype", "acc", "--record-every", "0"], "--record-every must be >= 1"),
        (["--vtype", "acc", "--set", "sensing.prediction_accuracy=0.5"], "no prediction accuracy"),
        (["--vtype", "acc", "--params", "--set", "controller.ks=0.3"], "the catalogue gives"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(config, tmp_path, capsys, argv, message):
    """Reference: the messages the issue asks for; SUMO's own refusal of an option it does not know."""
    code = main(["plug", str(config), "--out", str(tmp_path / "o"), "--end", "1", *argv])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()  # nothing written for a refused run


def test_out_inside_a_file_is_one_line_and_exit_2(config, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    code = main(["plug", str(config), "--vtype", "acc", "--out", str(afile / "sub"), "--end", "1"])
    _, stderr = capsys.readouterr()
    assert code == 2 and f"--out {afile / 'sub'} is inside {afile}, a file" in stderr
    assert stderr.count("\n") == 1 and afile.read_text() == "mine"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display variables are Linux's")
def test_gui_without_a_display_fails_at_once(config, tmp_path):
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "runner.cli",
        "plug",
        str(config),
        "--vtype",
        "acc",
        "--gui",
        "--out",
        str(out),
    ]
    done = subprocess.run(
        command, cwd=REPO, env=without_display(), capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("cutin-acc plug: error: sumo-gui needs a display")
    assert not out.exists()


def test_missing_configuration_is_a_clear_error(tmp_path, capsys):
    code = main(["plug", str(tmp_path / "none.sumocfg"), "--vtype", "acc", "--out", str(tmp_path / "o")])
    _, stderr = capsys.readouterr()
    assert code == 2 and "none.sumocfg" in stderr


def test_stops_at_the_configurations_end_time(config, tmp_path, capsys):
    """No --end: the run ends at the configuration's <end value="80"/>, not when vehicles leave."""
    code = main(
        ["plug", str(config), "--vtype", "acc", "--out", str(tmp_path), "--record-every", "50", "--json"]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    assert summary["end_time"] == pytest.approx(80.0) and summary["steps"] == 800
    # SUMO's steps are part of the loop's wall time, and not all of it (the plugin runs in between)
    assert 0.0 < summary["sumo_step_time_s"] < summary["wall_time_s"]


def _fcd(path):
    """SUMO's FCD output as {(time, vehicle): (pos, speed)}."""
    import xml.etree.ElementTree as ET

    out = {}
    for step in ET.parse(path).getroot().iter("timestep"):
        t = round(float(step.get("time")), 6)
        for v in step.iter("vehicle"):
            out[t, v.get("id")] = (float(v.get("pos")), float(v.get("speed")))
    return out


def test_states_carry_the_time_sumo_gives_that_state(config, tmp_path):
    """Reference: SUMO's own FCD output. The row stamped t holds the speed SUMO reports at t and
    the spacing between the FCD positions at t (FCD's pos is the front's lane position; one edge)."""
    from runner.sumo.plug import run_plugged

    fcd_path = tmp_path / "fcd.xml"
    result = run_plugged(
        config,
        vtypes=["acc"],
        params=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.3),
        response=ResponseParams(),
        end=10.0,
        sumo_args=["--fcd-output", str(fcd_path), "--precision", "6"],
    )
    fcd = _fcd(fcd_path)
    rows = result.states[result.states.vehicle == "acc0"]
    assert len(rows) == 100
    for row in rows.itertuples():
        t = round(row.time, 6)
        pos, speed = fcd[t, "acc0"]
        lead_pos, _ = fcd[t, "lead"]
        # FCD printed with 6 decimals: each value within 5e-7, a difference of two within 1e-6
        assert row.speed_mps == pytest.approx(speed, abs=1e-6)
        assert row.spacing_m == pytest.approx(lead_pos - pos, abs=2e-6)


@pytest.fixture(scope="module")
def crash_config(tmp_path_factory):
    """An ACC vehicle at 20 m/s 15 m behind a vehicle standing at a stop: no law can avoid it."""
    folder = tmp_path_factory.mktemp("crash")
    net = highway_network(HighwaySpec(length=3000.0, lanes=1, speed_limit=33.33))
    routes = folder / "crash.rou.xml"
    routes.write_text(
        "<routes>\n"
        '    <vType id="car" length="5" minGap="2.5" speedDev="0" sigma="0"/>\n'
        '    <vType id="acc" length="5" minGap="2.5" speedDev="0" sigma="0"/>\n'
        '    <route id="r" edges="highway"/>\n'
        '    <vehicle id="standing" type="car" route="r" depart="0" departPos="200" departSpeed="0">\n'
        '        <stop lane="highway_0" endPos="205" duration="1000"/>\n'
        "    </vehicle>\n"
        '    <vehicle id="acc0" type="acc" route="r" depart="0" departPos="185" departSpeed="20" insertionChecks="none"/>\n'
        "</routes>\n"
    )
    cfg = folder / "crash.sumocfg"
    cfg.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{net}"/><route-files value="{routes}"/></input>\n'
        '  <time><step-length value="0.1"/><end value="10"/></time>\n'
        '  <processing><collision.action value="warn"/></processing>\n'
        "</configuration>\n"
    )
    return cfg


def test_a_collision_is_reported_once_at_the_time_sumo_gives_it(crash_config, tmp_path):
    """Reference: SUMO's collision output. With collision.action=warn SUMO reports the overlap in
    every step it lasts; the result lists the pair once, at SUMO's time of its first report."""
    import xml.etree.ElementTree as ET

    from runner.sumo.plug import run_plugged

    out = tmp_path / "collisions.xml"
    result = run_plugged(
        crash_config,
        vehicles=["acc0"],
        params=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.3),
        response=ResponseParams(),
        sumo_args=["--collision-output", str(out)],
    )
    sumo = [
        (float(c.get("time")), c.get("collider"), c.get("victim"))
        for c in ET.parse(out).getroot().iter("collision")
    ]
    assert sumo, "the scenario must collide"
    assert len(result.collisions) == 1
    first = result.collisions.iloc[0]
    assert (first.collider, first.victim) == ("acc0", "standing")
    assert first.time == pytest.approx(min(t for t, _, _ in sumo), abs=1e-9)


def test_end_later_than_the_configurations_end_is_honoured(config, tmp_path, capsys):
    """--end replaces the configuration's end time (80 s), also when it is later."""
    code = main(
        [
            "plug",
            str(config),
            "--vtype",
            "acc",
            "--out",
            str(tmp_path),
            "--end",
            "90",
            "--record-every",
            "100",
            "--json",
        ]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["end_time"] == pytest.approx(90.0)


def test_intent_anticipation_without_adjacent_lanes_changes_nothing(config, tmp_path, capsys):
    """--set sensing.anticipation runs the intent predictor every step; on a one-lane road it has
    no candidate, so the states equal those without anticipation (bit for bit)."""
    runs = {}
    for phi in ("0", "1.0"):
        out = tmp_path / phi
        argv = ["plug", str(config), "--vtype", "acc", "--out", str(out), "--end", "10"]
        code = main([*argv, "--set", f"sensing.anticipation={phi}", "--json"])
        summary = json.loads(capsys.readouterr().out)
        assert code == 0 and summary["sensing"]["anticipation"] == float(phi)
        runs[phi] = pd.read_parquet(out / "states.parquet")
    pd.testing.assert_frame_equal(runs["0"], runs["1.0"])


@pytest.fixture(scope="module")
def cutin_config(tmp_path_factory):
    """Two lanes; a vehicle in the left lane, 30 m ahead of the ACC vehicle, moves into its lane
    (SUMO's strategic lane change, lanechange.duration 3 s: constant lateral speed)."""
    folder = tmp_path_factory.mktemp("cutin")
    net = highway_network(HighwaySpec(length=3000.0, lanes=2, speed_limit=33.33))
    routes = folder / "cutin.rou.xml"
    routes.write_text(
        "<routes>\n"
        '    <vType id="car" length="5" minGap="2.5" speedDev="0" sigma="0" lcStrategic="10"/>\n'
        '    <vType id="acc" length="5" minGap="2.5" speedDev="0" sigma="0" lcStrategic="-1"/>\n'
        '    <route id="r" edges="highway"/>\n'
        '    <vehicle id="acc0" type="acc" route="r" depart="0" departPos="100" departLane="0" departSpeed="20"/>\n'
        '    <vehicle id="cutter" type="car" route="r" depart="0" departPos="130" departLane="1" '
        'departSpeed="20" arrivalLane="0"/>\n'
        "</routes>\n"
    )
    cfg = folder / "cutin.sumocfg"
    cfg.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{net}"/><route-files value="{routes}"/></input>\n'
        '  <time><step-length value="0.1"/><end value="20"/></time>\n'
        '  <processing><lanechange.duration value="3"/><collision.action value="warn"/></processing>\n'
        "</configuration>\n"
    )
    return cfg


def test_intent_anticipation_senses_a_cut_in_phi_earlier(cutin_config, tmp_path, capsys):
    """With a constant lateral speed the predicted crossing time is exact, so the sensor reports the
    cut-in vehicle φ = 1 s before it does without anticipation (to one step, 0.1 s)."""
    first = {}
    for phi in (0.0, 1.0):
        out = tmp_path / str(phi)
        code = main(
            [
                "plug",
                str(cutin_config),
                "--vehicle",
                "acc0",
                "--out",
                str(out),
                "--set",
                f"sensing.anticipation={phi}",
            ]
        )
        capsys.readouterr()
        assert code == 0
        states = pd.read_parquet(out / "states.parquet")
        first[phi] = states[states.target == "cutter"].time.min()
    assert first[0.0] > 1.0  # the lane change is under way after the start, not at it
    assert first[0.0] - first[1.0] == pytest.approx(1.0, abs=0.1 + 1e-9)


def test_baseline_runs_sumo_alone_and_sumos_acc_on_the_same_vehicles(config, tmp_path, capsys):
    """--baseline: the same four vType-acc vehicles driven by SUMO's ACC model, and SUMO alone."""
    out = tmp_path / "out"
    code = main(["plug", str(config), "--vtype", "acc", "--out", str(out), "--end", "20", "--baseline"])
    printed = capsys.readouterr().out
    assert code == 0
    assert all(name in printed for name in ("with ACC", "SUMO's ACC", "SUMO alone"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sumo_acc"]["controlled_vehicles"] == N_ACC == summary["controlled_vehicles"]
    assert summary["sumo_alone"]["controlled_vehicles"] == 0


def test_native_acc_twin_types_use_sumos_acc_model(config, tmp_path):
    """SUMO loads the twins with the controller's time gap and the original's attributes (read back)."""
    import libsumo

    from runner.sumo.native_acc import TWIN_PREFIX, native_acc_inputs
    from runner.sumo.session import Session

    args = ["-c", str(config)]
    extra = native_acc_inputs(config, args, 1.18, tmp_path)
    with Session([*args, *extra]) as session:
        assert session.conn is libsumo
        twin = TWIN_PREFIX + "acc"
        assert libsumo.vehicletype.getTau(twin) == pytest.approx(1.18)
        assert libsumo.vehicletype.getLength(twin) == libsumo.vehicletype.getLength("acc")


@pytest.fixture(scope="module")
def spare_config(tmp_path_factory):
    """A 1-lane road: vType ``car`` drives now, ``late`` departs at 30 s, ``spare`` no vehicle has."""
    folder = tmp_path_factory.mktemp("spare")
    net = highway_network(HighwaySpec(length=1000.0, lanes=1, speed_limit=33.33))
    routes = folder / "spare.rou.xml"
    routes.write_text(
        "<routes>\n"
        '    <vType id="car"/><vType id="late"/><vType id="spare"/>\n'
        '    <vTypeDistribution id="mix"><vType id="m1" probability="1"/></vTypeDistribution>\n'
        '    <route id="r" edges="highway"/>\n'
        '    <vehicle id="c0" type="car" route="r" depart="0"/>\n'
        '    <vehicle id="l0" type="late" route="r" depart="30"/>\n'
        "</routes>\n"
    )
    cfg = folder / "spare.sumocfg"
    cfg.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{net}"/><route-files value="{routes}"/></input>\n'
        '  <time><step-length value="0.1"/><end value="60"/></time>\n'
        "</configuration>\n"
    )
    return cfg


@pytest.mark.parametrize(
    "vtype, message",
    [
        # Known before SUMO starts: the route file defines ``spare`` and no vehicle uses it.
        ("spare", "--vtype spare: no vehicle, flow or trip of"),
        # Known at the run's end only: ``late`` departs after --end.
        ("late", "no vehicle was driven by the ACC: no vType late was in the network before t = 1 s"),
        # A distribution is not a vehicle's vType (SUMO gives each vehicle one of its members).
        ("mix", "--vtype mix is a vTypeDistribution of"),
    ],
)
def test_a_vtype_no_vehicle_has_is_one_line_and_exit_2(spare_config, tmp_path, capsys, vtype, message):
    code = main(["plug", str(spare_config), "--vtype", vtype, "--out", str(tmp_path / "o"), "--end", "1"])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1, stderr
    assert not (tmp_path / "o").exists()


def test_a_used_vtype_passes_the_check(spare_config, tmp_path, capsys):
    """The same configuration with the vType its vehicle has: the run goes on and controls it."""
    code = main(
        ["plug", str(spare_config), "--vtype", "car", "--out", str(tmp_path / "o"), "--end", "1", "--json"]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["controlled_vehicles"] == 1


@pytest.mark.parametrize("argv, pull_out", [([], True), (["--no-pull-out"], False)])
def test_the_pull_out_choice_is_in_the_summary(config, tmp_path, capsys, argv, pull_out):
    """The network profile's settings as run, in summary.json (the default and ``--no-pull-out``)."""
    code = main(
        ["plug", str(config), "--vtype", "acc", "--out", str(tmp_path), "--end", "2", "--json", *argv]
    )
    summary = json.loads(capsys.readouterr().out)
    assert code == 0
    assert summary["profile"] == "network"
    assert summary["network_profile"]["pull_out"] is pull_out
    assert "pull_out" in summary["road_vehicle_steps"]
