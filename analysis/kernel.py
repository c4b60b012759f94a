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
from analysis.model import feedback_rows, follower_matrices

__all__ = ["KernelTable", "build_kernel", "MAX_SUBSTEP", "TAYLOR_ORDER", "CHAIN_BLOCKS"]

#: Largest anchor spacing h (s).
MAX_SUBSTEP = 0.02
#: Taylor order of the stored series at each anchor.
TAYLOR_ORDER = 14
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

    def evaluate(self, s: np.ndarray, set_index: np.ndarray | None = None) -> np.ndarray:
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
        c = self.coef[set_index, a]  # (..., n+1, 3, 6)
        out = c[..., -1, :, :]
        for n in range(c.shape[-3] - 2, -1, -1):
            out = out * delta[..., None, None] + c[..., n, :, :]
        return np.where((s >= 0)[..., None, None], out, 0.0)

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
    n_sets = len(catalogue)
    if delay > 0:
        n_sub = int(np.ceil(delay / MAX_SUBSTEP - 1e-9))
        h = delay / n_sub
    else:
        n_sub = 1
        h = MAX_SUBSTEP
    n_anchor = int(np.ceil(horizon / h - 1e-9)) + 2
    values = np.empty((n_sets, n_anchor, 6, 6))
    eye = np.broadcast_to(np.eye(6), (n_sets, 6, 6))
    if delay > 0:
        n_blocks = min(CHAIN_BLOCKS, n_anchor // n_sub + 2)
        big = np.zeros((n_sets, 6 * n_blocks, 6 * n_blocks))
        for k in range(n_blocks):
            big[:, 6 * k : 6 * k + 6, 6 * k : 6 * k + 6] = m_hat
            if k:
                big[:, 6 * k : 6 * k + 6, 6 * k - 6 : 6 * k] = n_hat
        first_column = expm(big * h)[:, :, :6]
        phi = first_column.reshape(n_sets, n_blocks, 6, 6)  # Φ_m(h)
        # Anchor a = k·n_sub + j holds z_k(j h); z_k((j+1)h) = Σ_m Φ_m(h) z_{k-m}(j h).
        values[:, 0] = eye
        for a in range(1, n_anchor):
            # the previous anchor of this level and those of the m lower levels at the same σ
            prev = a - 1
            lower = prev - n_sub * np.arange(n_blocks)
            valid = lower >= 0
            terms = np.einsum("smij,smjk->sik", phi[:, valid], values[:, lower[valid]])
            values[:, a] = terms
    else:
        step = expm((m_hat + n_hat) * h)
        values[:, 0] = eye
        for a in range(1, n_anchor):
            values[:, a] = step @ values[:, a - 1]
    # Taylor coefficients from the delay equation, exactly.
    derivs = np.empty((n_sets, n_anchor, TAYLOR_ORDER + 1, 6, 6))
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
    coef = derivs[:, :, :, :3, :] * scale[None, None, :, None, None]
    return KernelTable(coef=np.ascontiguousarray(coef), step=h, delay=float(delay), horizon=float(horizon))
