"""``cutin-acc reproduce --quick`` end to end, run once: REPORT.md's numbers recomputed from the files it wrote.

The report is built once (module fixture: both shipped catalogues, 20 sets each, SUMO cells through
the batch runner). Each test reads a number from REPORT.md's tables and recomputes it by another
route: from the per-cell or per-set results files, from the batch's own Parquet results, or from the
solve_ivp reference (tests/analysis/dde_reference.py), which shares no code with the engine.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from runner.batches.store import read_results
from runner.cli import main
from runner.commands.reproduce import FILES, TOP_FILES
from sumo_scenarios.files import load_catalogue, load_scenario, shipped_catalogue_path
from tests.analysis.dde_reference import reference_min_gap

CATALOGUES = ("default", "fitted")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """Run ``reproduce --quick --json`` once; return the folder, the printed summary and the report's claims."""
    out = tmp_path_factory.mktemp("reproduce") / "out"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(["reproduce", "--quick", "--out", str(out), "--json", "--jobs", "2"])
    assert code == 0, stderr.getvalue()
    summary = json.loads(stdout.getvalue())
    return out, summary, _claims_of(out / "REPORT.md")


def _claims_of(report) -> dict[str, dict[str, str]]:
    """The first Markdown table of REPORT.md's "Claims" section: claim -> column -> cell text."""
    text = report.read_text(encoding="utf-8")
    section = text.split("## Claims", 1)[1]
    rows = [line for line in section.splitlines() if line.startswith("|")]
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    table = {}
    for line in rows[2:]:
        if line.startswith("| claim | rule"):
            break
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        table[cells[0]] = dict(zip(header, cells))
    return table


def _number(cell: str, label: str | None = None) -> float:
    """The number after ``label`` (e.g. ``u_b=-5``) in a cell like ``linear 0.250 · u_b=-5 0.400``."""
    parts = [p.strip() for p in cell.split("·")]
    part = next(p for p in parts if label is None or p.startswith(label + " "))
    return float(re.findall(r"[-+]?\d+(?:\.\d+)?", part.removeprefix(label or ""))[0])


def test_every_file_is_written_and_the_summary_is_the_printed_one(reproduced):
    out, summary, _ = reproduced
    for name in TOP_FILES:
        assert (out / name).stat().st_size > 0, name
    for catalogue in CATALOGUES:
        for name in FILES:
            assert (out / catalogue / name).stat().st_size > 0, f"{catalogue}/{name}"
    assert summary == json.loads((out / "summary.json").read_text())
    assert summary["quick"] is True
    assert {c: v["n_sets"] for c, v in summary["catalogues"].items()} == {"default": 20, "fitted": 20}


def test_timings_cover_every_part_and_add_up(reproduced):
    """Each catalogue's parts are timed; the catalogues' analytic parts run in parallel processes, so each
    part (not their sum) is at most the total, and the SUMO parts and the parallel wall add up to at most it."""
    _, summary, _ = reproduced
    timings = summary["timings_s"]
    for catalogue in CATALOGUES:
        for part in ("headline", "study experiments", "SUMO cells"):
            assert any(k.startswith(f"{catalogue}: {part}") and v > 0 for k, v in timings.items()), part
    assert all(v <= timings["total"] + 1e-6 for v in timings.values())
    outer = [v for k, v in timings.items() if k.startswith("analytic parts") or "SUMO cells" in k]
    assert sum(outer) <= timings["total"] + 1e-6


@pytest.mark.parametrize("catalogue", CATALOGUES)
def test_stable_count_in_report_is_recounted_from_stability_csv(reproduced, catalogue):
    out, _, claims = reproduced
    table = pd.read_csv(out / catalogue / "stability.csv")
    for method in ("spectral", "lambertw"):
        row = claims[f"§3.2: sets stable at θ = 0.3 s ({'Lambert W' if method == 'lambertw' else method})"]
        reported = _number(row[f"ours ({catalogue})"])
        assert reported == round(table[f"stable_{method}"].sum() * 334 / len(table))


@pytest.mark.parametrize("catalogue, label", [("default", "linear"), ("fitted", "u_b=-5")])
def test_grid_claims_recomputed_from_grids_csv(reproduced, catalogue, label):
    """The cut-in grid's mean at θ = 0.3 s and its corner, from the per-cell file."""
    out, _, claims = reproduced
    grids = pd.read_csv(out / catalogue / "grids.csv")
    response = "linear" if label == "linear" else f"max-braking {label}"
    cells = grids[(grids.grid == "cutin") & (grids.response == response) & (grids.delay_s == 0.3)]
    plain = cells[cells.anticipation_s == 0]
    column = f"ours ({catalogue})"
    mean = _number(claims["§3.3: cut-in grid mean P, θ = 0.3 s"][column], label)
    assert mean == pytest.approx(round(plain.collision_probability.mean(), 3), abs=5e-4)
    corner = plain[(plain.spacing_deviation_m == -5) & (plain.speed_difference_mps == -5)]
    reported = _number(claims["§3.3: corner (-5, -5), θ = 0.3 s"][column], label)
    assert reported == pytest.approx(corner.collision_probability.item(), abs=5e-4)


