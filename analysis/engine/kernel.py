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
anchors include every multiple of θ, where ``Ŷ`` has kinks), the derivatives
``Ŷ^(n)(s_a)`` of the Taylor series obtained exactly from the delay equation
``ŷ^(n)(s) = M̂ ŷ^(n-1)(s) + N̂ ŷ^(n-1)(s-θ)``; evaluation between anchors sums
the series, whose truncation error is below round-off for ``h <=``
:data:`MAX_SUBSTEP` (docs/design.md §5.2: one matrix exponential per interval).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from analysis.engine.blas import single_blas_thread
from analysis.engine.model import feedback_rows, follower_matrices

__all__ = [
    "KernelTable",
    "INV_FACTORIAL",
    "derivative_windows",
    "taylor_sum",
    "build_kernel",
    "tabulate_fundamental",
    "MAX_SUBSTEP",
    "TAYLOR_ORDER",
    "CHAIN_BLOCKS",
    "toeplitz_exponential",
]

#: Largest anchor spacing h (s).
MAX_SUBSTEP = 0.02
#: Taylor order of the stored series at each anchor. The truncation error of
#: the series over one sub-step is about ``(‖T‖h)^11/11!``; with ``‖T‖ <= 15``
#: (lags down to 0.2 s, gains of the catalogue) and ``h = 0.02`` that is < 5e-15.
TAYLOR_ORDER = 10
#: Most Toeplitz blocks Φ_0..Φ_{CHAIN_BLOCKS-1} kept per sub-step (fewer when
#: ``(‖N̂‖h)^m/m!`` is already below 1e-17, see ``_blocks_needed``).
CHAIN_BLOCKS = 24

#: ``1/n!`` for ``n = 0..TAYLOR_ORDER``: the tables hold derivatives, the series divides.
INV_FACTORIAL = np.array([1.0 / factorial(n) for n in range(TAYLOR_ORDER + 1)])

#: Anchors per level of the stepping when θ = 0 (no lower blocks: any grouping is exact).
ANCHORS_PER_LEVEL_WITHOUT_DELAY = 15

