"""Plug sweeps through the batch runner (real SUMO: short runs of SUMO's shipped ramp.sumocfg)."""

from __future__ import annotations

from pathlib import Path

import pytest

from runner.batches.driver import run_batch
from runner.batches.plug import PlugSweep, pooled_events
from runner.batches.store import read_manifest
from runner.sumo.events import EventSettings, sweep_events
from tests.runner.test_events import RAMP

SETTINGS = {"n_sets": 1}


@pytest.fixture(scope="module")
def local_batch(tmp_path_factory):
    """Two plug runs (θ = 0.2 and 0.3 s, 80 s) and a run of a configuration that does not exist."""
    tmp = tmp_path_factory.mktemp("plug")
    spec = PlugSweep(RAMP, delay=(0.2, 0.3), seeds=(1,), end=80.0, settings=SETTINGS)
    missing = PlugSweep(tmp / "missing.sumocfg", seeds=(1,), end=10.0, settings=SETTINGS)
    return tmp, spec, run_batch(spec, tmp / "out", jobs=2), run_batch(missing, tmp / "missing", jobs=1)


def test_plug_runs_have_rows_and_their_events_pool_into_one_validation(local_batch):
    """Reference: each run's events found again by a single-run sweep (the same seeded SUMO run)."""
    tmp, spec, summary, _ = local_batch
    assert summary.n_ok == spec.n_runs == 2 and summary.n_failed == 0
    assert sorted(summary.results["delay"]) == [0.2, 0.3]
    pooled = pooled_events(summary.out_dir)
    assert pooled.validation["runs"] == ["p=0.3 θ=0.2 φ=0 seed=1", "p=0.3 θ=0.3 φ=0 seed=1"]
    assert pooled.validation["counts"]["events"] == len(pooled.events) > 0
    one = sweep_events(RAMP, delay=(0.3,), seeds=(1,), end=80.0, settings=EventSettings(**SETTINGS))
    assert (pooled.events.delay == 0.3).sum() == len(one.events) > 0
    keep = ["follower", "time", "observed_min_gap", "replay_min_gap"]
    mine = pooled.events[pooled.events.delay == 0.3][keep].reset_index(drop=True)
    assert mine.equals(one.events[keep].reset_index(drop=True))
    by_key = summary.results.set_index("key")
    assert set(pooled.events.key) <= set(by_key.index)
    assert read_manifest(summary.out_dir)["sweep"]["kind"] == "plug"


def test_a_resumed_plug_batch_runs_nothing_again_and_another_sweep_is_refused(local_batch):
    tmp, spec, summary, _ = local_batch
    again = run_batch(spec, tmp / "out", jobs=1, resume=True)
    assert again.n_skipped == 2 and again.n_ok == again.n_failed == 0
    other = PlugSweep(RAMP, delay=(0.1,), seeds=(1,), end=80.0, settings=SETTINGS)
    with pytest.raises(Exception, match="another sweep"):
        run_batch(other, tmp / "out", jobs=1, resume=True)


def test_a_failing_plug_run_is_a_failed_row(local_batch):
    _, _, _, missing = local_batch
    assert missing.n_failed == 1 and missing.n_ok == 0
    assert "missing.sumocfg" in missing.results["error"].iloc[0]
    assert pooled_events(missing.out_dir).validation["counts"]["events"] == 0


def test_a_plug_sweep_on_a_dask_cluster_gives_the_local_rows(local_batch, tmp_path):
    distributed = pytest.importorskip("distributed")
    _, spec, summary, _ = local_batch
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as c:
        on_dask = run_batch(spec, tmp_path / "dask", scheduler=c.scheduler_address)
    assert on_dask.n_ok == 2
    cols = ["key", "delay", "collision", "min_gap"]
    local = summary.results[cols].sort_values("key").reset_index(drop=True)
    assert on_dask.results[cols].sort_values("key").reset_index(drop=True).equals(local)
    assert len(pooled_events(on_dask.out_dir).events) == len(pooled_events(summary.out_dir).events)


def test_bad_plug_sweeps_are_refused():
    from acc_controller.validation import ParameterError

    with pytest.raises(ParameterError, match="delay is empty"):
        PlugSweep(Path("x.sumocfg"), delay=())
    with pytest.raises(ParameterError, match="end"):
        PlugSweep(Path("x.sumocfg"), end=-1.0)


def _plug_file(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "plug.toml"
    path.write_text(
        f'name = "ramp"\n[plug]\nconfig = "{RAMP}"\nend = 80\n{extra}'
        "[plug.axes]\ndelay = [0.3]\nseeds = [1]\n[plug.events]\nn_sets = 1\n",
        encoding="utf-8",
    )
    return path


def test_cutin_acc_batch_runs_a_plug_sweep_file_and_writes_the_pooled_events(local_batch, tmp_path, capsys):
    """Reference: the same run of the module's local batch (θ = 0.3 s, seed 1, 80 s)."""
    import json

    import pandas as pd

    from runner.cli import main

    _, _, summary, _ = local_batch
    out = tmp_path / "cli"
    assert main(["batch", str(_plug_file(tmp_path)), "--out", str(out), "--jobs", "1", "--no-progress"]) == 0
    assert "plug batch: 1 runs ok, 0 failed" in capsys.readouterr().out
    events = pd.read_parquet(out / "events.parquet")
    expected = pooled_events(summary.out_dir).events
    assert len(events) == (expected.delay == 0.3).sum() > 0
    assert json.loads((out / "validation.json").read_text())["counts"]["events"] == len(events)


def test_a_bad_plug_sweep_file_is_one_line_and_exit_code_2(tmp_path, capsys):
    from runner.cli import main

    out = tmp_path / "never"
    code = main(["batch", str(_plug_file(tmp_path, "speed = 3\n")), "--out", str(out), "--no-progress"])
    assert code == 2 and not out.exists()
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "unknown keys ['speed']" in err
