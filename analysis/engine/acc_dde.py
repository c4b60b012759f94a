"""The follower's delay equation in relative coordinates (docs/design.md §2.1, §5).

State ``x = [Δs, Δv, a_f]`` relative to the vehicle the controller acts on:

    x'(t) = A x(t) + B K x(t - θ) + D a_leader(t),
    A = [[0, 1, -τ], [0, 0, -1], [0, 0, -1/T_L]],  B = [0, 0, 1/T_L]ᵀ,
    K = [ks, kv, ka],  D = [0, 1, 0]ᵀ.

Its characteristic function is ``det(sI - A - BK e^{-sθ})``; because ``BK``
has rank one that determinant is ``p(s)/T_L`` with the scalar quasi-polynomial

    p(s) = T_L s³ + s² - e^{-sθ} (ka s² - (kv + τ ks) s - ks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_controller.catalogue import ParameterCatalogue

__all__ = ["DelaySystem", "delay_system", "quasi_polynomial"]


@dataclass(frozen=True)
class DelaySystem:
    """docs/design.md §2.1's matrices for M parameter sets.

    Attributes
    ----------
    A : numpy.ndarray
        Shape ``(M, 3, 3)``.
    B : numpy.ndarray
        Shape ``(M, 3)``: the input column ``[0, 0, 1/T_L]``.
    K : numpy.ndarray
        Shape ``(M, 3)``: the feedback row ``[ks, kv, ka]``.
    D : numpy.ndarray
        Shape ``(3,)``: where the leader's acceleration enters, ``[0, 1, 0]``.
    """

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    D: np.ndarray

    @property
    def Ad(self) -> np.ndarray:
        """The delay matrix ``B K``, shape ``(M, 3, 3)`` (rank one)."""
        return self.B[:, :, None] * self.K[:, None, :]


def delay_system(catalogue: ParameterCatalogue) -> DelaySystem:
    """``A``, ``B``, ``K`` and ``D`` of every set of ``catalogue``.

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> sys_ = delay_system(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER))
    >>> sys_.A.shape, sys_.K[0].tolist()
    ((1, 3, 3), [0.26, 0.71, -1.31])
    """
    lag = catalogue.lag
    m = len(catalogue)
    A = np.zeros((m, 3, 3))
    A[:, 0, 1] = 1.0
    A[:, 0, 2] = -catalogue.time_gap
    A[:, 1, 2] = -1.0
    A[:, 2, 2] = -1.0 / lag
    B = np.zeros((m, 3))
    B[:, 2] = 1.0 / lag
    K = np.stack([catalogue.ks, catalogue.kv, catalogue.ka], axis=-1)
    return DelaySystem(A=A, B=B, K=K, D=np.array([0.0, 1.0, 0.0]))


def quasi_polynomial(
    catalogue: ParameterCatalogue, s: np.ndarray, delay: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p(s)``, ``p'(s)`` and the size ``|p|`` is measured against, per set.

    Parameters
    ----------
    catalogue : ParameterCatalogue
        M sets.
    s : numpy.ndarray
        Complex, shape ``(M, r)``.
    delay : float
        θ (s).

    Returns
    -------
    value, derivative, scale : numpy.ndarray
        Shape ``(M, r)``; ``scale`` is the sum of the moduli of the terms of
        ``p(s)``, so ``|p(s)|/scale`` is a relative residual.

    Examples
    --------
    At θ = 0, ``p`` is the cubic of
    :func:`acc_controller.catalogue.characteristic_coefficients_no_delay`:

    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> cat = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    >>> p, _, _ = quasi_polynomial(cat, np.array([[1.0 + 0j]]), 0.0)
    >>> round(float(p[0, 0].real), 4)  # 0.37 + (1 + 1.31) + (0.71 + 1.18·0.26) + 0.26
    3.9568
    """
    s = np.asarray(s, dtype=complex)
    lag = catalogue.lag[:, None]
    ka = catalogue.ka[:, None]
    ks = catalogue.ks[:, None]
    c = (catalogue.kv + catalogue.time_gap * catalogue.ks)[:, None]
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.exp(-s * delay)
        q = ka * s**2 - c * s - ks
        value = lag * s**3 + s**2 - e * q
        derivative = 3 * lag * s**2 + 2 * s - e * (2 * ka * s - c) + delay * e * q
        scale = (
            np.abs(lag * s**3)
            + np.abs(s) ** 2
            + np.abs(e) * (np.abs(ka) * np.abs(s) ** 2 + np.abs(c * s) + np.abs(ks))
        )
    return value, derivative, scale
