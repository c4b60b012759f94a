"""An independent reference for the bounded law: scipy's solve_ivp with events.

The follower obeys ``u = clip(min(K·x(t - θ), kv·(v_set - v_f(t - θ))), lo, hi)``
(``u_b`` clipped after the switch under max-braking). Method of steps with
DOP853 at tight tolerances: the horizon is cut at every time where the
right-hand side is not smooth (breakpoints of the inputs and their multiples
of θ); inside a piece, terminal events stop the integration where the
unclipped demand crosses a bound, where the gap and cruise laws cross, and
where the speed reaches 0, and each such time adds its own multiples of θ to
the cuts (the delayed demand is not smooth there either). A stopped follower
restarts when its demand, scanned every 1 ms and refined with brentq, turns
positive. The delayed state is read from the dense output of earlier pieces.
It shares no code with the engine except the scripted vehicles' closed-form
tracks.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from analysis.engine.tracks import Track
from tests.analysis.dde_reference import DelayCuts


def solve_bounded_reference(
    params,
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
    demand_bounds=(-math.inf, math.inf),
    desired_speed: float = math.inf,
    follower_history=None,
    rtol: float = 1e-12,
    atol: float = 1e-12,
):
    """Return a function ``t -> [p_f, v_f, a_f]``.

    ``follower_history``: ``t -> [p_f, v_f, a_f]`` for ``t <= t_start`` (its value at
    ``t_start`` is the initial state); default: constant speed, ``a_f = 0``, front at 0.
    """
    if follower_history is None:

        def follower_history(t):
            return np.array([follower_speed * (t - t_start), follower_speed, 0.0])

    ks, kv, ka = params.ks, params.kv, params.ka
    tau, l0, lag = params.time_gap, params.standstill, params.lag
    lo, hi = demand_bounds
    theta = delay
    pieces: list[tuple[float, float, object]] = []

    def follower(t: float) -> np.ndarray:
        if t <= t_start:
            return np.asarray(follower_history(t), dtype=float)
        for a, b, sol in reversed(pieces):
            if a <= t <= b + 1e-12:
                return np.asarray(sol(min(t, b)), dtype=float)
        raise RuntimeError(f"no piece holds t = {t}")

    def raw_laws(t: float, y_now: np.ndarray) -> tuple[float, float]:
        """(gap law, cruise law) at t."""
        track = leader if t < switch_time else cutin
        r = t - theta
        y = y_now if theta == 0 else follower(r)
        p, v, _ = track.state(np.array([r]))
        gap = ks * (p[0] - y[0] - tau * y[1] - l0) + kv * (v[0] - y[1]) + ka * y[2]
        cruise = kv * (desired_speed - y[1]) if math.isfinite(desired_speed) else math.inf
        return gap, cruise

    def demand(t: float, y_now: np.ndarray) -> float:
        if mode == "max-braking" and t >= switch_time:
            return min(max(max_braking, lo), hi)
        return min(max(min(raw_laws(t, y_now)), lo), hi)

    cuts = DelayCuts(t_start, t_end, theta, [t_start, switch_time, *leader.breakpoints, *cutin.breakpoints])
    add_cuts = cuts.add

    def stop_event(t, y):
        return y[1]

    stop_event.terminal = True
    stop_event.direction = -1

    def law_events(lo_t: float, hi_t: float, y0: np.ndarray):
        def clamp(t):
            # just after the piece's start: the value there, so that an event that
            # ended the previous piece (a zero at lo_t) does not fire again at once
            return min(max(t, lo_t + 1e-9), hi_t - 1e-13)

        def upper(t, y):
            return min(raw_laws(clamp(t), y)) - hi if math.isfinite(hi) else 1.0

        def lower(t, y):
            return min(raw_laws(clamp(t), y)) - lo if math.isfinite(lo) else 1.0

        def crossing(t, y):
            gap, cruise = raw_laws(clamp(t), y)
            return gap - cruise if math.isfinite(cruise) else 1.0

        events = [upper, lower, crossing]
        for e in events:
            e.terminal = True
        return events

    y = np.asarray(follower_history(t_start), dtype=float)
    a = t_start
    while a < t_end - 1e-12:
        b = cuts.after(a)
        mid_a, mid_b = a, b
        braking = mode == "max-braking" and a >= switch_time - 1e-12

        def rhs(t, yy, lo_t=mid_a, hi_t=mid_b):
            # the right-hand side is smooth inside (lo_t, hi_t): read its formula there
            u = demand(min(max(t, lo_t + 1e-13), hi_t - 1e-13), yy)
            return [yy[1], yy[2], (u - yy[2]) / lag]

        events = [stop_event] if braking else [stop_event, *law_events(mid_a, mid_b, y)]
        sol = solve_ivp(
            rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True, events=events
        )
        if sol.status == 1:
            t_e, which = min((float(te[0]), i) for i, te in enumerate(sol.t_events) if te.size)
            if which == 0:  # stopped
                pieces.append((a, t_e, sol.sol))
                p_s = float(sol.sol(t_e)[0])
                stopped = np.array([p_s, 0.0, 0.0])
                grid = np.append(np.arange(t_e, t_end, 1e-3), t_end)
                t_r = t_end
                pieces.append((t_e, t_end, lambda t, s=stopped: s))
                if demand(t_e, stopped) > 0:  # a positive demand at the stop: no standstill at all
                    grid = grid[:1]
                    t_r = t_e
                for g_lo, g_hi in zip(grid[:-1], grid[1:]):
                    if demand(g_hi, stopped) > 0:
                        t_r = (
                            g_lo
                            if demand(g_lo, stopped) > 0
                            else brentq(lambda t, s=stopped: demand(t, s), g_lo, g_hi, xtol=1e-14)
                        )
                        break
                pieces[-1] = (t_e, min(t_r, t_end), lambda t, s=stopped: s)
                add_cuts(t_e)
                add_cuts(t_r)
                y = stopped
                a = min(t_r, t_end)
                continue
            pieces.append((a, t_e, sol.sol))
            add_cuts(t_e)
            y = np.asarray(sol.sol(t_e), dtype=float)
            a = t_e
            continue
        pieces.append((a, b, sol.sol))
        y = sol.y[:, -1]
        a = b
    return follower
