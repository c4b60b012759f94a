"""Exact method of steps for one cut-in, with events: the general (per-case) solver.

The follower's trajectory is built segment by segment. On each segment the
follower obeys a constant-coefficient linear ODE whose state stacks the
follower state ``y``, the state of the segment that holds ``t - θ`` (itself
such a stack, down to the constant-speed history) and the scripted vehicle's
``[p, v, a, 1]`` at ``t - θ``. Each segment is therefore solved exactly by one
matrix exponential ``z(t) = expm(F (t - t_a)) z(t_a)``: the classic method of
steps, written as an augmented block-triangular system. A segment ends where
anything its right-hand side depends on changes: the end of the delayed
segment (+θ), a breakpoint of the scripted vehicle's acceleration (+θ), the
sensor's switch to the cut-in vehicle at ``θ - φ``, or an event.

Events are exact: the follower's speed reaching 0 is located by root finding
(the follower then stays stopped with zero acceleration), and a stopped
follower restarts when its demand becomes positive again.

This solver handles every case and is the reference of the vectorized
engine in :mod:`analysis.engine.superposition`. The stacked state grows by 7 per
segment, and so does the cost of its matrix exponentials: for ``0 < θ <=``
:data:`~analysis.engine.chain_taylor.MAX_DELAY_S` :func:`solve_chain` holds each
segment as its Taylor polynomial instead (:mod:`analysis.engine.chain_taylor`: the
same segments and events, the exact recursion of the coefficients, the
dropped tail below round-off; 5-10x faster), and falls back to the stacked
form for θ = 0, longer delays or a segment whose series does not reach
round-off. :func:`solve_chains` solves many cases that share the timing at
once: in Taylor form they are stepped together, with array operations over
the cases. The bounded-law solver :mod:`analysis.engine.bounded` steps with the same
:class:`MethodOfSteps` (history, solved segments, switch, augmented system)
and the same event scans, in the stacked form.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq
from scipy.sparse.linalg import expm_multiply

from acc_controller.catalogue import ParameterCatalogue
from analysis.engine.blas import single_blas_thread
from analysis.engine.chain_taylor import MAX_DELAY_S, TaylorBank, solve_taylor
from analysis.engine.model import feedback_rows, follower_matrices
from analysis.engine.tracks import Track

__all__ = ["Segment", "ChainSolution", "MethodOfSteps", "solve_chain", "solve_chains"]

#: Sampling step (s) used to bracket events inside a segment before root finding.
EVENT_SCAN_STEP = 0.01
#: Root-finding tolerance (s) for events.
EVENT_XTOL = 1e-13
#: Times closer than this (s) to a segment or piece boundary count as on it.
SNAP = 1e-11
#: A speed below this (m/s) after a segment start counts as reversing.
REVERSE_TOLERANCE = 1e-10

_J_EXO = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])


#: Stacked states up to this size are propagated with a dense ``expm``; larger
#: ones (the stack grows by 7 per segment) with ``expm_multiply``, which forms
#: only the action on the state vector (10x faster at size 318, same result to 1e-14 m).
DENSE_EXPM_MAX_SIZE = 24


def _propagate(F: np.ndarray, z: np.ndarray, h: float) -> np.ndarray:
    """``expm(F h) @ z``."""
    if F.shape[0] <= DENSE_EXPM_MAX_SIZE:
        return expm(F * h) @ z
    return expm_multiply(F * h, z)


def _propagate_grid(F: np.ndarray, z: np.ndarray, h: float, n: int) -> np.ndarray:
    """``expm(F k h) @ z`` for ``k = 0 .. n``, shape ``(n + 1, len(z))``."""
    if F.shape[0] > DENSE_EXPM_MAX_SIZE:
        return expm_multiply(F, z, start=0.0, stop=n * h, num=n + 1, endpoint=True)
    step = expm(F * h)
    out = np.empty((n + 1, z.size))
    out[0] = z
    for k in range(1, n + 1):
        out[k] = step @ out[k - 1]
    return out


@dataclass(frozen=True)
class Segment:
    """One exactly solved piece ``z(t) = expm(F (t - t_a)) z_a`` on ``[t_a, t_b]``.

    The first three entries of ``z`` are always the follower state ``y``.
    ``kind`` is ``history``, ``feedback``, ``max-braking`` or ``stopped``.
    """

    t_a: float
    t_b: float
    F: np.ndarray
    z_a: np.ndarray
    kind: str

    def state(self, t: float) -> np.ndarray:
        """The stacked state at ``t``."""
        return _propagate(self.F, self.z_a, t - self.t_a)

    def follower(self, t: float) -> np.ndarray:
        """``y(t) = [p_f, v_f, a_f]``."""
        return self.state(t)[:3]


@dataclass(frozen=True)
class ChainSolution:
    """The follower's exact trajectory as a list of segments."""

    segments: tuple[Segment, ...]
    t_start: float
    t_end: float

    def segment_at(self, t: float) -> Segment:
        """The segment holding ``t`` (the later one at a boundary)."""
        if t < self.t_start:
            return self.segments[0]
        for seg in reversed(self.segments[1:]):
            if seg.t_a <= t:
                return seg
        return self.segments[0]

    def follower(self, t: float) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at ``t`` (history before the start)."""
        return self.segment_at(t).follower(t)

    @property
    def in_taylor_form(self) -> bool:
        """Whether the segments are those of :func:`~analysis.engine.chain_taylor.solve_taylor`."""
        return TaylorBank.holds(self.segments)

    @cached_property
    def _bank(self) -> TaylorBank:
        return TaylorBank([self.segments])

    def follower_on(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at each of ``times``, shape ``(n, 3)``."""
        times = np.asarray(times, dtype=float)
        if self.in_taylor_form:
            return self._bank.follower_on(times)[0]
        out = np.empty((times.size, 3))
        for i, t in enumerate(times):
            out[i] = self.follower(t)
        return out


