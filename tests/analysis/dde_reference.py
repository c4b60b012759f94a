"""An independent reference for the follower's delay equation: scipy's solve_ivp.

Method of steps with a general-purpose Runge-Kutta integrator (DOP853 at
rtol = atol = 1e-12): the horizon is cut at every time where the right-hand
side is not smooth (multiples of the delay after each breakpoint), each piece
is integrated with ``dense_output``, and the delayed state is read from the
dense output of earlier pieces. It shares no code with the engine except the
scripted vehicles' closed-form tracks.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from analysis.tracks import Track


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
    """Return a function ``t -> [p_f, v_f, a_f]`` (no standstill handling)."""
    ks, kv, ka = params.ks, params.kv, params.ka
    tau, l0, lag = params.time_gap, params.standstill, params.lag
    theta = delay
    pieces: list[tuple[float, float, object]] = []

    def follower(t: float) -> np.ndarray:
        if t <= t_start:
            return np.array([follower_speed * (t - t_start), follower_speed, 0.0])
        for a, b, sol in pieces:
            if a <= t <= b + 1e-12:
                return sol(min(t, b))
        raise RuntimeError(f"no piece holds t = {t}")

    def demand(t: float, y_now: np.ndarray) -> float:
        if mode == "max-braking" and t >= switch_time:
            return max_braking
        track = leader if t < switch_time else cutin
        r = t - theta
        y = y_now if theta == 0 else follower(r)
        p, v, _ = track.state(np.array([r]))
        return ks * (p[0] - y[0] - tau * y[1] - l0) + kv * (v[0] - y[1]) + ka * y[2]

    def rhs(t, y):
        u = demand(t, y)
        return [y[1], y[2], (u - y[2]) / lag]

    base = [t_start, t_end, switch_time]
    for track in (leader, cutin):
        base.extend(track.breakpoints.tolist())
    cuts = set()
    for b0 in base:
        k = 0
        while True:
            t = b0 + k * theta
            if t >= t_end or (theta == 0 and k > 0):
                break
            if t > t_start:
                cuts.add(round(t, 12))
            k += 1
    cuts = sorted(c for c in cuts if t_start < c < t_end) + [t_end]
    y = np.array([0.0, follower_speed, 0.0])
    a = t_start
    for b in cuts:
        if b - a < 1e-12:
            continue
        mid = 0.5 * (a + b)
        # evaluate the delayed term from the right-hand piece: the rhs is smooth inside (a, b)
        sol = solve_ivp(
            lambda t, yy, mid=mid: rhs(min(max(t, a + 1e-13), b - 1e-13), yy),
            (a, b), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
        )
        pieces.append((a, b, sol.sol))
        y = sol.y[:, -1]
        a = b
    return follower
