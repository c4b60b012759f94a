"""The fitted catalogue (acc_controller/data/fitted_catalogue.csv): the study's stable share at θ = 0.3 s."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from acc_controller.catalogue import stable_without_delay
from analysis.spectrum.stability import stability_lambertw, stability_spectral
from sumo_scenarios.files import load_catalogue, shipped_catalogue_path

ROOT = Path(__file__).resolve().parents[2]


def _script():
    spec = importlib.util.spec_from_file_location("make_catalogue", ROOT / "scripts" / "make_catalogue.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fitted():
    return load_catalogue(shipped_catalogue_path("fitted"))


@pytest.mark.parametrize("method", [stability_spectral, stability_lambertw])
def test_stable_share_at_0_3_s_is_the_studys_208_of_334(fitted, method):
    """The study reports 208 of its 334 sets stable at θ = 0.3 s. The fit used the closed-form delay
    margin (analysis.spectrum.stability.delay_margin); here each method decides from its own roots (spectral
    collocation; the Lambert W branch rule), and every set must be decided."""
    result = method(fitted, 0.3)
    assert len(fitted) == 334
    assert result.decided.all()
    assert abs(result.n_stable - 208) <= 5


def test_every_fitted_set_is_stable_without_delay(fitted):
    # Routh-Hurwitz at θ = 0, as every set of the study's was.
    assert stable_without_delay(fitted).all()


@pytest.mark.parametrize("name, fitted_csv", [("default", False), ("fitted", True)])
def test_shipped_csv_is_what_the_script_writes(name, fitted_csv):
    """Both shipped files are regenerated bit for bit from the script's seed and factor."""
    script = _script()
    factor = script.FITTED_GAIN_SPREAD if fitted_csv else 1.0
    text = script.catalogue_csv(script.make_catalogue(script.N_SETS, script.SEED, factor))
    assert text == shipped_catalogue_path(name).read_text(encoding="utf-8")


def test_fit_changes_only_the_gains_spread():
    """τ, l0 and T_L keep the default distribution; the gains keep their centre (median)."""
    script = _script()
    default, wide = script.distribution(1.0), script.distribution(script.FITTED_GAIN_SPREAD)
    for column in ("lag", "time_gap", "standstill"):
        assert wide[column] == default[column]
    for column in script.GAINS:
        assert wide[column][1] == default[column][1]
        assert wide[column][2] == pytest.approx(default[column][2] * script.FITTED_GAIN_SPREAD)


def test_gain_spread_below_one_is_refused():
    with pytest.raises(ValueError, match="gain_spread must be >= 1"):
        _script().distribution(0.5)


def test_fitted_gains_stay_below_the_ceiling(fitted):
    """ks and kv below GAIN_CEILING times the default generator's upper bounds (0.6 s⁻², 1.5 s⁻¹)."""
    script = _script()
    for column in ("ks", "kv"):
        ceiling = script.GAIN_CEILING * script.DISTRIBUTION[column][4]
        assert getattr(fitted, column).max() <= ceiling