class MethodOfSteps:
    """The solution so far of one cut-in: the constant-speed history and the solved segments.

    The part shared by the event solvers :func:`solve_chain` and
    :func:`analysis.engine.bounded.solve_bounded`: the segment holding ``t - θ``, the
    sensor's switch, the scripted vehicle acted on, and the augmented
    (method-of-steps) system of the next segment before the controller's law
    is added to it.

    Parameters
    ----------
    catalogue, follower_speed, leader, cutin, t_start, delay, switch_time, mode
        As for :func:`solve_chain`; before ``t_start`` the follower drove at
        ``follower_speed`` with ``a_f = 0`` (the history segment).
    """

    def __init__(self, catalogue, follower_speed, leader, cutin, t_start, delay, switch_time, mode):
        m3, b = follower_matrices(catalogue.lag)
        self.m3, self.b = m3[0], b[0]
        k_f, w_row = feedback_rows(catalogue)
        self.k_f, self.w_row = k_f[0], w_row[0]
        self.theta = float(delay)
        self.leader, self.cutin = leader, cutin
        self.t_start, self.switch_time, self.mode = t_start, switch_time, mode
        self.history = Segment(
            t_a=t_start,
            t_b=t_start,
            F=np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
            z_a=np.array([0.0, follower_speed, 0.0]),
            kind="history",
        )
        self.segments: list[Segment] = [self.history]

    def lookup(self, t: float) -> Segment:
        """The segment holding ``t`` (the later one at a boundary, within :data:`SNAP`)."""
        if t < self.t_start - SNAP:
            return self.history
        for seg in reversed(self.segments[1:]):
            if seg.t_a <= t + SNAP:
                return seg
        return self.history

    def switched(self, t: float) -> bool:
        """Whether the controller acts on the cut-in vehicle at ``t`` (also elementwise)."""
        # Segment starts are sums of θ-steps and carry round-off: a start a hair
        # before the switch is at the switch (else a whole segment of length θ
        # would still act on the original leader).
        return t >= self.switch_time - SNAP

    def braking(self, t: float) -> bool:
        """Whether the follower demands its braking bound at ``t`` (``max-braking``, switched; also elementwise)."""
        return (self.mode == "max-braking") & self.switched(t)

    def track_for(self, t: float) -> Track:
        """The scripted vehicle the controller acts on at ``t``."""
        return self.cutin if self.switched(t) else self.leader

    def braking_system(self, y: np.ndarray, u: float) -> tuple[np.ndarray, np.ndarray]:
        """``F`` and ``z`` of a segment from follower state ``y`` under the constant demand ``u``."""
        F = np.zeros((4, 4))
        F[:3, :3] = self.m3
        F[:3, 3] = self.b * u
        return F, np.concatenate([y, [1.0]])

    def open_loop(self, t: float, y: np.ndarray):
        """The augmented system of a segment from ``t`` with follower state ``y``, without the law.

        Returns
        -------
        F : numpy.ndarray
            The follower's own dynamics ``M`` in the first three rows, the
            delayed segment's and the scripted vehicle's blocks below; the
            caller adds its law ``b ⊗ row`` to the first three rows.
        z : numpy.ndarray
            ``[y, z(t - θ), p, v, a, 1]`` (no delayed block when θ = 0).
        y_cols : numpy.ndarray
            The columns of ``z`` holding ``y(t - θ)``.
        exo : int
            The first column of the scripted vehicle's ``[p, v, a, 1]``.
        ends : list of float
            Times where the right-hand side changes form: the switch, the end
            of the delayed segment (+θ), the next breakpoint of the scripted
            vehicle (+θ).
        """
        track = self.track_for(t)
        ends = [] if self.switched(t) else [self.switch_time]
        if self.theta > 0:
            r = t - self.theta
            delayed = self.lookup(r)
            z_delayed = delayed.state(r)
            d_j = z_delayed.size
            F = np.zeros((3 + d_j + 4, 3 + d_j + 4))
            F[3 : 3 + d_j, 3 : 3 + d_j] = delayed.F
            z = np.concatenate([y, z_delayed, _exo_state(track, r)])
            y_cols, exo = np.arange(3, 6), 3 + d_j
            delayed_end = delayed.t_b if delayed.kind != "history" else self.t_start
            if delayed_end > r + SNAP:
                ends.append(delayed_end + self.theta)
            ends.append(_next_exo_break(track, r) + self.theta)
        else:
            F = np.zeros((7, 7))
            z = np.concatenate([y, _exo_state(track, t)])
            y_cols, exo = np.arange(3), 3
            ends.append(_next_exo_break(track, t))
        F[:3, :3] = self.m3
        F[exo:, exo:] = _J_EXO
        return F, z, y_cols, exo, ends

    def solution(self, t_end: float) -> ChainSolution:
        """The segments solved so far as a :class:`ChainSolution` up to ``t_end``."""
        return ChainSolution(tuple(self.segments), self.t_start, t_end)


