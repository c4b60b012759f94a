"""Batch execution: local pool and Dask LocalCluster, failures, kills, resume, determinism.

The real analytic engine runs where a test is about results; the toy run
functions of ``batch_helpers`` (real, trivial, importable by the workers)
stand in where a test is about the machinery (timing of a kill, injected
failures).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from functools import partial
from pathlib import Path

import pandas as pd
import pytest

from runner.batches.driver import BatchError, run_batch
from runner.batches.store import ResultsFolder, read_results
from runner.batches.tasks import RunRequest, run_each
from sumo_scenarios.sweep import expand_runs, load_sweep, spec_fingerprint
from tests.runner.batch_helpers import FAILING_DELAY, dying_run, failing_run, slow_run, toy_run

REPO = Path(__file__).resolve().parents[2]
#: Columns that legitimately differ between two executions of the same runs.
TIMING = ["wall_time_s"]

SMALL = """\
name = "small"
engines = ["analytic", "sumo"]
[base]
scenario = "aggressive"
[base.set]
sensing.anticipation = 0.5
sensing.prediction_accuracy = 0.7
[axes]
sensing.delay = [0.0, 0.3]
catalogue = { n_sets = 4 }
seeds = [0, 1]
"""

TOY = """\
name = "toy"
[base]
scenario = "table1"
[axes]
sensing.delay = {{ start = 0.0, stop = 0.3, step = 0.1 }}
sensing.anticipation = [0.0, 0.5]
catalogue = {{ n_sets = {n_sets} }}
"""


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


def without_timing(frame: pd.DataFrame) -> pd.DataFrame:
    return frame.drop(columns=TIMING).reset_index(drop=True)


@pytest.fixture(scope="module")
def cluster():
    """A Dask LocalCluster of two single-threaded worker processes."""
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as local:
        yield local


@pytest.fixture(scope="module")
def small_local(tmp_path_factory):
    """The small sweep on both engines on a local pool of two processes."""
    tmp = tmp_path_factory.mktemp("small")
    spec = load_sweep(write(tmp, SMALL))
    return spec, run_batch(spec, tmp / "local", jobs=2)


def test_every_run_has_one_row_with_the_contract_columns(small_local):
    spec, summary = small_local
    results = summary.results
    assert summary.n_ok == spec.n_runs == 32 and summary.n_failed == 0
    assert sorted(results["key"]) == sorted(r.key for r in expand_runs(spec))
    for column in (
        "key",
        "sensing.delay",
        "param_set",
        "seed",
        "predicted",
        "collision",
        "ttc",
        "min_gap",
        "t_min_gap",
        "engine",
        "status",
        "error",
        "software_version",
    ):
        assert column in results.columns
    assert set(results["status"]) == {"ok"} and set(results["engine"]) == {"analytic", "sumo"}


def test_rows_match_the_engines_called_directly(small_local):
    # Reference: analysis.engine.exact.evaluate and runner.sumo.simulation.run_cutin on each resolved
    # scenario, in this process (the batch vectorizes the one and packs the other).
    from analysis.engine.exact import evaluate
    from runner.sumo.simulation import run_cutin
    from sumo_scenarios.files import scenario_from_dict

    spec, summary = small_local
    rows = summary.results.set_index("key")
    engines = {"analytic": evaluate, "sumo": lambda s: run_cutin(s).outcome}
    for run in expand_runs(spec):
        outcome = engines[run.engine](scenario_from_dict(run.scenario_dict(spec.base))).to_json()
        row = rows.loc[run.key]
        assert bool(row["collision"]) == outcome["collision"]
        assert row["min_gap"] == outcome["min_gap"]  # same code, same inputs: bit-identical
        assert (pd.isna(row["ttc"]) and outcome["ttc"] is None) or row["ttc"] == outcome["ttc"]


def test_dask_local_cluster_gives_the_local_pool_results(small_local, cluster, tmp_path):
    spec, local = small_local
    dask = run_batch(spec, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert dask.backend["backend"] == "dask"
    pd.testing.assert_frame_equal(without_timing(dask.results), without_timing(local.results))


def test_same_spec_and_seeds_give_identical_results(small_local, tmp_path):
    spec, first = small_local
    again = run_batch(load_sweep(spec.path), tmp_path / "again", jobs=1)
    pd.testing.assert_frame_equal(without_timing(again.results), without_timing(first.results))
    # The seeds matter: with prediction accuracy 0.7 both outcomes of the draw occur here.
    assert set(first.results["predicted"]) == {True, False}


def test_injected_failures_are_recorded_and_the_rest_completes(tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=3)))
    summary = run_batch(spec, tmp_path / "out", jobs=2, tasks={"analytic": partial(run_each, failing_run)})
    results = summary.results
    failed = results[results["status"] == "failed"]
    assert len(results) == spec.n_runs == 24 and summary.n_failed == len(failed) == 6
    assert set(failed["sensing.delay"]) == {FAILING_DELAY}
    assert failed["error"].str.startswith("RuntimeError: injected failure for delay 0.2").all()
    assert failed[["collision", "ttc", "min_gap"]].isna().all().all()
    ok = results[results["status"] == "ok"]
    assert ok["error"].isna().all() and ok["min_gap"].notna().all()


def test_injected_failures_on_dask_are_recorded_too(cluster, tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=2)))
    summary = run_batch(
        spec,
        tmp_path / "out",
        scheduler=cluster.scheduler_address,
        tasks={"analytic": partial(run_each, failing_run)},
    )
    assert summary.n_failed == 4 and summary.n_ok == 12


def test_a_submission_to_a_pool_a_dying_worker_just_broke_fails_like_the_running_chunks():
    """The race behind a once-flaky batch: the next chunk is submitted after the pool broke.

    ``ProcessPoolExecutor.submit`` then raises; the driver must see the chunk fail as a lost
    worker (and retry it on a new pool), not get the exception from the submission.
    """
    import concurrent.futures as cf

    from runner.batches.driver import _LocalPool, _WorkerLost

    killer = RunRequest("k", "analytic", {"sensing": {"delay": FAILING_DELAY}}, False)
    pool = _LocalPool(1)
    try:
        cf.wait([pool.submit(partial(run_each, dying_run), [killer], "first")])
        late = pool.submit(partial(run_each, dying_run), [killer], "second")
        assert late.done()
        with pytest.raises(_WorkerLost, match="worker process died"):
            pool.result(late)
    finally:
        pool.close()


def test_a_run_that_kills_its_worker_is_failed_and_the_rest_completes(tmp_path):
    # One parameter set and one anticipation: the single run with delay 0.2 kills its worker.
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=1).replace("[0.0, 0.5]", "[0.0]")))
    summary = run_batch(spec, tmp_path / "out", jobs=1, tasks={"analytic": partial(run_each, dying_run)})
    results = summary.results.set_index("sensing.delay")
    assert len(results) == 4 and summary.n_ok == 3
    assert results.loc[FAILING_DELAY, "status"] == "failed"
    assert "worker process died" in results.loc[FAILING_DELAY, "error"]
    assert (results.drop(index=FAILING_DELAY)["status"] == "ok").all()


def test_an_invalid_combination_is_a_failed_row_and_is_not_run(tmp_path):
    spec = load_sweep(
        write(
            tmp_path,
            """\
            [base]
            scenario = "table1"
            [axes]
            time.start = [-1.0, -2.0]
            cutin.lane_change = ["instant", 3.0]
            """,
        )
    )
    summary = run_batch(spec, tmp_path / "out", jobs=1, tasks={"analytic": partial(run_each, toy_run)})
    failed = summary.results[summary.results["status"] == "failed"]
    assert summary.n_ok == 3 and len(failed) == 1
    assert failed["error"].iloc[0].startswith("invalid combination of axis values: cutin.lane_change")


DRIVER = """\
import sys
from functools import partial
from runner.batches.driver import run_batch
from runner.batches.tasks import RunRequest, run_each
from sumo_scenarios.sweep import load_sweep
from tests.runner.batch_helpers import slow_run
run_batch(load_sweep(sys.argv[1]), sys.argv[2], jobs=2, resume=True,
          tasks={"analytic": partial(run_each, slow_run)}, chunk_sizes={"analytic": 4},
          flush_interval_s=0.2)
