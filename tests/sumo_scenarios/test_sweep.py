"""Sweep files: validation with one-line errors, expansion, stable keys, prediction draws."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from sumo_scenarios.files import ScenarioError, load_catalogue, load_scenario, resolve_scenario_path
from sumo_scenarios.sweep import expand_runs, input_columns, load_sweep, parse_sweep, spec_fingerprint

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "sweep_small.toml"

BASE = """\
[base]
scenario = "table1"
"""


def sweep(text: str, tmp_path: Path, name: str = "sweep.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return load_sweep(path)


def test_shipped_example_expands_to_the_documented_runs():
    spec = load_sweep(EXAMPLE)
    runs = expand_runs(spec)
    # 3 delays x 3 anticipations x 20 parameter sets x 2 engines, as its header says.
    assert spec.n_runs == len(runs) == 360
    assert spec.engines == ("analytic", "sumo")
    assert [a.key for a in spec.axes] == ["sensing.delay", "sensing.anticipation"]
    assert spec.base["cutin"] == {
        **load_scenario("aggressive").cutin.__dict__,
        "accel": [[0.0, -2.0], [2.0, 2.0], [5.0, 0.0]],
    }
    assert len({r.key for r in runs}) == 360 and len({r.case_key for r in runs}) == 180


def test_range_includes_stop_and_rounds_to_the_grid(tmp_path):
    spec = sweep(BASE + "[axes]\nsensing.delay = { start = 0.0, stop = 0.3, step = 0.1 }\n", tmp_path)
    # 0.1 + 0.1 + 0.1 is 0.30000000000000004 in binary; the axis holds the decimal grid.
    assert spec.axes[0].values == (0.0, 0.1, 0.2, 0.3)


def test_integers_and_floats_of_equal_value_are_the_same_sweep(tmp_path):
    """``0`` and ``0.0`` give the same runs (same keys), so a resume must accept either spelling."""
    ints = sweep(BASE + "[base.set]\nsensing.anticipation = 0\n[axes]\nsensing.delay = [0, 0.3]\n", tmp_path)
    floats = sweep(
        BASE + "[base.set]\nsensing.anticipation = 0.0\n[axes]\nsensing.delay = [0.0, 0.3]\n",
        tmp_path,
        "f.toml",
    )
    assert [r.key for r in expand_runs(ints)] == [r.key for r in expand_runs(floats)]
    assert spec_fingerprint(ints) == spec_fingerprint(floats)


def test_large_seeds_keep_their_exact_values_in_the_fingerprint(tmp_path):
    """Only whole floats are normalised: seeds 2**53 and 2**53 + 1 (equal as floats) are two sweeps."""
    one = sweep(BASE + f"[axes]\nseeds = [{2**53}]\n", tmp_path)
    other = sweep(BASE + f"[axes]\nseeds = [{2**53 + 1}]\n", tmp_path, "other.toml")
    assert spec_fingerprint(one) != spec_fingerprint(other)


def test_integer_range_stays_integer(tmp_path):
    spec = sweep(BASE + "[axes]\nseeds = { start = 0, stop = 4, step = 2 }\n", tmp_path)
    assert spec.seeds == (0, 2, 4)


def test_quoted_and_toml_dotted_keys_are_the_same_sweep(tmp_path):
    dotted = sweep(
        BASE + "[base.set]\nresponse.mode = 'max-braking'\n[axes]\nsensing.delay = [0.0, 0.3]\n", tmp_path
    )
    quoted = sweep(
        BASE + "[base.set]\n'response.mode' = 'max-braking'\n[axes]\n'sensing.delay' = [0.0, 0.3]\n",
        tmp_path,
        "other.toml",
    )
    assert spec_fingerprint(dotted) == spec_fingerprint(quoted)
    assert [r.key for r in expand_runs(dotted)] == [r.key for r in expand_runs(quoted)]
    assert dotted.base["response"]["mode"] == "max-braking"


def test_keys_are_stable_and_follow_the_resolved_scenario(tmp_path):
    text = BASE + "[axes]\nsensing.delay = [0.0, 0.3]\n"
    first = expand_runs(sweep(text, tmp_path))
    # Comments, the sweep's name and the file do not change any key.
    again = expand_runs(sweep("# a comment\nname = 'x'\n" + text, tmp_path, "again.toml"))
    assert [r.key for r in first] == [r.key for r in again]
    # Setting the base to what the axis gives yields the same run (same resolved scenario).
    single = expand_runs(sweep(BASE + "[base.set]\nsensing.delay = 0.3\n", tmp_path, "single.toml"))
    assert single[0].key == first[1].key
    # A different value gives a different key.
    other = expand_runs(sweep(BASE + "[axes]\nsensing.delay = [0.0, 0.2]\n", tmp_path, "o.toml"))
    assert other[1].key != first[1].key and other[0].key == first[0].key


def test_engines_share_the_case_key_but_not_the_run_key(tmp_path):
    runs = expand_runs(
        sweep("engines = ['analytic', 'sumo']\n" + BASE + "[axes]\nsensing.delay = [0.0]\n", tmp_path)
    )
    analytic, sumo = runs
    assert analytic.case_key == sumo.case_key and analytic.key != sumo.key
    assert (analytic.engine, sumo.engine) == ("analytic", "sumo")


def test_catalogue_axis_samples_sets_reproducibly(tmp_path):
    text = BASE + "[axes]\ncatalogue = { source = 'default', n_sets = 7, sample_seed = 3 }\n"
    spec = sweep(text, tmp_path)
    again = sweep(text, tmp_path, "again.toml")
    indices = spec.catalogue.indices
    assert indices == again.catalogue.indices and len(set(indices)) == 7 and list(indices) == sorted(indices)
    catalogue = load_catalogue()
    for run in expand_runs(spec):
        params = catalogue.params(run.inputs["param_set"])
        assert run.inputs["controller.ks"] == params.ks
        assert run.overrides["controller.lag"] == params.lag
    assert ("param_set", "int") in input_columns(spec)


def test_catalogue_from_a_csv_next_to_the_sweep(tmp_path):
    (tmp_path / "sets.csv").write_text(
        "ks,kv,ka,lag,time_gap,standstill\n0.26,0.71,-1.31,0.37,1.18,7.64\n0.3,0.6,-1.0,0.4,1.2,7.0\n"
    )
    spec = sweep(BASE + "[axes]\ncatalogue = 'sets.csv'\n", tmp_path)
    assert spec.catalogue.indices == (0, 1) and spec.n_runs == 2


def test_prediction_draws_follow_the_accuracy(tmp_path):
    spec = sweep(
        "engines = ['analytic', 'sumo']\n"
        + BASE
        + "[base.set]\nsensing.anticipation = 1.0\nsensing.prediction_accuracy = 0.5\n"
        + "[axes]\nseeds = { start = 0, stop = 399, step = 1 }\n",
        tmp_path,
    )
    runs = expand_runs(spec)
    analytic = [r for r in runs if r.engine == "analytic"]
    sumo = {r.case_key: r for r in runs if r.engine == "sumo"}
    predicted = [r.inputs["predicted"] for r in analytic]
    # Reference: Binomial(400, 0.5) has standard deviation 10; 4 sigma (40) bounds a correct draw.
    assert 160 <= sum(predicted) <= 240
    for run in analytic:
        assert sumo[run.case_key].inputs["predicted"] == run.inputs["predicted"]  # same draw per case
        assert run.overrides["sensing.prediction_accuracy"] == 1.0
        assert run.overrides.get("sensing.anticipation", 1.0) == (1.0 if run.inputs["predicted"] else 0.0)
    assert [r.inputs["predicted"] for r in expand_runs(spec)] == [r.inputs["predicted"] for r in runs]


def test_invalid_combination_is_a_run_with_its_error(tmp_path):
    spec = sweep(BASE + "[axes]\ntime.start = [-1.0, -2.0]\ncutin.lane_change = ['instant', 3.0]\n", tmp_path)
    runs = expand_runs(spec)
    bad = [r for r in runs if r.error]
    # Only (start = -1, lane change 3 s) fails: a 3 s manoeuvre centred on t = 0 needs start <= -1.5.
    assert len(bad) == 1 and bad[0].inputs == {
        "time.start": -1.0,
        "cutin.lane_change": "3.0",
        "seed": 0,
        "predicted": True,
    }
    assert "lane_change" in bad[0].error


def test_structured_axis_values_are_stored_as_text(tmp_path):
    spec = sweep(BASE + "[axes]\ncutin.accel = [[[0.0, -2.0]], []]\n", tmp_path)
    runs = expand_runs(spec)
    assert [r.inputs["cutin.accel"] for r in runs] == ["[[0.0,-2.0]]", "[]"]
    assert runs[0].scenario_dict(spec.base)["cutin"]["accel"] == [[0.0, -2.0]]


MALFORMED = [
    ("engines = 'analytic'\n", r"\[base\] table with scenario"),
    ("colour = 1\n" + BASE, r"unknown key 'colour'"),
    (BASE + "colour = 1\n", r"unknown key base\.colour"),
    (BASE.replace("table1", "nope"), r"'nope' is neither a file nor a shipped example"),
    (BASE + "[base.set]\nsensing.delai = 0.1\n", r"unknown key base\.set\.sensing\.delai"),
    (BASE + "[base.set]\nsensing.delay = -0.1\n", r"delay must be >= 0 s, got -0\.1"),
    (BASE + "[axes]\nsensing.delay = 0.3\n", r"axes\.sensing\.delay must be a list of values or a range"),
    (BASE + "[axes]\nsensing.delay = []\n", r"axes\.sensing\.delay has no values"),
    (BASE + "[axes]\nsensing.delay = [0.1, 0.1]\n", r"lists the value 0\.1 twice"),
    (
        BASE + "[axes]\nsensing.delay = ['fast']\n",
        r"value 'fast' gives no valid scenario: .*delay must be a number",
    ),
    (BASE + "[axes]\nsensing.delay = [0.1, -0.2]\n", r"value -0\.2 gives no valid scenario"),
    (
        BASE + "[axes]\nsensing.delay = {start = 0, stop = 1}\n",
        r"range needs exactly start, stop, step; missing step",
    ),
    (
        BASE + "[axes]\nsensing.delay = {start = 0, stop = 1, step = 0}\n",
        r"axes\.sensing\.delay\.step must be > 0",
    ),
    (BASE + "[axes]\nsensing.delay = {start = 1, stop = 0, step = 0.1}\n", r"stop must be >= start"),
    (
        BASE + "[axes]\nsensing.delay = {start = 0, stop = 1, step = 1e-9}\n",
        r"more than 100000; is the step right",
    ),
    (BASE + "[axes]\nsensing.delay = [nan]\n", r"must be finite numbers"),
    (BASE + "[axes]\nsensing.speed = [1.0]\n", r"unknown key axes\.sensing\.speed"),
    (BASE + "[axes]\nname = ['a']\n", r"unknown key axes\.name"),
    (
        BASE + "[axes]\n'sensing.delay' = [0.0]\nsensing.delay = [0.1]\n",
        r"axes\.sensing\.delay is given twice",
    ),
    (BASE + "[axes]\nseeds = [0, -1]\n", r"seeds must hold integers >= 0, got -1"),
    (BASE + "[axes]\nseeds = [1.5]\n", r"seeds must hold integers >= 0, got 1\.5"),
    (BASE + "[axes]\ncatalogue = 'missing.csv'\n", r"no such catalogue file 'missing\.csv'"),
    (BASE + "[axes]\ncatalogue = { n_sets = 100000 }\n", r"n_sets is 100000 but the catalogue has 334 sets"),
    (BASE + "[axes]\ncatalogue = { n_sets = 0 }\n", r"n_sets must be an integer >= 1, got 0"),
    (BASE + "[axes]\ncatalogue = { sets = 3 }\n", r"unknown key axes\.catalogue\.sets"),
    (BASE + "[axes]\ncatalogue = 'default'\ncontroller.ks = [0.1]\n", r"controller\.ks cannot be swept"),
    ("engines = ['sumo', 'carla']\n" + BASE, r"unknown engine 'carla'"),
    ("engines = []\n" + BASE, r"engines must be 'analytic', 'sumo' or a list"),
    ("keep = 'everything'\n" + BASE, r"keep must be one of 'summary', 'trajectories', got 'everything'"),
    (BASE + "[axes\n", r"not valid TOML"),
]


@pytest.mark.parametrize(("text", "message"), MALFORMED, ids=[m for _, m in MALFORMED])
def test_malformed_sweep_files_give_one_line_errors(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError, match=message) as caught:
        expand_runs(load_sweep(path))
    text_of_error = str(caught.value)
    assert "\n" not in text_of_error and text_of_error.startswith(str(path))


def test_missing_sweep_file_names_the_file(tmp_path):
    with pytest.raises(ScenarioError, match=r"nowhere\.toml: cannot read sweep file"):
        load_sweep(tmp_path / "nowhere.toml")


def test_parse_sweep_without_a_file_uses_the_working_folder():
    spec = parse_sweep(BASE + "[axes]\nsensing.delay = [0.1]\n")
    assert spec.name == "sweep" and spec.path is None and spec.n_runs == 1


def test_the_base_as_a_renamed_copy_is_the_same_sweep(tmp_path):
    shipped = sweep("[base]\nscenario = 'aggressive'\n[axes]\nsensing.delay = [0.0, 0.3]\n", tmp_path)
    text = resolve_scenario_path("aggressive").read_text()
    (tmp_path / "mine.toml").write_text(text.replace('name = "aggressive"', 'name = "my-copy"'))
    copy = sweep("[base]\nscenario = 'mine.toml'\n[axes]\nsensing.delay = [0.0, 0.3]\n", tmp_path, "c.toml")
    assert copy.base["name"] == "my-copy"
    assert spec_fingerprint(copy) == spec_fingerprint(shipped)
    assert [r.key for r in expand_runs(copy)] == [r.key for r in expand_runs(shipped)]
