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

A stopped follower's demand is read from the stopped state once the delay
line reaches the stop (``y(t - θ) = [p_s, 0, 0]`` for ``t - θ`` after the
stop), as in the solve_ivp reference.

Used by :func:`analysis.engine.chain.solve_chain` for ``0 < θ <=`` :data:`MAX_DELAY_S`.
"""

from __future__ import annotations

import numpy as np
from scipy.special import comb

from analysis.engine.tracks import Track

__all__ = ["DEGREE", "MAX_DELAY_S", "TaylorUnfit", "TaylorSegment", "BrakingSegment", "solve_taylor"]

#: Degree of each segment's Taylor polynomial.
DEGREE = 40
#: Longest delay (s), and so longest feedback segment, this solver takes.
MAX_DELAY_S = 0.6
#: The dropped tail of a segment's series, relative to ``1 + max |y|``, must stay below this.
TAIL_TOLERANCE = 1e-16

_J = np.arange(DEGREE + 1)
_BINOMIAL = comb(_J[None, :], _J[:, None])  # [i, j] = C(j, i)
_SHIFT_POWER = np.clip(_J[None, :] - _J[:, None], 0, None)  # [i, j] = j - i
_FACTORIAL = np.cumprod(np.concatenate([[1.0], _J[1:].astype(float)]))
_SIGN = (-1.0) ** _J


class TaylorUnfit(ValueError):
    """A segment's Taylor series does not reach round-off at :data:`DEGREE` (use the stacked solver)."""


