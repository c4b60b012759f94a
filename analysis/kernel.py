"""The fundamental solution of the follower's delay equation, tabulated exactly.

For ``t >= t_start`` the follower obeys ``y' = M y + N y(t-θ) + b f(t)`` with
``N = b k_f`` acting only on the part of the solution after ``t_start`` (the
history is moved into the known input ``f``). By linearity and time
invariance the solution is

    y(t) = G(t - t_start) y0 + Σ_i Σ_p c_ip R_p(t - β_i),

where ``G`` is the fundamental matrix (zero initial function, ``G(0) = I``)
and ``R_p(s) = ∫_0^s G(s - r) b r^p/p! dr`` is the response to a truncated
power starting at ``β_i``. Augmenting ``y`` with a polynomial generator
``q = [q0, q1, q2]`` (``q0' = 0, q1' = q0, q2' = q1``, input ``b q2``) turns all
four into the columns of one 6×6 fundamental matrix
``Ŷ(s) = [G | R_2 | R_1 | R_0]`` of ``ŷ' = M̂ ŷ + N̂ ŷ(s - θ)``.

On ``s = kθ + σ`` the chain ``z_k(σ) = Ŷ(kθ + σ)`` obeys the block-bidiagonal
ODE ``z_k' = M̂ z_k + N̂ z_{k-1}``; its exponential over a sub-step ``h`` is
block lower-triangular Toeplitz with blocks ``Φ_m(h)``, computed exactly as
the first block column of one matrix exponential. ``‖Φ_m(h)‖`` falls like
``(‖N̂‖h)^m/m!``, so blocks beyond :data:`CHAIN_BLOCKS` are below round-off
and are not formed. The table stores, at every anchor ``s_a = a·h`` (the
anchors include every multiple of θ, where ``Ŷ`` has kinks), the Taylor
coefficients ``Ŷ^(n)(s_a)/n!`` obtained exactly from the delay equation
``ŷ^(n)(s) = M̂ ŷ^(n-1)(s) + N̂ ŷ^(n-1)(s-θ)``; evaluation between anchors sums
the series, whose truncation error is below round-off for ``h <=``
:data:`MAX_SUBSTEP` (DESIGN.md §5: one matrix exponential per interval).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np
from scipy.linalg import expm

from acc_controller.catalogue import ParameterCatalogue
from analysis.blas import single_blas_thread
from analysis.model import feedback_rows, follower_matrices

__all__ = [
    "KernelTable",
    "build_kernel",
    "tabulate_fundamental",
    "MAX_SUBSTEP",
    "TAYLOR_ORDER",
    "CHAIN_BLOCKS",
]

#: Largest anchor spacing h (s).
MAX_SUBSTEP = 0.02
#: Taylor order of the stored series at each anchor. The truncation error of
#: the series over one sub-step is about ``(‖T‖h)^11/11!``; with ``‖T‖ <= 15``
#: (lags down to 0.2 s, gains of the catalogue) and ``h = 0.02`` that is < 5e-15.
TAYLOR_ORDER = 10
#: Number of Toeplitz blocks Φ_0..Φ_{CHAIN_BLOCKS-1} kept per sub-step.
CHAIN_BLOCKS = 16

_J = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class KernelTable:
    """Taylor tables of ``Ŷ(s)`` for ``M`` parameter sets at one delay.

    Attributes
    ----------
    coef : numpy.ndarray
        Shape ``(M, A, TAYLOR_ORDER + 1, 3, 6)``: ``Ŷ^(n)(a·h)/n!``, follower rows only.
    step : float
        Anchor spacing h (s).
    delay : float
        θ (s).
    horizon : float
        Largest ``s`` (s) the table covers.
    """

    coef: np.ndarray
    step: float
    delay: float
    horizon: float

    @property
    def n_sets(self) -> int:
        return self.coef.shape[0]

    def evaluate(
        self, s: np.ndarray, set_index: np.ndarray | None = None, rows: slice = slice(0, 3)
    ) -> np.ndarray:
        """``Ŷ(s)[:3]`` (zero for ``s < 0``).

        Parameters
        ----------
        s : numpy.ndarray
            Shape ``(M, ...)`` (a row per set), or any shape with ``set_index``
            of the same shape.

        Returns
        -------
        numpy.ndarray
            Shape ``s.shape + (3, 6)``.
        """
        s = np.asarray(s, dtype=float)
        if set_index is None:
            set_index = np.arange(self.n_sets).reshape((-1,) + (1,) * (s.ndim - 1))
            set_index = np.broadcast_to(set_index, s.shape)
        n_anchor = self.coef.shape[1]
        a = np.clip(np.floor(s / self.step + 1e-9).astype(int), 0, n_anchor - 1)
        delta = np.where(s >= 0, s - a * self.step, 0.0)
        c = self.coef[set_index, a, :, rows]  # (..., n+1, r, 6)
        out = c[..., -1, :, :]
        for n in range(c.shape[-3] - 2, -1, -1):
            out = out * delta[..., None, None] + c[..., n, :, :]
        return np.where((s >= 0)[..., None, None], out, 0.0)

    def at_offset(self, fraction: float, rows: slice = slice(0, 3)) -> np.ndarray:
        """``Ŷ((a + fraction)·h)`` at every anchor a, shape ``(M, A, rows, 6)``; ``0 <= fraction < 1``."""
        powers = (fraction * self.step) ** np.arange(self.coef.shape[2])
        return np.tensordot(self.coef[:, :, :, rows, :], powers, axes=([2], [0]))

    def evaluate_shared(self, s: np.ndarray) -> np.ndarray:
        """``Ŷ(s)[:3]`` at the same ``s`` (shape ``(n,)``) for every set: ``(M, n, 3, 6)``."""
        s = np.asarray(s, dtype=float)
        n_anchor = self.coef.shape[1]
        a = np.clip(np.floor(s / self.step + 1e-9).astype(int), 0, n_anchor - 1)
        delta = np.where(s >= 0, s - a * self.step, 0.0)
        c = self.coef[:, a]  # (M, n, order+1, 3, 6)
        out = c[:, :, -1]
        for n in range(c.shape[2] - 2, -1, -1):
            out = out * delta[None, :, None, None] + c[:, :, n]
        return np.where((s >= 0)[None, :, None, None], out, 0.0)


def _augmented(catalogue: ParameterCatalogue) -> tuple[np.ndarray, np.ndarray]:
    m3, b = follower_matrices(catalogue.lag)
    k_f, _ = feedback_rows(catalogue)
    n_sets = len(catalogue)
    m_hat = np.zeros((n_sets, 6, 6))
    m_hat[:, :3, :3] = m3
    m_hat[:, :3, 5] = b
    m_hat[:, 3:, 3:] = _J
    n_hat = np.zeros((n_sets, 6, 6))
    n_hat[:, :3, :3] = b[:, :, None] * k_f[:, None, :]
    return m_hat, n_hat


@single_blas_thread
def build_kernel(catalogue: ParameterCatalogue, delay: float, horizon: float) -> KernelTable:
    """Tabulate ``Ŷ`` on ``[0, horizon]`` for every set of ``catalogue`` at delay θ.

    Parameters
    ----------
    catalogue : ParameterCatalogue
    delay : float
        θ (s), ``>= 0``.
    horizon : float
        Largest ``s`` needed (s): ``t_end - t_start``.
    """
    m_hat, n_hat = _augmented(catalogue)
    coef, h = tabulate_fundamental(m_hat, n_hat, delay, horizon, rows=slice(0, 3))
    return KernelTable(coef=coef, step=h, delay=float(delay), horizon=float(horizon))


def tabulate_fundamental(
    m_hat: np.ndarray, n_hat: np.ndarray, delay: float, horizon: float, rows: slice = slice(None)
) -> tuple[np.ndarray, float]:
    """Taylor tables of the fundamental matrix of ``x' = M̂ x + N̂ x(s - θ)`` (zero history, ``x(0) = I``).

    Parameters
    ----------
    m_hat, n_hat : numpy.ndarray
        Shape ``(M, d, d)``.
    delay : float
        θ (s), ``>= 0``.
    horizon : float
        Largest ``s`` (s).
    rows : slice
        Rows of the fundamental matrix to keep.

    Returns
    -------
    coef : numpy.ndarray
        ``X^(n)(a·h)/n!``, shape ``(M, A, TAYLOR_ORDER + 1, rows, d)``.
    step : float
        Anchor spacing h (s); θ is a whole number of steps.
    """
    n_sets, d = m_hat.shape[0], m_hat.shape[-1]
    if delay > 0:
        n_sub = int(np.ceil(delay / MAX_SUBSTEP - 1e-9))
        h = delay / n_sub
    else:
        n_sub = 1
        h = MAX_SUBSTEP
    n_anchor = int(np.ceil(horizon / h - 1e-9)) + 2
    values = np.empty((n_sets, n_anchor, d, d))
    eye = np.broadcast_to(np.eye(d), (n_sets, d, d))
    values[:, 0] = eye
    if delay > 0:
        n_blocks = min(CHAIN_BLOCKS, n_anchor // n_sub + 2)
        big = np.zeros((n_sets, d * n_blocks, d * n_blocks))
        for k in range(n_blocks):
            big[:, d * k : d * k + d, d * k : d * k + d] = m_hat
            if k:
                big[:, d * k : d * k + d, d * k - d : d * k] = n_hat
        phi = expm(big * h)[:, :, :d].reshape(n_sets, n_blocks, d, d)  # Φ_m(h)
        # Φ as one (d, d·blocks) row per set, so each step is one matmul.
        phi_row = phi.transpose(0, 2, 1, 3).reshape(n_sets, d, d * n_blocks)
        # Anchor a = k·n_sub + j holds z_k(j h); z_k((j+1)h) = Σ_m Φ_m(h) z_{k-m}(j h).
        for a in range(1, n_anchor):
            lower = (a - 1) - n_sub * np.arange(n_blocks)
            valid = int(np.count_nonzero(lower >= 0))
            stacked = values[:, lower[:valid]].reshape(n_sets, d * valid, d)
            values[:, a] = phi_row[:, :, : d * valid] @ stacked
    else:
        step = expm((m_hat + n_hat) * h)
        for a in range(1, n_anchor):
            values[:, a] = step @ values[:, a - 1]
    # Taylor coefficients from the delay equation, exactly.
    derivs = np.empty((n_sets, n_anchor, TAYLOR_ORDER + 1, d, d))
    derivs[:, :, 0] = values
    for n in range(1, TAYLOR_ORDER + 1):
        prev = derivs[:, :, n - 1]
        if delay > 0:
            shifted = np.zeros_like(prev)
            shifted[:, n_sub:] = prev[:, :-n_sub]
            derivs[:, :, n] = m_hat[:, None] @ prev + n_hat[:, None] @ shifted
        else:
            derivs[:, :, n] = (m_hat + n_hat)[:, None] @ prev
    scale = np.array([1.0 / factorial(n) for n in range(TAYLOR_ORDER + 1)])
    coef = derivs[:, :, :, rows, :] * scale[None, None, :, None, None]
    return np.ascontiguousarray(coef), h
