"""Vectorized bracketed root finding and the gap measures built on it.

Newton steps safeguarded by bisection inside a sign-changing bracket: each
element converges to ``xtol`` independently; all elements are evaluated in
one call per iteration, so the cost is a few vectorized evaluations.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["bracketed_newton", "ROOT_XTOL"]

#: Time tolerance (s) of located roots (TTC, time of the minimum gap, stops).
ROOT_XTOL = 1e-11


def bracketed_newton(
    func: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    xtol: float = ROOT_XTOL,
    max_iter: int = 200,
    f_lo: np.ndarray | None = None,
    f_hi: np.ndarray | None = None,
) -> np.ndarray:
    """Roots of ``func`` in ``[lo, hi]`` where ``func(lo)`` and ``func(hi)`` differ in sign.

    Parameters
    ----------
    func : callable
        ``func(x, index) -> (f, df)``: values and derivatives at ``x`` for the
        elements ``index`` (an integer array into the brackets, shape ``(K,)``);
        only elements still iterating are evaluated.
    lo, hi : numpy.ndarray
        Brackets, shape ``(K,)``; elements with ``lo == hi`` are returned as they are.
    f_lo, f_hi : numpy.ndarray, optional
        ``func``'s values at ``lo`` and ``hi`` when the caller knows them, shape ``(K,)``
        (saves the first two evaluations).

    Returns
    -------
    numpy.ndarray
        The roots, within ``xtol`` (bisection guarantees it; Newton speeds it),
        or where a Newton step no longer moves ``x`` (the root to round-off).
    """
    lo = np.array(lo, dtype=float).ravel()
    hi = np.array(hi, dtype=float).ravel()
    x = lo.copy()
    active = np.flatnonzero(hi - lo > xtol)
    if active.size == 0:
        return x
    f_lo = func(lo[active], active)[0] if f_lo is None else np.asarray(f_lo, dtype=float).ravel()[active]
    f_hi = func(hi[active], active)[0] if f_hi is None else np.asarray(f_hi, dtype=float).ravel()[active]
    a_lo, a_hi = lo[active], hi[active]
    sign_lo = np.sign(f_lo)
    denom = np.where(f_hi != f_lo, f_hi - f_lo, 1.0)
    xa = np.clip(a_lo - f_lo * (a_hi - a_lo) / denom, a_lo, a_hi)
    xa = np.where(f_lo == 0, a_lo, np.where(f_hi == 0, a_hi, xa))
    x[active] = xa
    keep = (f_lo != 0) & (f_hi != 0)
    active, sign_lo = active[keep], sign_lo[keep]
    lo_a, hi_a = a_lo[keep], a_hi[keep]
    for _ in range(max_iter):
        if active.size == 0:
            break
        xa = x[active]
        f, df = func(xa, active)
        same = np.sign(f) == sign_lo
        lo_a = np.where(same, xa, lo_a)
        hi_a = np.where(same, hi_a, xa)
        newton = xa - f / np.where(df != 0, df, np.inf)
        inside = (newton > lo_a) & (newton < hi_a) & np.isfinite(newton)
        x_new = np.where(inside, newton, 0.5 * (lo_a + hi_a))
        settled = (df != 0) & (newton == xa)  # a Newton step below the float spacing: xa is the root
        done = (f == 0) | settled
        converged = done | (hi_a - lo_a <= xtol) | (inside & (np.abs(newton - xa) <= 0.5 * xtol))
        x[active] = np.where(done, xa, x_new)
        keep = ~converged
        active, sign_lo, lo_a, hi_a = active[keep], sign_lo[keep], lo_a[keep], hi_a[keep]
    return x
