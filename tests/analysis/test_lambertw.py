"""Matrix Lambert W and the branch solutions against published and closed-form values."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.special import lambertw

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import EXAMPLE_CONTROLLER
from acc_controller.validation import ParameterError
from analysis.engine.acc_dde import delay_system
from analysis.spectrum.lambertw import (
    RESIDUAL_TOL,
    LambertWError,
    batched_expm,
    branch_index,
    lambertw_residual,
    matrix_lambertw,
    rank_one_lambertw,
    solve_branch,
    solve_branch_rank_one,
)

# Asl & Ulsoy (2003), "Analysis of a system of linear delay differential
# equations", J. Dyn. Sys. Meas. Control 125, Example 1 (h = 1).
ASL_A = np.array([[-1.0, -3.0], [2.0, -5.0]])
ASL_AD = np.array([[1.66, -0.697], [0.93, -0.330]])
ASL_ROOTS = {
    0: [-1.0119, -1.9841],
    1: [-1.3990 + 5.0935j, -4.0558 + 4.4458j],
    -1: [-1.3990 - 5.0935j, -4.0558 - 4.4458j],
}


def _distance(a, b) -> float:
    """Largest distance from a root in ``a`` to the nearest in ``b`` (order-free comparison)."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a[:, None] - b[None, :]).min(axis=1).max())


def _example_system():
    return delay_system(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER))


@pytest.mark.parametrize("branch", [0, 1, -1])
def test_asl_ulsoy_example_to_four_decimals(branch):
    # Reference: the published eigenvalues of S_k (four decimals); rounding to
    # four decimals is the published precision.
    sol = solve_branch(ASL_A, ASL_AD, 1.0, branch).raise_if_failed()
    assert sol.method == "eigendecomposition"
    got = sorted(np.round(sol.eigenvalues[0], 4), key=lambda z: -z.real)
    assert got == pytest.approx(ASL_ROOTS[branch], abs=5e-5)
    assert sol.residual[0] <= RESIDUAL_TOL


@pytest.mark.parametrize(
    ("a", "b", "delay", "branch"),
    [
        (-1.0, -0.5, 1.0, 0),
        (-1.0, -0.5, 1.0, 1),
        (0.5, -2.0, 0.3, 0),
        (0.5, -2.0, 0.3, -2),
        (-2.0, 1.0, 0.7, 3),
    ],
)
def test_scalar_branches_match_scipy_lambertw(a, b, delay, branch):
    # Closed form for x' = a x + b x(t-θ): s_k = a + W_k(bθ e^{-aθ})/θ.
    # Newton stops at ||F|| ~ 1e-14, so 1e-11 relative covers its round-off.
    expected = a + lambertw(b * delay * np.exp(-a * delay), branch) / delay
    full = solve_branch(np.array([[a]]), np.array([[b]]), delay, branch).raise_if_failed()
    rank1 = solve_branch_rank_one(np.array([[a]]), np.array([b]), np.array([1.0]), delay, branch)
    rank1.raise_if_failed()
    assert full.eigenvalues[0, 0] == pytest.approx(expected, rel=1e-11)
    assert rank1.eigenvalues[0, 0] == pytest.approx(expected, rel=1e-11)


@pytest.mark.parametrize("branch", [0, 1, -2])
def test_commuting_matrices_have_the_closed_form(branch):
    # Diagonal A and Ad commute: S_k = A + W_k(Ad θ e^{-Aθ})/θ entrywise.
    A, Ad, delay = np.diag([-1.0, 0.4]), np.diag([0.8, -1.5]), 0.6
    expected = np.diag(A) + lambertw(np.diag(Ad) * delay * np.exp(-np.diag(A) * delay), branch) / delay
    sol = solve_branch(A, Ad, delay, branch).raise_if_failed()
    assert _distance(sol.eigenvalues[0], expected) <= 1e-11 * np.abs(expected).max()


@pytest.mark.parametrize("delay", [1e-3, 1e-4, 1e-5])
def test_principal_branch_tends_to_a_plus_bk(delay):
    # Expanding S = A + BK e^{-Sθ} in θ: S = S0 + θ S1 + θ² S2 + O(θ³) with
    # S0 = A + BK, S1 = -BK S0, S2 = BK (BK S0 + S0²/2). So S_0 → A + BK at
    # rate ‖S1‖θ, and the first-order remainder over θ² tends to S2; the O(θ)
    # correction is below 2 % of ‖S2‖ for θ <= 1e-3 with these gains.
    sy = _example_system()
    S = solve_branch_rank_one(sy.A, sy.B, sy.K, delay, 0).raise_if_failed().S[0]
    BK, S0 = sy.Ad[0], sy.A[0] + sy.Ad[0]
    S1 = -BK @ S0
    S2 = BK @ (BK @ S0 + 0.5 * S0 @ S0)
    assert np.linalg.norm(S - S0) <= 1.01 * delay * np.linalg.norm(S1)
    remainder = (S - S0 - delay * S1) / delay**2
    assert np.linalg.norm(remainder - S2) <= 0.02 * np.linalg.norm(S2)


def test_zero_delay_gives_a_plus_ad_and_no_other_branch():
    sy = _example_system()
    s0 = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.0, 0)
    s1 = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.0, 1)
    assert np.array_equal(s0.S[0].real, sy.A[0] + sy.Ad[0]) and s0.success[0]
    assert not s1.success[0] and "does not exist at zero delay" in s1.message[0]
    assert np.isnan(s1.S).all()


