"""Replay of observed cut-ins: the follower's delay equation driven by the observed trajectories.

For a batch of E cut-in events on a common step grid ``h`` (a SUMO run's
step), :func:`replay` solves the continuous model of docs/design.md §2 from each
follower's actual state at the window start, with the sensed vehicles'
observed motion as input, and reports the minimum gap to the cut-in
vehicle, its time, collision and TTC. It is the analytic side of the
"replay" prediction of issue 13 (how consistent the two engines are in
traffic), vectorized over events.

Model
-----
Follower ``y = [p_f, v_f, a_f]``, ``a_f' = (u - a_f)/T_L``, and the demand

    u(t) = clip(min(K·x_j(t - θ), kv·(v_set - v_f(t - θ))), u_low, u_high),

with ``x_j = [s_j - τ v_f - l0, v_j - v_f, a_f]`` relative to the sensed
vehicle ``j``: the original target before the controller's switch
``t_switch + θ`` (``t_switch``: the first sample at which the sensor reports
the cut-in vehicle), the cut-in vehicle after it; under ``max-braking`` the
demand is ``clip(u_b, u_low, u_high)`` from the controller's switch on. With
``avoidance_spacing`` the minimum also takes the network profile's
collision-avoidance demand, computed per step as the plugin's controller
computes it and held over the step (see :func:`replay`). The
follower never reverses: it stops with ``a_f = 0`` and stays stopped while
the demand is not positive. Both sensed vehicles follow their observed
accelerations, piecewise constant per step (exact kinematics, as SUMO's
ballistic update). Before the window the readings are the given delayed
history (or a constant-speed history).

Method
------
Not the event solver of :mod:`analysis.engine.bounded` (one element at a time), but
a vectorized scheme that converges to the same solution: each step is cut
into ``substeps`` intervals of ``δ = h/substeps`` (θ is a whole number of
steps, so ``t - θ`` falls on the sub-grid). On each interval the demand's
candidate laws (gap law on the current target, cruise law) are cubics in
time given by their Taylor coefficients at the interval's start: the
delayed follower state lies on a past interval whose cubic demand is
stored, so its derivatives follow from the equation ``y' = M y + b u``; the
sensed vehicle's motion is exactly quadratic on a step. The lag and the
kinematics are integrated exactly for that cubic (one 7x7 matrix
exponential per event). The active law is the clipped minimum at the
interval's start; where it differs at the interval's end (a bound entered
or left, the set speed taking over), the change is located by bisection on
the cubics and each part integrated exactly. Intervals read before the
window use the cubic through four history readings (one-sided, never
across the window start, where ``a_f`` has a kink). The error is O(δ⁴) on
smooth stretches and O(δ²) locally at law changes, stops and restarts (a
stop is placed by linear interpolation of the speed inside its interval).
``scripts/replay_accuracy.py`` holds it against solve_ivp with events: at
``h = 0.1 s`` with the default ``substeps=10`` the follower positions and
minimum gaps agree to 3e-6 m; 1,000 events of 6 s take about 1.8 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.controller import avoidance_demand
from acc_controller.delay_line import delay_in_steps
from acc_controller.validation import ParameterError

__all__ = ["ReplayResult", "replay"]


@dataclass(frozen=True)
class ReplayResult:
    """Per-event outcome of :func:`replay`, arrays of shape ``(E,)`` unless stated.

    Attributes
    ----------
    min_gap : ndarray
        Minimum gap (m) to the cut-in vehicle over ``t >= gap_from``:
        its front-to-front spacing minus its length.
    t_min_gap : ndarray
        Its time (s from the window start).
    collision : ndarray of bool
        The gap reaches 0 at some ``t >= gap_from``.
    collision_time : ndarray
        The first such time (s from the window start), NaN without collision.
    ttc : ndarray
        ``collision_time - gap_from`` (s), NaN without collision: the
        trajectory TTC counted from ``gap_from`` (the study's counts from the
        cut-in).
    times : ndarray, shape (n + 1,)
        The step grid (s from the window start).
    follower : ndarray, shape (E, n + 1, 3)
        ``[p_f, v_f, a_f]`` on the step grid (m, m/s, m/s²; ``p_f = 0`` at
        the window start).
    gap : ndarray, shape (E, n + 1)
        Gap (m) to the cut-in vehicle on the step grid (every t, also
        before ``gap_from``).
    """

    min_gap: np.ndarray
    t_min_gap: np.ndarray
    collision: np.ndarray
    collision_time: np.ndarray
    ttc: np.ndarray
    times: np.ndarray
    follower: np.ndarray
    gap: np.ndarray


def _per_event(name: str, value, n: int, dtype=float) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype)
    if arr.ndim == 0:
        arr = np.full(n, arr, dtype=dtype)
    if arr.shape != (n,):
        raise ParameterError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    return arr


def _kinematics(spacing: np.ndarray, speed: np.ndarray, accel: np.ndarray, h: float, substeps: int):
    """Position (m, relative to the follower's start) and speed on the sub-grid, ``(E, n·substeps + 1)``."""
    n_e, n = accel.shape
    frac = np.arange(substeps) / substeps * h  # offsets inside a step
    v_steps = speed[:, None] + np.concatenate([np.zeros((n_e, 1)), np.cumsum(accel * h, axis=1)], axis=1)
    p_steps = spacing[:, None] + np.concatenate(
        [np.zeros((n_e, 1)), np.cumsum(v_steps[:, :-1] * h + 0.5 * accel * h * h, axis=1)], axis=1
    )
    p = p_steps[:, :-1, None] + v_steps[:, :-1, None] * frac + 0.5 * accel[:, :, None] * frac**2
    v = v_steps[:, :-1, None] + accel[:, :, None] * frac
    p = np.concatenate([p.reshape(n_e, -1), p_steps[:, -1:]], axis=1)
    v = np.concatenate([v.reshape(n_e, -1), v_steps[:, -1:]], axis=1)
    return p, v


def _cubic_propagators(lag: np.ndarray, delta: float) -> tuple[np.ndarray, np.ndarray]:
    """``Φ`` ``(E, 3, 3)`` and ``Γ`` ``(E, 3, 4)``: ``y(δ) = Φ y(0) + Γ [u, u', u'', u''']`` for a cubic demand."""
    return _cubic_propagators_of(lag, np.full(lag.shape[0], delta))


#: Finite-difference weights: derivatives at 0 of the cubic through the values at -2δ, -δ, 0, δ
#: (one-sided: an interval read in the history never reaches past the window start, where a_f has a kink).
_CUBIC = np.array(
    [
        [0.0, 0.0, 1.0, 0.0],
        [1.0 / 6.0, -1.0, 0.5, 1.0 / 3.0],
        [0.0, 1.0, -2.0, 1.0],
        [-1.0, 3.0, -3.0, 1.0],
    ]
)


def replay(
    params: ParameterCatalogue,
    delay: float | np.ndarray,
    step: float,
    follower_speed: np.ndarray,
    follower_accel: np.ndarray,
    leader_spacing: np.ndarray,
    leader_speed: np.ndarray,
    leader_accel: np.ndarray,
    cutin_spacing: np.ndarray,
    cutin_speed: np.ndarray,
    cutin_accel: np.ndarray,
    switch_step: np.ndarray,
    *,
    cutin_length: float | np.ndarray,
    history: np.ndarray | None = None,
    demand_bounds: tuple = (-math.inf, math.inf),
    desired_speed: float | np.ndarray = math.inf,
    max_braking: float | np.ndarray | None = None,
    gap_from_step: np.ndarray | None = None,
    substeps: int = 10,
    avoidance_spacing: float | np.ndarray | None = None,
    avoidance_onset: float = 0.2,
) -> ReplayResult:
    """Replay E cut-in events of equal window length on a common step grid.

    Times are seconds from the window start; the window has ``n`` steps of
    ``step`` seconds. "Leader" is the vehicle the follower senses at the
    window start (its original target), "cut-in" the vehicle it senses from
    ``switch_step`` on.

    Parameters
    ----------
    params : ParameterCatalogue
        E sets, one per event (``ks, kv, ka``, ``time_gap`` τ (s),
        ``standstill`` l0 (m), ``lag`` T_L (s)).
    delay : float or ndarray, shape (E,)
        Sensing delay θ (s), a whole number of steps, ``>= step``.
    step : float
        h (s).
    follower_speed, follower_accel : ndarray, shape (E,)
        The follower's speed (m/s) and realised acceleration (m/s²) at the window start.
    leader_spacing, leader_speed : ndarray, shape (E,)
        The original target's front-to-front spacing (m) and speed (m/s) at the window start.
    leader_accel : ndarray, shape (E, n)
        Its acceleration (m/s²) over each step (piecewise constant). Only the
        values up to two sub-steps past the controller's switch are used.
    cutin_spacing, cutin_speed : ndarray, shape (E,)
        The cut-in vehicle's front-to-front spacing (m) and speed (m/s) at the
        window start (it may still be in the adjacent lane).
    cutin_accel : ndarray, shape (E, n)
        Its acceleration (m/s²) over each step.
    switch_step : ndarray of int, shape (E,)
        The first step (``0 <= switch_step <= n``) whose sensor reading is
        the cut-in vehicle; the controller acts on it ``θ`` later.
    cutin_length : float or ndarray, shape (E,)
        The cut-in vehicle's length (m): gap = spacing - length.
    history : ndarray, shape (E, K, 4), optional
        Readings before the window: entry ``k`` is the sample taken ``k + 1``
        steps before the window start, channels ``[spacing (m), target
        speed (m/s), own speed (m/s), own acceleration (m/s²)]`` of the
        original target, ``K >= θ/h + 2``. Default: constant speeds with
        ``a_f = 0`` (the spacing extrapolated with the speed difference).
    demand_bounds : (low, high)
        Scalars or arrays of shape ``(E,)`` (m/s²); unbounded by default.
    desired_speed : float or ndarray, shape (E,)
        Set speed ``v_set`` (m/s) of the cruise law; ``inf`` (default): none.
    max_braking : float or ndarray, shape (E,), optional
        ``u_b`` (m/s²): the ``max-braking`` response from the controller's
        switch on; ``None`` (default): the linear response.
    gap_from_step : ndarray of int, shape (E,), optional
        The minimum gap and the collision are sought over ``t >=
        gap_from_step·h`` (default ``switch_step``; e.g. the lane change).
    substeps : int
        Sub-steps per step (``>= 2``; even with ``avoidance_spacing``); see the module notes.
    avoidance_spacing : float or ndarray, shape (E,), optional
        The network profile's collision avoidance
        (:func:`acc_controller.controller.avoidance_demand` of ``spacing -
        avoidance_spacing``, m) as :class:`acc_controller.controller.AccController`
        computes it: once per step from the delayed readings at the step's
        midpoint (interpolated between samples), the target's acceleration
        from two consecutive such readings of the same target, held over the
        step; the demand is the smaller of it and the law, then bounded.
        ``None`` (default): none.
    avoidance_onset : float
        A needed deceleration weaker than this (m/s², ``>= 0``) leaves the law alone.

    Returns
    -------
    ReplayResult

    Examples
    --------
    Two followers 5 m too close to a vehicle 5 m/s slower, sensed from the
    window start (no original leader), that brakes at -1 and -2 m/s² for 6 s:

    >>> import numpy as np
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER as p
    >>> sets = ParameterCatalogue.from_params([p, p])
    >>> s0 = 20.0 * p.time_gap + p.standstill - 5.0
    >>> n = 60
    >>> braking = np.repeat([[-1.0], [-2.0]], n, axis=1)
    >>> out = replay(sets, 0.3, 0.1, [20.0, 20.0], 0.0, s0, 15.0, np.zeros((2, n)),
    ...              s0, 15.0, braking, np.array([0, 0]), cutin_length=3.0)
    >>> out.collision.tolist(), out.follower.shape
    ([False, True], (2, 61, 3))
    >>> bool(5.6 < out.ttc[1] < 5.8)
    True
    """
    # ---------------------------------------------------------------- validation
    if not isinstance(params, ParameterCatalogue):
        raise ParameterError(f"params must be a ParameterCatalogue (one set per event), got {params!r}")
    n_e = len(params)
    if not (isinstance(substeps, (int, np.integer)) and substeps >= 2):
        raise ParameterError(f"substeps must be an integer >= 2, got {substeps!r}")
    h = float(step)
    if not h > 0:
        raise ParameterError(f"step must be > 0 s, got {step!r}")
    leader_accel = np.asarray(leader_accel, dtype=float)
    cutin_accel = np.asarray(cutin_accel, dtype=float)
    if leader_accel.ndim != 2 or leader_accel.shape[0] != n_e or cutin_accel.shape != leader_accel.shape:
        raise ParameterError(
            f"leader_accel and cutin_accel must have shape (E, n) = ({n_e}, n), "
            f"got {leader_accel.shape} and {cutin_accel.shape}"
        )
    n = leader_accel.shape[1]
    delays = _per_event("delay", delay, n_e)
    steps_of_delay = np.empty(n_e, dtype=np.int64)
    for i, d in enumerate(delays):
        j, w = delay_in_steps(float(d), h)
        if w != 0.0 or j < 1:
            raise ParameterError(
                f"delay must be a whole number (>= 1) of steps of {h!r} s, got {float(d)!r} s"
            )
        steps_of_delay[i] = j
    v_f0 = _per_event("follower_speed", follower_speed, n_e)
    a_f0 = _per_event("follower_accel", follower_accel, n_e)
    s_a0 = _per_event("leader_spacing", leader_spacing, n_e)
    v_a0 = _per_event("leader_speed", leader_speed, n_e)
    s_b0 = _per_event("cutin_spacing", cutin_spacing, n_e)
    v_b0 = _per_event("cutin_speed", cutin_speed, n_e)
    length = _per_event("cutin_length", cutin_length, n_e)
    switch = _per_event("switch_step", switch_step, n_e, dtype=np.int64)
    if np.any(switch < 0) or np.any(switch > n):
        raise ParameterError(f"switch_step must lie in [0, {n}], got {switch!r}")
    gap_from = switch if gap_from_step is None else _per_event("gap_from_step", gap_from_step, n_e, np.int64)
    if np.any(gap_from < 0) or np.any(gap_from > n):
        raise ParameterError(f"gap_from_step must lie in [0, {n}], got {gap_from!r}")
    try:
        lo, hi = (_per_event("demand_bounds", b, n_e) for b in demand_bounds)
    except (TypeError, ValueError):
        raise ParameterError(f"demand_bounds must be (low, high), got {demand_bounds!r}") from None
    if not np.all(lo < 0.0) or not np.all(hi > 0.0):
        raise ParameterError(f"demand_bounds must have low < 0 < high (m/s²), got {demand_bounds!r}")
    v_set = _per_event("desired_speed", desired_speed, n_e)
    if np.any(np.isnan(v_set)) or not np.all(v_set >= 0):
        raise ParameterError(f"desired_speed must be >= 0 m/s, got {desired_speed!r}")
    braking = max_braking is not None
    u_b = np.clip(_per_event("max_braking", 0.0 if max_braking is None else max_braking, n_e), lo, hi)
    for name, arr in (("follower_speed", v_f0), ("leader_speed", v_a0), ("cutin_speed", v_b0)):
        if not np.all(arr >= 0):
            raise ParameterError(f"{name} must be >= 0 m/s, got {arr!r}")
    for name, arr in (("leader_accel", leader_accel), ("cutin_accel", cutin_accel)):
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"{name} must be finite")

    avoiding = avoidance_spacing is not None
    if avoiding:
        s_avoid = _per_event("avoidance_spacing", avoidance_spacing, n_e)
        if substeps % 2:
            raise ParameterError(f"substeps must be even with collision avoidance, got {substeps!r}")

    # ---------------------------------------------------------------- grids
    q = int(substeps)
    delta = h / q
    big_j = steps_of_delay * q  # delay in sub-steps, (E,)
    n_sub = n * q
    # sub-grid points before the window start held in the buffers (the avoidance reads one step more)
    lead = int(big_j.max()) + 2 + (q if avoiding else 0)
    rows = np.arange(n_e)
    p_a, v_a = _kinematics(s_a0, v_a0, leader_accel, h, q)
    p_b, v_b = _kinematics(s_b0, v_b0, cutin_accel, h, q)
    # Readings on the sub-grid, index lead + i for time i·δ: own speed, own accel, and the
    # spacing and speed of the original target (a) and of the cut-in vehicle (b).
    vf = np.empty((n_e, lead + n_sub + 1))
    af = np.empty_like(vf)
    pf = np.empty_like(vf)
    sa, va, sb, vb = (np.empty_like(vf) for _ in range(4))
    ages = (lead - np.arange(lead)) * delta  # ages (s) of the pre-window points
    if history is None:
        vf[:, :lead] = v_f0[:, None]
        af[:, :lead] = 0.0
        sa[:, :lead] = s_a0[:, None] - (v_a0 - v_f0)[:, None] * ages
        va[:, :lead] = v_a0[:, None]
    else:
        hist = np.asarray(history, dtype=float)
        need = int(steps_of_delay.max()) + 2
        if hist.ndim != 3 or hist.shape[0] != n_e or hist.shape[2] != 4 or hist.shape[1] < need:
            raise ParameterError(
                f"history must have shape (E, K >= {need}, 4) = ({n_e}, K, 4), got {hist.shape}"
            )
        # Samples at -k·h (k = K .. 1) and the window start, interpolated by cubic Lagrange polynomials.
        k_hist = hist.shape[1]
        sample_t = -h * np.arange(k_hist, 0, -1)
        at_start = np.stack([s_a0, v_a0, v_f0, a_f0], axis=-1)[:, None, :]
        samples = np.concatenate([hist[:, ::-1, :], at_start], axis=1)  # (E, K + 1, 4), time increasing
        times = np.concatenate([sample_t, [0.0]])
        values = _lagrange_cubic(times, samples, -ages)  # (E, lead, 4)
        sa[:, :lead], va[:, :lead], vf[:, :lead], af[:, :lead] = np.moveaxis(values, -1, 0)
    # The cut-in vehicle before the window: constant speed (read at most one sub-step before its switch).
    sb[:, :lead] = s_b0[:, None] - (v_b0 - v_f0)[:, None] * ages
    vb[:, :lead] = v_b0[:, None]
    pf[:, :lead] = 0.0
    vf[:, lead], af[:, lead], pf[:, lead] = v_f0, a_f0, 0.0
    va[:, lead:], vb[:, lead:] = v_a, v_b
    sa[:, lead] = s_a0
    sb[:, lead] = s_b0

    ks, kv, ka = params.ks, params.kv, params.ka
    tau, l0 = params.time_gap, params.standstill
    w_speed = -(ks * tau + kv)
    phi, gamma = _cubic_propagators(np.asarray(params.lag, dtype=float), delta)
    controller_switch = (
        switch * q + big_j
    )  # first sub-step on which the controller acts on the cut-in vehicle
    cruising = np.isfinite(v_set)
    any_cruise = bool(cruising.any())
    v_set_finite = np.where(cruising, v_set, 0.0)
    offsets = np.arange(-2, 2)  # stencil of an interval read in the history: -2δ, -δ, 0, δ

    def laws(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Candidate laws at sub-grid indices ``idx`` (E, 4) of the controller: reading at idx - J."""
        r = idx - big_j[:, None] + lead
        vf_r, af_r = vf[rows[:, None], r], af[rows[:, None], r]
        base = w_speed[:, None] * vf_r + ka[:, None] * af_r - (ks * l0)[:, None]
        law_a = base + ks[:, None] * sa[rows[:, None], r] + kv[:, None] * va[rows[:, None], r]
        law_b = base + ks[:, None] * sb[rows[:, None], r] + kv[:, None] * vb[rows[:, None], r]
        cruise = kv[:, None] * (v_set_finite[:, None] - vf_r)
        return law_a, law_b, cruise

    stopped = np.zeros(n_e, dtype=bool)
    y = np.stack([np.zeros(n_e), v_f0, a_f0], axis=-1)
    scale = np.array([1.0, 1.0 / delta, 1.0 / delta**2, 1.0 / delta**3])
    lag = np.asarray(params.lag, dtype=float)
    zero_d = np.zeros((n_e, 4))
    acc_a = np.repeat(leader_accel, q, axis=1)  # (E, n_sub): acceleration on each sub-interval
    acc_b = np.repeat(cutin_accel, q, axis=1)
    demand_store = np.zeros((n_e, n_sub, 4))  # the demand's Taylor coefficients of each interval
    still_store = np.zeros((n_e, n_sub), dtype=bool)  # the follower stood still on the interval
    c_own = np.stack([-ks, w_speed, ka], axis=-1)  # the law's weights on [p_f, v_f, a_f]
    inv_lag = 1.0 / lag
    avoid = None
    if (
        avoiding
    ):  # the spacings the plugin reads: SUMO's Euler positions (x_k = x_{k-1} + v_k·h) on the samples
        euler_a, euler_b = sa.copy(), sb.copy()
    for i in range(n_sub):
        on_b = i >= controller_switch  # (E,)
        if avoiding and i % q == 0:
            if i:
                for euler, v in ((euler_a, va), (euler_b, vb)):
                    euler[:, lead + i] = euler[:, lead + i - q] + h * (v[:, lead + i] - vf[:, lead + i])
            avoid = _avoidance(
                i // q, steps_of_delay, switch, lead, q, h, (euler_a, va, euler_b, vb, vf), s_avoid, lag,
                avoidance_onset,
            )  # fmt: skip
        r = i - big_j  # the interval read θ earlier
        d_target, d_cruise = _delayed_laws(
            r, rows, lead, pf, vf, af, demand_store, still_store, inv_lag, c_own, kv, ks, l0, v_set_finite,
            on_b, (p_a, v_a, acc_a), (p_b, v_b, acc_b),
        )  # fmt: skip
        early = r < 0
        if early.any():  # the interval read lies before the window: cubics through the history's readings
            idx = i + offsets[None, :] + np.zeros((n_e, 1), dtype=np.int64)
            law_a, law_b, cruise = laws(idx)
            target = np.where(on_b[:, None], law_b, law_a)
            d_target = np.where(early[:, None], (target @ _CUBIC.T) * scale, d_target)
            d_cruise = np.where(early[:, None], (cruise @ _CUBIC.T) * scale, d_cruise)
        if not any_cruise:
            d_cruise = zero_d
        laws_d = (d_target, d_cruise, avoid)
        mode_start = _mode(laws_d, 0.0, cruising, lo, hi, braking, on_b)
        mode_end = _mode(laws_d, delta, cruising, lo, hi, braking, on_b)
        d = _coefficients(mode_start, laws_d, lo, hi, u_b)
        y_next = np.einsum("eij,ej->ei", phi, y) + np.einsum("eij,ej->ei", gamma, d)
        change = mode_start != mode_end
        if change.any():  # the active law changes inside the interval: split it at the change
            e = np.flatnonzero(change)
            y_next[e] = _split_interval(
                y[e], [None if dd is None else dd[e] for dd in laws_d], mode_start[e], mode_end[e], cruising[e], lo[e], hi[e], u_b[e],
                lag[e], delta,
            )  # fmt: skip
        if stopped.any():  # a stopped follower restarts on an interval whose demand is positive at its start
            stay = stopped & ~(d[:, 0] > 0.0)
            y_next[stay] = y[stay]
            stopped &= stay
        demand_store[:, i] = d
        still_store[:, i] = stopped
        reverse = ~stopped & (y_next[:, 1] < 0.0)
        if reverse.any():
            v0, v1 = y[reverse, 1], y_next[reverse, 1]
            frac = np.clip(v0 / (v0 - v1), 0.0, 1.0)
            y_next[reverse, 0] = y[reverse, 0] + 0.5 * v0 * frac * delta
            y_next[reverse, 1] = 0.0
            y_next[reverse, 2] = 0.0
            stopped |= reverse
        y = y_next
        k = lead + i + 1
        pf[:, k], vf[:, k], af[:, k] = y[:, 0], y[:, 1], y[:, 2]
        sa[:, k] = p_a[:, i + 1] - y[:, 0]
        sb[:, k] = p_b[:, i + 1] - y[:, 0]

    # ---------------------------------------------------------------- outcome
    gap_sub = sb[:, lead:] - length[:, None]  # (E, n_sub + 1)
    times_sub = np.arange(n_sub + 1) * delta
    start = gap_from * q
    masked = np.where(np.arange(n_sub + 1)[None, :] >= start[:, None], gap_sub, np.inf)
    k_min = np.argmin(masked, axis=1)
    g_min = masked[rows, k_min]
    t_min = times_sub[k_min]
    interior = (k_min > start) & (k_min < n_sub)
    if interior.any():  # the vertex of the parabola through the three samples around the sampled minimum
        e = np.flatnonzero(interior)
        g0, g1, g2 = (gap_sub[e, k_min[e] + o] for o in (-1, 0, 1))
        curvature = g0 - 2.0 * g1 + g2
        ok = curvature > 0
        shift = np.where(ok, 0.5 * (g0 - g2) / np.where(ok, curvature, 1.0), 0.0)
        g_min[e] = np.where(ok, g1 - 0.25 * (g0 - g2) * shift, g1)
        t_min[e] = t_min[e] + shift * delta
    below = masked <= 0.0
    collision = below.any(axis=1) | (g_min <= 0.0)
    first = np.argmax(below, axis=1)
    t_hit = np.full(n_e, np.nan)
    hit = below.any(axis=1)
    at_start = hit & (first == start)
    t_hit[at_start] = times_sub[first[at_start]]
    cross = hit & ~at_start
    if cross.any():
        e = np.flatnonzero(cross)
        g_prev, g_now = gap_sub[e, first[e] - 1], gap_sub[e, first[e]]
        t_hit[e] = times_sub[first[e] - 1] + delta * g_prev / (g_prev - g_now)
    dip = collision & ~hit  # a dip below 0 between samples: the parabola's vertex time
    t_hit[dip] = t_min[dip]
    steps_idx = np.arange(n + 1) * q + lead
    follower = np.stack([pf[:, steps_idx], vf[:, steps_idx], af[:, steps_idx]], axis=-1)
    return ReplayResult(
        min_gap=g_min,
        t_min_gap=t_min,
        collision=collision,
        collision_time=t_hit,
        ttc=t_hit - gap_from * h,
        times=np.arange(n + 1) * h,
        follower=follower,
        gap=gap_sub[:, ::q],
    )


# Active laws of an interval: the candidates of the minimum, then the constants (from _AVOID on).
_TARGET, _CRUISE_LAW, _AVOID, _LOW, _HIGH, _BRAKE = range(6)


def _poly(d: np.ndarray, s) -> np.ndarray:
    """The cubic with derivatives ``d = [u, u', u'', u''']`` at 0, evaluated at ``s``: ``(k,)``."""
    return d[:, 0] + s * (d[:, 1] + s * (d[:, 2] / 2.0 + s * d[:, 3] / 6.0))


def _candidates(laws_d, s, cruising) -> np.ndarray:
    """The candidate laws at offset ``s``: target, cruise (``inf`` without), avoidance (``inf`` without), ``(3, k)``."""
    target, cruise = (_poly(d, s) for d in laws_d[:2])
    avoid = np.full(target.shape, np.inf) if laws_d[2] is None else laws_d[2]
    return np.stack([target, np.where(cruising, cruise, np.inf), avoid])


def _mode(laws_d, s, cruising, lo, hi, braking: bool, on_b) -> np.ndarray:
    """The active law at offset ``s`` of the interval, per row: the clipped minimum of the candidates."""
    values = _candidates(laws_d, s, cruising)
    mode = np.argmin(values, axis=0)  # a tie: the target law, then the cruise law
    raw = values[mode, np.arange(mode.size)]
    mode = np.where(raw > hi, _HIGH, np.where(raw < lo, _LOW, mode))
    if braking:
        mode = np.where(on_b, _BRAKE, mode)
    return mode


def _coefficients(mode, laws_d, lo, hi, u_b) -> np.ndarray:
    """The demand's ``[u, u', u'', u''']`` at the interval start under ``mode``, ``(k, 4)``."""
    d = np.where((mode == _CRUISE_LAW)[:, None], laws_d[1], laws_d[0])
    const = np.where(mode == _LOW, lo, np.where(mode == _HIGH, hi, u_b))
    if laws_d[2] is not None:
        const = np.where(mode == _AVOID, laws_d[2], const)
    fixed = mode >= _AVOID
    if fixed.any():
        d = d.copy()
        d[fixed] = 0.0
        d[fixed, 0] = const[fixed]
    return d


def _shift(d: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Derivatives of the cubic at ``s`` from those at 0 (Taylor shift), ``(k, 4)``."""
    return np.stack(
        [_poly(d, s), d[:, 1] + s * (d[:, 2] + s * d[:, 3] / 2.0), d[:, 2] + s * d[:, 3], d[:, 3]], axis=-1
    )


def _expm_small(a: np.ndarray) -> np.ndarray:
    """``expm`` of a stack ``(k, n, n)`` of small matrices: Taylor series with scaling and squaring.

    Scaled to a norm below 1/2, 20 terms leave a remainder below ``2^-20/20!`` (far below
    round-off); a batched ``scipy.linalg.expm`` costs ~100x more on these 7x7 stacks.
    """
    norm = float(np.abs(a).sum(axis=-1).max()) if a.size else 0.0
    squarings = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    a = a / 2.0**squarings
    out = np.broadcast_to(np.eye(a.shape[-1]), a.shape).copy()
    term = out.copy()
    for n in range(1, 21):
        term = term @ a / n
        out += term
    for _ in range(squarings):
        out = out @ out
    return out


def _cubic_propagators_of(lag: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Φ(s)`` ``(k, 3, 3)`` and ``Γ(s)`` ``(k, 3, 4)`` of the lag and kinematics under a cubic demand."""
    a = np.zeros((lag.shape[0], 7, 7))
    a[:, 0, 1] = 1.0
    a[:, 1, 2] = 1.0
    a[:, 2, 2] = -1.0 / lag
    a[:, 2, 3] = 1.0 / lag
    a[:, 3, 4] = a[:, 4, 5] = a[:, 5, 6] = 1.0
    e = _expm_small(a * np.asarray(s, dtype=float)[:, None, None])
    return e[:, :3, :3], e[:, :3, 3:]


def _propagate_cubic(y: np.ndarray, d: np.ndarray, lag: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``[p, v, a]`` after ``s`` (``(k,)``) under the cubic demand ``d``, exactly."""
    phi, gamma = _cubic_propagators_of(lag, s)
    return np.einsum("eij,ej->ei", phi, y) + np.einsum("eij,ej->ei", gamma, d)


def _split_interval(y, laws_d, mode_start, mode_end, cruising, lo, hi, u_b, lag, delta) -> np.ndarray:
    """Rows whose active law changes inside the interval: the change located by bisection on the
    switching function (as in :mod:`analysis.engine.bounded`), each part integrated exactly."""
    bounds = {_LOW: lo, _HIGH: hi}
    start_bound = np.isin(mode_start, list(bounds))
    rows = np.arange(y.shape[0])
    # one candidate against the other (the target law against the cruise law where a bound is involved)
    first_law = np.where(mode_start <= _AVOID, mode_start, _TARGET)
    second_law = np.where(mode_end <= _AVOID, mode_end, _CRUISE_LAW)

    def switching(s: np.ndarray) -> np.ndarray:
        values = _candidates(laws_d, s, cruising)
        raw = values.min(axis=0)
        out = values[first_law, rows] - values[second_law, rows]
        for mode, bound in bounds.items():
            at_bound = (mode_start == mode) | ((mode_end == mode) & ~start_bound)
            out = np.where(at_bound, raw - bound, out)
        return out

    lo_s, hi_s = np.zeros(y.shape[0]), np.full(y.shape[0], delta)
    f_lo = switching(lo_s)
    for _ in range(40):  # δ/2^40: far below the round-off of the times
        mid = 0.5 * (lo_s + hi_s)
        f_mid = switching(mid)
        same = np.sign(f_mid) == np.sign(f_lo)
        lo_s = np.where(same, mid, lo_s)
        f_lo = np.where(same, f_mid, f_lo)
        hi_s = np.where(same, hi_s, mid)
    s_star = 0.5 * (lo_s + hi_s)
    first = _coefficients(mode_start, laws_d, lo, hi, u_b)
    second = _shift(_coefficients(mode_end, laws_d, lo, hi, u_b), s_star)
    y_mid = _propagate_cubic(y, first, lag, s_star)
    return _propagate_cubic(y_mid, second, lag, delta - s_star)


def _delayed_laws(
    r,
    rows,
    lead,
    pf,
    vf,
    af,
    demand_store,
    still_store,
    inv_lag,
    c_own,
    kv,
    ks,
    l0,
    v_set,
    on_b,
    track_a,
    track_b,
):
    """Taylor coefficients ``[u, u', u'', u''']`` ``(E, 4)`` of the target law and the cruise law on an
    interval whose delayed reading starts the past interval ``r`` (rows with ``r < 0``: placeholders).

    The follower's state on the past interval solves ``y' = M y + b u`` with the stored cubic
    demand, so its derivatives at the interval start follow from the equation; the target's
    motion is exactly quadratic there.
    """
    rr = np.maximum(r, 0)
    k = lead + rr
    y0 = np.stack([pf[rows, k], vf[rows, k], af[rows, k]], axis=-1)
    u = demand_store[rows, rr]
    still = still_store[rows, rr] | (r < 0)
    y1 = np.stack([y0[:, 1], y0[:, 2], (u[:, 0] - y0[:, 2]) * inv_lag], axis=-1)
    y2 = np.stack([y1[:, 1], y1[:, 2], (u[:, 1] - y1[:, 2]) * inv_lag], axis=-1)
    y3 = np.stack([y2[:, 1], y2[:, 2], (u[:, 2] - y2[:, 2]) * inv_lag], axis=-1)
    moving = ~still[:, None]
    y1, y2, y3 = y1 * moving, y2 * moving, y3 * moving
    own = np.stack([np.einsum("ek,ek->e", c_own, yk) for yk in (y0, y1, y2, y3)], axis=-1)
    p, v, a = (np.where(on_b, xb[rows, rr], xa[rows, rr]) for xa, xb in zip(track_a, track_b))
    target = own + np.stack([ks * p + kv * v - ks * l0, ks * v + kv * a, ks * a, np.zeros_like(a)], axis=-1)
    cruise = -kv[:, None] * np.stack([y0[:, 1] - v_set, y1[:, 1], y2[:, 1], y3[:, 1]], axis=-1)
    return target, cruise


def _avoidance(k, j, switch, lead, q, h, buffers, s_avoid, lag, onset) -> np.ndarray:
    """The collision-avoidance demand held over step ``k`` (m/s², ``inf`` where it does not act), ``(E,)``.

    As :meth:`acc_controller.controller.AccController.step` computes it: the
    delayed readings at ``t_k + h/2 - θ``, between the samples ``k - j`` (whose
    target the controller acts on) and ``k - j + 1`` (the older sample alone
    where the newer one already senses another vehicle); the target's
    acceleration from this and the previous step's reading of the same target.
    The spacings in ``buffers`` are the ones the plugin reads (SUMO's Euler
    positions) on the samples: the demand is sensitive to them near its onset.
    """
    sa, va, sb, vb, vf = buffers
    rows = np.arange(j.size)

    def reading(step):
        m = step - j  # the held sample
        on_b = m >= switch
        split = (m + 1 >= switch) & ~on_b  # the newer sample is of the cut-in vehicle already
        older, newer = lead + m * q, lead + (m + 1) * q
        newer = np.where(split, older, newer)
        spacing, speed = (np.where(on_b, b[rows, older] + b[rows, newer], a[rows, older] + a[rows, newer]) / 2.0
                          for a, b in ((sa, sb), (va, vb)))  # fmt: skip
        return spacing, speed, (vf[rows, older] + vf[rows, newer]) / 2.0, on_b

    spacing, target_speed, speed, on_b = reading(k)
    _, last_speed, _, last_on_b = reading(k - 1)
    accel = np.where(on_b == last_on_b, (target_speed - last_speed) / h, 0.0)
    need = avoidance_demand(spacing - s_avoid, speed, target_speed, accel, lag)
    acts = ((speed > target_speed) | (accel < 0)) & (need <= -onset)
    return np.where(acts, need, np.inf)


def _lagrange_cubic(times: np.ndarray, samples: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Cubic Lagrange interpolation of ``samples`` ``(E, T, C)`` at ``times`` ``(T,)`` to ``at`` ``(A,)``."""
    t_n = times.size
    j = np.clip(np.searchsorted(times, at, side="right") - 2, 0, max(t_n - 4, 0))
    out = np.zeros((samples.shape[0], at.size, samples.shape[2]))
    nodes = [np.minimum(j + k, t_n - 1) for k in range(4)]
    for a in range(4):
        weight = np.ones(at.size)
        for b in range(4):
            if a != b:
                weight *= (at - times[nodes[b]]) / (times[nodes[a]] - times[nodes[b]])
        out += weight[None, :, None] * samples[:, nodes[a], :]
    return out
