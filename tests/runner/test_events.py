"""Cut-in events of real plug runs and ``cutin-acc events``.

Network: SUMO's own shipped ``tools/game/ramp.sumocfg`` (a motorway with on- and
off-ramps; nobody here wrote it), 30 % of the passenger cars on the network ACC,
θ = 0.3 s, step 0.1 s, 200 simulated seconds. References: the plugin's own cut-in
counter (``states.cutins``, counted inside the sensor from SUMO's ``getLeader``), which
every extracted event must have incremented; the run itself repeated with the same seed.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pandas as pd
import pytest

from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from runner.cli import main
from runner.sumo.events import analyse_run
from runner.sumo.plug import run_plugged
from sumo_scenarios.shipped import GAME_DIR

RAMP = GAME_DIR / "ramp.sumocfg"
STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]
END = 200.0


def _run():
    profile = NetworkProfile()
    result = run_plugged(
        RAMP, vclasses=("passenger",), penetration=0.3, seed=1, profile=profile, params=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.3), response=ResponseParams(), end=END, sumo_args=STEP,
    )  # fmt: skip
    summary = {
        "controller": asdict(EXAMPLE_CONTROLLER),
        "sensing": asdict(SensingParams(delay=0.3)),
        "response": asdict(ResponseParams()),
        "network_profile": asdict(profile),
        "seed": 1,
        "end_time": result.end_time - 0.1,
    }
    return result, summary


@pytest.fixture(scope="module")
def run():
    return _run()


@pytest.fixture(scope="module")
def event_analysis(run):
    result, summary = run
    from runner.sumo.events import EventSettings

    return analyse_run(result.states, result.collisions, summary, settings=EventSettings(n_sets=4))


def test_every_event_is_one_the_sensor_counted(run, event_analysis):
    states = run[0].states.sort_values(["vehicle", "time"])
    step = states.groupby("vehicle").cutins.diff()
    counted = set(zip(states.vehicle[step > 0], np.round(states.time[step > 0], 6)))
    ev = event_analysis.events
    assert len(ev) >= 20
    assert set(zip(ev.follower, np.round(ev.time, 6))) <= counted
    # each event: a new vehicle, closer than the previous one, at t0
    for e in ev.itertuples():
        rows = states[
            (states.vehicle == e.follower) & states.time.between(e.time - 0.1 - 1e-6, e.time + 1e-6)
        ]
        before, at = rows.iloc[0], rows.iloc[-1]
        assert before.target == e.previous_vehicle and at.target == e.cutin_vehicle
        assert at.spacing_m < before.spacing_m


def test_the_table_has_the_issues_columns_and_validation(event_analysis):
    for column in ("clean", "observed_min_gap", "replay_min_gap", "predicted_collision_probability",
                   "observed_min_ttc", "time_start", "cutin_spacing_deviation"):  # fmt: skip
        assert column in event_analysis.events.columns
    v = event_analysis.validation
    assert v["counts"]["events"] == len(event_analysis.events)
    assert v["settings"]["catalogue_sets"] == 4
    assert event_analysis.events.predicted.any() and event_analysis.events.replayed.any()
    # an observed min gap is a min over the samples it was sensed: never above the accepted gap
    ev = event_analysis.events
    assert (ev.observed_min_gap <= ev.accepted_gap + 1e-9).all()


def test_the_same_seed_gives_identical_events(run, event_analysis):
    again, summary = _run()
    from runner.sumo.events import EventSettings

    other = analyse_run(again.states, again.collisions, summary, settings=EventSettings(n_sets=4))
    pd.testing.assert_frame_equal(event_analysis.events, other.events)


def test_events_command_writes_its_files(tmp_path, capsys):
    out = tmp_path / "plug"
    code = main(["plug", str(RAMP), "--penetration", "0.3", "--seed", "1", "--end", "120", "--out", str(out),
                 "--", "--step-length", "0.1"])  # fmt: skip
    capsys.readouterr()
    assert code == 0
    assert not (out / "events.parquet").exists()
    ssm = ["--device.ssm.probability", "1", "--device.ssm.measures", "TTC DRAC", "--device.ssm.file",
           str(out / "ssm.xml")]  # fmt: skip
    code = main(["plug", str(RAMP), "--penetration", "0.3", "--seed", "1", "--end", "120", "--out", str(out),
                 "--events", "--", "--step-length", "0.1", *ssm])  # fmt: skip
    capsys.readouterr()
    assert code == 0 and (out / "events.parquet").is_file() and (out / "validation.json").is_file()
    # SUMO's SSM device on the same run: its TTC and DRAC per event, and their scores
    assert {"sumo_ssm_min_ttc", "sumo_ssm_max_drac"} <= set(pd.read_parquet(out / "events.parquet").columns)
    assert "sumo_ssm" in json.loads((out / "validation.json").read_text())
    code = main(["events", str(out), "--n-sets", "2", "--json"])
    stdout, _ = capsys.readouterr()
    assert code == 0
    validation = json.loads(stdout)
    assert validation["counts"]["events"] == len(pd.read_parquet(out / "events.parquet"))
    for name in ("validation.json", "events_min_gap.png", "events_roc.png", "events_inverse_ttc.png",
                 "events_distributions.png"):  # fmt: skip
        assert (out / name).is_file()
    code = main(["events", str(out), str(out), "--n-sets", "2", "--out", str(tmp_path / "pooled")])
    stdout, _ = capsys.readouterr()
    pooled = json.loads((tmp_path / "pooled" / "validation.json").read_text())
    assert code == 0 and pooled["counts"]["events"] == 2 * validation["counts"]["events"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["nowhere"], "is not a plug results folder"),
        (["a", "b"], "give --out FOLDER"),
        (["x", "--n-sets", "-2"], "--n-sets must be >= 0"),
        (["x", "--horizon", "0"], "--horizon must be > 0"),
        (["x", "--max-braking", "-4"], "--max-braking is the braking bound of --assume max-braking"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code = main(["events", *[str(tmp_path / a) if a in ("nowhere", "a", "b", "x") else a for a in argv]])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1


def test_neighbour_records_give_the_cutin_vehicles_state_before_it_is_sensed():
    """Reference: the sensor's own spacing to the cut-in vehicle at t0 (getLeader), against the
    recorder's (getNeighbors) one step earlier: they differ by one Euler step of relative motion."""
    from runner.sumo.events import NeighbourRecorder
    from runner.sumo.plugin import AccPlugin
    from runner.sumo.session import Session

    profile = NetworkProfile()
    recorder = NeighbourRecorder(profile.reference_length)
    sensed = []
    args = ["-c", str(RAMP), "--no-step-log", "true", "--end", "150", *STEP]
    with Session(args) as session:
        conn = session.conn
        plugin = AccPlugin(conn, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), ResponseParams(), vclasses=("passenger",),
                           penetration=0.3, seed=1, profile=profile, assign_sets="seeded")  # fmt: skip
        while conn.simulation.getTime() < 150.0 - 1e-9:
            conn.simulationStep()
            plugin.step()
            t = round(plugin.readings_time, 6)
            recorder.record(conn.vehicle, plugin.vehicle_ids, t)
            speeds, _ = plugin.controller.last_state()
            for v, target, s, vc, vf in zip(
                plugin.vehicle_ids, plugin.sensed_ids(), plugin.readings.spacing,
                plugin.readings.target_speed, speeds,
            ):  # fmt: skip
                sensed.append((t, v, target, s, vc, vf))
    table = recorder.table()
    states = pd.DataFrame(sensed, columns=["time", "vehicle", "target", "spacing", "target_speed", "speed"])
    states = states.sort_values(["vehicle", "time"])
    change = (states.vehicle == states.vehicle.shift()) & (states.target != states.target.shift())
    change &= (states.target != "") & (states.spacing < states.spacing.shift())
    checked = 0
    for row in states[change].itertuples():
        before = table[(table.vehicle == row.vehicle) & (table.other == row.target)
                       & np.isclose(table.time, row.time - 0.1)]  # fmt: skip
        if len(before):
            # one step of relative motion at most 40 m/s, plus the lateral change of reference
            # Euler: s(t0) = s(t0 - h) + h·(v_c - v_f), both speeds of t0 (the sensor's v_c: a
            # cut-in vehicle braking at up to 9 m/s² in a take-over changes v_c by 0.9 m/s a step)
            expected = row.spacing - 0.1 * (row.target_speed - row.speed)
            assert before.spacing_m.iloc[0] == pytest.approx(expected, abs=0.05)
            checked += 1
    assert checked >= 5