def _exo_state(track: Track, r: float) -> np.ndarray:
    """The scripted vehicle's ``[p, v, a, 1]`` at ``r`` (right-continuous, snapped)."""
    return np.array([*track.state_at(r, snap=SNAP), 1.0])


def _next_exo_break(track: Track, r: float) -> float:
    """The scripted vehicle's first breakpoint after ``r`` (``inf``: none)."""
    later = track.breakpoints[track.breakpoints > r + SNAP]
    return float(later[0]) if later.size else np.inf


@single_blas_thread
def solve_chain(
    catalogue: ParameterCatalogue,
    follower_speed: float,
    leader: Track,
    cutin: Track,
    *,
    t_start: float,
    t_end: float,
    delay: float,
    switch_time: float,
    mode: str,
    max_braking: float,
) -> ChainSolution:
    """Solve one cut-in exactly (one parameter set: ``len(catalogue) == 1``).

    Parameters
    ----------
    catalogue : ParameterCatalogue
        One parameter set.
    follower_speed : float
        v_f at ``t_start`` (m/s); the follower's front is at 0 then.
    leader, cutin : Track
        The scripted vehicles.
    t_start, t_end : float
        Horizon (s, paper time).
    delay : float
        θ (s).
    switch_time : float
        ``θ - φ`` (s): from then on the controller acts on the cut-in vehicle.
    mode : {"linear", "max-braking"}
    max_braking : float
        u_b (m/s²).
    """
    (solution,) = solve_chains(
        [(catalogue, follower_speed, leader, cutin)],
        t_start=t_start,
        t_end=t_end,
        delay=delay,
        switch_time=switch_time,
        mode=mode,
        max_braking=max_braking,
    )
    return solution


@single_blas_thread
def solve_chains(
    cases,
    *,
    t_start: float,
    t_end: float,
    delay: float,
    switch_time: float,
    mode: str,
    max_braking: float,
) -> list[ChainSolution]:
    """:func:`solve_chain` for several cut-ins that share the timing and the response.

    Parameters
    ----------
    cases : sequence of (ParameterCatalogue, float, Track, Track)
        Each case's parameter set (one), follower speed (m/s), leader and cut-in vehicle.
    t_start, t_end, delay, switch_time, mode, max_braking
        As for :func:`solve_chain`.

    For ``0 < θ <=`` :data:`~analysis.engine.chain_taylor.MAX_DELAY_S` the cases
    are solved together in Taylor form; a case whose series does not reach
    round-off, or any case at other delays, in the stacked form.
    """
    for catalogue, *_ in cases:
        if len(catalogue) != 1:
            raise ValueError(f"solve_chain takes one parameter set, got {len(catalogue)}")

    def steps_of(case) -> MethodOfSteps:
        return MethodOfSteps(*case, t_start, delay, switch_time, mode)

    taylor = [None] * len(cases)
    if 0.0 < float(delay) <= MAX_DELAY_S and cases:
        taylor = solve_taylor(
            [steps_of(case) for case in cases],
            t_end=t_end,
            max_braking=max_braking,
            snap=SNAP,
            scan_step=EVENT_SCAN_STEP,
            xtol=EVENT_XTOL,
            reverse_tol=REVERSE_TOLERANCE,
        )
    return [
        _solve_stacked(steps_of(case), t_end, max_braking)
        if segments is None
        else ChainSolution(tuple(segments), t_start, t_end)
        for case, segments in zip(cases, taylor)
    ]