@pytest.mark.parametrize("catalogue", CATALOGUES)
def test_sumo_agreement_recomputed_from_the_batch_results(reproduced, catalogue):
    """sumo_agreement.csv's probabilities are the shares of colliding runs in the batch's own Parquet results,
    and SUMO (midpoint hold, step 0.1 s) agrees with the exact engine on most verdicts."""
    out, summary, _ = reproduced
    agreement = pd.read_csv(out / catalogue / "sumo_agreement.csv")
    results = read_results(out / catalogue / "sumo" / "corners")
    assert (results.status == "ok").all()
    cell = results[
        (results["leader.spacing_deviation"] == 5.0)
        & (results["leader.speed_difference"] == 5.0)
        & (results["sensing.delay"] == 0.3)
        & (results["sensing.anticipation"] == 0.0)
    ]
    row = agreement[
        (agreement.sweep == "corners")
        & (agreement["leader.spacing_deviation"] == 5.0)
        & (agreement["leader.speed_difference"] == 5.0)
        & (agreement["sensing.delay"] == 0.3)
        & (agreement["sensing.anticipation"] == 0.0)
    ]
    for engine in ("sumo", "analytic"):
        runs = cell[cell.engine == engine]
        assert len(runs) == 20
        assert row[f"p_{engine}"].item() == pytest.approx(runs.collision.mean())
    # A verdict flips only within a step's error of 0, also at φ = -t_start = 1 s, where the
    # sensor's switch falls on the start sample (a SUMO-side defect there, 27.7 m from the exact
    # solution, was fixed: tests/runner/test_compare.py::test_a_switch_on_the_start_sample_acts_there).
    onset = agreement["sensing.anticipation"] == 1.0
    assert onset.any()
    assert agreement.verdict_agreement.min() >= 0.8
    assert len(summary["sumo"][catalogue]) == len(agreement)


def test_high_risk_gap_in_report_is_the_solve_ivp_references(reproduced):
    """Fig. 10 with φ = 0.3 s (linear law, example set): the report's minimum gap against the
    solve_ivp method of steps (tests/analysis/dde_reference.py, 2 ms grid over 10 s: the grid
    misses a minimum by at most closing speed × 2 ms ≈ 1 cm)."""
    _, _, claims = reproduced
    reported = _number(claims["Fig. 10: min gap with φ = 0.3 s (our reading)"]["ours (default)"], "linear")
    base = load_scenario("aggressive")
    case = replace(
        base,
        time=replace(base.time, end=10.0),
        controller=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.3, anticipation=0.3),
        response=ResponseParams(mode="linear"),
    )
    assert reported == pytest.approx(reference_min_gap(case, n_points=5001), abs=0.015)


def test_fitted_corner_probability_is_the_reference_share(reproduced):
    """The fitted catalogue's corner at θ = 0.3 s with u_b = -5 (20 sets): the share of sets whose
    solve_ivp minimum gap is negative (sets within 1 cm of 0 would be undecided; none is)."""
    _, _, claims = reproduced
    reported = _number(claims["§3.3: corner (-5, -5), θ = 0.3 s"]["ours (fitted)"], "u_b=-5")
    sets = load_catalogue(shipped_catalogue_path("fitted")).subset(slice(0, 20))
    base = replace(
        load_scenario("aggressive"),
        sensing=SensingParams(delay=0.3),
        response=ResponseParams(mode="max-braking", max_braking=-5.0),
    )
    gaps = np.array([reference_min_gap(replace(base, controller=sets.params(m))) for m in range(20)])
    assert np.all(np.abs(gaps) > 0.01)
    assert reported == pytest.approx(np.mean(gaps < 0), abs=5e-4)


def test_every_claim_of_the_issue_has_a_row_with_a_verdict(reproduced):
    _, _, claims = reproduced
    assert len(claims) >= 30
    for row in claims.values():
        assert row["verdict"] in ("agree", "partly", "disagree", "not comparable")
        assert row["reason"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--params", "no-such.csv"], "no-such.csv"),
        (["--set", "sensing.dealy=0.3"], "sensing.dealy"),
        (["--scenario", "no-such-scenario"], "no-such-scenario"),
        (["--set", "sensing.delay=0.2"], "the experiments' axes"),
        (["--set", "response.mode=max-braking"], "the experiments' axes"),
        (["--set", "controller.ks=5"], "the catalogue (--params) gives the controller parameters"),
        (["--jobs", "0"], "--jobs must be >= 1"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code = main(["reproduce", "--quick", "--out", str(tmp_path / "bad"), *argv])
    _, stderr = capsys.readouterr()
    assert code == 2
    assert message in stderr and len(stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()  # refused before anything is written


@pytest.mark.parametrize("argv", [["--dpi", "0"], ["--dpi", "100000"], ["--catalogue", "nope"]])
def test_argparse_refusals_are_one_line_and_exit_2(tmp_path, capsys, argv):
    with pytest.raises(SystemExit) as exit_info:
        main(["reproduce", "--quick", "--out", str(tmp_path / "bad"), *argv])
    stderr = capsys.readouterr().err
    assert exit_info.value.code == 2 and argv[0] in stderr
    assert len(stderr.strip().splitlines()) == 1 and not (tmp_path / "bad").exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    code = main(["reproduce", "--quick", "--out", str(target)])
    _, stderr = capsys.readouterr()
    assert code == 2 and "not a folder" in stderr
    assert target.read_text() == "keep me"
