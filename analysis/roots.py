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
    func: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    xtol: float = ROOT_XTOL,
    max_iter: int = 100,
) -> np.ndarray:
    """Roots of ``func`` in ``[lo, hi]`` where ``func(lo)`` and ``func(hi)`` differ in sign.

    Parameters
    ----------
    func : callable
        ``func(x) -> (f, df)`` for an array ``x`` of the brackets' shape.
    lo, hi : numpy.ndarray
        Brackets; elements with ``lo == hi`` are returned as they are.

    Returns
    -------
    numpy.ndarray
        The roots, within ``xtol`` (bisection guarantees it; Newton speeds it).
    """
    lo = np.array(lo, dtype=float)
    hi = np.array(hi, dtype=float)
    f_lo, _ = func(lo)
    f_hi, _ = func(hi)
    sign_lo = np.sign(f_lo)
    x = np.where(
        np.abs(f_hi - f_lo) > 0, lo - f_lo * (hi - lo) / np.where(f_hi != f_lo, f_hi - f_lo, 1.0), lo
    )
    x = np.clip(x, lo, hi)
    x = np.where(f_lo == 0, lo, np.where(f_hi == 0, hi, x))
    done = (f_lo == 0) | (f_hi == 0) | (hi - lo <= xtol)
    for _ in range(max_iter):
        if done.all():
            break
        f, df = func(x)
        same = np.sign(f) == sign_lo
        lo = np.where(~done & same, x, lo)
        hi = np.where(~done & ~same, x, hi)
        exact = f == 0
        newton = x - f / np.where(df != 0, df, np.inf)
        inside = (newton > lo) & (newton < hi) & np.isfinite(newton)
        step_small = np.abs(newton - x) <= 0.5 * xtol
        x_new = np.where(inside, newton, 0.5 * (lo + hi))
        newly_done = ~done & (exact | (hi - lo <= xtol) | (inside & step_small))
        x = np.where(done | exact, x, x_new)
        done = done | newly_done
    return x