def _solve_stacked(steps: MethodOfSteps, t_end: float, max_braking: float) -> ChainSolution:
    """The method of steps of ``steps`` to ``t_end`` in the stacked form (matrix exponentials)."""
    b, k_f, w_row, theta = steps.b, steps.k_f, steps.w_row, steps.theta

    def demand(t: float) -> float:
        """The controller's demand u(t) (m/s²) from the solution so far."""
        if steps.braking(t):
            return max_braking
        r = t - theta
        y = steps.lookup(r).follower(r)
        p, v, _ = steps.track_for(t).state(np.array([r]), side=1)
        return float(k_f @ y + w_row @ np.array([p[0], v[0], 0.0, 1.0]))

    t = steps.t_start
    y = steps.history.z_a.copy()
    stopped = False
    while t < t_end - SNAP:
        ends = [t_end]
        if stopped:
            t_b = t_end if steps.braking(t) else _first_positive(demand, t, t_end)
            seg = Segment(t, t_b, np.zeros((3, 3)), np.array([y[0], 0.0, 0.0]), "stopped")
            steps.segments.append(seg)
            y = np.array([y[0], 0.0, 0.0])
            t = t_b
            stopped = False
            continue
        if steps.braking(t):
            F, z = steps.braking_system(y, max_braking)
            kind = "max-braking"
        else:
            F, z, y_cols, exo, more = steps.open_loop(t, y)
            F[:3, y_cols] += np.outer(b, k_f)
            F[:3, exo:] = np.outer(b, w_row)
            ends += more
            kind = "feedback"
        t_b = min(e for e in ends if e > t + SNAP)
        t_stop = _stop_time(F, z, t, t_b)
        if t_stop is not None:
            t_b = t_stop
            stopped = True
        seg = Segment(t, t_b, F, z, kind)
        steps.segments.append(seg)
        y = seg.follower(t_b)
        if stopped:
            y = np.array([y[0], 0.0, 0.0])
        t = t_b
    return steps.solution(t_end)


def _scan(F: np.ndarray, z: np.ndarray, t_a: float, t_b: float) -> tuple[float, np.ndarray]:
    """The stacked state sampled on ``[t_a, t_b]`` at most :data:`EVENT_SCAN_STEP` apart.

    Returns the sampling step ``h`` and the samples, shape ``(n + 1, len(z))``.
    """
    n = max(1, int(np.ceil((t_b - t_a) / EVENT_SCAN_STEP)))
    h = (t_b - t_a) / n
    return h, _propagate_grid(F, z, h, n)


def _first_reversing(grid: np.ndarray) -> int | None:
    """The first sample after the start whose speed counts as reversing, or None."""
    below = np.flatnonzero(grid[1:, 1] < -REVERSE_TOLERANCE)
    return int(below[0]) + 1 if below.size else None


def _refine(f, t_lo: float, t_hi: float) -> float:
    """The root of ``f`` in ``[t_lo, t_hi]`` (a sign change) to :data:`EVENT_XTOL`."""
    return brentq(f, t_lo, t_hi, xtol=EVENT_XTOL, rtol=4 * np.finfo(float).eps)


def _stop_time(F: np.ndarray, z: np.ndarray, t_a: float, t_b: float) -> float | None:
    """First time in ``(t_a, t_b]`` at which the follower's speed falls to 0, or None."""
    h, grid = _scan(F, z, t_a, t_b)
    k = _first_reversing(grid)
    if k is None:
        return None
    t_lo, t_hi = t_a + (k - 1) * h, t_a + k * h

    def speed(t: float) -> float:
        return float(_propagate(F, z, t - t_a)[1])

    if speed(t_lo) <= 0.0:
        return t_lo
    return _refine(speed, t_lo, t_hi)


def _first_positive(demand, t_a: float, t_end: float) -> float:
    """First time after ``t_a`` at which a stopped follower's demand is positive (else ``t_end``).

    The demand is scanned every :data:`EVENT_SCAN_STEP` and the first positive
    sample's interval refined with ``brentq``.
    """
    n = max(1, int(np.ceil((t_end - t_a) / EVENT_SCAN_STEP)))
    times = np.linspace(t_a, t_end, n + 1)
    previous = times[0]
    for t in times[1:]:
        if demand(t) > 0.0:
            if demand(previous) > 0.0:
                return previous
            return _refine(demand, previous, t)
        previous = t
    return t_end
