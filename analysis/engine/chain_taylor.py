"""The event solver of :mod:`analysis.engine.chain` with each segment held as its Taylor polynomial.

Same problem, same segments and same events as the stacked solver
(:class:`analysis.engine.chain.MethodOfSteps`): the method of steps cuts the horizon
where the right-hand side changes form (the end of the delayed segment +θ, a
breakpoint of the scripted vehicle +θ, the sensor's switch, a stop or a
restart). On a feedback segment ``[t_a, t_b]`` (at most θ long) the follower
obeys ``p' = v, v' = a, a' = (u - a)/T_L`` with the demand
``u(t) = k_f·y(t - θ) + w·[p, v, 0, 1](t - θ)``, where ``y(t - θ)`` lies on
one earlier segment (a polynomial) and the scripted vehicle on one quadratic
piece: ``u`` is a polynomial in ``h = t - t_a``, and so is ``y``, whose
Taylor coefficients follow from ``u``'s by the exact recursion

    p_{j+1} = v_j/(j+1),  v_{j+1} = a_j/(j+1),  a_{j+1} = (u_j - a_j)/(T_L (j+1)).

The solution is entire, so its Taylor series converges on any segment; it is
kept to degree :data:`DEGREE` and each segment checks that the dropped tail
is below round-off (:data:`TAIL_TOLERANCE` relative to the state, about
1e-17 m on a 0.3 s segment). A max-braking segment
(``u = u_b``, no delay term) is held in closed form. The stacked system
(one matrix exponential whose size grows by 7 per segment) and this
representation give the same trajectory; this one costs a few polynomial
operations per segment instead of matrix exponentials of size up to ~150.

Many cases are solved together (:class:`_TaylorBatch`; the standstill
cases of a whole catalogue evaluation, or one case). Each keeps its own
time, state and segments, in arrays padded over the cases; every pass
solves the next segment of every case still running, with array operations
over the cases and none that grows with the number of segments:

* each solved segment keeps the series of its feedback term ``k_f·y`` (in
  ``t - t_a``), so the delayed demand is that series moved to the new
  origin ``c = t - θ - t_a``: the Taylor shift
  ``i!·d_i = Σ_k (i + k)!·s_{i+k}·c^k/k!``, one Hankel product (none where
  ``c = 0``, the common case: segment ends propagate by θ);
* the scripted vehicle's quadratic piece at ``t - θ`` and its next
  breakpoint are read from padded tracks
  (:class:`~analysis.engine.tracks.TrackBank`);
* the recursion in closed form (:func:`_feedback_coefficients`), then the
  powers of each segment's length serve the tail check, the end state and
  a bound ``|v(h) - v_0| <= Σ_j |v_j| L^j`` that rules a stop out without
  sampling the speed.

The events of a pass are found together too, with the scans of the
stacked solver: the segments whose bound allows a stop are sampled every
``scan_step`` (at most) and the first reversing sample's interval refined;
the followers that stopped wait for a positive demand, sampled from the
stop to the end and the first positive sample's interval refined. Both
roots by bracketed Newton iterations over the cases
(:func:`analysis.engine.roots.bracketed_newton`: speed and acceleration,
demand and its rate, from the series). Only a max-braking segment (closed
form, once per case) is taken one case at a time.

A stopped follower's demand is read from the stopped state once the delay
line reaches the stop (``y(t - θ) = [p_s, 0, 0]`` for ``t - θ`` after the
stop), as in the solve_ivp reference.

The solutions are evaluated together by :class:`TaylorBank`
(coefficients stacked: one gather and one contraction per call).

Used by :func:`analysis.engine.chain.solve_chains` (and so
:func:`~analysis.engine.chain.solve_chain`) for ``0 < θ <=`` :data:`MAX_DELAY_S`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from analysis.engine.roots import bracketed_newton
from analysis.engine.tracks import TrackBank

__all__ = [
    "DEGREE",
    "MAX_DELAY_S",
    "TaylorSegment",
    "BrakingSegment",
    "TaylorBank",
    "solve_taylor",
]

#: Degree of each segment's Taylor polynomial.
DEGREE = 40
#: Longest delay (s), and so longest feedback segment, this solver takes.
MAX_DELAY_S = 0.6
#: The dropped tail of a segment's series, relative to ``1 + max |y|``, must stay below this.
TAIL_TOLERANCE = 1e-16

_J = np.arange(DEGREE + 1)
_FACTORIAL = np.cumprod(np.concatenate([[1.0], _J[1:].astype(float)]))
_SIGN = (-1.0) ** _J


def _powers(h, width: int = DEGREE + 1) -> np.ndarray:
    """``[1, h, h², ...]`` (``width`` terms) of each ``h``: shape ``h.shape + (width,)``.

    By doubling: the terms ``k .. 2k - 1`` are the first ``k`` times ``h^k``, so
    ``log2(width)`` products of whole blocks (contiguous along the values, the
    powers axis moved last at the end).
    """
    h = np.asarray(h, dtype=float)
    out = np.empty((width,) + h.shape)
    out[0] = 1.0
    done, step = 1, h  # step = h^done
    while done < width:
        block = min(done, width - done)
        np.multiply(out[:block], step, out=out[done : done + block])
        done += block
        step = step * step
    return out.transpose(tuple(range(1, out.ndim)) + (0,))


class TaylorSegment:
    """``y(t) = Σ_j c_j (t - t_a)^j`` on ``[t_a, t_b]``; ``coeffs`` has shape ``(3, n)``.

    ``kind`` is ``history``, ``feedback`` or ``stopped``.
    """

    def __init__(self, t_a: float, t_b: float, coeffs: np.ndarray, kind: str):
        self.t_a, self.t_b, self.coeffs, self.kind = float(t_a), float(t_b), coeffs, kind

    def follower_at(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at each of ``times``, shape ``(n, 3)``."""
        return _powers(np.asarray(times, dtype=float) - self.t_a, self.coeffs.shape[1]) @ self.coeffs.T

    def follower(self, t: float) -> np.ndarray:
        """``y(t) = [p_f, v_f, a_f]``."""
        return self.coeffs @ _powers(t - self.t_a, self.coeffs.shape[1])


