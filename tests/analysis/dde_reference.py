"""An independent reference for the follower's delay equation: scipy's solve_ivp.

Method of steps with a general-purpose Runge-Kutta integrator (DOP853, tight
tolerances): the horizon is cut at every time where the right-hand side is not
smooth (the breakpoints and their multiples of the delay), each piece is
integrated with ``dense_output``, and the delayed state is read from the dense
output of earlier pieces. A stop (speed reaching 0) is a terminal event; the
stopped follower restarts when its demand, scanned on a fine grid and refined
with brentq, becomes positive. It shares no code with the engine except the
scripted vehicles' closed-form tracks.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from analysis.engine.tracks import Track, scenario_tracks, timing_of


class DelayCuts:
    """The times a method-of-steps integration must stop at: each break and its θ-multiples.

    The delayed input is not smooth at ``b + k·θ`` for every break ``b`` (start, switch,
    scripted accelerations, a stop or restart added later): the integration is cut there.
    Shared by the solve_ivp references (they import nothing from the engine).
    """

    def __init__(self, t_start: float, t_end: float, theta: float, breaks) -> None:
        self.t_start, self.t_end, self.theta = t_start, t_end, theta
        self.times: set[float] = {t_end}
        for b in breaks:
            self.add(b)

    def add(self, t0: float) -> None:
        """Cut at ``t0 + k·θ`` (``k >= 0``) inside ``(t_start, t_end)``."""
        k = 0
        while True:
            t = t0 + k * self.theta
            if t >= self.t_end or (self.theta == 0 and k > 0):
                break
            if t > self.t_start:
                self.times.add(round(t, 12))
            k += 1

    def after(self, a: float) -> float:
        """The first cut after ``a``."""
        return min(c for c in self.times if c > a + 1e-12)


def solve_reference(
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
    rtol: float = 1e-12,
    atol: float = 1e-12,
):
    """Return a function ``t -> [p_f, v_f, a_f]``."""
    ks, kv, ka = params.ks, params.kv, params.ka
    tau, l0, lag = params.time_gap, params.standstill, params.lag
    theta = delay
    pieces: list[tuple[float, float, object]] = []

    def follower(t: float) -> np.ndarray:
        if t <= t_start:
            return np.array([follower_speed * (t - t_start), follower_speed, 0.0])
        for a, b, sol in reversed(pieces):
            if a <= t <= b + 1e-12:
                return np.asarray(sol(min(t, b)), dtype=float)
        raise RuntimeError(f"no piece holds t = {t}")

    def demand(t: float, y_now: np.ndarray | None = None) -> float:
        if mode == "max-braking" and t >= switch_time:
            return max_braking
        track = leader if t < switch_time else cutin
        r = t - theta
        y = y_now if theta == 0 else follower(r)
        p, v, _ = track.state(np.array([r]))
        return ks * (p[0] - y[0] - tau * y[1] - l0) + kv * (v[0] - y[1]) + ka * y[2]

    cuts = DelayCuts(t_start, t_end, theta, [t_start, switch_time, *leader.breakpoints, *cutin.breakpoints])
    add_cuts = cuts.add

    def stop_event(t, y):
        return y[1]

    stop_event.terminal = True
    stop_event.direction = -1

    y = np.array([0.0, follower_speed, 0.0])
    a = t_start
    while a < t_end - 1e-12:
        b = cuts.after(a)
        mid_a, mid_b = a, b

        def rhs(t, yy, lo=mid_a, hi=mid_b):
            # the right-hand side is smooth inside (lo, hi): read its formula there
            u = demand(min(max(t, lo + 1e-13), hi - 1e-13), yy)
            return [yy[1], yy[2], (u - yy[2]) / lag]

        sol = solve_ivp(
            rhs, (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True, events=stop_event
        )
        if sol.status == 1:  # stopped
            t_s = float(sol.t_events[0][0])
            pieces.append((a, t_s, sol.sol))
            p_s = float(sol.sol(t_s)[0])
            stopped = np.array([p_s, 0.0, 0.0])
            # restart: first time the demand is positive again
            grid = np.arange(t_s + 1e-3, t_end + 1e-3, 1e-3)
            t_r = t_end
            pieces.append((t_s, t_end, lambda t, s=stopped: s))
            for lo, hi in zip(grid[:-1], grid[1:]):
                if demand(hi, stopped) > 0:
                    t_r = (
                        lo
                        if demand(lo, stopped) > 0
                        else brentq(lambda t, s=stopped: demand(t, s), lo, hi, xtol=1e-14)
                    )
                    break
            pieces[-1] = (t_s, min(t_r, t_end), lambda t, s=stopped: s)
            add_cuts(t_s)
            add_cuts(t_r)
            y = stopped
            a = min(t_r, t_end)
            continue
        pieces.append((a, b, sol.sol))
        y = sol.y[:, -1]
        a = b
    return follower


def reference_min_gap(scenario, n_points: int = 2501) -> float:
    """Minimum gap (m) over t > 0 of :func:`solve_reference` for ``scenario``, on a uniform grid.

    The default grid of ``time.end`` = 5 s has a 2 ms spacing; a minimum between grid points is
    missed by at most ``max|closing speed|·1 ms``, so callers treat gaps within 1 cm of 0 as
    undecided.
    """
    leader, cutin = scenario_tracks(scenario)
    follower = solve_reference(
        scenario.controller, scenario.follower_speed, leader, cutin, **timing_of(scenario)
    )
    times = np.linspace(1e-9, scenario.time.end, n_points)
    cutin_position = cutin.state(times)[0]
    follower_position = np.array([follower(t)[0] for t in times])
    return float((cutin_position - follower_position - scenario.vehicle.length).min())