_J = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class KernelTable:
    """Taylor tables of ``Ŷ(s)`` for ``M`` parameter sets at one delay.

    The follower's rows of ``Ŷ`` are the position row and its derivatives
    (``v = p'``, ``a = p''``), so the table stores the derivative sequence of
    the position row, ``D_k = p^(k)``: the speed and acceleration rows of order
    ``n`` are ``D_{n+1}`` and ``D_{n+2}`` (:func:`derivative_windows`), a third
    of the numbers of the three rows' series.

    Attributes
    ----------
    sequence : numpy.ndarray
        Shape ``(M, A, TAYLOR_ORDER + 3, 6)``: ``D_k(a·h)``, ``k = 0..TAYLOR_ORDER + 2``.
    step : float
        Anchor spacing h (s).
    delay : float
        θ (s).
    horizon : float
        Largest ``s`` (s) the table covers.
    """

    sequence: np.ndarray
    step: float
    delay: float
    horizon: float

    @property
    def n_sets(self) -> int:
        return self.sequence.shape[0]

    def anchor_of(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Anchor index ``a`` and offset ``s - a·h`` (s) of times ``s`` (offset 0 for ``s < 0``)."""
        n_anchor = self.sequence.shape[1]
        a = np.clip(np.floor(s / self.step + 1e-9).astype(int), 0, n_anchor - 1)
        return a, np.where(s >= 0, s - a * self.step, 0.0)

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
        a, delta = self.anchor_of(s)
        windows = derivative_windows(self.sequence[set_index, a])[..., rows, :, :]
        out = taylor_sum(windows, delta[..., None, None])
        return np.where((s >= 0)[..., None, None], out, 0.0)

    def at_offset(self, fraction: float, columns: np.ndarray | None = None) -> np.ndarray:
        """``Ŷ((a + fraction)·h)[:3]`` at every anchor a, shape ``(M, A, 3, 6)``; ``0 <= fraction < 1``.

        With ``columns`` (shape ``(M, 6, q)``) the product ``Ŷ[:3]·columns``,
        ``(M, A, 3, q)``: contracted before the series is summed.
        """
        sequence = self.sequence
        if columns is not None:
            n_sets, n_anchor, n_orders, _ = sequence.shape
            sequence = (sequence.reshape(n_sets, n_anchor * n_orders, 6) @ columns).reshape(
                n_sets, n_anchor, n_orders, -1
            )
        if fraction == 0.0:
            return sequence[:, :, :3]
        windows = derivative_windows(sequence)
        delta = fraction * self.step
        out = windows[..., -1].copy()
        for n in range(windows.shape[-1] - 2, -1, -1):
            out *= delta / (n + 1)
            out += windows[..., n]
        return out

    def evaluate_shared(self, s: np.ndarray) -> np.ndarray:
        """``Ŷ(s)[:3]`` at the same ``s`` (shape ``(n,)``) for every set: ``(M, n, 3, 6)``."""
        s = np.asarray(s, dtype=float)
        a, delta = self.anchor_of(s)
        out = taylor_sum(derivative_windows(self.sequence[:, a]), delta[None, :, None, None])
        return np.where((s >= 0)[None, :, None, None], out, 0.0)


def derivative_windows(sequence: np.ndarray) -> np.ndarray:
    """The three follower rows' derivatives from the position row's sequence, as a view.

    Parameters
    ----------
    sequence : numpy.ndarray
        ``D_k``, ``k = 0..TAYLOR_ORDER + 2`` on axis -2, shape ``(..., TAYLOR_ORDER + 3, c)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(..., 3, c, TAYLOR_ORDER + 1)``: element ``[..., i, j, n]`` is
        ``D_{n+i}[..., j]``, the n-th derivative of row i (position, speed, acceleration).
    """
    return np.lib.stride_tricks.sliding_window_view(sequence, TAYLOR_ORDER + 1, axis=-2)


def taylor_sum(derivatives: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """``Σ_n derivatives[..., n]·δ^n/n!`` by Horner's rule.

    Parameters
    ----------
    derivatives : numpy.ndarray
        The derivatives ``f^(n)`` at the expansion point, order ``n`` on the last axis.
    delta : numpy.ndarray
        Offsets δ (s), broadcastable to ``derivatives[..., 0]``.

    Examples
    --------
    >>> bool(np.isclose(taylor_sum(np.ones(30), np.array(0.5)), np.exp(0.5)))
    True
    """
    out = derivatives[..., -1]
    for n in range(derivatives.shape[-1] - 2, -1, -1):
        out = out * (delta / (n + 1)) + derivatives[..., n]
    return out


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
    values, h, shift = _follower_anchor_values(m_hat, n_hat, delay, horizon)
    k_f, _ = feedback_rows(catalogue)
    sequence = _follower_sequence(values, catalogue.lag, k_f, h, shift)
    return KernelTable(sequence=sequence, step=h, delay=float(delay), horizon=float(horizon))


def _follower_sequence(
    values: np.ndarray, lag: np.ndarray, k_f: np.ndarray, h: float, shift: int
) -> np.ndarray:
    """The position row's derivatives ``D_k(a·h)`` from the structure of ``M̂`` and ``N̂``.

    Rows 3-5 of ``Ŷ`` are the generator's known polynomials (``q2 = s²/2, s, 1``
    in columns 3, 4, 5), so the delay equation for the follower rows reads
    ``p' = v, v' = a, a' = (q2 - a + k_f·y(s - θ))/T_L``: each derivative order
    is a few element-wise operations (``shift`` = anchors per delay, 0 for θ = 0).
    Returns :attr:`KernelTable.sequence`.
    """
    n_sets, n_anchor = values.shape[:2]
    order, width = TAYLOR_ORDER, n_anchor * 6
    # D_k, the k-th derivative of the position row (D_0 = p, D_1 = v, D_2 = a), as (M, k, A·6):
    # the rows p, v, a of derivative order n are D_n, D_{n+1}, D_{n+2}
    seq = np.empty((n_sets, order + 3, n_anchor, 6))
    seq[:, :3] = values[:, :, :3, :].transpose(0, 2, 1, 3)
    flat = seq.reshape(n_sets, order + 3, width)
    s = h * np.arange(n_anchor)
    # q2 row and its derivatives at the anchors, per column: (A·6) per order
    q2 = np.zeros((order + 1, n_anchor, 6))
    q2[0, :, 3], q2[0, :, 4], q2[0, :, 5] = 0.5 * s**2, s, 1.0
    q2[1, :, 3], q2[1, :, 4] = s, 1.0
    q2[2, :, 3] = 1.0
    q2 = q2.reshape(order + 1, width)
    inv_lag = (1.0 / lag)[:, None]
    gains = k_f[:, None, :]  # (M, 1, 3)
    cut = width - 6 * shift  # k_f·y(s - θ) is zero before θ
    for n in range(1, order + 1):
        jerk = flat[:, n + 2]
        np.subtract(q2[n - 1][None], flat[:, n + 1], out=jerk)
        jerk[:, 6 * shift :] += (gains @ flat[:, n - 1 : n + 2, :cut])[:, 0]
        jerk *= inv_lag
    return np.ascontiguousarray(seq.transpose(0, 2, 1, 3))  # anchor-major: gathers read one block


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
    derivatives : numpy.ndarray
        ``X^(n)(a·h)`` (not divided by ``n!``), shape ``(M, A, TAYLOR_ORDER + 1, rows, d)``.
    step : float
        Anchor spacing h (s); θ is a whole number of steps.
    """
    values, h, n_sub = _anchor_values(m_hat, n_hat, delay, horizon)
    n_sets, n_anchor, d = values.shape[0], values.shape[1], values.shape[-1]
    # Taylor coefficients from the delay equation, exactly. Layout (M, row, anchor·col)
    # so that each product with M̂ or N̂ is one (d×d)·(d×A·d) matrix product per set.
    current = values.transpose(0, 2, 1, 3).reshape(n_sets, d, n_anchor * d)
    orders = [current]
    m_plus_n = m_hat + n_hat
    for _ in range(TAYLOR_ORDER):
        if delay > 0:
            shifted = np.zeros_like(current)
            shifted[:, :, n_sub * d :] = current[:, :, : -n_sub * d]
            current = m_hat @ current + n_hat @ shifted
        else:
            current = m_plus_n @ current
        orders.append(current)
    derivs = np.stack(orders, axis=1).reshape(n_sets, TAYLOR_ORDER + 1, d, n_anchor, d)
    return np.ascontiguousarray(derivs[:, :, rows].transpose(0, 3, 1, 2, 4)), h


