"""Characteristic roots of a delay equation by Chebyshev collocation and Newton refinement.

The independent root finder the Lambert W method is held against. For
``x'(t) = A x(t) + Ad x(t - θ)`` the infinitesimal generator of the solution
semigroup acts on functions ``φ`` on ``[-θ, 0]`` as ``φ ↦ φ'`` with the domain
condition ``φ'(0) = A φ(0) + Ad φ(-θ)``; its eigenvalues are exactly the
characteristic roots. Breda, Maset & Vermiglio (2005, SIAM J. Sci. Comput.
27(2), 482-495) collocate it at the N + 1 Chebyshev extremal points of
``[-θ, 0]``: the eigenvalues of the resulting matrix converge to the roots
spectrally fast, the rightmost first. Every eigenvalue in the disc where the
collocation is trusted is then refined by Newton's method on the
characteristic function -- for the ACC follower the scalar quasi-polynomial
of :func:`analysis.engine.acc_dde.quasi_polynomial`, in general ``det Δ(s)`` -- and
accepted only when its relative residual is below :data:`ROOT_RTOL`.

Completeness. A root with ``Re s >= σ`` is an eigenvalue of
``A + Ad e^{-sθ}``, so ``|s| <= R(σ) = ‖A‖₂ + ‖Ad‖₂ e^{-σθ}``. The
collocation is trusted in ``|s| <= ρ N / θ`` (:data:`TRUST_FACTOR` ρ; measured
relative eigenvalue errors below 1e-8 there for N >= 16). The number of nodes
is raised until ``R(σ̂) <= ρ N/θ`` for the rightmost refined root σ̂; then no
root to the right of σ̂ can be missing, and σ̂ is the spectral abscissa.

When ``Ad`` has rank one (``Ad = b kᵀ``) only the scalar ``kᵀx`` is delayed,
and the generator is collocated on ``C^n × C([-θ, 0))`` for that scalar alone:
a matrix of size ``n + N`` instead of ``n(N + 1)``, with the same spectrum in
the limit. :func:`acc_characteristic_roots` uses that form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.validation import require_delay
from analysis.engine.acc_dde import delay_system, quasi_polynomial

__all__ = [
    "CharacteristicRoots",
    "TRUST_FACTOR",
    "ROOT_RTOL",
    "chebyshev_differentiation",
    "collocation_matrix",
    "collocation_matrix_rank_one",
    "root_radius_bound",
    "characteristic_roots",
    "acc_characteristic_roots",
    "spectral_abscissa",
    "right_half_plane_roots",
]

#: Collocation eigenvalues are trusted (and refined) in ``|s| <= TRUST_FACTOR·N/θ``.
TRUST_FACTOR = 0.5
#: A refined root is accepted when ``|p(s)|`` is below this fraction of the size of its terms.
ROOT_RTOL = 1e-10
#: Fewest collocation nodes used.
MIN_NODES = 16
#: Default cap on collocation nodes.
MAX_NODES = 800
_NEWTON_ITER = 40


@dataclass(frozen=True)
class CharacteristicRoots:
    """Characteristic roots of M systems at one delay.

    Attributes
    ----------
    delay : float
        θ (s).
    roots : numpy.ndarray
        Complex, shape ``(M, R)``: every root with ``|s| <= radius``, sorted
        by decreasing real part (then increasing ``|Im s|``, positive first);
        rows padded with NaN.
    residual : numpy.ndarray
        Relative residual of each root (``|p(s)|`` over the sum of the
        moduli of its terms), shape ``(M, R)``; NaN in the padding.
    abscissa : numpy.ndarray
        Spectral abscissa (rightmost real part, 1/s), shape ``(M,)``.
    radius : numpy.ndarray
        Radius (1/s) of the disc where the collocation is trusted, shape ``(M,)``.
    complete : numpy.ndarray
        Bool, shape ``(M,)``: the bound ``R(abscissa) <= radius`` holds, so
        no root right of ``abscissa`` is missing.
    n_nodes : numpy.ndarray
        Collocation nodes used per set, shape ``(M,)``.
    """

    delay: float
    roots: np.ndarray
    residual: np.ndarray
    abscissa: np.ndarray
    radius: np.ndarray
    complete: np.ndarray
    n_nodes: np.ndarray

    def __len__(self) -> int:
        return int(self.abscissa.shape[0])

    @property
    def count(self) -> np.ndarray:
        """Number of roots per set, shape ``(M,)``."""
        return np.isfinite(self.roots).sum(axis=-1)

    @property
    def rightmost(self) -> np.ndarray:
        """The rightmost root of each set (of a pair, the one with ``Im >= 0``), shape ``(M,)``."""
        return self.roots[:, 0]

    def of_set(self, i: int) -> np.ndarray:
        """The roots of set ``i``, shape ``(r,)``."""
        row = self.roots[i]
        return row[np.isfinite(row)]

    def right_half_plane(self, i: int) -> np.ndarray:
        """The roots of set ``i`` with ``Re s > 0``, shape ``(r,)``."""
        row = self.of_set(i)
        return row[row.real > 0]


# ----------------------------------------------------------------------------- collocation


def chebyshev_differentiation(n_nodes: int, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev extremal nodes on ``[-θ, 0]`` and their differentiation matrix.

    Parameters
    ----------
    n_nodes : int
        N: the nodes are ``η_j = θ (cos(πj/N) - 1)/2``, ``j = 0..N`` (``η_0 = 0``,
        ``η_N = -θ``).
    delay : float
        θ (s), ``> 0``.

    Returns
    -------
    nodes : numpy.ndarray
        Shape ``(N + 1,)``.
    D : numpy.ndarray
        Shape ``(N + 1, N + 1)``: ``(D f)_i = p'(η_i)`` for the interpolating
        polynomial ``p`` of the values ``f_j`` (Trefethen 2000, *Spectral
        Methods in MATLAB*, program ``cheb``), scaled to ``[-θ, 0]``.

    Examples
    --------
    >>> nodes, D = chebyshev_differentiation(8, 2.0)
    >>> bool(np.allclose(D @ nodes**3, 3 * nodes**2))
    True
    """
    N = int(n_nodes)
    j = np.arange(N + 1)
    x = np.cos(np.pi * j / N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** j
    dx = x[:, None] - x[None, :]
    D = np.outer(c, 1.0 / c) / (dx + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return delay * (x - 1.0) / 2.0, D * (2.0 / delay)


def collocation_matrix(A: np.ndarray, Ad: np.ndarray, delay: float, n_nodes: int) -> np.ndarray:
    """The collocated generator of Breda, Maset & Vermiglio, shape ``(M, n(N+1), n(N+1))``.

    Unknowns ``[φ(η_0), ..., φ(η_N)]``; the first block row is the domain
    condition ``A φ(0) + Ad φ(-θ)``, the others ``(D ⊗ I_n) φ`` at ``η_1..η_N``.
    """
    A = np.asarray(A, dtype=float)
    Ad = np.asarray(Ad, dtype=float)
    M, n, _ = A.shape
    _, D = chebyshev_differentiation(n_nodes, delay)
    N = int(n_nodes)
    L = np.zeros((M, n * (N + 1), n * (N + 1)))
    L[:, :n, :n] = A
    L[:, :n, n * N :] += Ad
    L[:, n:, :] = np.kron(D[1:], np.eye(n))[None]
    return L


def collocation_matrix_rank_one(
    A: np.ndarray, b: np.ndarray, k: np.ndarray, delay: float, n_nodes: int
) -> np.ndarray:
    """The collocated generator for ``Ad = b kᵀ``, shape ``(M, n + N, n + N)``.

    Unknowns ``[x, z(η_1), ..., z(η_N)]`` with ``z = kᵀx`` the delayed
    scalar and ``z(η_0) = kᵀx``: rows ``A x + b z(-θ)`` and
    ``D_{i0} kᵀx + Σ_{j>=1} D_{ij} z(η_j)``.
    """
    A = np.asarray(A, dtype=float)
    M, n, _ = A.shape
    _, D = chebyshev_differentiation(n_nodes, delay)
    N = int(n_nodes)
    L = np.zeros((M, n + N, n + N))
    L[:, :n, :n] = A
    L[:, :n, n + N - 1] = b
    L[:, n:, :n] = D[1:, 0][None, :, None] * np.asarray(k)[:, None, :]
    L[:, n:, n:] = D[1:, 1:][None]
    return L


def root_radius_bound(A: np.ndarray, Ad: np.ndarray, delay: float, sigma: np.ndarray) -> np.ndarray:
    """``R(σ) = ‖A‖₂ + ‖Ad‖₂ e^{-σθ}``: every root with ``Re s >= σ`` has ``|s| <= R(σ)``.

    Shapes: ``A``, ``Ad`` ``(M, n, n)``, ``sigma`` ``(M,)``; returns ``(M,)``.
    """
    a = np.linalg.norm(A, ord=2, axis=(-2, -1))
    ad = np.linalg.norm(Ad, ord=2, axis=(-2, -1))
    with np.errstate(over="ignore"):
        return a + ad * np.exp(-np.asarray(sigma, dtype=float) * delay)


# ----------------------------------------------------------------------------- refinement


def _newton_scalar(value_fn, s0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Newton on a scalar characteristic function, vectorized; returns (s, relative residual)."""
    s = np.array(s0, dtype=complex)
    active = np.isfinite(s)
    for _ in range(_NEWTON_ITER):
        if not active.any():
            break
        f, df, _ = value_fn(s)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            step = np.where(active, f / df, 0.0)
        step = np.where(np.isfinite(step), step, np.nan)
        s = np.where(active, s - step, s)
        active &= np.isfinite(s) & (np.abs(step) > 1e-14 * (1 + np.abs(s)))
    f, _, scale = value_fn(s)
    with np.errstate(invalid="ignore", divide="ignore"):
        residual = np.abs(f) / scale
    return s, residual


def _det_value(A, Ad, delay):
    """Newton data for ``det Δ(s)``, in the form of :func:`analysis.engine.acc_dde.quasi_polynomial`.

    The step ``f/f' = 1/trace(Δ⁻¹Δ')``; the "value" is ``σ_min(Δ(s))`` and the
    scale ``|s| + ‖A‖₂ + ‖Ad‖₂ |e^{-sθ}|``, so value/scale is a relative residual.
    """
    n = A.shape[-1]
    ident = np.eye(n)
    norm_a = np.linalg.norm(A, ord=2, axis=(-2, -1))[:, None]
    norm_ad = np.linalg.norm(Ad, ord=2, axis=(-2, -1))[:, None]

    def value_fn(s):
        with np.errstate(over="ignore", invalid="ignore"):
            ez = np.exp(-s * delay)
            e = ez[..., None, None]
            Dl = s[..., None, None] * ident - A[:, None] - Ad[:, None] * e
            dD = ident + delay * Ad[:, None] * e
            finite = np.isfinite(Dl).all(axis=(-2, -1))
            Dl = np.where(finite[..., None, None], Dl, ident)
            sv = np.linalg.svd(Dl, compute_uv=False)
            singular = sv[..., -1] <= 1e-15 * np.maximum(sv[..., 0], 1e-300)
            safe = np.where(singular[..., None, None], ident, Dl)
            tr = np.trace(np.linalg.solve(safe, dD), axis1=-2, axis2=-1)
            scale = np.abs(s) + norm_a + norm_ad * np.abs(ez)
        value = np.where(finite, sv[..., -1] + 0j, np.nan)
        deriv = np.where(finite & ~singular, value * tr, np.inf)
        return value, deriv, scale

    return value_fn


def _dedupe_sort(s: np.ndarray, residual: np.ndarray, keep: np.ndarray):
    """Drop rejected and duplicate roots, sort each row, pad with NaN."""
    s = np.where(keep, s, np.nan)
    tol = 1e-7 * (1 + np.abs(s))
    close = np.abs(s[:, :, None] - s[:, None, :]) <= tol[:, :, None]
    earlier = np.tril(np.ones(close.shape[-1], dtype=bool), -1)
    dup = (close & earlier[None]).any(axis=-1)
    s = np.where(dup, np.nan, s)
    key_re = np.where(np.isfinite(s), -s.real, np.inf)
    key_im = np.where(np.isfinite(s), np.abs(s.imag) - 1e-12 * np.sign(s.imag), np.inf)
    order = np.lexsort((key_im, key_re), axis=-1)
    residual = np.take_along_axis(np.where(np.isfinite(s), residual, np.nan), order, axis=-1)
    s = np.take_along_axis(s, order, axis=-1)
    width = max(int(np.isfinite(s).sum(axis=-1).max(initial=0)), 1)
    return s[:, :width], np.where(np.isfinite(s[:, :width]), residual[:, :width], np.nan)


def _solve(build, value_fn_of, A, Ad, delay, n_nodes, radius, max_nodes, extra_bound=None):
    """Adaptive collocation + refinement for M systems (delay > 0)."""
    M = A.shape[0]
    radius = np.broadcast_to(np.asarray(0.0 if radius is None else radius, dtype=float), (M,))

    def bound(sigma, idx):
        r = root_radius_bound(A[idx], Ad[idx], delay, sigma)
        if extra_bound is not None:
            r = np.minimum(r, extra_bound(sigma, idx))
        return r

    if n_nodes is None:
        need0 = np.maximum(bound(np.zeros(M), np.arange(M)), radius)
        N = int(np.clip(np.ceil(need0.max() * delay / TRUST_FACTOR) + 2, MIN_NODES, max_nodes))
    else:
        N = int(n_nodes)
    rows: list = [None] * M
    pending = np.arange(M)
    while pending.size:
        L = build(pending, N)
        ev = np.linalg.eigvals(L)
        trusted = TRUST_FACTOR * N / delay
        cand = np.where(np.abs(ev) <= trusted, ev, np.nan)
        s, residual = _newton_scalar(value_fn_of(pending), cand)
        keep = np.isfinite(s) & (residual <= ROOT_RTOL) & (np.abs(s) <= trusted)
        s, residual = _dedupe_sort(s, residual, keep)
        abscissa = np.where(np.isfinite(s[:, 0]), s[:, 0].real, -np.inf)
        need = np.maximum(bound(abscissa, pending), radius[pending])
        complete = need <= trusted
        last = n_nodes is not None or N >= max_nodes
        done = complete | last
        for j in np.flatnonzero(done):
            i = pending[j]
            rows[i] = (s[j], residual[j], abscissa[j], trusted, bool(complete[j]), N)
        if last:
            break
        pending = pending[~done]
        if pending.size:
            N = int(min(max(np.ceil(need[~done].max() * delay / TRUST_FACTOR) + 2, 2 * N), max_nodes))
    width = max(len(r[0]) for r in rows)
    roots = np.full((M, width), np.nan + 0j)
    res = np.full((M, width), np.nan)
    for i, r in enumerate(rows):
        roots[i, : len(r[0])] = r[0]
        res[i, : len(r[1])] = r[1]
    return CharacteristicRoots(
        delay=float(delay),
        roots=roots,
        residual=res,
        abscissa=np.array([r[2] for r in rows]),
        radius=np.array([r[3] for r in rows]),
        complete=np.array([r[4] for r in rows]),
        n_nodes=np.array([r[5] for r in rows], dtype=int),
    )


def _zero_delay(A, Ad) -> CharacteristicRoots:
    ev = np.linalg.eigvals(A + Ad)
    s, residual = _dedupe_sort(ev, np.zeros(ev.shape), np.ones(ev.shape, dtype=bool))
    M = A.shape[0]
    return CharacteristicRoots(
        delay=0.0,
        roots=s,
        residual=residual,
        abscissa=s[:, 0].real,
        radius=np.full(M, np.inf),
        complete=np.ones(M, dtype=bool),
        n_nodes=np.zeros(M, dtype=int),
    )


def characteristic_roots(
    A: np.ndarray,
    Ad: np.ndarray,
    delay: float,
    *,
    n_nodes: int | None = None,
    radius: float | np.ndarray | None = None,
    max_nodes: int = MAX_NODES,
) -> CharacteristicRoots:
    """Roots of ``det(sI - A - Ad e^{-sθ}) = 0`` for M systems (full collocation).

    Parameters
    ----------
    A, Ad : numpy.ndarray
        Shape ``(M, n, n)`` or ``(n, n)``.
    delay : float
        θ (s), ``>= 0``.
    n_nodes : int, optional
        Fixed number of Chebyshev nodes N; by default chosen (and raised) until
        the completeness bound holds (module docstring).
    radius : float or numpy.ndarray, optional
        Also return every root with ``|s| <= radius`` (1/s).
    max_nodes : int
        Cap on N.

    Returns
    -------
    CharacteristicRoots

    Examples
    --------
    Asl & Ulsoy (2003), Example 1 (h = 1):

    >>> A = np.array([[-1.0, -3.0], [2.0, -5.0]])
    >>> Ad = np.array([[1.66, -0.697], [0.93, -0.330]])
    >>> r = characteristic_roots(A, Ad, 1.0)
    >>> np.round(r.of_set(0)[:4], 4).tolist()
    [(-1.0119+0j), (-1.399+5.0935j), (-1.399-5.0935j), (-1.9841+0j)]
    """
    delay = require_delay(delay)
    A = np.asarray(A, dtype=float)
    Ad = np.asarray(Ad, dtype=float)
    if A.ndim == 2:
        A = A[None]
    if Ad.ndim == 2:
        Ad = Ad[None]
    A, Ad = np.broadcast_arrays(A, Ad)
    if delay == 0:
        return _zero_delay(A, Ad)
    return _solve(
        lambda idx, N: collocation_matrix(A[idx], Ad[idx], delay, N),
        lambda idx: _det_value(A[idx], Ad[idx], delay),
        A,
        Ad,
        delay,
        n_nodes,
        radius,
        max_nodes,
    )


def acc_characteristic_roots(
    catalogue: ParameterCatalogue,
    delay: float,
    *,
    n_nodes: int | None = None,
    radius: float | np.ndarray | None = None,
    max_nodes: int = MAX_NODES,
) -> CharacteristicRoots:
    """Characteristic roots of the ACC follower for every set of ``catalogue``.

    Rank-one collocation (``n + N`` unknowns) refined by Newton on the scalar
    quasi-polynomial ``T_L s³ + s² - e^{-sθ}(ka s² - (kv + τ ks) s - ks)``.
    Besides the generic bound, a root with ``Re s >= σ`` satisfies
    ``T_L r³ - (1 + E|ka|) r² - E|kv + τ ks| r - E ks <= 0`` with
    ``r = |s|``, ``E = e^{-σθ}``; the smaller of the two radii is used.
    Parameters as in :func:`characteristic_roots`.

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> r = acc_characteristic_roots(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER), 0.3)
    >>> bool(r.complete[0]), round(float(r.abscissa[0]), 4)
    (True, -0.2335)
    """
    delay = require_delay(delay)
    system = delay_system(catalogue)
    A, Ad = system.A, system.Ad
    if delay == 0:
        return _zero_delay(A, Ad)
    lag = catalogue.lag
    c = np.abs(catalogue.kv + catalogue.time_gap * catalogue.ks)

    def poly_bound(sigma, idx):
        with np.errstate(over="ignore"):
            E = np.exp(-sigma * delay)
        coeff = np.stack(
            [lag[idx], -(1 + E * np.abs(catalogue.ka[idx])), -E * c[idx], -E * np.abs(catalogue.ks[idx])],
            axis=-1,
        )
        coeff = coeff / coeff[:, :1]
        comp = np.zeros((len(idx), 3, 3))
        comp[:, 0, :] = -coeff[:, 1:]
        comp[:, 1, 0] = comp[:, 2, 1] = 1.0
        good = np.isfinite(comp).all(axis=(1, 2))
        r = np.full(len(idx), np.inf)
        if good.any():
            ev = np.linalg.eigvals(comp[good])
            r[good] = np.where(np.abs(ev.imag) < 1e-9 * (1 + np.abs(ev)), ev.real, -np.inf).max(axis=-1)
        return r

    def value_fn_of(idx):
        sub = catalogue.subset(idx)
        return lambda s: quasi_polynomial(sub, s, delay)

    return _solve(
        lambda idx, N: collocation_matrix_rank_one(A[idx], system.B[idx], system.K[idx], delay, N),
        value_fn_of,
        A,
        Ad,
        delay,
        n_nodes,
        radius,
        max_nodes,
        extra_bound=poly_bound,
    )


def spectral_abscissa(catalogue: ParameterCatalogue, delay: float) -> np.ndarray:
    """Rightmost real part (1/s) of the characteristic roots of each set, shape ``(M,)``."""
    return acc_characteristic_roots(catalogue, delay).abscissa


def right_half_plane_roots(catalogue: ParameterCatalogue, delay: float) -> list[np.ndarray]:
    """Per set, the characteristic roots with ``Re s > 0`` (empty when stable)."""
    roots = acc_characteristic_roots(catalogue, delay)
    return [roots.right_half_plane(i) for i in range(len(roots))]
