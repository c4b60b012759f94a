"""The vectorized exact engine: M parameter sets × G initial conditions in one call.

For one delay θ, the follower's solution is a superposition of the tabulated
fundamental solution (:mod:`analysis.engine.kernel`) shifted to the breakpoints of
the known input ``f(t)`` (docs/design.md §2.1 in absolute coordinates, see
:mod:`analysis.engine.model`):

    f(r) = ks (p_j(r-θ) - l0) + kv v_j(r-θ) + [r - θ < t_start] k_f·y_hist(r-θ),

with ``j`` the original leader before the switch time ``θ - φ`` and the cut-in
vehicle after. ``f`` is piecewise quadratic; at each breakpoint ``β`` its jumps
``Δf, Δf', Δf''`` weight the responses ``R_0, R_1, R_2`` (shifted by ``β``).
Cases whose breakpoints coincide (the same manoeuvre timing; initial
conditions differ) share the shifted kernels: their trajectories are one
tensor contraction.

The ``max-braking`` response uses the superposition up to the switch and the
closed-form solution of ``a' = (u_b - a)/T_L`` after it, with the stop at zero
speed located exactly. The linear response's follower stopping (rare) is
flagged: :mod:`analysis.engine.exact` hands such cases to the event-handling solver
of :mod:`analysis.engine.chain`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from analysis.engine.kernel import INV_FACTORIAL, KernelTable, derivative_windows
from analysis.engine.roots import bracketed_newton
from analysis.engine.tracks import Track

__all__ = [
    "CaseGroup",
    "GroupSolution",
    "solve_group",
    "forcing_breakpoints",
    "Y0",
    "C2",
    "C1",
    "C0",
    "N_COEFFICIENTS",
]

#: Times closer than this (s) count as the same breakpoint.
SNAP = 1e-11

# Layout of the last axis of :attr:`GroupSolution.coefficients`, one weight per column of the
# kernel's fundamental matrix ``Ŷ = [G | R_2 | R_1 | R_0]`` (:mod:`analysis.engine.kernel`):
#: Columns of ``G``: the initial state ``y0 = [p_f, v_f, a_f]`` (first breakpoint only).
Y0 = slice(0, 3)
#: Column of ``R_2``: weighted by the jump ``Δf''`` of the input's second derivative.
C2 = 3
#: Column of ``R_1``: weighted by the jump ``Δf'`` of the input's slope.
C1 = 4
#: Column of ``R_0``: weighted by the jump ``Δf`` of the input itself.
C0 = 5
#: Length of the coefficient axis.
N_COEFFICIENTS = 6


@dataclass(frozen=True)
class CaseGroup:
    """G cases sharing time grid, sensing, response and manoeuvre timing.

    Attributes
    ----------
    follower_speed : numpy.ndarray
        v_f at start (m/s), shape ``(G,)``.
    leader_spacing_deviation, cutin_spacing_deviation : numpy.ndarray
        Δs at start (m), shape ``(G,)``.
    leader, cutin : list of Track
        Displacement tracks (position 0 at ``t_start``), one per case.
    t_start, t_end, delay, switch_time, max_braking, length : float
    mode : str
    """

    follower_speed: np.ndarray
    leader_spacing_deviation: np.ndarray
    cutin_spacing_deviation: np.ndarray
    leader: list[Track]
    cutin: list[Track]
    t_start: float
    t_end: float
    delay: float
    switch_time: float
    mode: str
    max_braking: float
    length: float

    @property
    def size(self) -> int:
        return int(self.follower_speed.shape[0])


def forcing_breakpoints(
    leader: Track, cutin: Track, *, t_start: float, t_end: float, delay: float, switch_time: float, mode: str
) -> tuple[float, ...]:
    """Times ``β >= t_start`` where the input ``f`` may not be smooth (sorted, unique)."""
    last = min(t_end, switch_time) if mode == "max-braking" else t_end
    candidates = [t_start]
    if delay > 0:
        candidates.append(t_start + delay)
    if t_start < switch_time < last:
        candidates.append(switch_time)
    for track in (leader, cutin):
        candidates.extend((track.breakpoints + delay).tolist())
    kept: list[float] = [t_start]
    for c in sorted(c for c in candidates if t_start < c < last - SNAP):
        if not kept or c - kept[-1] > SNAP:
            kept.append(float(c))
    return tuple(kept)


@dataclass(frozen=True)
class GroupSolution:
    """Superposition data of one group: evaluate the follower anywhere.

    Attributes
    ----------
    breakpoints : numpy.ndarray
        β, shape ``(B,)``.
    coefficients : numpy.ndarray
        Weights of the kernel's columns per breakpoint, shape ``(M, G, B, 6)``:
        ``[..., Y0]`` the initial state (at the first breakpoint), ``[..., C2]``,
        ``[..., C1]``, ``[..., C0]`` the jumps ``Δf''``, ``Δf'``, ``Δf`` of the
        input weighting ``R_2``, ``R_1``, ``R_0`` (see :data:`Y0`, :data:`C2`,
        :data:`C1`, :data:`C0`).
    switch_state : numpy.ndarray or None
        ``max-braking``: follower state at the switch, shape ``(M, G, 3)``.
    stop_time : numpy.ndarray or None
        ``max-braking``: time the follower stops after the switch (inf if not), ``(M, G)``.
    """

    kernel: KernelTable
    group: CaseGroup
    catalogue: ParameterCatalogue
    breakpoints: np.ndarray
    coefficients: np.ndarray
    switch_state: np.ndarray | None
    stop_time: np.ndarray | None

    @property
    def t_switch_effective(self) -> float:
        return max(self.group.switch_time, self.group.t_start)

    @property
    def superposition_end(self) -> float:
        """Last time (s) the superposition holds: the switch under ``max-braking``, else the end."""
        if self.group.mode == "max-braking":
            return min(self.group.t_end, self.t_switch_effective)
        return self.group.t_end

    # -- superposition ------------------------------------------------------------------

    def _superposed_shared(self, times: np.ndarray) -> np.ndarray:
        """Superposition at shared times ``(n,)``: ``(M, G, n, 3)`` (any times)."""
        n_sets, n_cases, n_b, _ = self.coefficients.shape
        kern = np.stack(
            [self.kernel.evaluate_shared(times - beta) for beta in self.breakpoints], axis=-2
        )  # (M, n, 3, B, 6)
        return self._contract(kern)

    def _contract(self, kern: np.ndarray) -> np.ndarray:
        """``Σ_b kern[..., b, :] · coefficients[:, g, b]`` for kern ``(M, n, r, B, 6)``: ``(M, G, n, r)``."""
        n_sets, n, rows = kern.shape[:3]
        n_cases = self.coefficients.shape[1]
        lhs = self.coefficients.reshape(n_sets, n_cases, -1)  # (M, G, B·6)
        rhs = kern.reshape(n_sets, n * rows, -1).transpose(0, 2, 1)  # (M, B·6, n·r)
        return (lhs @ rhs).reshape(n_sets, n_cases, n, rows)

    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        """The follower on the kernel's anchor grid from ``t_start``: ``(times, y (M, G, n, 3))``.

        Every ``t_k - β_i`` has the same fractional anchor offset for all k, so
        the kernel is summed once per breakpoint and gathered: no per-point series.
        """
        h = self.kernel.step
        g = self.group
        n = int(np.floor((g.t_end - g.t_start) / h + 1e-9)) + 1
        times = g.t_start + h * np.arange(n)
        if times[-1] < g.t_end - 1e-12:
            times = np.append(times, g.t_end)
        n_full = int(np.floor((g.t_end - g.t_start) / h + 1e-9)) + 1
        parts = []
        for beta in self.breakpoints:
            u = (g.t_start - beta) / h
            base = int(np.floor(u + 1e-7))
            frac = u - base
            frac = 0.0 if abs(frac) < 1e-7 else max(frac, 0.0)
            table = self.kernel.at_offset(frac)  # (M, A, 3, 6)
            anchors = np.arange(n_full) + base
            valid = (anchors >= 0) & (anchors < table.shape[1])
            part = np.zeros((table.shape[0], n_full, 3, 6))
            part[:, valid] = table[:, anchors[valid]]
            parts.append(part)
        y = self._contract(np.stack(parts, axis=-2))
        if times.size > n_full:
            y = np.concatenate([y, self._superposed_shared(times[n_full:])], axis=2)
        if g.mode == "max-braking":
            after = times > self.t_switch_effective
            if after.any():
                t_after = np.broadcast_to(times[after], y.shape[:2] + (int(after.sum()),))
                y[:, :, after] = self._braking(t_after, slice(None), slice(None))
        return times, y

    def _superposed_flat(self, times: np.ndarray, m: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Superposition at element times ``(K,)`` of sets ``m`` and cases ``g``: ``(K, 3)``."""
        s = times[:, None] - self.breakpoints[None, :]  # (K, B)
        kern = self.kernel.evaluate(s, np.broadcast_to(m[:, None], s.shape))  # (K, B, 3, 6)
        coef = self.coefficients[m, g]  # (K, B, 6)
        return np.matmul(
            kern.transpose(0, 2, 1, 3).reshape(len(times), 3, -1), coef.reshape(len(times), -1, 1)
        )[..., 0]

    def anchor_offsets(self) -> np.ndarray | None:
        """``(β_i - t_start)/h`` as integers when every breakpoint is on the anchor grid, else None."""
        u = (self.breakpoints - self.group.t_start) / self.kernel.step
        offsets = np.rint(u)
        if np.all(np.abs(u - offsets) < 1e-7):
            return offsets.astype(int)
        return None

    def interval_polynomials(self, j: np.ndarray, m: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Polynomials of the superposed state on scan intervals ``[t_j, t_j + h]``.

        Only for breakpoints on the anchor grid (:meth:`anchor_offsets`): then
        each shifted kernel is a single Taylor series over the whole interval and
        ``y(t_j + δ) = Σ_n P_n δ^n`` exactly (up to the series' round-off).

        Returns
        -------
        numpy.ndarray
            Shape ``(K, TAYLOR_ORDER + 1, 3)``.
        """
        offsets = self.anchor_offsets()
        sequence = self.kernel.sequence
        out = np.zeros((j.size, sequence.shape[2], 1))  # Σ_i D_k(t_j - β_i)·c_i, k = 0..n+2
        for i, offset in enumerate(offsets):
            anchors = j - offset
            valid = np.flatnonzero(anchors >= 0)
            if valid.size == 0:
                continue
            out[valid] += (
                sequence[m[valid], anchors[valid]] @ self.coefficients[m[valid], g[valid], i][:, :, None]
            )
        derivatives = derivative_windows(out)[:, :, 0, :]  # (K, 3, n+1): row i's n-th derivative
        return derivatives.transpose(0, 2, 1) * INV_FACTORIAL[:, None]

    # -- max-braking after the switch ---------------------------------------------------

    def _braking(self, times: np.ndarray, m, g) -> np.ndarray:
        """Closed-form state after the switch at ``times`` (shape of ``switch_state[m, g]`` + extra)."""
        y_sw = self.switch_state[m, g]
        stop = self.stop_time[m, g]
        lag = np.broadcast_to(self.catalogue.lag[:, None], self.stop_time.shape)[m, g]
        extra = times.ndim - stop.ndim
        expand = (Ellipsis,) + (None,) * extra
        p0, v0, a0 = (y_sw[..., k][expand] for k in range(3))
        t_stop = stop[expand]
        delta = np.minimum(times, t_stop) - self.t_switch_effective
        p, v, a = _braking_state(p0, v0, a0, lag[expand], self.group.max_braking, delta)
        stopped = times >= t_stop
        return np.stack([p, np.where(stopped, 0.0, v), np.where(stopped, 0.0, a)], axis=-1)

    # -- public evaluation ----------------------------------------------------------------

    def follower_shared(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at shared times ``(n,)``: shape ``(M, G, n, 3)``."""
        times = np.asarray(times, dtype=float)
        out = self._superposed_shared(np.minimum(times, self.superposition_end))
        if self.group.mode == "max-braking":
            after = times > self.t_switch_effective
            if after.any():
                t_after = np.broadcast_to(times[after], out.shape[:2] + (int(after.sum()),))
                out[:, :, after] = self._braking(t_after, slice(None), slice(None))
        return out

    def follower_flat(self, times: np.ndarray, m: np.ndarray, g: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` of elements (set ``m``, case ``g``) at ``times``, all ``(K,)``: ``(K, 3)``."""
        times = np.asarray(times, dtype=float)
        out = self._superposed_flat(np.minimum(times, self.superposition_end), m, g)
        if self.group.mode == "max-braking":
            after = times > self.t_switch_effective
            if after.any():
                out[after] = self._braking(times[after], m[after], g[after])
        return out


def _braking_state(p0, v0, a0, lag, ub, delta):
    """State after ``delta`` s of demand ``ub`` through the lag, from ``(p0, v0, a0)``."""
    e = np.exp(-delta / lag)
    da = a0 - ub
    a = ub + da * e
    v = v0 + ub * delta + da * lag * (1.0 - e)
    p = p0 + v0 * delta + 0.5 * ub * delta**2 + da * lag * (delta - lag * (1.0 - e))
    return p, v, a


def _case_quantities(group: CaseGroup, breakpoints: np.ndarray, side: int) -> dict[str, np.ndarray]:
    """Param-independent pieces of ``f`` at each breakpoint (``side`` ±1): arrays ``(G, B)``."""
    theta = group.delay
    r = breakpoints - theta
    t_sw, t_hist = group.switch_time, group.t_start + theta
    if side > 0:
        use_cutin = breakpoints >= t_sw - SNAP
        hist = breakpoints < t_hist - SNAP
    else:
        use_cutin = breakpoints > t_sw + SNAP
        hist = breakpoints <= t_hist + SNAP
    g = group.size
    out = {k: np.zeros((g, breakpoints.size)) for k in ("ds", "p", "v", "a")}
    for i in range(g):
        pl, vl, al = group.leader[i].state(r, side=side, snap=SNAP)
        pc, vc, ac = group.cutin[i].state(r, side=side, snap=SNAP)
        out["ds"][i] = np.where(
            use_cutin, group.cutin_spacing_deviation[i], group.leader_spacing_deviation[i]
        )
        out["p"][i] = np.where(use_cutin, pc, pl)
        out["v"][i] = np.where(use_cutin, vc, vl)
        out["a"][i] = np.where(use_cutin, ac, al)
    out["hist"] = np.broadcast_to(hist.astype(float), (g, breakpoints.size))
    out["r"] = r
    return out


def _forcing(catalogue: ParameterCatalogue, group: CaseGroup, q: dict, v_f0: np.ndarray) -> np.ndarray:
    """``[f, f', f'']`` from :func:`_case_quantities`: shape ``(M, G, B, 3)``."""
    ks = catalogue.ks[:, None, None]
    kv = catalogue.kv[:, None, None]
    tau = catalogue.time_gap[:, None, None]
    v0 = v_f0[None, :, None]
    hist = q["hist"][None]
    r = q["r"][None, None, :]
    f0 = (
        ks * (q["ds"][None] + v0 * tau + q["p"][None])
        + kv * q["v"][None]
        + hist * (-ks * v0 * (r - group.t_start) - (ks * tau + kv) * v0)
    )
    f1 = ks * q["v"][None] + kv * q["a"][None] + hist * (-ks * v0)
    f2 = ks * q["a"][None] + 0.0 * v0
    return np.stack(np.broadcast_arrays(f0, f1, f2), axis=-1)


def solve_group(catalogue: ParameterCatalogue, kernel: KernelTable, group: CaseGroup) -> GroupSolution:
    """Superposition data for every set of ``catalogue`` and every case of ``group``.

    All cases of ``group`` must share :func:`forcing_breakpoints`.
    """
    breakpoints = np.array(
        forcing_breakpoints(
            group.leader[0],
            group.cutin[0],
            t_start=group.t_start,
            t_end=group.t_end,
            delay=group.delay,
            switch_time=group.switch_time,
            mode=group.mode,
        )
    )
    v_f0 = group.follower_speed
    right = _forcing(catalogue, group, _case_quantities(group, breakpoints, +1), v_f0)
    left = _forcing(catalogue, group, _case_quantities(group, breakpoints, -1), v_f0)
    jumps = right - left
    jumps[:, :, 0] = right[:, :, 0]  # nothing acts before t_start
    n_sets, n_cases = len(catalogue), group.size
    coefficients = np.zeros((n_sets, n_cases, breakpoints.size, N_COEFFICIENTS))
    coefficients[:, :, 0, Y0][..., 1] = v_f0[None, :]  # y0 = [p_f, v_f, a_f] = [0, v_f0, 0]
    coefficients[:, :, :, C2] = jumps[..., 2]  # jumps are [Δf, Δf', Δf''] (see _forcing)
    coefficients[:, :, :, C1] = jumps[..., 1]
    coefficients[:, :, :, C0] = jumps[..., 0]
    solution = GroupSolution(kernel, group, catalogue, breakpoints, coefficients, None, None)
    if group.mode != "max-braking":
        return solution
    t_sw = max(group.switch_time, group.t_start)
    m, g = np.meshgrid(np.arange(n_sets), np.arange(n_cases), indexing="ij")
    y_sw = solution._superposed_flat(np.full(m.size, t_sw), m.ravel(), g.ravel()).reshape(n_sets, n_cases, 3)
    stop = _braking_stop_time(y_sw, catalogue.lag, group.max_braking, t_sw)
    return GroupSolution(kernel, group, catalogue, breakpoints, coefficients, y_sw, stop)


def _braking_stop_time(y_sw: np.ndarray, lag: np.ndarray, ub: float, t_sw: float) -> np.ndarray:
    """Exact time the follower's speed reaches 0 under constant demand ``ub < 0``: ``(M, G)``.

    ``v(δ)`` is concave when ``a0 > ub`` and decreasing when ``a0 <= ub``, so it
    has exactly one downward zero crossing after the switch.
    """
    shape = y_sw.shape[:2]
    p0, v0, a0 = (y_sw[..., k].ravel() for k in range(3))
    lag_b = np.broadcast_to(lag[:, None], shape).ravel()
    hi = (np.maximum(v0, 0.0) + np.abs(a0 - ub) * lag_b) / -ub + 2.0 * lag_b + 1.0
    lo = np.zeros_like(v0)

    def speed(delta, idx):
        _, v, a = _braking_state(p0[idx], v0[idx], a0[idx], lag_b[idx], ub, delta)
        return v, a

    all_idx = np.arange(v0.size)
    for _ in range(60):
        v_hi, _ = speed(hi, all_idx)
        if (v_hi < 0).all():
            break
        hi = np.where(v_hi < 0, hi, 2 * hi)
    delta = bracketed_newton(speed, lo, hi)
    return np.where(v0 <= 0, t_sw, t_sw + delta).reshape(shape)