def _anchor_grid(delay: float, horizon: float) -> tuple[float, int, int]:
    """Anchor spacing h (s), anchors per level (θ = n·h; a fixed count when θ = 0) and anchor count."""
    if delay > 0:
        per_level = int(np.ceil(delay / MAX_SUBSTEP - 1e-9))
        h = delay / per_level
    else:
        per_level, h = ANCHORS_PER_LEVEL_WITHOUT_DELAY, MAX_SUBSTEP
    return h, per_level, int(np.ceil(horizon / h - 1e-9)) + 2


def _step_blocks(m_hat: np.ndarray, n_hat: np.ndarray, delay: float, h: float, n_anchor: int) -> np.ndarray:
    """``Φ_m(h)``, ``(M, blocks, d, d)``: the exact step of the chain (one block, of ``M̂ + N̂``, when θ = 0)."""
    if delay > 0:
        n_blocks = min(_blocks_needed(n_hat, h), n_anchor // int(round(delay / h)) + 2)
        return toeplitz_exponential(m_hat * h, n_hat * h, n_blocks)
    return toeplitz_exponential((m_hat + n_hat) * h, np.zeros_like(n_hat), 1)


def _chain_levels(
    start: np.ndarray, phi: np.ndarray, forcing: np.ndarray | None, per_level: int, n_anchor: int
) -> np.ndarray:
    """``x`` at the anchors of ``x((a+1)h) = Φ_0 x(a·h) + Σ_{m>=1} Φ_m x((a - m·n)h) + f(a·h)``.

    ``x`` is zero before 0, ``n`` = ``per_level`` anchors per delay. Level by
    level (``n`` anchors each): with ``F(i) = Σ_{m>=1} Φ_m x(first + i - m·n) + f(first + i)``
    known from lower levels, ``x(first + j) = P_j x(first) + Σ_{i<j} P_{j-1-i} F(i)``,
    ``P_j = Φ_0^j``: two matrix products per level.

    Parameters
    ----------
    start : numpy.ndarray
        ``x(0)``, shape ``(M, r, c)``.
    phi : numpy.ndarray
        ``Φ_m`` acting on ``x``, shape ``(M, blocks, r, r)``.
    forcing : numpy.ndarray or None
        ``f(a·h)``, shape ``(M, A', r, c)`` with ``A' >= n_anchor - 1``; None for none.

    Returns
    -------
    numpy.ndarray
        ``x(a·h)``, shape ``(M, n_anchor, r, c)``.
    """
    n_sets, r, c = start.shape
    n_blocks = phi.shape[1]
    values = np.empty((n_sets, n_anchor, r, c))
    values[:, 0] = start
    eye = np.broadcast_to(np.eye(r), (n_sets, r, r))
    powers = [eye]
    for _ in range(per_level):
        powers.append(phi[:, 0] @ powers[-1])
    p_stack = np.concatenate(powers[1:], axis=1)  # (M, n·r, r): P_1..P_n
    conv = np.zeros((n_sets, per_level * r, per_level * r))
    for j in range(1, per_level + 1):
        for i in range(j):
            conv[:, (j - 1) * r : j * r, i * r : (i + 1) * r] = powers[j - 1 - i]
    phi_lower = phi[:, 1:].transpose(0, 2, 1, 3).reshape(n_sets, r, r * (n_blocks - 1))
    n_levels = int(np.ceil((n_anchor - 1) / per_level))
    # the levels x_l(i h), i < n, as (row, i, col) blocks in reverse order of l, so that
    # levels k-1, k-2, ..., k-depth are one contiguous slice: reversed_levels[:, n_levels - l] = x_l
    reversed_levels = np.empty((n_sets, n_levels + 1, r, per_level, c)) if n_blocks > 1 else None
    for k in range(n_levels):
        first = k * per_level
        last = min(first + per_level, n_anchor - 1)
        known = np.zeros((n_sets, per_level, r, c))
        if forcing is not None:
            known[:, : last - first] = forcing[:, first:last]
        depth = min(k, n_blocks - 1)
        if depth:
            # stacked[:, (m-1, row), (i, col)] = x_{k-m}(i h), m = 1..depth
            lower = reversed_levels[:, n_levels - k + 1 : n_levels - k + 1 + depth]
            stacked = lower.reshape(n_sets, depth * r, per_level * c)
            known += (
                (phi_lower[:, :, : depth * r] @ stacked)
                .reshape(n_sets, r, per_level, c)
                .transpose(0, 2, 1, 3)
            )
        level = p_stack @ values[:, first] + conv @ known.reshape(n_sets, per_level * r, c)
        values[:, first + 1 : last + 1] = level.reshape(n_sets, per_level, r, c)[:, : last - first]
        if reversed_levels is not None and last == first + per_level:  # level k complete
            reversed_levels[:, n_levels - k] = values[:, first:last].transpose(0, 2, 1, 3)
    return values


def _anchor_values(
    m_hat: np.ndarray, n_hat: np.ndarray, delay: float, horizon: float
) -> tuple[np.ndarray, float, int]:
    """The fundamental matrix at the anchors ``a·h``: ``(values (M, A, d, d), h, anchors per delay)``."""
    h, per_level, n_anchor = _anchor_grid(delay, horizon)
    phi = _step_blocks(m_hat, n_hat, delay, h, n_anchor)
    start = np.broadcast_to(np.eye(m_hat.shape[-1]), m_hat.shape)
    return _chain_levels(start, phi, None, per_level, n_anchor), h, per_level if delay > 0 else 0


def _follower_anchor_values(
    m_hat: np.ndarray, n_hat: np.ndarray, delay: float, horizon: float
) -> tuple[np.ndarray, float, int]:
    """The follower rows of ``Ŷ`` at the anchors: ``(values (M, A, 3, 6), h, anchors per delay)``.

    Rows 3-5 of ``Ŷ`` are the generator's ``[0 | E(s)]``, ``E(s) = exp(J s)``, and
    every lower block ``Φ_m`` (m >= 1) is zero in rows 3-5, so the chain for
    rows 0-2 is three-dimensional with the known forcing
    ``f(s) = Σ_m Φ_m[:3, 3:] E(s - mθ)`` (``E = 0`` before 0): a quarter of the
    products of the six-dimensional chain.
    """
    h, per_level, n_anchor = _anchor_grid(delay, horizon)
    phi = _step_blocks(m_hat, n_hat, delay, h, n_anchor)  # (M, B, 6, 6)
    n_sets, n_blocks = phi.shape[:2]
    # E(t) = I + t J + t²/2 J²: f(a h) = Σ_{m, p} [t >= 0] t^p/p! · Φ_m[:3, 3:] J^p, t = (a - m n) h
    shift = per_level if delay > 0 else 0
    t = h * (np.arange(n_anchor)[:, None] - shift * np.arange(n_blocks)[None, :])  # (A, B)
    weights = np.where(t[..., None] >= 0, t[..., None] ** np.arange(3) / np.array([1.0, 1.0, 2.0]), 0.0)
    j_powers = np.stack([np.eye(3), _J, _J @ _J])  # (3, 3, 3)
    products = np.einsum("mbik,pkj->mbpij", phi[:, :, :3, 3:], j_powers)  # (M, B, 3, 3, 3)
    forcing = np.zeros((n_sets, n_anchor, 3, 6))
    forcing[..., 3:] = (weights.reshape(n_anchor, -1) @ products.reshape(n_sets, n_blocks * 3, 9)).reshape(
        n_sets, n_anchor, 3, 3
    )
    start = np.zeros((n_sets, 3, 6))
    start[:, :, :3] = np.eye(3)
    values = _chain_levels(start, np.ascontiguousarray(phi[:, :, :3, :3]), forcing, per_level, n_anchor)
    return values, h, shift


def toeplitz_exponential(diagonal: np.ndarray, lower: np.ndarray, n_blocks: int) -> np.ndarray:
    """First block column of ``expm`` of the block lower-bidiagonal Toeplitz matrix of ``diagonal``, ``lower``.

    The matrix has ``diagonal`` (``A``) on its block diagonal and ``lower``
    (``B``) below it, ``n_blocks`` blocks a side; its exponential is block
    lower-triangular Toeplitz, so its first block column ``E_0 .. E_{n-1}``
    holds all of it, and the truncation to ``n_blocks`` leaves those blocks
    exact. Taylor series on the column (``(T C)_k = A C_k + B C_{k-1}``) after
    scaling to a norm ``<= 1/2`` (30 terms: remainder ``< 2^-31/31!``, far below
    round-off; stopped once a term is below 1e-17), then squaring as a block convolution ``(E²)_k = Σ_j E_{k-j} E_j``.
    Costs ``O(n_blocks²)`` small products where a dense ``expm`` costs
    ``O(n_blocks³)``.

    Parameters
    ----------
    diagonal, lower : numpy.ndarray
        ``A`` and ``B``, shape ``(M, d, d)``.
    n_blocks : int
        Blocks of the column, ``>= 1``.

    Returns
    -------
    numpy.ndarray
        ``E_k``, shape ``(M, n_blocks, d, d)``.

    Examples
    --------
    >>> from scipy.linalg import expm
    >>> rng = np.random.default_rng(1)
    >>> a, b = rng.normal(size=(2, 3, 2, 2))
    >>> big = np.block([[a[0], np.zeros((2, 2)), np.zeros((2, 2))],
    ...                 [b[0], a[0], np.zeros((2, 2))], [np.zeros((2, 2)), b[0], a[0]]])
    >>> first_column = expm(big)[:, :2].reshape(3, 2, 2)
    >>> bool(np.allclose(toeplitz_exponential(a[:1], b[:1], 3)[0], first_column, rtol=1e-12, atol=1e-14))
    True
    """
    n_sets, d = diagonal.shape[0], diagonal.shape[-1]
    norm = float(np.abs(diagonal).sum(axis=-2).max() + np.abs(lower).sum(axis=-2).max()) if n_sets else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    a, b = diagonal / 2.0**squarings, lower / 2.0**squarings
    column = np.zeros((n_sets, n_blocks, d, d))
    column[:, 0] = np.eye(d)
    term = column.copy()
    for n in range(1, 31):
        new = a[:, None] @ term
        new[:, 1:] += b[:, None] @ term[:, :-1]
        term = new / n
        column += term
        if not np.abs(term).max(initial=0.0) > 1e-17:  # the rest is below round-off of E_0 ~ I
            break
    if squarings and n_blocks > 1:
        rows, cols = np.tril_indices(n_blocks)  # block (k, j) of the Toeplitz matrix is E_{k-j}
    for _ in range(squarings):
        if n_blocks == 1:
            column = column @ column
            continue
        toeplitz = np.zeros((n_sets, n_blocks, n_blocks, d, d))
        toeplitz[:, rows, cols] = column[:, rows - cols]
        full = toeplitz.transpose(0, 1, 3, 2, 4).reshape(n_sets, n_blocks * d, n_blocks * d)
        column = (full @ column.reshape(n_sets, n_blocks * d, d)).reshape(n_sets, n_blocks, d, d)
    return column


def _blocks_needed(n_hat: np.ndarray, h: float) -> int:
    """Toeplitz blocks to keep: the smallest m with ``(‖N̂‖h)^m/m! < 1e-17`` (at least 2)."""
    nu = float(np.abs(n_hat).sum(axis=-2).max()) * h
    m, term = 1, nu
    while term >= 1e-17 and m < CHAIN_BLOCKS:
        m += 1
        term *= nu / m
    return max(m + 1, 2)
