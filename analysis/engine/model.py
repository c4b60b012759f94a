"""The follower's equations in absolute coordinates, shared by the exact solvers.

The follower state is ``y = [p_f, v_f, a_f]`` (front position, speed,
realised acceleration). With actuation lag ``T_L``,

    y' = M y + b u(t),   M = [[0, 1, 0], [0, 0, 1], [0, 0, -1/T_L]],   b = [0, 0, 1/T_L].

The controller demand acts on the state ``θ`` old, relative to vehicle j
(original leader or cut-in vehicle) with front position ``p_j`` and speed ``v_j``:

    u(t) = K·x_j(t-θ),  x_j = [p_j - p_f - τ v_f - l0,  v_j - v_f,  a_f]
         = k_f·y(t-θ) + w_j(t-θ),
    k_f = [-ks, -(ks τ + kv), ka],   w_j = ks (p_j - l0) + kv v_j.

This is docs/design.md §2.1's ``dx/dt = A x + B K x(t-θ) + D a_leader`` written for
the follower alone, so that the leader's motion is an input.
"""

from __future__ import annotations

import numpy as np

from acc_controller.catalogue import ParameterCatalogue

__all__ = ["follower_matrices", "feedback_rows"]


def follower_matrices(lag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M`` and ``b`` for each set.

    Parameters
    ----------
    lag : numpy.ndarray
        T_L (s), shape ``(m,)``.

    Returns
    -------
    M : numpy.ndarray
        Shape ``(m, 3, 3)``.
    b : numpy.ndarray
        Shape ``(m, 3)``.
    """
    lag = np.asarray(lag, dtype=float)
    m = np.zeros(lag.shape + (3, 3))
    m[..., 0, 1] = 1.0
    m[..., 1, 2] = 1.0
    m[..., 2, 2] = -1.0 / lag
    b = np.zeros(lag.shape + (3,))
    b[..., 2] = 1.0 / lag
    return m, b


def feedback_rows(catalogue: ParameterCatalogue) -> tuple[np.ndarray, np.ndarray]:
    """``k_f`` and the input row ``[ks, kv, 0, -ks·l0]`` acting on ``[p_j, v_j, a_j, 1]``.

    Returns
    -------
    k_f : numpy.ndarray
        Shape ``(m, 3)``.
    w_row : numpy.ndarray
        Shape ``(m, 4)``.
    """
    c = catalogue
    k_f = np.stack([-c.ks, -(c.ks * c.time_gap + c.kv), c.ka], axis=-1)
    w_row = np.stack([c.ks, c.kv, np.zeros_like(c.ks), -c.ks * c.standstill], axis=-1)
    return k_f, w_row
