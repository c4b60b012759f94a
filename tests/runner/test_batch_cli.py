"""``cutin-acc batch`` and ``cutin-acc report`` end to end, and their one-line errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from analysis.measures.batch_report import collision_probability
from runner.batches.driver import run_batch
from runner.batches.store import read_results
from runner.cli import main
from sumo_scenarios.sweep import load_sweep

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "sweep_small.toml"


def analytic_only(tmp_path: Path) -> Path:
    """The shipped small sweep on the analytic engine alone, with fewer sets."""
    text = EXAMPLE.read_text().replace('engines = ["analytic", "sumo"]', 'engines = ["analytic"]')
    text = text.replace("n_sets = 20", "n_sets = 6")
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    return path


def test_batch_then_report(tmp_path, capsys):
    spec, out = analytic_only(tmp_path), tmp_path / "out"
    code = main(["batch", str(spec), "--out", str(out), "--jobs", "2"])
    printed, progress = capsys.readouterr()
    assert code == 0, progress
    assert "54 runs" in printed and "54 ok, 0 failed" in printed
    assert "collision probability by sensing.delay:" in printed
    assert "collision probability by sensing.anticipation:" in printed
    assert "run/s" in progress or "s/run" in progress  # the progress bar's rate

    results = read_results(out)
    assert len(results) == 54 and results["key"].is_unique

    code = main(["report", str(out)])
    printed, _ = capsys.readouterr()
    assert code == 0
    report = out / "report"
    for name in (
        "runs.csv",
        "collision_by_sensing-delay.csv",
        "collision_by_sensing-delay_sensing-anticipation.csv",
        "heatmap_sensing-delay_sensing-anticipation.png",
        "curve_sensing-anticipation_by_sensing-delay.png",
        "inverse_ttc_cdf.png",
    ):
        assert (report / name).is_file(), name
        assert name in printed
    # The CSV holds the same numbers as the table computed from the results.
    written = pd.read_csv(report / "collision_by_sensing-delay.csv")
    expected = collision_probability(results, ["sensing.delay"])
    assert written["collision_probability"].tolist() == pytest.approx(
        expected["collision_probability"].tolist()
    )

    # Resuming a finished batch runs nothing and reports the same totals.
    code = main(["batch", str(spec), "--out", str(out), "--resume", "--no-progress", "--json"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and summary["n_skipped"] == 54 and summary["n_ok"] == 0
    assert summary["totals"] == [{"engine": "analytic", "ok": 54, "failed": 0, "total": 54}]


def test_a_malformed_sweep_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[base]\nscenario = "table1"\n[axes]\nsensing.delay = [0.1, -0.2]\n')
    code = main(["batch", str(bad), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert err.startswith("cutin-acc batch: error: ") and "axes.sensing.delay value -0.2" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--jobs and --scheduler exclude each other"),
        (["--jobs", "0"], "--jobs must be >= 1, got 0"),
    ],
)
def test_bad_options_are_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code = main(["batch", str(EXAMPLE), "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1


def test_an_occupied_folder_needs_resume(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"fingerprint": "x", "sessions": []}))
    code = main(["batch", str(analytic_only(tmp_path)), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "pass --resume" in err and err.count("\n") == 1


def test_report_of_a_folder_without_results_is_one_line_and_exit_2(tmp_path, capsys):
    code = main(["report", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "is not a batch results folder" in err and err.count("\n") == 1


def test_batch_and_report_have_help(capsys):
    for command in ("batch", "report"):
        with pytest.raises(SystemExit) as caught:
            main([command, "--help"])
        assert caught.value.code == 0
    assert "--scheduler" in capsys.readouterr().out


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished analytic batch of the shipped small sweep (54 runs); tests must not change it."""
    tmp = tmp_path_factory.mktemp("finished")
    out = tmp / "out"
    assert main(["batch", str(analytic_only(tmp)), "--out", str(out), "--jobs", "1", "--no-progress"]) == 0
    return out


@pytest.mark.parametrize(("inside", "message"), [(False, "exists and is not a folder"), (True, "a file")])
def test_out_on_a_file_is_one_line_and_exit_2(tmp_path, capsys, finished, inside, message):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    out = afile / "sub" if inside else afile
    for argv in (
        ["batch", str(analytic_only(tmp_path)), "--out", str(out), "--jobs", "1"],
        ["report", str(finished), "--out", str(out)],
    ):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"cutin-acc {argv[0]}: error: --out {out} "), err
        assert message in err and err.count("\n") == 1
    assert afile.read_text() == "mine"


