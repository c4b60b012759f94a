"""``cutin-acc reproduce`` end to end: the files, the JSON, the printed table, bad input."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from analysis.reproduction import RESPONSES
from runner.cli import main
from runner.commands.reproduce import FILES
from sumo_scenarios.files import load_catalogue, load_scenario
from tests.analysis.dde_reference import reference_min_gap

CATALOGUE = (
    "ks,kv,ka,lag,time_gap,standstill\n"
    "0.26,0.71,-1.31,0.37,1.18,7.64\n"
    "0.10,0.30,-1.00,0.50,1.00,5.00\n"
    "0.40,0.90,-0.50,0.30,1.40,8.00\n"
)

#: The headline cases (θ, φ) in s, the printed table's columns in order.
HEADLINE = [(0.0, 0.0), (0.1, 0.0), (0.3, 0.0), (0.3, 0.6), (0.3, 2.0)]


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reproduce")
    params = folder / "sets.csv"
    params.write_text(CATALOGUE)
    return folder, params


def test_quick_writes_every_file_and_a_consistent_summary(reproduced, capsys):
    folder, params = reproduced
    out = folder / "out"
    code = main(["reproduce", "--quick", "--out", str(out), "--params", str(params), "--json"])
    stdout, stderr = capsys.readouterr()
    assert code == 0
    for name in FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    summary = json.loads(stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["catalogue"]["n_sets"] == 3 and summary["quick"] is True
    headline = pd.read_csv(out / "headline.csv")
    assert len(headline) == 15 and len(summary["headline"]) == 15
    # The headline rows are the curves' values at those cases.
    curves = pd.read_csv(out / "curves.csv")
    merged = headline.merge(curves, on=["response", "delay_s", "anticipation_s"], suffixes=("", "_curve"))
    assert len(merged) == 15
    assert (merged.collision_probability == merged.collision_probability_curve).all()
    assert "curves:" in stderr  # progress


def _printed_cells(stdout: str, labels: list[str]) -> dict[str, list[str]]:
    """The printed table's cells per response: the line after the label, cut in 18-character columns."""
    lines = {line[:22].strip(): line[22:] for line in stdout.splitlines()}
    return {
        label: [lines[label][i : i + 18].strip() for i in range(0, len(lines[label]), 18)] for label in labels
    }


def test_printed_table_recomputed_from_curves_csv_and_solve_ivp(reproduced, capsys):
    """The printed probabilities are curves.csv's values at the headline cases, the bracketed
    changes are recomputed from those values, and the θ = 0.3 s, φ = 0 column is the share of
    the three sets that collide by the solve_ivp reference (tests/analysis/dde_reference.py)."""
    folder, params = reproduced
    out = folder / "text"
    code = main(["reproduce", "--quick", "--out", str(out), "--params", str(params)])
    stdout, _ = capsys.readouterr()
    assert code == 0
    curves = pd.read_csv(out / "curves.csv")
    labels = [label for label, _ in RESPONSES]
    cells = _printed_cells(stdout, labels)
    sets = load_catalogue(params)
    base = load_scenario("aggressive")
    for index, label in enumerate(labels):
        mine = curves[curves.response == label]

        def value(delay, anticipation, mine=mine):
            row = mine[np.isclose(mine.delay_s, delay) & np.isclose(mine.anticipation_s, anticipation)]
            return float(row.collision_probability.drop_duplicates().item())

        plain = value(0.3, 0.0)
        assert plain > 0  # some of the three sets collide at θ = 0.3 s, φ = 0: the changes are defined
        expected = [f"{value(d, a):.3f}" for d, a in HEADLINE]
        expected[3:] = [
            f"{value(d, a):.3f} ({100 * (value(d, a) - plain) / plain:+.0f} %)" for d, a in HEADLINE[3:]
        ]
        assert cells[label] == expected
        _, response = RESPONSES[index]
        gaps = np.array(
            [
                reference_min_gap(replace(base, controller=sets.params(m), response=response))
                for m in range(len(sets))
            ]
        )
        assert np.all(np.abs(gaps) > 0.01)  # within 1 cm the 2 ms grid's verdict would be ambiguous
        assert plain == pytest.approx(np.mean(gaps < 0), abs=1e-12)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--params", "no-such.csv"], "no-such.csv"),
        (["--set", "sensing.dealy=0.3"], "sensing.dealy"),
        (["--scenario", "no-such-scenario"], "no-such-scenario"),
        (["--set", "sensing.delay=0.2"], "the experiments' axes"),
        (["--set", "response.mode=max-braking"], "the experiments' axes"),
        (["--set", "controller.ks=5"], "the catalogue (--params) gives the controller parameters"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(reproduced, capsys, argv, message):
    folder, _ = reproduced
    code = main(["reproduce", "--quick", "--out", str(folder / "bad"), *argv])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1
    assert not (folder / "bad").exists()  # refused before anything is written


@pytest.mark.parametrize("dpi", ["0", "100000"])
def test_dpi_out_of_range_is_one_line_and_exit_2(reproduced, capsys, dpi):
    folder, _ = reproduced
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--quick", "--out", str(folder / "bad"), "--dpi", dpi])
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2 and "--dpi: must be from 10 to 1200" in stderr
    assert len(stderr.strip().splitlines()) == 1 and not (folder / "bad").exists()


def test_out_that_is_a_file_is_refused(reproduced, capsys):
    folder, _ = reproduced
    target = folder / "a-file"
    target.write_text("keep me")
    code = main(["reproduce", "--quick", "--out", str(target)])
    _, stderr = capsys.readouterr()
    assert code == 2 and "not a folder" in stderr
    assert target.read_text() == "keep me"
