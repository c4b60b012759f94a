"""Batches on real SUMO: packed simulations equal single runs, an interrupted batch resumes
with every key once, SUMO-side failures are rows. (Dask against the local pool on both
engines: tests/runner/test_batch.py.)"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from acc_controller.parameters import ResponseParams, SensingParams
from runner.batches.driver import run_batch
from runner.batches.store import ResultsFolder, read_results
from runner.cli import main
from runner.sumo.packed import run_cutins_packed
from runner.sumo.simulation import run_cutin
from sumo_scenarios.files import load_catalogue, load_scenario
from sumo_scenarios.scenario import Manoeuvre
from sumo_scenarios.sweep import expand_runs, load_sweep

REPO = Path(__file__).resolve().parents[2]


def packs():
    """Groups of cut-ins that share a simulation: varied sets, manoeuvres and initial conditions."""
    base = load_scenario("aggressive")
    catalogue = load_catalogue()
    groups = {
        "delay 0.3, linear": base,
        "no delay": replace(base, sensing=SensingParams(delay=0.0)),
        "anticipation 0.5": replace(base, sensing=SensingParams(delay=0.3, anticipation=0.5)),
        "max-braking -3.5": replace(base, response=ResponseParams("max-braking", -3.5)),
        "gradual lane change": replace(base, cutin=replace(base.cutin, lane_change=1.0)),
    }
    out = {}
    for name, scenario in groups.items():
        members = []
        for i in range(12):
            cutin = Manoeuvre(
                spacing_deviation=-5.0 + 0.4 * (i % 4),
                speed_difference=-5.0 + 0.5 * (i % 3),
                accel=scenario.cutin.accel if i % 2 else ((0.0, -3.0), (1.5, 0.0)),
                lane_change=scenario.cutin.lane_change,
            )
            members.append(replace(scenario, controller=catalogue.params(7 * i), cutin=cutin))
        out[name] = members
    return out


PACKS = packs()


@pytest.mark.parametrize("name", list(PACKS))
def test_packed_simulation_gives_the_single_run_outcomes_exactly(name):
    # Reference: runner.sumo.simulation.run_cutin, one SUMO simulation per cut-in. Packing is adopted
    # only because these agree bit for bit (collision, TTC, minimum gap and its time).
    scenarios = PACKS[name]
    packed = [run.outcome for run in run_cutins_packed(scenarios)]
    single = [run_cutin(s).outcome for s in scenarios]
    assert packed == single
    if name == "delay 0.3, linear":
        assert 0 < sum(o.collision for o in single) < len(single)  # both kinds of outcome are covered


SWEEP = """\
name = "sumo-small"
engines = ["analytic", "sumo"]
[base]
scenario = "aggressive"
[axes]
sensing.delay = [0.0, 0.05, 0.3]
catalogue = { n_sets = 5 }
"""


@pytest.fixture(scope="module")
def sumo_sweep(tmp_path_factory):
    path = tmp_path_factory.mktemp("sumo") / "sweep.toml"
    path.write_text(SWEEP)
    return load_sweep(path)


def test_a_sumo_side_failure_is_a_row_and_the_rest_completes(sumo_sweep, tmp_path):
    # A delay of 0.05 s is below the SUMO step of 0.1 s: the microsimulation refuses it (the
    # analytic engine does not), so those 5 SUMO runs fail and the other 25 runs complete.
    summary = run_batch(sumo_sweep, tmp_path / "out", jobs=2)
    results = summary.results
    failed = results[results["status"] == "failed"]
    assert len(results) == 30 and len(failed) == 5
    assert set(failed["engine"]) == {"sumo"} and set(failed["sensing.delay"]) == {0.05}
    assert failed["error"].str.contains("delay").all()
    ok = results[results["status"] == "ok"]
    assert ok.loc[ok["engine"] == "sumo", "sumo_version"].eq("1.28.0").all()
    manifest = ResultsFolder(summary.out_dir).read_manifest()
    assert manifest["sumo_version"] == "1.28.0"


def test_sumo_trajectories_are_kept(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(
        'engines = "sumo"\nkeep = "trajectories"\n[base]\nscenario = "aggressive"\n'
        "[axes]\nsensing.delay = [0.0, 0.3]\n"
    )
    summary = run_batch(load_sweep(path), tmp_path / "out", jobs=1)
    trajectories = ResultsFolder(summary.out_dir).read_trajectories("sumo")
    # Three vehicles on 61 steps (-1 s to 5 s by 0.1 s) per run.
    assert trajectories.groupby("key").size().tolist() == [183, 183]
    assert set(trajectories["vehicle"]) == {"follower", "leader", "cutin"}


# 640 runs, one simulation each: several seconds on one worker, so that the batch is still
# running when the test stops it (160 runs ended in about 1.5 s, sometimes before the signal).
LONG = """\
name = "interrupt-me"
engines = ["sumo"]
[base]
scenario = "aggressive"
[axes]
sensing.delay = [0.0, 0.1, 0.2, 0.3]
sensing.anticipation = [0.0, 0.5]
catalogue = { n_sets = 80 }
"""


def test_cli_batch_interrupted_then_resumed_has_every_key_once(tmp_path, capsys):
    spec_path = tmp_path / "sweep.toml"
    spec_path.write_text(textwrap.dedent(LONG))
    spec = load_sweep(spec_path)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runner.cli", "batch", str(spec_path), "--out", str(out)]
    # One simulation per run (slow on purpose), so the batch is still running when it is stopped.
    proc = subprocess.Popen(
        [*command, "--jobs", "1", "--no-packing", "--no-progress"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    folder = ResultsFolder(out)
    deadline = time.monotonic() + 120
    while not folder.result_parts() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)  # as a job manager or `kill` does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted; every finished run is saved" in err and "--resume" in err
    (session,) = folder.read_manifest()["sessions"]
    saved = read_results(out)
    # Every run counted as finished before the interrupt is in the results.
    assert session["status"] == "interrupted" and session["ok"] + session["failed"] == len(saved)
    assert 0 < len(saved) < spec.n_runs

    code = main(["batch", str(spec_path), "--out", str(out), "--resume", "--no-progress", "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_skipped"] == len(saved) and summary["n_ok"] + summary["n_skipped"] == spec.n_runs
    results = read_results(out)
    assert results["key"].is_unique and sorted(results["key"]) == sorted(r.key for r in expand_runs(spec))
    # Reference: the same sweep in one uninterrupted (packed) batch.
    straight = run_batch(spec, tmp_path / "straight", jobs=2)
    pd.testing.assert_frame_equal(
        results.drop(columns=["wall_time_s"]), straight.results.drop(columns=["wall_time_s"])
    )