"""


def test_a_batch_killed_in_the_middle_resumes_with_every_key_once(tmp_path):
    spec_path = write(tmp_path, TOY.format(n_sets=25))  # 200 runs of 20 ms on two workers: ~2 s
    spec = load_sweep(spec_path)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", DRIVER, str(spec_path), str(out)],
        cwd=REPO,
        start_new_session=True,  # its own process group: the kill takes the workers too
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    folder = ResultsFolder(out)
    deadline = time.monotonic() + 60
    try:
        while len(folder.result_parts()) < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    before = read_results(out)
    assert 0 < len(before) < spec.n_runs  # killed in the middle, with finished rows saved

    summary = run_batch(spec, out, jobs=2, resume=True, tasks={"analytic": partial(run_each, toy_run)})
    results = summary.results
    assert summary.n_skipped == len(before) and summary.n_ok == spec.n_runs - len(before)
    assert results["key"].is_unique and sorted(results["key"]) == sorted(r.key for r in expand_runs(spec))
    # Reference: the toy outcome of each run, computed here.
    by_key = results.set_index("key")
    for run in expand_runs(spec):
        expected = toy_run(RunRequest(run.key, run.engine, run.scenario_dict(spec.base)))
        assert by_key.loc[run.key, "min_gap"] == expected["min_gap"]
        assert by_key.loc[run.key, "collision"] == expected["collision"]
    sessions = folder.read_manifest()["sessions"]
    assert [s["status"] for s in sessions] == ["running", "finished"]  # the killed one never finished


def test_resume_skips_finished_keys_and_ignores_temporary_files(tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=2)))
    out = tmp_path / "out"
    tasks = {"analytic": partial(run_each, toy_run)}
    first = run_batch(spec, out, jobs=1, tasks=tasks)
    stray = out / "results" / ".part-001-000000.parquet.tmp"
    stray.write_bytes(b"half a file")  # what a kill during a write leaves behind
    again = run_batch(spec, out, jobs=1, resume=True, tasks=tasks)
    assert (again.n_skipped, again.n_ok, again.n_failed) == (spec.n_runs, 0, 0)
    assert not stray.exists()
    pd.testing.assert_frame_equal(again.results, first.results)


def test_a_folder_with_the_fingerprint_of_version_0_2_resumes(tmp_path):
    """cutin-acc 0.2.0 told ``0`` from ``0.0`` in its sweep key; its folders must still resume."""
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=1)))
    assert spec_fingerprint(spec, normalise_numbers=False) != spec_fingerprint(
        spec
    )  # whole floats (time.start = -1.0, ...)
    out = tmp_path / "out"
    tasks = {"analytic": partial(run_each, toy_run)}
    run_batch(spec, out, jobs=1, tasks=tasks)
    folder = ResultsFolder(out)
    manifest = folder.read_manifest()
    manifest["fingerprint"] = spec_fingerprint(spec, normalise_numbers=False)
    folder.write_manifest(manifest)
    again = run_batch(spec, out, jobs=1, resume=True, tasks=tasks)
    assert (again.n_skipped, again.n_ok) == (spec.n_runs, 0)
    assert folder.read_manifest()["fingerprint"] == spec_fingerprint(spec)


def test_an_existing_batch_needs_resume_and_the_same_sweep(tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=1)))
    out = tmp_path / "out"
    tasks = {"analytic": partial(run_each, toy_run)}
    run_batch(spec, out, jobs=1, tasks=tasks)
    with pytest.raises(BatchError, match="already holds batch results; pass --resume"):
        run_batch(spec, out, jobs=1, tasks=tasks)
    other = load_sweep(write(tmp_path, TOY.format(n_sets=2), "other.toml"))
    with pytest.raises(BatchError, match="holds the results of another sweep"):
        run_batch(other, out, jobs=1, resume=True, tasks=tasks)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(BatchError, match="is not empty and holds no batch results"):
        run_batch(spec, tmp_path / "busy", jobs=1, tasks=tasks)


def test_manifest_records_the_sweep_and_versions(small_local):
    spec, summary = small_local
    manifest = ResultsFolder(summary.out_dir).read_manifest()
    assert manifest["sweep_source"] == spec.path.read_text()
    assert manifest["sweep"]["n_runs"] == 32 and manifest["axes"] == ["sensing.delay"]
    assert {"cutin-acc", "python", "numpy", "eclipse-sumo", "libsumo", "dask"} <= set(manifest["software"])
    (session,) = manifest["sessions"]
    assert session["status"] == "finished" and session["ok"] == 32 and session["backend"] == "local"
    assert manifest["sumo_version"] == "1.28.0"


def test_trajectories_are_kept_per_run(tmp_path):
    spec = load_sweep(
        write(
            tmp_path,
            """\
            keep = "trajectories"
            [base]
            scenario = "table1"
            [axes]
            sensing.delay = [0.0, 0.3]
            """,
        )
    )
    summary = run_batch(spec, tmp_path / "out", jobs=1)
    trajectories = ResultsFolder(summary.out_dir).read_trajectories("analytic")
    assert set(trajectories["key"]) == set(summary.results["key"])
    # The scenario's grid from -1 s to 5 s in steps of 0.1 s: 61 samples per run.
    assert trajectories.groupby("key").size().tolist() == [61, 61]
    assert {"t", "gap", "follower_speed"} <= set(trajectories.columns)


def test_jobs_and_scheduler_exclude_each_other(tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=1)))
    with pytest.raises(BatchError, match="not both"):
        run_batch(spec, tmp_path / "out", jobs=2, scheduler="tcp://127.0.0.1:1")


def test_an_unreachable_scheduler_is_a_batch_error(tmp_path):
    spec = load_sweep(write(tmp_path, TOY.format(n_sets=1)))
    with pytest.raises(BatchError, match="cannot reach the Dask scheduler"):
        run_batch(spec, tmp_path / "out", scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0)
    assert not (tmp_path / "out").exists()


def test_slow_run_is_the_toy_outcome():
    # The kill test resumes slow_run's batch with toy_run: they must agree.
    request = RunRequest("k", "analytic", {"sensing": {"delay": 0.3, "anticipation": 0.0}})
    assert slow_run(request) == toy_run(request)
