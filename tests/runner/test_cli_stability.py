"""``cutin-acc stability`` end to end: output contract, methods, plot, bad input."""

from __future__ import annotations

import json
import re

import pytest

from runner.cli import main

HEADER = "ks,kv,ka,lag,time_gap,standstill\n"
TWO_SETS = HEADER + "0.26,0.71,-1.31,0.37,1.18,7.64\n0.1,0.3,-1.0,0.5,1.0,5.0\n"


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def two_sets(tmp_path):
    path = tmp_path / "sets.csv"
    path.write_text(TWO_SETS)
    return str(path)


def test_json_contract_on_the_default_catalogue(capsys):
    code, out, _ = _run(capsys, "stability", "--delay", "0.3", "--json")
    data = json.loads(out)
    assert code == 0
    assert {"n_sets", "n_stable", "method", "sets"} <= set(data)
    assert data["method"] == "both" and data["n_sets"] == 334 == len(data["sets"])
    assert data["n_stable"] == sum(s["stable"] for s in data["sets"])
    first = data["sets"][0]
    assert {"stable", "rightmost_real", "delay_margin"} <= set(first)
    assert first["delay_margin"] > 0.3 and first["rightmost_real"] < 0
    # issue 3 acceptance: agreement on every set at θ = 0.3, nothing to list
    assert data["n_verdict_agree"] == 334 and data["disagreements"] == []


@pytest.mark.parametrize("method", ["lambertw", "spectral", "both"])
def test_each_method_gives_the_same_verdicts(capsys, two_sets, method):
    code, out, _ = _run(
        capsys, "stability", "--delay", "0.9", "--params", two_sets, "--method", method, "--json"
    )
    data = json.loads(out)
    assert code == 0 and data["method"] == method and data["n_sets"] == 2
    # Example set: margin 0.877 s < 0.9 s -> unstable; the slow set (margin 4.2 s) is stable.
    assert [s["stable"] for s in data["sets"]] == [False, True]
    assert [s["delay_margin"] > 0.9 for s in data["sets"]] == [False, True]


def test_readable_table(capsys, two_sets):
    code, out, _ = _run(capsys, "stability", "--delay", "0.3", "--params", two_sets)
    assert code == 0
    assert "stability at delay θ = 0.3 s over 2 parameter sets" in out
    assert "the two methods agree on every set" in out
    assert "margin" in out.splitlines()[4]


def test_plot_is_written(capsys, two_sets, tmp_path):
    png = tmp_path / "stability.png"
    code, _, err = _run(capsys, "stability", "--delay", "0.3", "--params", two_sets, "--plot", str(png))
    assert code == 0 and "figure written" in err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("content", "argv", "message"),
    [
        (TWO_SETS, ["--delay", "-0.1"], "delay must be >= 0 s"),
        (HEADER + "0.26,nan,-1.31,0.37,1.18,7.64\n", ["--delay", "0.3"], "line 2: kv must be finite"),
        (HEADER + "0.26,0.71,1.5,0.37,1.18,7.64\n", ["--delay", "0.3"], "set 0 .* is unstable without delay"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, content, argv, message):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    code, out, err = _run(capsys, "stability", "--params", str(path), *argv)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert re.search(message, err)


def test_missing_catalogue_file(capsys, tmp_path):
    code, _, err = _run(capsys, "stability", "--delay", "0.3", "--params", str(tmp_path / "none.csv"))
    assert code == 2 and "cannot read catalogue" in err


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("stab.txt", "no figure format .txt; give one of .avif, .eps"),
        ("stab", r"no figure format \(no extension\)"),
        ("folder", "is a folder; give a file such as"),
        ("none/stab.png", "no folder"),
    ],
)
def test_a_bad_plot_path_is_refused_before_any_work(capsys, tmp_path, two_sets, name, message):
    (tmp_path / "folder").mkdir()
    code, out, err = _run(
        capsys, "stability", "--delay", "0.3", "--params", two_sets, "--plot", str(tmp_path / name)
    )
    assert code == 2 and out == "" and re.search(message, err), err
    assert (
        err.startswith("cutin-acc stability: error: --plot ") and err.count("\n") == 1
    )  # no "spectral abscissa" line
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "folder",
        "sets.csv",
    ]  # nothing written (was folder.png)
