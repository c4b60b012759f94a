"""Stability by Lambert W and by collocation, held against each other and against Routh-Hurwitz."""

from __future__ import annotations

import numpy as np
import pytest

from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.parameters import EXAMPLE_CONTROLLER
from acc_controller.validation import ParameterError
from analysis.engine.acc_dde import delay_system, quasi_polynomial
from analysis.spectrum.lambertw import RESIDUAL_TOL, solve_branch_rank_one
from analysis.spectrum.stability import (
    AGREEMENT_DELAYS,
    compare_at,
    delay_margin,
    method_agreement,
    require_stable_without_delay,
    stability,
    stability_lambertw,
    stability_spectral,
)
from sumo_scenarios.files import load_catalogue


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue()


@pytest.fixture(scope="module")
def agreement(catalogue):
    return method_agreement(catalogue, AGREEMENT_DELAYS)


def test_agreement_delays_are_zero_to_point_three():
    assert AGREEMENT_DELAYS == (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)


def test_methods_agree_on_every_default_set(agreement, catalogue):
    # Acceptance (issue 3): on the default catalogue at θ = 0..0.3 s the two
    # independent methods agree on every set, or each disagreement is listed.
    # Measured: no disagreement at all; both find the same rightmost root to
    # round-off (the 1e-8 of ROOT_MATCH_TOL is far above the ~1e-14 observed).
    for row in agreement.rows:
        assert row.n_sets == len(catalogue)
        assert row.n_verdict_agree == len(catalogue), row.disagreements
        assert row.n_root_agree == len(catalogue), row.disagreements
        assert row.disagreements == ()
        assert row.max_residual <= RESIDUAL_TOL


def test_zero_delay_verdict_is_routh_hurwitz():
    # Independent reference at θ = 0: the Routh-Hurwitz test of the cubic.
    rng = np.random.default_rng(11)
    m = 200
    cat = ParameterCatalogue(
        ks=rng.uniform(0.01, 1.0, m),
        kv=rng.uniform(-0.5, 2.0, m),
        ka=rng.uniform(-2.0, 1.5, m),
        lag=rng.uniform(0.1, 0.8, m),
        time_gap=rng.uniform(0.0, 2.0, m),
        standstill=np.full(m, 5.0),
    )
    routh = stable_without_delay(cat)
    assert 0 < routh.sum() < m  # both kinds present
    assert np.array_equal(stability_spectral(cat, 0.0).stable, routh)
    assert np.array_equal(stability_lambertw(cat, 0.0).stable, routh)


def test_delay_margin_is_where_the_spectral_abscissa_crosses_zero(catalogue):
    # Two independent routes: the crossing-frequency formula (a cubic in ω²)
    # and the collocation roots. Just below the margin the set is stable; just
    # above, exactly one conjugate pair is in the right half plane, at ≈ ±iω*.
    sub = catalogue.subset(np.arange(0, 334, 23))
    m = delay_margin(sub)
    # With ks > 0 the ω² cubic ends in -ks² < 0, so it has a positive root:
    # no ACC set is stable for every delay.
    assert np.isfinite(m.margin).all()
    for i in range(len(sub)):
        one = sub.subset(np.array([i]))
        below = stability_spectral(one, m.margin[i] * (1 - 1e-4))
        above = stability_spectral(one, m.margin[i] * (1 + 1e-4))
        assert below.stable[0] and not above.stable[0]
        rhp = above.roots.right_half_plane(0)
        assert len(rhp) == 2
        assert np.abs(rhp.imag).max() == pytest.approx(m.crossing_frequency[i], rel=1e-3)
        # The crossing root itself: p(iω*) = 0 at θ = margin (relative residual).
        p, _, scale = quasi_polynomial(one, np.array([[1j * m.crossing_frequency[i]]]), m.margin[i])
        assert abs(p[0, 0]) <= 1e-12 * scale[0, 0]


@pytest.mark.parametrize("delay", [0.3, 0.5, 1.0])
def test_catalogue_stability_is_exactly_margin_above_delay(catalogue, delay):
    # No stability switches on the default catalogue: a set is stable at θ iff
    # its margin (crossing formula) exceeds θ (collocation verdict).
    m = delay_margin(catalogue)
    assert np.array_equal(stability_spectral(catalogue, delay).stable, m.margin > delay)