def _damaged_copy(finished: Path, tmp_path: Path, damaged: str) -> tuple[Path, Path]:
    """A copy of the finished batch with ``damaged`` (a file in it) cut to 10 bytes; and that file."""
    out = tmp_path / "copy"
    shutil.copytree(finished, out)
    path = out / damaged if damaged == "manifest.json" else sorted((out / "results").iterdir())[0]
    path.write_bytes(path.read_bytes()[:10])
    return out, path


@pytest.mark.parametrize(
    ("damaged", "message"), [("manifest.json", "is not valid JSON"), ("part", "is damaged")]
)
def test_a_damaged_file_is_named_in_one_line_and_exit_2(tmp_path, capsys, finished, damaged, message):
    out, path = _damaged_copy(finished, tmp_path, damaged)
    spec = analytic_only(tmp_path)
    for argv in (["report", str(out)], ["batch", str(spec), "--out", str(out), "--resume", "--no-progress"]):
        code = main(argv)
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"cutin-acc {argv[0]}: error: {path} {message}"), err
        assert err.count("\n") == 1


def test_a_damaged_part_deleted_is_redone_on_resume(tmp_path, capsys, finished):
    out, part = _damaged_copy(finished, tmp_path, "part")
    spec = analytic_only(tmp_path)
    assert main(["batch", str(spec), "--out", str(out), "--resume", "--no-progress"]) == 2
    assert "delete it to redo its runs with: cutin-acc batch SPEC" in capsys.readouterr().err
    part.unlink()
    n_lost = len(pd.read_parquet(finished / "results" / part.name))
    assert main(["batch", str(spec), "--out", str(out), "--resume", "--no-progress", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_ok"] == n_lost and summary["n_skipped"] == 54 - n_lost
    columns = ["key", "collision", "ttc", "min_gap", "status"]
    assert read_results(out)[columns].equals(read_results(finished)[columns])


class _InterruptAtFirstRuns:
    """Progress that interrupts the batch (as Ctrl-C would) when its first runs finish."""

    def start(self, total: int, already_done: int) -> None:
        pass

    def advance(self, n_ok: int, n_failed: int) -> None:
        raise KeyboardInterrupt


def test_report_of_an_interrupted_batch_says_how_to_go_on(tmp_path, capsys, finished):
    spec, out = analytic_only(tmp_path), tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_batch(
            load_sweep(spec), out, jobs=1, chunk_sizes={"analytic": 6}, progress=_InterruptAtFirstRuns()
        )
    n_done = len(read_results(out))
    assert 0 < n_done < 54

    assert main(["report", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"{n_done} of 54 planned runs finished" in printed
    assert "the last batch (started " in printed and ") was interrupted." in printed
    assert f"Continue with: cutin-acc batch {spec} --out {out} --resume" in printed

    assert main(["report", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["planned_runs"] == 54 and report["finished_runs"] == n_done
    assert report["incomplete"].endswith(f"--out {out} --resume")

    assert main(["report", str(finished), "--out", str(tmp_path / "report")]) == 0
    printed = capsys.readouterr().out
    assert "54 of 54 planned runs finished" in printed and "--resume" not in printed


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("garbage", "'garbage' is not a Dask scheduler address (missing port number"),
        ("foo://head-node:8786", "unknown address scheme 'foo'"),
        ("tcp://nosuchhost.invalid:8786", "cannot resolve the Dask scheduler address"),
    ],
)
def test_a_bad_scheduler_address_fails_at_once(tmp_path, address, message):
    # A malformed address once printed the error, then hung a minute in Client.__del__.
    out = tmp_path / "out"
    argv = ["batch", str(EXAMPLE), "--out", str(out), "--scheduler", address, "--no-progress"]
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "runner.cli", *argv], cwd=REPO, capture_output=True, text=True, timeout=50
    )
    assert time.monotonic() - started < 20  # imports only; the hang was 60 s
    assert done.returncode == 2 and done.stderr.startswith("cutin-acc batch: error: ")
    assert message in done.stderr and done.stderr.count("\n") == 1, done.stderr
    assert not out.exists()


def test_report_refuses_an_axis_given_twice(capsys, finished):
    assert main(["report", str(finished), "--axes", "sensing.delay", "sensing.delay"]) == 2
    err = capsys.readouterr().err
    assert err == "cutin-acc report: error: --axes 'sensing.delay' is given twice\n"


@pytest.mark.parametrize("dpi", ["9", "1201", "100000", "x"])
def test_report_refuses_a_dpi_out_of_range(capsys, finished, dpi):
    with pytest.raises(SystemExit) as caught:
        main(["report", str(finished), "--dpi", dpi])
    assert caught.value.code == 2
    assert "argument --dpi: must be " in capsys.readouterr().err
    assert not (finished / "report").exists()
