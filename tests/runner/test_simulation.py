"""run_cutin: one cut-in in real SUMO with the external ACC on the follower."""

from __future__ import annotations

import subprocess
import sys
import threading
from dataclasses import replace

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from acc_controller.parameters import ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from runner.sumo.session import Session, SessionError
from runner.sumo.simulation import TRAJECTORY_COLUMNS, run_cutin
from sumo_scenarios.files import ScenarioError, load_scenario, parse_overrides
from sumo_scenarios.network import HighwaySpec, highway_network
from sumo_scenarios.scenario import Manoeuvre


def _with(scenario, **sensing):
    return replace(scenario, sensing=replace(scenario.sensing, **sensing))


def test_result_has_the_documented_shape(table1):
    run = run_cutin(table1)
    assert run.outcome.engine == "sumo"
    assert run.sumo_version == "1.28.0"
    assert tuple(run.trajectories.columns) == TRAJECTORY_COLUMNS
    n = len(table1.time.times())
    assert len(run.trajectories) == 3 * n
    assert set(run.trajectories.vehicle) == {"follower", "leader", "cutin"}
    assert not run.outcome.collision and run.outcome.ttc is None
    assert 0.0 <= run.outcome.t_min_gap <= table1.time.end
    # The minimum gap is the minimum of the recorded gap over t >= 0.
    gap = run.gap()
    assert run.outcome.min_gap == pytest.approx(gap[gap.index >= -1e-9].min(), abs=1e-12)


def test_a_collision_is_reported_by_sumo_and_by_the_runner_at_the_same_step(table1):
    # A cut-in 8 m ahead at t = 0 (gap 5 m after l' = 3 m), 8 m/s slower and
    # braking at -4 m/s²: the follower (θ = 0.3 s) cannot avoid it.
    sc = replace(table1, cutin=Manoeuvre(-23.24 + 8.0, -8.0, ((0.0, -4.0),), "instant"))
    run = run_cutin(sc)
    gap = run.gap()
    first_overlap = gap.index[(gap.values < 0) & (gap.index >= -1e-9)][0]  # the runner's own gap
    assert run.outcome.collision
    assert run.collision_time == pytest.approx(first_overlap, abs=1e-9)  # SUMO's collision step
    kinds = {(c.collider, c.victim) for c in run.collisions}
    assert ("follower", "cutin") in kinds
    # TTC: the zero crossing of the gap inside that step (linear interpolation).
    step = sc.time.step
    assert first_overlap - step < run.outcome.ttc <= first_overlap
    i = gap.index.get_loc(first_overlap)
    g0, g1 = gap.iloc[i - 1], gap.iloc[i]
    assert run.outcome.ttc == pytest.approx(first_overlap - step + step * g0 / (g0 - g1), abs=1e-12)


def test_anticipation_enlarges_the_minimum_gap_in_the_aggressive_case(aggressive):
    # Acceptance (issue 4): Δs_c = Δv_c = -5, Δs_l = Δv_l = 5, θ = 0.3 s.
    without = run_cutin(_with(aggressive, delay=0.3, anticipation=0.0)).outcome
    with_phi = run_cutin(_with(aggressive, delay=0.3, anticipation=0.6)).outcome
    assert with_phi.min_gap > without.min_gap


def test_missed_predictions_behave_like_no_anticipation(aggressive):
    base = run_cutin(_with(aggressive, anticipation=0.0))
    missed = run_cutin(_with(aggressive, anticipation=0.6, prediction_accuracy=0.0))
    assert not missed.anticipated and missed.switch_time == 0.0
    assert missed.outcome.min_gap == base.outcome.min_gap
    # With 0 < p < 1 the seed decides, reproducibly.
    sc = _with(aggressive, anticipation=0.6, prediction_accuracy=0.5)
    draws = [run_cutin(sc, seed=s).anticipated for s in range(8)]
    assert draws == [run_cutin(sc, seed=s).anticipated for s in range(8)]
    assert True in draws and False in draws


@pytest.mark.parametrize(("phi", "expected_switch"), [(0.3, -0.3), (0.6, -0.4), (0.0, 0.0)])
def test_the_intent_predictor_foresees_a_gradual_lane_change_from_its_first_lateral_motion(
    table1, phi, expected_switch
):
    # A 1 s lateral manoeuvre centred on t = 0 moves from t = -0.5 s; the first
    # step with lateral speed is -0.4 s. So φ = 0.3 s switches at -0.3 s and
    # φ = 0.6 s at -0.4 s, the earliest the motion is visible (to within a step).
    sc = _with(replace(table1, cutin=Manoeuvre(-2.5, -2.5, table1.cutin.accel, 1.0)), anticipation=phi)
    run = run_cutin(sc, predictor="intent")
    assert run.switch_time == pytest.approx(expected_switch, abs=1e-9)


def test_the_intent_predictor_cannot_foresee_an_instant_lane_change(aggressive):
    intent = run_cutin(_with(aggressive, anticipation=0.6), predictor="intent")
    plain = run_cutin(_with(aggressive, anticipation=0.0))
    assert intent.switch_time == 0.0 and not intent.anticipated
    assert intent.outcome.min_gap == plain.outcome.min_gap


def test_max_braking_response_runs_to_a_stop(table1):
    sc = replace(table1, response=ResponseParams("max-braking", -5.0), sensing=SensingParams(delay=0.3))
    run = run_cutin(sc)
    f = run.trajectories[run.trajectories.vehicle == "follower"]
    assert f.speed.min() >= 0.0
    assert f.speed.iloc[-1] == 0.0  # 20 m/s at -5 m/s² stops within the 5 s horizon