def test_unstable_set_without_delay_is_a_clear_error():
    cat = ParameterCatalogue(
        ks=[0.26, 0.26],
        kv=[0.71, 0.71],
        ka=[-1.31, 1.5],
        lag=[0.37, 0.37],
        time_gap=[1.18, 1.18],
        standstill=[7.64, 7.64],
    )
    with pytest.raises(ParameterError, match=r"set 1 \(ks=0.26.*ka=1.5.*\) is unstable without delay"):
        require_stable_without_delay(cat)
    with pytest.raises(ParameterError, match="unstable without delay"):
        delay_margin(cat)


def test_bad_delay_and_method():
    cat = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    with pytest.raises(ParameterError, match="delay must be >= 0 s"):
        stability_lambertw(cat, -0.3)
    with pytest.raises(ParameterError, match="method must be"):
        stability(cat, 0.3, "newton")


def test_a_failed_branch_is_listed_with_the_reason(catalogue):
    # Default catalogue at θ = 1.5 s: set 171's branch 1 is not found by any
    # start (measured). The triple the continuation follows crosses into the
    # range of W_2 between θ = 1.2 and 1.25 s, so no continuation in θ reaches
    # a branch-1 solution. The set must be listed, naming branch 1 and its
    # residual, while the solved branches still hold the rightmost root.
    sp, lw, row = compare_at(catalogue.subset(np.array([171])), 1.5)
    (d,) = row.disagreements
    assert d.kind == "lambertw incomplete"
    assert d.explanation.startswith("branch 1 failed: Newton stopped") and "residual" in d.explanation
    assert not lw.complete[0] and np.isnan(lw.solutions[1].S).all()
    assert lw.rightmost_real[0] == pytest.approx(sp.rightmost_real[0], abs=1e-9)


def test_adaptive_continuation_follows_a_branch_equal_steps_lose(catalogue):
    # Set 128's principal branch at θ = 1.5 s: Newton from the commuting and
    # identity starts fails, and a continuation in 64 equal steps loses the
    # branch on the way (measured); with the step halved after a failure it
    # arrives. Independent check: the three eigenvalues of S_0 are roots of
    # the quasi-polynomial found by the spectral method (Chebyshev collocation).
    sub = catalogue.subset(np.array([128]))
    system = delay_system(sub)
    solution = solve_branch_rank_one(system.A, system.B, system.K, 1.5, 0)
    assert solution.success[0] and solution.residual[0] <= RESIDUAL_TOL
    assert "continuation" in solution.message[0]
    spectral_roots = stability_spectral(sub, 1.5).roots.roots[0]
    spectral_roots = spectral_roots[np.isfinite(spectral_roots)]
    for root in solution.eigenvalues[0]:
        assert np.min(np.abs(spectral_roots - root)) <= 1e-8 * (1 + abs(root))


def test_a_missed_root_is_listed_with_its_branch(catalogue):
    # Without the delay continuation (Newton from the commuting and identity
    # starts, as in the literature) set 135 at θ = 3 s loses its principal
    # branch, and S_±1 hold a different pair than the rightmost one: the
    # rule's answer is wrong, and must be listed with the missed root's branch.
    sp, lw, row = compare_at(catalogue.subset(np.array([135])), 3.0, continuation_steps=0)
    (d,) = row.disagreements
    assert d.kind == "rightmost root"
    assert lw.rightmost_real[0] < sp.rightmost_real[0]
    assert "is in no S_k, k in [0, 1, -1]" in d.explanation and "gives a solution on branch" in d.explanation
    assert d.to_json()["spectral_rightmost"]["re"] == pytest.approx(sp.rightmost_real[0])


def test_lambertw_reports_which_branch_holds_the_rightmost_root(catalogue):
    lw = stability_lambertw(catalogue.subset(np.arange(10)), 0.3)
    assert set(lw.branch_of_rightmost) <= {0, 1, -1}
    assert lw.complete.all() and np.all(lw.max_residual <= RESIDUAL_TOL)


def test_a_method_without_an_answer_is_undecided_not_unstable():
    """θ = 100 s: every Lambert W branch fails (residuals ~1e100) while the spectral method finds
    the rightmost root; the Lambert W verdict is None and no agreement is counted."""
    sub = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    sp, lw, row = compare_at(sub, 100.0)
    assert sp.verdicts() == [False] and lw.verdicts() == [None]
    assert row.n_verdict_agree == 0 and len(row.disagreements) == 1
