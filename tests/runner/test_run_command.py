"""``cutin-acc run``: JSON keys, --out files, one-line errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest

from runner.cli import main
from tests.runner.cli_helpers import REPO, without_display


def test_json_has_the_design_keys(capsys):
    assert main(["run", "table1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"collision", "ttc", "min_gap", "t_min_gap"} <= out.keys()
    assert out["engine"] == "sumo" and out["collision"] is False and out["ttc"] is None


def test_out_writes_trajectories_figure_outcome_and_sumo_files(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "aggressive", "--set", "sensing.anticipation=0.6", "--out", str(out)]) == 0
    assert "minimum gap" in capsys.readouterr().out
    frame = pd.read_parquet(out / "trajectories.parquet")
    assert list(frame.columns) == [
        "time", "vehicle", "position", "speed", "acceleration", "lane", "lateral_position"
    ]  # fmt: skip
    assert (out / "cutin.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    outcome = json.loads((out / "outcome.json").read_text())
    assert outcome["switch_time"] == pytest.approx(-0.6)
    for name in ("cutin.sumocfg", "cutin.rou.xml", "highway.net.xml", "collisions.xml"):
        assert (out / "sumo" / name).exists()


@pytest.mark.parametrize(
    ("argv", "match"),
    [
        (["run", "nosuch"], "nosuch"),
        (["run", "table1", "--set", "time.step=0"], "step must be > 0"),
        (["run", "table1", "--set", "sensing.delay=0.05"], "sensing.delay must be 0 or at least one step"),
        (["run", "table1", "--fcd"], "--fcd and --ssm write files: give --out DIR"),
        (["run", "table1", "--set", "controller.kx=1"], "kx"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("cutin-acc run: error:") and match in err
    assert "\n" not in err and "Traceback" not in err


@pytest.mark.parametrize(("inside", "message"), [(False, "exists and is not a folder"), (True, "a file")])
def test_out_on_a_file_is_one_line_and_exit_2(tmp_path, capsys, inside, message):
    afile = tmp_path / "afile"
    afile.write_text("mine")
    out = afile / "sub" if inside else afile
    assert main(["run", "table1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"cutin-acc run: error: --out {out} ") and message in err
    assert err.count("\n") == 1 and afile.read_text() == "mine"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the display variables are Linux's")
def test_gui_without_a_display_fails_at_once(tmp_path):
    # sumo-gui without a display once made traci retry its connection forever.
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runner.cli", "run", "table1", "--gui", "--out", str(out)]
    done = subprocess.run(
        command, cwd=REPO, env=without_display(), capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert done.stderr.startswith("cutin-acc run: error: sumo-gui needs a display")
    assert not out.exists()  # refused before --out is written


def test_a_refused_run_writes_no_out_folder(tmp_path, capsys):
    out = tmp_path / "out"
    argv = [
        "run",
        "aggressive",
        "--seed",
        "-1",
        "--set",
        "sensing.prediction_accuracy=0.5",
        "--out",
        str(out),
    ]
    with pytest.raises(SystemExit) as exit_info:  # refused by the argument parser, in one line
        main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--seed: must be an integer >= 0, got -1" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()