@pytest.mark.parametrize("branch", [0, 1, -1])
def test_acc_rank_one_path_solves_and_checks_its_residual(branch):
    # The residual is recomputed here with scipy's expm, independently of the
    # solver's own (batched Padé) exponential.
    sy = _example_system()
    sol = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.3, branch).raise_if_failed()
    S = sol.S[0]
    independent = np.linalg.norm(S - sy.A[0] - sy.Ad[0] @ expm(-0.3 * S))
    assert independent <= RESIDUAL_TOL
    # Each eigenvalue is a characteristic root: T_L s³ + s² - e^{-sθ}(ka s² - (kv + τks)s - ks) = 0.
    c = EXAMPLE_CONTROLLER
    s = sol.eigenvalues[0]
    p = c.lag * s**3 + s**2 - np.exp(-0.3 * s) * (c.ka * s**2 - (c.kv + c.time_gap * c.ks) * s - c.ks)
    assert np.abs(p).max() <= 1e-10
    # The branch is built in: trace(θ(S - A)) = W_k(μ) lies in branch k's range.
    assert int(branch_index(np.array(0.3 * np.trace(S - sy.A[0])))) == branch


def test_general_entry_point_sends_rank_one_delay_matrices_to_the_closed_form():
    sy = _example_system()
    general = solve_branch(sy.A, sy.Ad, 0.3, 1).raise_if_failed()
    direct = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.3, 1).raise_if_failed()
    assert general.method == "rank-one"
    assert _distance(general.eigenvalues[0], direct.eigenvalues[0]) <= 1e-10


def test_negative_branch_is_the_conjugate_for_real_systems():
    # W_{-k}(z̄) = conj W_k(z): for real A, BK the solutions mirror.
    sy = _example_system()
    plus = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.3, 1).raise_if_failed()
    minus = solve_branch_rank_one(sy.A, sy.B, sy.K, 0.3, -1).raise_if_failed()
    assert minus.S[0] == pytest.approx(np.conj(plus.S[0]), abs=1e-12)


def test_a_failed_solve_is_reported_not_returned():
    # No Newton iterations and no fallback starts: the commuting start of a
    # non-commuting system is not a solution, and must not be passed off as one.
    sol = solve_branch(ASL_A, ASL_AD, 1.0, 0, max_iter=0, Q0=expm(-ASL_A))
    assert not sol.success[0]
    assert np.isnan(sol.S).all() and np.isnan(sol.eigenvalues).all()
    assert sol.residual[0] > RESIDUAL_TOL and "residual" in sol.message[0]
    with pytest.raises(LambertWError, match="branch 0 .* failed for 1 of 1"):
        sol.raise_if_failed()


def test_rank_one_closed_form_satisfies_the_defining_identity():
    # W e^W = H is the definition of a matrix Lambert W.
    b, q = np.array([0.3, -1.2, 0.5]), np.array([0.7, 0.1, -0.4])
    H = np.outer(b, q)
    for branch in (0, 1, -1):
        W = rank_one_lambertw(b, q, branch)
        assert W @ expm(W) == pytest.approx(H, abs=1e-13)


def test_rank_one_with_zero_trace_exists_only_on_the_principal_branch():
    b, q = np.array([1.0, 0.0]), np.array([0.0, 1.0])  # H nilpotent, μ = 0
    assert rank_one_lambertw(b, q, 0) == pytest.approx(np.outer(b, q))
    with pytest.raises(LambertWError, match="trace 0"):
        rank_one_lambertw(b, q, 1)


def test_eigendecomposition_lambertw_satisfies_the_identity_and_refuses_bad_matrices():
    rng = np.random.default_rng(3)
    H = rng.standard_normal((4, 3, 3))
    for branch in (0, 2):
        W = matrix_lambertw(H, branch)
        assert np.einsum("mij,mjk->mik", W, expm(W)) == pytest.approx(H, abs=1e-11)
    with pytest.raises(LambertWError, match="without zero eigenvalues"):
        matrix_lambertw(np.diag([1.0, 0.0]), 1)
    with pytest.raises(LambertWError, match="diagonalizable"):
        matrix_lambertw(np.array([[1.0, 1.0], [0.0, 1.0]]), 0)


def test_batched_expm_matches_scipy():
    # scipy.linalg.expm is the reference; 1e-12 relative allows for the
    # different scaling choices of two Padé implementations.
    rng = np.random.default_rng(7)
    X = 4 * (rng.standard_normal((50, 3, 3)) + 1j * rng.standard_normal((50, 3, 3)))
    ref = expm(X)
    assert np.abs(batched_expm(X) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_residual_is_zero_for_a_known_solution():
    # Scalar: s = a + W_0(bθe^{-aθ})/θ solves s - a - b e^{-sθ} = 0.
    a, b, th = -1.0, 0.5, 0.8
    s = a + lambertw(b * th * np.exp(-a * th)) / th
    assert lambertw_residual(np.array([[s]]), np.array([[a]]), np.array([[b]]), th) <= 1e-14


@pytest.mark.parametrize(
    ("delay", "message"),
    [(-0.1, "delay must be >= 0 s"), (float("nan"), "delay must be >= 0 s"), ("0.3", "number of seconds")],
)
def test_bad_delay_is_refused(delay, message):
    with pytest.raises(ParameterError, match=message):
        solve_branch(ASL_A, ASL_AD, delay)


def test_non_finite_matrices_are_refused():
    with pytest.raises(ParameterError, match="A must be finite"):
        solve_branch(np.array([[np.nan]]), np.array([[1.0]]), 0.3)


@pytest.mark.parametrize("branch", [-3, 0, 2, 5])
def test_branch_index_recovers_the_branch(branch):
    # By definition W_k(z) lies in the range of branch k.
    w = lambertw(0.7 - 2.0j, branch)
    assert int(branch_index(np.array(w))) == branch