def test_traci_gives_the_same_result_as_libsumo(aggressive):
    # Second method: the same run through the socket API (SUMO as a subprocess).
    lib = run_cutin(aggressive)
    tra = run_cutin(aggressive, backend="traci")
    assert tra.outcome == lib.outcome
    pd.testing.assert_frame_equal(tra.trajectories, lib.trajectories)


def test_runs_from_a_non_main_thread(table1):
    out = {}
    thread = threading.Thread(target=lambda: out.setdefault("run", run_cutin(table1)))
    thread.start()
    thread.join(timeout=60)
    assert out["run"].outcome == run_cutin(table1).outcome


def test_runs_in_a_fresh_process():
    code = (
        "from sumo_scenarios.files import load_scenario\n"
        "from runner.sumo.simulation import run_cutin\n"
        "print(run_cutin(load_scenario('table1')).outcome.min_gap)\n"
    )
    cmd = [sys.executable, "-c", code]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    assert float(out.stdout) > 0.0


def test_a_running_libsumo_simulation_is_not_replaced(table1):
    with Session(["-n", str(highway_network(HighwaySpec(length=1000.0)))]):
        with pytest.raises(SessionError, match=r"already running in this process"):
            run_cutin(table1)


def test_sumo_outputs_and_parquet_work_next_to_pyarrow(tmp_path):
    # libsumo 1.28 is built against libarrow 23, pyarrow here may be newer: SUMO
    # writes Parquet FCD with its own libarrow, pyarrow reads it and writes
    # Parquet in the same process.
    closer = parse_overrides(["cutin.spacing_deviation=-15.0", "cutin.speed_difference=-6.0"])
    sc = load_scenario("table1", closer)
    run = run_cutin(sc, out_dir=tmp_path, fcd=True, ssm=True)
    fcd = pq.read_table(run.files["fcd"]).to_pandas()
    assert {"follower", "leader", "cutin"} <= set(fcd["vehicle_id"])
    follower = run.trajectories[run.trajectories.vehicle == "follower"]
    fcd_speed = fcd[fcd.vehicle_id == "follower"].sort_values("timestep_time").vehicle_speed.to_numpy()
    np.testing.assert_allclose(fcd_speed, follower.speed.to_numpy(), atol=1e-9)  # same run, two outputs
    run.trajectories.to_parquet(tmp_path / "t.parquet")
    assert pd.read_parquet(tmp_path / "t.parquet").equals(run.trajectories)
    assert {"minTTC", "maxDRAC"} <= set(run.ssm.measure)
    assert (run.ssm.foe == "cutin").any()
    assert run.files["config"].exists() and run.files["network"].parent == tmp_path / "sumo"


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        (["time.step=0"], ScenarioError, r"step must be > 0"),
        (["time.step=-0.1"], ScenarioError, r"step must be > 0"),
        (["cutin.lane_change=3.0"], ScenarioError, r"lane_change of 3.0 s does not fit the horizon"),
        (
            ["time.step=0.01", "sensing.delay=0.005"],
            ParameterError,
            r"sensing.delay must be 0 or at least one step",
        ),
        (["time.step=0.3"], ParameterError, r"time.start \(-1.0 s\) must be a whole number of steps"),
    ],
)
def test_bad_input_is_a_clear_error_before_sumo_starts(overrides, error, match):
    with pytest.raises(error, match=match):
        run_cutin(load_scenario("table1", parse_overrides(overrides)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"predictor": "oracle"}, r"predictor must be one of scheduled, intent"),
        ({"seed": 1.5}, r"seed must be"),
        ({"seed": -1}, r"seed must be an integer >= 0, got -1"),
        ({"backend": "socket"}, r"backend must be 'libsumo' or 'traci'"),
    ],
)
def test_bad_options(table1, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        run_cutin(table1, **kwargs)


def test_not_a_scenario():
    with pytest.raises(ParameterError, match=r"scenario must be a Scenario, got dict"):
        run_cutin({"name": "x"})


def test_sumo_realises_the_followers_commanded_speed_at_every_step(aggressive, tmp_path):
    # The cut-in scenario driven step by step as run_cutin does; reference: SUMO's
    # getSpeed of the follower after each step, which must equal the plugin's
    # command to the bit (speed mode 32).
    from runner.sumo.manoeuvres import ScriptedManoeuvres
    from runner.sumo.plugin import AccPlugin
    from sumo_scenarios.sumo_inputs import write_sumo_inputs

    inputs = write_sumo_inputs(aggressive, tmp_path)
    with Session(inputs.sumo_args()) as s:
        conn = s.conn
        conn.simulationStep()
        conn.vehicle.setLaneChangeMode("follower", 0)
        manoeuvres = ScriptedManoeuvres(conn, aggressive, inputs.layout)
        plugin = AccPlugin(conn, aggressive.controller, aggressive.sensing, vehicles=["follower"])
        plugin.schedule_cutin("follower", "cutin", -inputs.layout.start)
        differences = []
        for k in range(inputs.layout.n_steps):
            (commanded,) = plugin.step()
            manoeuvres.command(k)
            conn.simulationStep()
            differences.append(conn.vehicle.getSpeed("follower") - commanded)
    assert max(map(abs, differences)) == 0.0
