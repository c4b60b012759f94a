"""Chebyshev collocation + Newton roots against published, closed-form and polynomial roots."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import lambertw

from acc_controller.catalogue import ParameterCatalogue, characteristic_coefficients_no_delay
from acc_controller.parameters import EXAMPLE_CONTROLLER
from acc_controller.validation import ParameterError
from analysis.engine.acc_dde import delay_system, quasi_polynomial
from analysis.spectrum.spectral import (
    ROOT_RTOL,
    acc_characteristic_roots,
    characteristic_roots,
    chebyshev_differentiation,
    right_half_plane_roots,
    spectral_abscissa,
)
from sumo_scenarios.files import load_catalogue


def _distance(a, b) -> float:
    """Largest distance from a root in ``a`` to the nearest in ``b``."""
    a, b = np.asarray(a), np.asarray(b)
    return float(np.abs(a[:, None] - b[None, :]).min(axis=1).max())


@pytest.fixture(scope="module")
def catalogue():
    return load_catalogue()


def test_chebyshev_differentiation_is_exact_on_polynomials():
    # Differentiating the interpolant of a degree-N polynomial is exact.
    nodes, D = chebyshev_differentiation(10, 0.3)
    assert nodes[0] == 0.0 and nodes[-1] == pytest.approx(-0.3)
    f = 2 * nodes**10 - nodes**3 + 1
    assert D @ f == pytest.approx(20 * nodes**9 - 3 * nodes**2, abs=1e-9)


def test_asl_ulsoy_roots_by_collocation():
    # Reference: Asl & Ulsoy (2003), Example 1, the rightmost roots to four decimals.
    A = np.array([[-1.0, -3.0], [2.0, -5.0]])
    Ad = np.array([[1.66, -0.697], [0.93, -0.330]])
    roots = characteristic_roots(A, Ad, 1.0)
    published = {-1.0119, -1.9841, -1.3990 + 5.0935j, -1.3990 - 5.0935j, -4.0558 + 4.4458j, -4.0558 - 4.4458j}
    assert roots.complete[0]
    found = {complex(round(z.real, 4), round(z.imag, 4)) for z in roots.of_set(0)}
    assert published <= found
    assert roots.abscissa[0] == pytest.approx(-1.0119, abs=5e-5)


@pytest.mark.parametrize(("a", "b", "delay"), [(-1.0, -0.5, 1.0), (0.5, -2.0, 0.3), (-2.0, 1.5, 0.7)])
def test_scalar_roots_are_the_lambertw_branches(a, b, delay):
    # x' = a x + b x(t-θ) has exactly the roots a + W_k(bθe^{-aθ})/θ, k ∈ Z.
    roots = characteristic_roots(np.array([[a]]), np.array([[b]]), delay, radius=60.0).of_set(0)
    roots = roots[np.abs(roots) <= 60.0]
    branches = np.array([a + lambertw(b * delay * np.exp(-a * delay), k) / delay for k in range(-40, 41)])
    inside = branches[np.abs(branches) <= 60.0]
    # Both ways: every closed-form root in the disc is found and nothing else.
    assert _distance(inside, roots) <= 1e-9 * 60
    assert _distance(roots, inside) <= 1e-9 * 60
    assert len(roots) == len(inside)


def test_rank_one_collocation_matches_the_full_generator(catalogue):
    # Two discretisations of the same generator (n + N and n(N + 1) unknowns),
    # each refined by Newton on a different function (scalar quasi-polynomial
    # vs det Δ): they must give the same roots in the shared disc.
    sub = catalogue.subset(np.arange(0, 334, 17))
    sy = delay_system(sub)
    reduced = acc_characteristic_roots(sub, 0.3, radius=40.0)
    full = characteristic_roots(sy.A, sy.Ad, 0.3, radius=40.0)
    for i in range(len(sub)):
        a, b = reduced.of_set(i), full.of_set(i)
        a, b = a[np.abs(a) <= 40], b[np.abs(b) <= 40]
        assert len(a) == len(b)
        assert _distance(a, b) <= 1e-9 * 40


def test_zero_delay_roots_are_the_routh_cubic(catalogue):
    # θ = 0: the roots of T_L s³ + (1 - ka) s² + (kv + τ ks) s + ks (numpy.roots).
    sub = catalogue.subset(np.arange(5))
    roots = acc_characteristic_roots(sub, 0.0)
    coeff = characteristic_coefficients_no_delay(sub)
    for i in range(5):
        assert _distance(np.roots(coeff[i]), roots.of_set(i)) <= 1e-10


def test_quasi_polynomial_is_the_determinant(catalogue):
    # docs/design.md §5.1: det(sI - A - BK e^{-sθ}) = p(s)/T_L, checked at random s.
    sub = catalogue.subset(np.arange(4))
    sy = delay_system(sub)
    rng = np.random.default_rng(0)
    s = rng.standard_normal((4, 6)) * 3 + 1j * rng.standard_normal((4, 6)) * 3
    p, dp, _ = quasi_polynomial(sub, s, 0.3)
    e = np.exp(-0.3 * s)[..., None, None]
    det = np.linalg.det(s[..., None, None] * np.eye(3) - sy.A[:, None] - sy.Ad[:, None] * e)
    assert p / sub.lag[:, None] == pytest.approx(det, rel=1e-12)
    # and p' is its derivative (central difference, error O(h²) ~ 1e-10)
    h = 1e-5
    fd = (quasi_polynomial(sub, s + h, 0.3)[0] - quasi_polynomial(sub, s - h, 0.3)[0]) / (2 * h)
    assert dp == pytest.approx(fd, rel=1e-7)


@pytest.mark.parametrize("delay", [0.1, 0.3, 1.0])
def test_catalogue_roots_are_refined_and_complete(catalogue, delay):
    roots = acc_characteristic_roots(catalogue, delay)
    assert roots.complete.all()
    assert np.nanmax(roots.residual) <= ROOT_RTOL
    # every returned root satisfies the quasi-polynomial to round-off
    p, _, scale = quasi_polynomial(catalogue, np.nan_to_num(roots.roots, nan=0.0), delay)
    finite = np.isfinite(roots.roots)
    assert (np.abs(p[finite]) / scale[finite]).max() <= ROOT_RTOL
    assert np.array_equal(spectral_abscissa(catalogue, delay), roots.abscissa)


def test_nodes_are_raised_for_long_delays():
    # At θ = 3 s the completeness bound needs more than the 16 starting nodes.
    cat = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    roots = acc_characteristic_roots(cat, 3.0)
    assert roots.complete[0] and roots.n_nodes[0] > 16
    rhp = right_half_plane_roots(cat, 3.0)[0]
    # unstable at 3 s (delay margin 0.88 s): a conjugate pair at least
    assert len(rhp) >= 2 and np.all(rhp.real > 0)
    assert _distance(rhp, np.conj(rhp)) <= 1e-10


def test_negative_delay_is_refused():
    cat = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    with pytest.raises(ParameterError, match="delay must be >= 0 s"):
        acc_characteristic_roots(cat, -0.1)