class BrakingSegment:
    """The follower under the constant demand ``u_b`` from ``y_a`` at ``t_a`` (closed form)."""

    kind = "max-braking"

    def __init__(self, t_a: float, t_b: float, y_a: np.ndarray, demand: float, lag: float):
        self.t_a, self.t_b, self.y_a, self.u, self.lag = (
            float(t_a),
            float(t_b),
            y_a,
            float(demand),
            float(lag),
        )

    def follower_at(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at each of ``times``, shape ``(n, 3)``."""
        h = np.asarray(times, dtype=float) - self.t_a
        p0, v0, a0 = self.y_a
        T, u = self.lag, self.u
        decay = -np.expm1(-h / T)  # 1 - e^{-h/T}
        a = u + (a0 - u) * (1.0 - decay)
        v = v0 + u * h + (a0 - u) * T * decay
        p = p0 + v0 * h + 0.5 * u * h**2 + (a0 - u) * T * (h - T * decay)
        return np.column_stack([p, v, a])

    def follower(self, t: float) -> np.ndarray:
        """``y(t) = [p_f, v_f, a_f]``."""
        return self.follower_at(np.array([t]))[0]

    def speed_at(self, times: np.ndarray) -> np.ndarray:
        """``v_f`` (m/s) at ``times`` (any shape)."""
        return self.follower_at(np.ravel(times))[:, 1].reshape(np.shape(times))

    def speed(self, t: float) -> float:
        """``v_f(t)`` (m/s)."""
        return float(self.follower(t)[1])


#: The (zero) coefficient rows a :class:`TaylorBank` keeps for a closed-form segment.
_NO_COEFFICIENTS = np.zeros((3, DEGREE + 1))


def _padded(coeffs: np.ndarray) -> np.ndarray:
    """``coeffs`` ``(3, n)`` zero-padded to ``(3, DEGREE + 1)``."""
    if coeffs.shape[1] == DEGREE + 1:
        return coeffs
    return np.pad(coeffs, ((0, 0), (0, DEGREE + 1 - coeffs.shape[1])))


class TaylorBank:
    """Solutions of :func:`solve_taylor` (segment lists, history first) evaluated together.

    The polynomial segments' coefficients are stacked, zero-padded to
    :data:`DEGREE`: ``coeffs`` has shape ``(S, 3, DEGREE + 1)`` for the S
    segments of all solutions; a max-braking segment (closed form) keeps a
    zero row and is evaluated by itself.

    Parameters
    ----------
    solutions : sequence of sequences of TaylorSegment or BrakingSegment
        The segments of each solution, in time order.
    """

    def __init__(self, solutions: Sequence[Sequence]):
        counts = np.array([len(segments) for segments in solutions])
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]])  # each solution's history row
        flat = [seg for segments in solutions for seg in segments]
        self.t_a = np.array([seg.t_a for seg in flat])
        self.closed_form = {k: seg for k, seg in enumerate(flat) if isinstance(seg, BrakingSegment)}
        self.coeffs = np.stack([_padded(getattr(seg, "coeffs", _NO_COEFFICIENTS)) for seg in flat])
        self.is_closed_form = np.zeros(len(flat), dtype=bool)
        self.is_closed_form[list(self.closed_form)] = True
        self.starts = np.full((len(solutions), max(counts.max() - 1, 1)), np.inf)  # t_a after the history
        for i, segments in enumerate(solutions):
            self.starts[i, : len(segments) - 1] = [seg.t_a for seg in segments[1:]]

    @staticmethod
    def holds(segments: Sequence) -> bool:
        """Whether ``segments`` are all in the form of :func:`solve_taylor`."""
        return all(isinstance(seg, (TaylorSegment, BrakingSegment)) for seg in segments)

    def follower_at(self, times: np.ndarray, which: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` of solution ``which[k]`` at ``times[k]``, shape ``(n, 3)``.

        At a segment boundary the later segment; before the start, the history.
        """
        times = np.asarray(times, dtype=float)
        return self._on_segments(
            times, self.first[which] + (self.starts[which] <= times[:, None]).sum(axis=1)
        )

    def follower_on(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` of every solution at the shared ``times``, shape ``(G, n, 3)``."""
        times = np.asarray(times, dtype=float)
        return np.stack(
            [
                self._on_segments(times, first + np.searchsorted(starts, times, side="right"))
                for first, starts in zip(self.first, self.starts)
            ]
        )

    def _on_segments(self, times: np.ndarray, row: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at each of ``times`` on the segments ``row`` (of all solutions), ``(n, 3)``."""
        y = np.einsum("nij,nj->ni", self.coeffs[row], _powers(times - self.t_a[row]))
        closed = self.is_closed_form[row]
        if closed.any():
            for k in np.unique(row[closed]):
                sel = row == k
                y[sel] = self.closed_form[int(k)].follower_at(times[sel])
        return y


def _feedback_coefficients(y: np.ndarray, u: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Taylor coefficients of the follower from ``y`` under the demand polynomial ``u``, ``(K, 3, DEGREE + 1)``.

    ``y`` is ``(K, 3)``, ``u`` ``(K, DEGREE + 1)`` and ``scale`` the cases'
    ``j! T_L^j`` (:func:`_lag_scale`). The recursion
    ``a_{j+1} = (u_j - a_j)/(T_L (j+1))`` in closed form: with
    ``A_j = a_j j! T_L^j`` and ``U_j = u_j j! T_L^j``, ``A_{j+1} = U_j - A_j``, so
    ``(-1)^j A_j = A_0 - Σ_{i<j} (-1)^i U_i``.
    """
    c = np.empty((y.shape[0], 3, DEGREE + 1))
    a = c[:, 2]
    a[:, 0] = y[:, 2]
    big_u = _SIGN[:-1] * u[:, :-1] * scale[:, :-1]
    a[:, 1:] = _SIGN[1:] * (y[:, 2:3] - np.cumsum(big_u, axis=1)) / scale[:, 1:]
    c[:, 1, 0], c[:, 1, 1:] = y[:, 1], a[:, :-1] / _J[1:]
    c[:, 0, 0], c[:, 0, 1:] = y[:, 0], c[:, 1, :-1] / _J[1:]
    return c


def _lag_scale(lag: np.ndarray) -> np.ndarray:
    """``j! T_L^j`` of each lag ``T_L`` (s), shape ``(K, DEGREE + 1)``."""
    return _FACTORIAL * np.asarray(lag, dtype=float)[:, None] ** _J


#: ``[i, k] = i + k``: the Hankel gather of :func:`_shifted`.
_HANKEL = _J[:, None] + _J[None, :]


def _shifted(series: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The coefficients in ``h`` of ``Σ_j s_j (h + c)^j`` for each row of ``series`` ``(K, DEGREE + 1)``.

    ``i!·d_i = Σ_k (i + k)!·s_{i+k}·c^k/k!``: a Hankel matrix of ``j!·s_j``
    (zero beyond :data:`DEGREE`) times ``c^k/k!``. Rows with ``c = 0`` are copied.
    """
    out = series.copy()
    move = np.flatnonzero(c != 0.0)
    if move.size:
        padded = np.zeros((move.size, 2 * DEGREE + 1))
        padded[:, : DEGREE + 1] = series[move] * _FACTORIAL
        weights = _powers(c[move]) / _FACTORIAL
        out[move] = np.einsum("mik,mk->mi", padded[:, _HANKEL], weights) / _FACTORIAL
    return out


def _tail_fits(c: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """Whether each series ``c`` ``(K, 3, DEGREE + 1)`` is complete to round-off over its segment.

    ``powers`` are those of the segments' lengths, ``(K, DEGREE + 1)``: the last
    two terms, at their largest over the rows, are below :data:`TAIL_TOLERANCE`
    relative to ``1 + max |y|``.
    """
    tail = np.einsum("kj,kj->k", np.abs(c[:, :, -2:]).max(axis=1), powers[:, -2:])
    return tail <= TAIL_TOLERANCE * (1.0 + np.abs(c[:, :, 0]).max(axis=1))


def _may_stop(speed: np.ndarray, powers: np.ndarray, reverse_tol: float) -> np.ndarray:
    """Whether each speed series ``(K, DEGREE + 1)`` may fall to 0 on its segment: ``v_0 - Σ_j |v_j| L^j <= tol``."""
    return ~(speed[:, 0] - np.einsum("kj,kj->k", np.abs(speed[:, 1:]), powers[:, 1:]) > reverse_tol)


def _first_reversing(t_a, t_b, speed_on, scan_step: float, reverse_tol: float):
    """The first scan interval of each segment ``[t_a, t_b]`` whose end counts as reversing.

    Each segment is sampled at most ``scan_step`` (s) apart, ``n + 1`` times;
    ``speed_on(times)`` gives the speeds (m/s) at ``times`` ``(K, n_max + 1)``.
    Returns the interval ends ``t_lo``, ``t_hi`` (s) and whether there is one, each ``(K,)``.
    """
    n = np.maximum(1, np.ceil((t_b - t_a) / scan_step).astype(int))
    h = (t_b - t_a) / n
    k = np.arange(n.max() + 1)
    speeds = speed_on(t_a[:, None] + h[:, None] * k)
    below = (speeds[:, 1:] < -reverse_tol) & (k[1:] <= n[:, None])
    first = np.argmax(below, axis=1) + 1
    return t_a + (first - 1) * h, t_a + first * h, below.any(axis=1)


#: Kinds of segments, indexed by the codes of :class:`_SegmentStore`.
_KINDS = ("history", "feedback", "stopped", "max-braking")
_HISTORY, _FEEDBACK, _STOPPED, _BRAKING = range(len(_KINDS))


class _SegmentStore:
    """The segments of K solutions so far, padded to a shared capacity.

    Row ``k`` holds ``n[k]`` segments in time order, history first: start and
    end times ``t_a``, ``t_b`` (s; ``inf`` beyond ``n[k]``), Taylor
    coefficients ``(3, DEGREE + 1)`` (zero for a closed-form braking segment),
    the series of the feedback term ``k_f·y`` in ``t - t_a`` and the kind (an
    index into :data:`_KINDS`).
    """

    def __init__(self, n_cases: int, capacity: int = 48):
        self.n = np.zeros(n_cases, dtype=int)
        self.t_a = np.full((n_cases, capacity), np.inf)
        self.t_b = np.full((n_cases, capacity), np.inf)
        self.coeffs = np.zeros((n_cases, capacity, 3, DEGREE + 1))
        self.series = np.zeros((n_cases, capacity, DEGREE + 1))
        self.kind = np.zeros((n_cases, capacity), dtype=np.int8)

    def append(self, rows, t_a, t_b, coeffs, series, kind: int) -> None:
        """Append one segment to each of ``rows``."""
        if self.n[rows].max() >= self.t_a.shape[1]:
            self._grow()
        j = self.n[rows]
        self.t_a[rows, j], self.t_b[rows, j] = t_a, t_b
        self.coeffs[rows, j], self.series[rows, j], self.kind[rows, j] = coeffs, series, kind
        self.n[rows] += 1

    def _grow(self) -> None:
        for name, fill in (("t_a", np.inf), ("t_b", np.inf), ("coeffs", 0.0), ("series", 0.0), ("kind", 0)):
            old = getattr(self, name)
            new = np.full((old.shape[0], 2 * old.shape[1]) + old.shape[2:], fill, dtype=old.dtype)
            new[:, : old.shape[1]] = old
            setattr(self, name, new)

    def holding(self, rows, r: np.ndarray, t_start: float, snap: float) -> np.ndarray:
        """Index of the segment that holds ``r[i]`` (the later one at a boundary, within ``snap``).

        In solution ``rows[i]``, or with an integer ``rows`` in that one solution.
        """
        if np.ndim(rows) == 0:
            later = np.searchsorted(self.t_a[rows, 1 : self.n[rows]], r + snap, side="right")
        else:
            later = (self.t_a[rows, 1:] <= (r + snap)[:, None]).sum(axis=1)
        return np.where(r < t_start - snap, 0, later)

    def segments(self, k: int, closed_form: dict) -> list:
        """Solution ``k`` as :class:`TaylorSegment` and (``closed_form[(k, j)]``) :class:`BrakingSegment` objects."""
        n = self.n[k]
        rows = zip(
            self.t_a[k, :n].tolist(), self.t_b[k, :n].tolist(), self.coeffs[k, :n], self.kind[k, :n].tolist()
        )
        return [
            closed_form[(k, j)] if kind == _BRAKING else TaylorSegment(t_a, t_b, coeffs, _KINDS[kind])
            for j, (t_a, t_b, coeffs, kind) in enumerate(rows)
        ]


class _TaylorBatch:
    """The method of steps of K cut-ins in Taylor form, stepped together.

    Every case keeps its own time and segments; each pass solves the next
    segment of every case still running with array operations over the cases
    (the delayed series, its shift, the scripted vehicle, the recursion, the
    tail and stop checks, the stops' roots and the waits for a positive
    demand); only a max-braking segment is taken case by case. See
    :func:`solve_taylor` for the parameters.
    """

    def __init__(self, steps: Sequence, *, t_end, max_braking, snap, scan_step, xtol, reverse_tol):
        first = steps[0]
        self.steps = steps
        self.t_start, self.theta = first.t_start, first.theta
        self.switch_time, self.mode = first.switch_time, first.mode
        if any(
            (s.t_start, s.theta, s.switch_time, s.mode)
            != (self.t_start, self.theta, self.switch_time, self.mode)
            for s in steps
        ):
            raise ValueError("cases solved together must share t_start, delay, switch_time and mode")
        self.switched, self.braking = first.switched, first.braking  # elementwise over times
        self.t_end, self.max_braking, self.snap = t_end, max_braking, snap
        self.scan_step, self.xtol, self.reverse_tol = scan_step, xtol, reverse_tol
        self.lag = np.array([1.0 / s.b[2] for s in steps])
        self.scale = _lag_scale(self.lag)
        self.k_f = np.array([s.k_f for s in steps])
        self.w_row = np.array([s.w_row for s in steps])
        self.leaders = TrackBank.from_tracks([s.leader for s in steps])
        self.cutins = TrackBank.from_tracks([s.cutin for s in steps])
        n_cases = len(steps)
        v0 = np.array([float(s.history.z_a[1]) for s in steps])
        self.t = np.full(n_cases, float(self.t_start))
        self.y = np.column_stack([np.zeros(n_cases), v0, np.zeros(n_cases)])
        self.unfit = np.zeros(n_cases, dtype=bool)
        self.closed_form: dict[tuple[int, int], BrakingSegment] = {}
        self.store = _SegmentStore(n_cases)
        history = np.zeros((n_cases, 3, DEGREE + 1))
        history[:, 0, 1] = history[:, 1, 0] = v0  # p = v0 (t - t_start), v = v0
        rows = np.arange(n_cases)
        self.store.append(rows, self.t_start, self.t_start, history, self._series(rows, history), _HISTORY)

    def _series(self, rows: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
        """``k_f·y`` of ``rows`` on segments with coefficients ``coeffs`` ``(K, 3, DEGREE + 1)``."""
        return np.einsum("ki,kij->kj", self.k_f[rows], coeffs)

    def run(self) -> list:
        """Solve every case to ``t_end``: its segments, history first, or None where a series was unfit."""
        while True:
            live = np.flatnonzero((self.t < self.t_end - self.snap) & ~self.unfit)
            if live.size == 0:
                break
            braking = self.braking(self.t[live])
            for k in live[braking]:
                self._brake(int(k))
            if not braking.all():
                self._step(live[~braking])
        return [
            None if self.unfit[k] else self.store.segments(k, self.closed_form) for k in range(self.t.size)
        ]

    def _step(self, rows: np.ndarray) -> None:
        """The next feedback segment of each of ``rows``: appended, or cut at a stop."""
        t, y = self.t[rows], self.y[rows]
        r = t - self.theta
        held = self.store.holding(rows, r, self.t_start, self.snap)
        switched = self.switched(t)
        t_b = self._segment_ends(rows, t, r, held, switched)
        coeffs = _feedback_coefficients(y, self._delayed_demand(rows, r, held, switched), self.scale[rows])
        powers = _powers(t_b - t)
        fits = _tail_fits(coeffs, powers)
        self.unfit[rows[~fits]] = True
        t_stop = np.full(rows.size, np.nan)
        may = np.flatnonzero(fits & _may_stop(coeffs[:, 1], powers, self.reverse_tol))
        if may.size:
            t_stop[may] = self._stop_times(t[may], t_b[may], coeffs[may])
        moving = np.flatnonzero(fits & np.isnan(t_stop))
        if moving.size:
            self._advance(rows[moving], t[moving], t_b[moving], coeffs[moving], powers[moving])
        stops = np.flatnonzero(~np.isnan(t_stop))
        if stops.size:
            self._stop_in_segments(rows[stops], t[stops], t_stop[stops], coeffs[stops])

    def _segment_ends(self, rows, t, r, held, switched) -> np.ndarray:
        """Where the segments of ``rows`` from ``t`` end (s): the first change of their right-hand side.

        The end of the horizon, the switch, the end of the delayed segment
        ``held`` (+θ) or the acted-on vehicle's next breakpoint after ``r = t - θ`` (+θ).
        """
        delayed_end = self.store.t_b[rows, held]
        ends = np.column_stack(
            [
                np.full(rows.size, self.t_end),
                np.where(switched, np.inf, self.switch_time),
                np.where(delayed_end > r + self.snap, delayed_end + self.theta, np.inf),
                self._next_breakpoints(rows, r, switched) + self.theta,
            ]
        )
        return np.where(ends > (t + self.snap)[:, None], ends, np.inf).min(axis=1)

    def _delayed_demand(self, rows, r, held, switched) -> np.ndarray:
        """The demand on the segments of ``rows`` as series in ``t - t_a``, ``(K, DEGREE + 1)``.

        The feedback series of the delayed segments ``held``, moved to ``r = t_a - θ``,
        plus the acted-on vehicle's quadratic piece at ``r``.
        """
        u = _shifted(self.store.series[rows, held], r - self.store.t_a[rows, held])
        p, v, a = self._scripted(rows, r, switched, self.snap)
        w = self.w_row[rows]
        u[:, 0] += w[:, 0] * p + w[:, 1] * v + w[:, 3]
        u[:, 1] += w[:, 0] * v + w[:, 1] * a
        u[:, 2] += w[:, 0] * 0.5 * a
        return u

    def _advance(self, rows, t_a, t_b, coeffs, powers) -> None:
        """Append the feedback segments ``[t_a, t_b]`` with ``coeffs`` of ``rows``; move them to ``t_b``."""
        self.store.append(rows, t_a, t_b, coeffs, self._series(rows, coeffs), _FEEDBACK)
        self.t[rows] = t_b
        self.y[rows] = np.einsum("kij,kj->ki", coeffs, powers)

    def _acted_on(self, switched: np.ndarray):
        """``(bank, selection)`` of the vehicles acted on: the leaders before the switch, the cut-in vehicles after."""
        return ((self.leaders, ~switched), (self.cutins, switched))

    def _scripted(self, rows: np.ndarray, r: np.ndarray, switched: np.ndarray, snap: float) -> np.ndarray:
        """Position (m), speed (m/s) and acceleration (m/s²) of the acted-on vehicles at ``r``, ``(3, K)``.

        A time within ``snap`` (s) before a breakpoint counts as on it.
        """
        out = np.empty((3, rows.size))
        for bank, sel in self._acted_on(switched):
            if sel.any():
                out[:, sel] = bank.state_of(r[sel], rows[sel], snap=snap)
        return out

    def _next_breakpoints(self, rows: np.ndarray, r: np.ndarray, switched: np.ndarray) -> np.ndarray:
        """The acted-on vehicles' first breakpoints after ``r`` (s; ``inf``: none)."""
        out = np.empty(rows.size)
        for bank, sel in self._acted_on(switched):
            if sel.any():
                out[sel] = bank.next_breakpoint_of(r[sel], rows[sel], snap=self.snap)
        return out

    def _stop_times(self, t_a: np.ndarray, t_b: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
        """When the follower with ``coeffs`` ``(K, 3, DEGREE + 1)`` on ``[t_a, t_b]`` stops (NaN: it does not)."""

        def speed_on(times: np.ndarray) -> np.ndarray:
            return np.einsum("kj,knj->kn", coeffs[:, 1], _powers(times - t_a[:, None]))

        def speed_and_accel(times: np.ndarray, idx: np.ndarray) -> np.ndarray:
            return np.einsum("kij,kj->ik", coeffs[idx, 1:], _powers(times - t_a[idx]))

        t_lo, t_hi, found = _first_reversing(t_a, t_b, speed_on, self.scan_step, self.reverse_tol)
        out = np.full(t_a.size, np.nan)
        rows = np.flatnonzero(found)
        if rows.size:
            out[rows] = self._stop_roots(lambda x, idx: speed_and_accel(x, rows[idx]), t_lo[rows], t_hi[rows])
        return out

    def _stop_roots(self, speed_and_accel, t_lo: np.ndarray, t_hi: np.ndarray) -> np.ndarray:
        """The stop in each ``[t_lo, t_hi]``: ``t_lo`` where the speed is not positive there, else its root.

        ``speed_and_accel(times, idx)`` gives the speeds (m/s) and accelerations
        (m/s²) of the intervals ``idx`` at ``times``, shape ``(2, len(idx))``.
        """
        speed_lo = speed_and_accel(t_lo, np.arange(t_lo.size))[0]
        out = t_lo.copy()
        moving = np.flatnonzero(speed_lo > 0.0)
        if moving.size:
            out[moving] = bracketed_newton(
                lambda x, idx: speed_and_accel(x, moving[idx]),
                t_lo[moving],
                t_hi[moving],
                xtol=self.xtol,
                f_lo=speed_lo[moving],
            )
        return out

    def _stop_in_segments(
        self, rows: np.ndarray, t_a: np.ndarray, t_stop: np.ndarray, coeffs: np.ndarray
    ) -> None:
        """The feedback segments from ``t_a`` with ``coeffs`` of ``rows``, cut at their stops; then the stops."""
        self.store.append(rows, t_a, t_stop, coeffs, self._series(rows, coeffs), _FEEDBACK)
        self._stop(rows, t_stop, np.einsum("kj,kj->k", coeffs[:, 0], _powers(t_stop - t_a)))

    def _stop(self, rows: np.ndarray, t_stop: np.ndarray, position: np.ndarray) -> None:
        """``rows`` stop at ``t_stop`` at ``position`` (m) and wait for a positive demand (or the end)."""
        stopped = np.zeros((rows.size, 3, DEGREE + 1))
        stopped[:, 0, 0] = position
        # the demand reads the stopped state from the delay line while they wait
        self.store.append(rows, t_stop, self.t_end, stopped, self._series(rows, stopped), _STOPPED)
        t_restart = np.full(rows.size, float(self.t_end))
        waits = np.flatnonzero(~self.braking(t_stop))
        if waits.size:
            t_restart[waits] = self._first_positive(rows[waits], t_stop[waits])
        self.store.t_b[rows, self.store.n[rows] - 1] = t_restart
        self.t[rows] = t_restart
        self.y[rows] = np.column_stack([position, np.zeros(rows.size), np.zeros(rows.size)])

    def _brake(self, k: int) -> None:
        """Case ``k`` from the switch on under ``max-braking``: closed form to the end, or to its stop."""
        t, y = float(self.t[k]), self.y[k].copy()
        seg = BrakingSegment(t, self.t_end, y, self.max_braking, self.lag[k])
        t_lo, t_hi, found = _first_reversing(
            np.array([t]), np.array([self.t_end]), seg.speed_at, self.scan_step, self.reverse_tol
        )
        if not found[0]:
            self._append_braking(k, seg)
            self.t[k] = self.t_end
            return
        (t_stop,) = self._stop_roots(lambda x, idx: seg.follower_at(x)[:, 1:].T, t_lo, t_hi)
        self._append_braking(k, BrakingSegment(t, t_stop, y, self.max_braking, self.lag[k]))
        self._stop(np.array([k]), np.array([t_stop]), seg.follower_at(np.array([t_stop]))[:, 0])

    def _append_braking(self, k: int, seg: BrakingSegment) -> None:
        """Append the closed-form segment ``seg`` to case ``k`` (a zero row in the store)."""
        self.closed_form[(k, int(self.store.n[k]))] = seg
        nothing = np.zeros((1, 3, DEGREE + 1))
        self.store.append(np.array([k]), seg.t_a, seg.t_b, nothing, np.nan, _BRAKING)

    def _demand(self, rows: np.ndarray, times: np.ndarray, rate: bool = True) -> np.ndarray:
        """The demand (m/s²) of case ``rows[i]`` at ``times[i]`` from its solution so far, and its rate (m/s³).

        Shape ``(2, len(rows))`` (``(1, len(rows))`` without ``rate``). The linear
        law ``k_f·y(t - θ) + w·[p, v, 0, 1](t - θ)`` (the delayed state read from
        the solved segments), or ``u_b`` when braking.
        """
        r = times - self.theta
        held = self.store.holding(rows, r, self.t_start, self.snap)
        out = np.zeros((1 + rate, rows.size))  # first k_f·y(t - θ) and its rate
        out[0] = self.store.series[rows, held, 0]
        varying = np.flatnonzero(self.store.kind[rows, held] != _STOPPED)  # a stopped one's is constant
        series = self.store.series[rows[varying], held[varying]]
        powers = _powers(r[varying] - self.store.t_a[rows[varying], held[varying]])
        out[0, varying] = np.einsum("kj,kj->k", series, powers)
        p, v, a = self._scripted(rows, r, self.switched(times), 0.0)
        w = self.w_row[rows]
        out[0] += w[:, 0] * p + w[:, 1] * v + w[:, 3]
        if rate:
            out[1, varying] = np.einsum("kj,kj->k", series[:, 1:] * _J[1:], powers[:, :-1])
            out[1] += w[:, 0] * v + w[:, 1] * a
        braking = self.braking(times)
        out[0, braking] = self.max_braking
        out[1:, braking] = 0.0
        return out

    def _first_positive(self, rows: np.ndarray, t_a: np.ndarray) -> np.ndarray:
        """First time after each ``t_a`` at which case ``rows``' demand is positive (else ``t_end``).

        Each wait is sampled ``n + 1`` times to the end, at most ``scan_step``
        apart (all waits' samples in one flat array), and the first positive
        sample's interval refined by bracketed Newton iterations.
        """
        n = np.maximum(1, np.ceil((self.t_end - t_a) / self.scan_step).astype(int))
        wait = np.repeat(np.arange(rows.size), n + 1)
        first = np.cumsum(n + 1) - (n + 1)  # each wait's first sample
        k = np.arange(wait.size) - first[wait]
        times = t_a[wait] + k * ((self.t_end - t_a) / n)[wait]
        times[first + n] = self.t_end
        demand = self._demand(rows[wait], times, rate=False)[0]
        positive = np.flatnonzero((demand > 0.0) & (k > 0))
        waits, j = np.unique(wait[positive], return_index=True)  # the first positive sample of each wait
        j = positive[j]
        out = np.full(rows.size, float(self.t_end))
        at_start = (j == first[waits] + 1) & (demand[j - 1] > 0.0)
        out[waits[at_start]] = t_a[waits[at_start]]
        refine, j = waits[~at_start], j[~at_start]
        if refine.size:
            out[refine] = bracketed_newton(
                lambda x, idx: self._demand(rows[refine[idx]], x),
                times[j - 1],
                times[j],
                xtol=self.xtol,
                f_lo=demand[j - 1],
                f_hi=demand[j],
            )
        return out


def solve_taylor(
    steps: Sequence,
    *,
    t_end: float,
    max_braking: float,
    snap: float,
    scan_step: float,
    xtol: float,
    reverse_tol,
) -> list:
    """Run the method of steps of several cases (each a :class:`analysis.engine.chain.MethodOfSteps`) to ``t_end``.

    The cases share ``t_start``, θ, the switch time and the response mode and
    are stepped together (:class:`_TaylorBatch`). Returns, per case, the
    segments (history first) as :class:`TaylorSegment` and
    :class:`BrakingSegment` objects, or None where a segment's series does not
    reach round-off at :data:`DEGREE` (solve that case in the stacked form).
    ``snap`` (s), ``scan_step`` (s), ``xtol`` (s, events' roots) and
    ``reverse_tol`` (m/s) are those of :mod:`analysis.engine.chain`.
    """
    return _TaylorBatch(
        steps,
        t_end=t_end,
        max_braking=max_braking,
        snap=snap,
        scan_step=scan_step,
        xtol=xtol,
        reverse_tol=reverse_tol,
    ).run()
