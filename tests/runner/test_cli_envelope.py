"""``cutin-acc envelope`` end to end: JSON contract, files, bad input (one line, exit code 2)."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from runner.cli import main

HEADER = "ks,kv,ka,lag,time_gap,standstill\n"
#: The study's example set and two sets of the shipped catalogue's range.
THREE_SETS = HEADER + "0.26,0.71,-1.31,0.37,1.18,7.64\n0.1,0.3,-1.0,0.5,1.0,5.0\n0.4,0.9,-1.2,0.3,1.4,8.0\n"


def _run(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argument errors: argparse exits (code 2, one line)
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def three_sets(tmp_path):
    path = tmp_path / "sets.csv"
    path.write_text(THREE_SETS)
    return str(path)


def test_one_set_json_contract(capsys):
    code, out, _ = _run(capsys, "envelope", "aggressive", "--set", "cutin.spacing_deviation=-10", "--json")
    data = json.loads(out)
    assert code == 0
    assert {"critical_anticipation", "critical_delay", "min_gap_at_zero_anticipation"} <= set(data)
    # 10 m too close, the example set collides without anticipation and needs φ* > 0
    assert data["min_gap_at_zero_anticipation"] < 0
    assert 0 < data["critical_anticipation"] < data["largest_acting_anticipation"]
    assert data["anticipation_crossings"][0]["becomes_safe"] is True
    # the minimum gap near the root changes sign at φ* (it is reported on both sides)
    near = data["min_gap_near_critical_anticipation"]
    assert min(near["min_gap"]) < 0 < max(near["min_gap"])
    assert data["critical_delay_status"] == "found" and data["critical_delay"] > 0


def test_one_set_safe_at_zero_and_text(capsys):
    code, out, _ = _run(capsys, "envelope", "aggressive")
    assert code == 0
    assert "critical anticipation φ*   0 s (collision-free without anticipation)" in out
    assert "critical delay θ*" in out


def test_one_set_none_is_null(capsys):
    code, out, _ = _run(
        capsys,
        "envelope",
        "aggressive",
        "--set",
        "cutin.spacing_deviation=-20",
        "--set",
        "cutin.speed_difference=-10",
        "--json",
    )
    data = json.loads(out)
    assert code == 0
    assert data["critical_anticipation"] is None and data["critical_delay"] is None
    assert data["critical_delay_status"] == "collision already at θ = 0"


def test_one_set_out_writes_boundary(capsys, tmp_path):
    out_dir = tmp_path / "env"
    code, out, _ = _run(capsys, "envelope", "aggressive", "--out", str(out_dir), "--json")
    assert code == 0
    for name in ("safe_boundary.csv", "safe_region.png", "envelope.json"):
        assert (out_dir / name).stat().st_size > 0
    boundary = pd.read_csv(out_dir / "safe_boundary.csv")
    assert list(boundary.columns) == [
        "cutin_speed_difference_mps",
        "cutin_spacing_deviation_m",
        "becomes_safe",
    ]
    # the scenario itself (Δs_c = -5, Δv_c = -5) is safe: on its line the boundary lies at smaller Δs_c
    line = boundary[boundary.cutin_speed_difference_mps == -5.0]
    assert len(line) == 1 and line.cutin_spacing_deviation_m.iloc[0] < -5 and line.becomes_safe.iloc[0]


def test_catalogue_json_and_files(capsys, tmp_path, three_sets):
    out_dir = tmp_path / "cat"
    code, out, _ = _run(
        capsys,
        "envelope",
        "aggressive",
        "--set",
        "cutin.spacing_deviation=-10",
        "--params",
        three_sets,
        "--delays",
        "0.1,0.2",
        "--risk",
        "0.5",
        "--max-delay",
        "0.5",
        "--out",
        str(out_dir),
        "--json",
    )
    data = json.loads(out)
    assert code == 0
    assert data["n_sets"] == 3 and len(data["critical_anticipation"]) == 3 == len(data["critical_delay"])
    rows = {r["prediction_accuracy"]: r for r in data["anticipation_needed"]}
    assert set(rows) == {1.0, 0.99, 0.98} and rows[1.0]["delays"] == [0.1, 0.2]
    assert data["study_points"] == [{"delay": 0.1, "anticipation": 0.4}, {"delay": 0.2, "anticipation": 0.6}]
    for name in data["files"]:
        assert (out_dir / name).stat().st_size > 0
    needed = pd.read_csv(out_dir / "anticipation_needed.csv")
    assert len(needed) == 6
    levels = pd.read_csv(out_dir / "collision_levels.csv")
    assert set(levels.columns) >= {"level", "cutin_spacing_deviation_m", "cutin_speed_difference_mps"}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--params", "--risk", "0"], "--risk: must be in (0, 1), got 0"),
        (["--params", "--risk", "1.5"], "--risk: must be in (0, 1), got 1.5"),
        (["--params", "--risk", "nan"], "--risk: must be in (0, 1), got nan"),
        (["--params", "--delays", ""], "--delays (the θ grid) is empty"),
        (["--params", "--delays", " , "], "--delays (the θ grid) is empty"),
        (["--params", "--delays", "0.1,-0.2"], "--delays (the θ grid): -0.2 is out of range"),
        (["--params", "--accuracy", "0"], "--accuracy: 0 is out of range"),
        (["--set", "sensing.delay=0.9"], "the controller is unstable at θ=0.9 s"),
        (["--max-delay", "0"], "--max-delay must be > 0 s"),
    ],
)
def test_bad_input_one_line_exit_2(capsys, argv, message):
    code, out, err = _run(capsys, "envelope", "aggressive", *argv)
    assert code == 2
    assert out == ""
    assert len(err.strip().splitlines()) == 1
    assert message in err


def test_unstable_catalogue_refused_then_allowed(capsys, three_sets):
    # θ = 0.9 s is past the example set's delay margin (0.877 s)
    argv = ["envelope", "aggressive", "--set", "sensing.delay=0.9", "--json"]
    code, _, err = _run(capsys, *argv)
    assert code == 2 and "--allow-unstable" in err
    code, out, _ = _run(capsys, *argv, "--allow-unstable")
    assert code == 0 and "critical_anticipation" in json.loads(out)