class TaylorSegment:
    """``y(t) = Σ_j c_j (t - t_a)^j`` on ``[t_a, t_b]``; ``coeffs`` has shape ``(3, n)``.

    ``kind`` is ``history``, ``feedback`` or ``stopped``.
    """

    def __init__(self, t_a: float, t_b: float, coeffs: np.ndarray, kind: str):
        self.t_a, self.t_b, self.coeffs, self.kind = float(t_a), float(t_b), coeffs, kind

    def follower_at(self, times: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` at each of ``times``, shape ``(n, 3)``."""
        h = np.asarray(times, dtype=float) - self.t_a
        powers = np.empty((h.size, self.coeffs.shape[1]))
        powers[:, 0] = 1.0
        powers[:, 1:] = h[:, None]
        return np.cumprod(powers, axis=1, out=powers) @ self.coeffs.T

    def follower(self, t: float) -> np.ndarray:
        """``y(t) = [p_f, v_f, a_f]``."""
        return self.follower_at(np.array([t]))[0]

    def shifted(self, c: float) -> np.ndarray:
        """The coefficients about ``t_a + c``, padded to :data:`DEGREE`, shape ``(3, DEGREE + 1)``."""
        full = np.zeros((3, DEGREE + 1))
        full[:, : self.coeffs.shape[1]] = self.coeffs
        if c == 0.0:
            return full
        return full @ (_BINOMIAL * c**_SHIFT_POWER).T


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


def _feedback_coefficients(y: np.ndarray, u: np.ndarray, lag: float) -> np.ndarray:
    """Taylor coefficients of the follower from ``y`` under the demand polynomial ``u``, ``(3, DEGREE + 1)``.

    The recursion ``a_{j+1} = (u_j - a_j)/(T_L (j+1))`` in closed form: with
    ``A_j = a_j j! T_L^j`` and ``U_j = u_j j! T_L^j``, ``A_{j+1} = U_j - A_j``, so
    ``(-1)^j A_j = A_0 - Σ_{i<j} (-1)^i U_i``.
    """
    scale = _FACTORIAL * lag**_J  # j! T_L^j
    big_u = u * scale
    a = np.empty(DEGREE + 1)
    a[0] = y[2]
    a[1:] = _SIGN[1:] * (y[2] - np.cumsum(_SIGN[:-1] * big_u[:-1])) / scale[1:]
    c = np.empty((3, DEGREE + 1))
    c[2] = a
    c[1, 0], c[1, 1:] = y[1], a[:-1] / _J[1:]
    c[0, 0], c[0, 1:] = y[0], c[1, :-1] / _J[1:]
    return c


def _check_tail(c: np.ndarray, length: float) -> None:
    tail = float(np.abs(c[:, -2]).max() * length ** (DEGREE - 1) + np.abs(c[:, -1]).max() * length**DEGREE)
    if tail > TAIL_TOLERANCE * (1.0 + float(np.abs(c[:, 0]).max())):
        raise TaylorUnfit(f"Taylor tail {tail:.1e} on a {length:.3f} s segment")


def solve_taylor(
    steps, *, t_end: float, max_braking: float, snap: float, scan_step: float, refine, reverse_tol
):
    """Run the method of steps of ``steps`` (a :class:`analysis.engine.chain.MethodOfSteps`) to ``t_end``.

    Returns the segments (history first) as a list of :class:`TaylorSegment`
    and :class:`BrakingSegment`. ``refine(f, lo, hi)`` locates a sign change.
    """
    from analysis.engine.chain import _exo_state, _next_exo_break  # noqa: PLC0415 (chain imports this module)

    theta, lag = steps.theta, float(1.0 / steps.b[2])
    k_f, w_row = steps.k_f, steps.w_row
    v0 = float(steps.history.z_a[1])
    history = TaylorSegment(
        steps.t_start, steps.t_start, np.array([[0.0, v0], [v0, 0.0], [0.0, 0.0]]), "history"
    )
    segments: list = [history]
    starts: list[float] = []  # t_a of segments[1:]

    def lookup(r: float):
        if r < steps.t_start - snap:
            return history
        i = int(np.searchsorted(starts, r + snap, side="right"))
        return segments[i] if i > 0 else history

    def demand_on(times: np.ndarray) -> np.ndarray:
        """The controller's demand at ``times`` from the solution so far."""
        out = np.empty(times.size)
        r = times - theta
        switched = times >= steps.switch_time - snap
        idx = np.searchsorted(starts, r + snap, side="right")
        idx[r < steps.t_start - snap] = 0
        y = np.empty((times.size, 3))
        for i in np.unique(idx):
            sel = idx == i
            y[sel] = segments[i].follower_at(r[sel])
        for flag, track in ((False, steps.leader), (True, steps.cutin)):
            sel = switched == flag
            if sel.any():
                p, v, _ = track.state(r[sel], side=1)
                out[sel] = y[sel] @ k_f + w_row[0] * p + w_row[1] * v + w_row[3]
        if steps.mode == "max-braking":
            out[switched] = max_braking
        return out

    def first_positive(t_a: float) -> float:
        n = max(1, int(np.ceil((t_end - t_a) / scan_step)))
        times = np.linspace(t_a, t_end, n + 1)
        positive = np.flatnonzero(demand_on(times[1:]) > 0.0)
        if positive.size == 0:
            return t_end
        k = int(positive[0]) + 1
        if demand_on(times[k - 1 : k])[0] > 0.0:
            return float(times[k - 1])

        def scalar(t: float) -> float:
            return float(demand_on(np.array([t]))[0])

        return refine(scalar, float(times[k - 1]), float(times[k]))

    def stop_time(seg, t_a: float, t_b: float) -> float | None:
        if isinstance(seg, TaylorSegment):  # no stop where the speed's series cannot reach 0
            c = seg.coeffs[1]
            if c[0] - float(np.abs(c[1:]) @ np.cumprod(np.full(c.size - 1, t_b - t_a))) > reverse_tol:
                return None
        n = max(1, int(np.ceil((t_b - t_a) / scan_step)))
        h = (t_b - t_a) / n
        speeds = seg.follower_at(t_a + h * np.arange(n + 1))[:, 1]
        below = np.flatnonzero(speeds[1:] < -reverse_tol)
        if below.size == 0:
            return None
        k = int(below[0]) + 1
        t_lo, t_hi = t_a + (k - 1) * h, t_a + k * h
        if seg.follower(t_lo)[1] <= 0.0:
            return t_lo
        return refine(lambda t: float(seg.follower(t)[1]), t_lo, t_hi)

    def append(seg) -> None:
        segments.append(seg)
        starts.append(seg.t_a)

    t = steps.t_start
    y = np.array([0.0, v0, 0.0])
    while t < t_end - snap:
        if steps.braking(t):
            seg = BrakingSegment(t, t_end, y, max_braking, lag)
            t_stop = stop_time(seg, t, t_end)
            if t_stop is None:
                append(seg)
                break
            append(BrakingSegment(t, t_stop, y, max_braking, lag))
            y = np.array([seg.follower(t_stop)[0], 0.0, 0.0])
            append(TaylorSegment(t_stop, t_end, y[:, None].copy(), "stopped"))
            break
        track: Track = steps.track_for(t)
        ends = [t_end] + ([] if steps.switched(t) else [steps.switch_time])
        r = t - theta
        delayed = lookup(r)
        delayed_end = delayed.t_b if delayed.kind != "history" else steps.t_start
        if delayed_end > r + snap:
            ends.append(delayed_end + theta)
        ends.append(_next_exo_break(track, r) + theta)
        t_b = min(e for e in ends if e > t + snap)
        q = delayed.shifted(r - delayed.t_a)
        u = k_f @ q
        pe, ve, ae, _ = _exo_state(track, r)
        u[0] += w_row[0] * pe + w_row[1] * ve + w_row[3]
        u[1] += w_row[0] * ve + w_row[1] * ae
        u[2] += w_row[0] * 0.5 * ae
        coeffs = _feedback_coefficients(y, u, lag)
        _check_tail(coeffs, t_b - t)
        seg = TaylorSegment(t, t_b, coeffs, "feedback")
        t_stop = stop_time(seg, t, t_b)
        if t_stop is None:
            append(seg)
            y = seg.follower(t_b)
            t = t_b
            continue
        append(TaylorSegment(t, t_stop, coeffs, "feedback"))
        y = np.array([seg.follower(t_stop)[0], 0.0, 0.0])
        stopped = TaylorSegment(t_stop, t_end, y[:, None].copy(), "stopped")
        append(stopped)
        t_restart = t_end if steps.braking(t_stop) else first_positive(t_stop)
        segments[-1] = TaylorSegment(t_stop, t_restart, stopped.coeffs, "stopped")
        t = t_restart
    return segments
