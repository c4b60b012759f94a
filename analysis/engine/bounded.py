"""Exact method of steps for one cut-in under a bounded demand (and a set speed).

The follower's demand is the linear law clipped to the bounds,

    u(t) = clip(min(u_gap(t), u_cruise(t)), u_low, u_high),
    u_gap(t) = K·x(t - θ),   u_cruise(t) = kv·(v_set - v_f(t - θ)),

(``u_cruise`` only with a finite set speed ``v_set``, as in
:class:`acc_controller.controller.AccController`), and under the
``max-braking`` response, from the switch ``θ - φ`` on, the constant
``clip(u_b, u_low, u_high)``. Between events the follower obeys one of
these laws, each linear, so each segment is solved exactly by one matrix
exponential of the augmented (method-of-steps) state of
:mod:`analysis.engine.chain`: the follower ``y = [p_f, v_f, a_f]``, the stacked
state of the segment holding ``t - θ`` and the targeted vehicle's
``[p, v, a, 1]`` at ``t - θ``. Every candidate law is a linear functional
of that state, so the solver knows all of them on every segment.

Events, located by scanning each segment every :data:`~analysis.engine.chain.EVENT_SCAN_STEP`
and refining with ``brentq`` to :data:`~analysis.engine.chain.EVENT_XTOL`:

* the active law changes: the demand enters a bound (``u_gap`` or
  ``u_cruise`` crosses it), leaves it, or the smaller of ``u_gap`` and
  ``u_cruise`` changes;
* the follower's speed reaches 0: it stays stopped with zero acceleration
  until its demand (the clipped law, read from the solution so far) is
  positive again.

A segment also ends where its right-hand side changes form, as in
:mod:`analysis.engine.chain`: the end of the delayed segment (+θ), a breakpoint of
the targeted vehicle (+θ), the sensor's switch ``θ - φ``. The active law is
chosen afresh at the start, at the switch (the targeted vehicle changes, so
``u_gap`` jumps) and at a restart; at every other boundary the laws are
continuous and the active one carries on.

With unbounded demand and no set speed this solver and
:func:`analysis.engine.chain.solve_chain` solve the same problem; the exact engine
(:mod:`analysis.engine.exact`) uses this one only when bounds or a set speed are
given.
"""

from __future__ import annotations

import math

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.validation import ParameterError
from analysis.engine.blas import single_blas_thread
from analysis.engine.chain import (
    SNAP,
    ChainSolution,
    MethodOfSteps,
    Segment,
    _exo_state,
    _first_positive,
    _first_reversing,
    _propagate,
    _refine,
    _scan,
)
from analysis.engine.tracks import Track

__all__ = ["solve_bounded", "require_demand_bounds", "UNBOUNDED"]

#: The default demand bounds (m/s²): none.
UNBOUNDED = (-math.inf, math.inf)

# Laws a segment can follow.
_GAP, _CRUISE, _LOW, _HIGH, _BRAKING = "gap", "cruise", "low", "high", "max-braking"


def require_demand_bounds(demand_bounds) -> tuple[float, float]:
    """``(low, high)`` as floats, ``low < 0 < high`` (m/s²; either may be infinite).

    Examples
    --------
    >>> require_demand_bounds((-3.5, 2))
    (-3.5, 2.0)
    """
    try:
        lo, hi = (float(b) for b in demand_bounds)
    except (TypeError, ValueError):
        raise ParameterError(f"demand_bounds must be (low, high) in m/s², got {demand_bounds!r}") from None
    if not (lo < 0.0 < hi):
        raise ParameterError(
            f"demand_bounds must be (low, high) with low < 0 < high (m/s²), got {demand_bounds!r}"
        )
    return lo, hi


@single_blas_thread
def solve_bounded(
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
    demand_bounds: tuple[float, float] = UNBOUNDED,
    desired_speed: float = math.inf,
) -> ChainSolution:
    """Solve one cut-in exactly under the bounded law (one parameter set).

    Parameters
    ----------
    catalogue : ParameterCatalogue
        One parameter set.
    follower_speed : float
        v_f at ``t_start`` (m/s); the follower's front is at 0 then, and
        before it the follower drove at this speed with ``a_f = 0``.
    leader, cutin : Track
        The scripted vehicles (positions of their fronts, m).
    t_start, t_end : float
        Horizon (s, paper time).
    delay : float
        θ (s), ``>= 0``.
    switch_time : float
        ``θ - φ`` (s): from then on the controller acts on the cut-in vehicle.
    mode : {"linear", "max-braking"}
    max_braking : float
        u_b (m/s²), used by ``max-braking`` (clipped to the bounds).
    demand_bounds : (float, float)
        ``(u_low, u_high)`` (m/s²), ``u_low < 0 < u_high``; unbounded by default.
    desired_speed : float
        Set speed ``v_set`` (m/s) of the cruise law; ``inf`` (default): none.

    Returns
    -------
    ChainSolution
        Segments of kind ``history``, ``gap``, ``cruise``, ``low``, ``high``,
        ``max-braking`` or ``stopped``.

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> from analysis.engine.tracks import build_track
    >>> sets = ParameterCatalogue.from_params(EXAMPLE_CONTROLLER)
    >>> s0 = 20.0 * EXAMPLE_CONTROLLER.time_gap + EXAMPLE_CONTROLLER.standstill
    >>> leader = build_track(s0 + 30.0, 20.0, (), -1.0, 5.0)
    >>> cutin = build_track(s0 - 10.0, 15.0, (), -1.0, 5.0)
    >>> sol = solve_bounded(sets, 20.0, leader, cutin, t_start=-1.0, t_end=5.0, delay=0.3,
    ...                     switch_time=0.3, mode="linear", max_braking=-5.0, demand_bounds=(-3.5, 2.0))
    >>> sorted({s.kind for s in sol.segments})
    ['gap', 'high', 'history', 'low']
    """
    if len(catalogue) != 1:
        raise ParameterError(f"solve_bounded takes one parameter set, got {len(catalogue)}")
    if mode not in ("linear", "max-braking"):
        raise ParameterError(f"mode must be 'linear' or 'max-braking', got {mode!r}")
    lo, hi = UNBOUNDED if tuple(demand_bounds) == UNBOUNDED else require_demand_bounds(demand_bounds)
    v_set = float(desired_speed)
    if math.isnan(v_set) or not v_set >= 0:
        raise ParameterError(f"desired_speed must be >= 0 m/s, got {desired_speed!r}")
    if not delay >= 0:
        raise ParameterError(f"delay must be >= 0 s, got {delay!r}")
    steps = MethodOfSteps(catalogue, follower_speed, leader, cutin, t_start, delay, switch_time, mode)
    b, k_f, w_row, theta = steps.b, steps.k_f, steps.w_row, steps.theta
    kv = float(catalogue.kv[0])
    cruising = math.isfinite(v_set)
    braking_demand = min(max(float(max_braking), lo), hi)
    segments = steps.segments

    def laws_from(y_delayed: np.ndarray, exo: np.ndarray) -> dict[str, float]:
        """Values (m/s²) of the candidate laws from the delayed follower and target states."""
        values = {_GAP: float(k_f @ y_delayed + w_row @ np.array([exo[0], exo[1], 0.0, exo[3]]))}
        if cruising:
            values[_CRUISE] = kv * (v_set - float(y_delayed[1]))
        return values

    def select(values: dict[str, float]) -> str:
        raw = _GAP
        if cruising and values[_CRUISE] < values[_GAP]:
            raw = _CRUISE
        if values[raw] > hi:
            return _HIGH
        if values[raw] < lo:
            return _LOW
        return raw

    def demand_at(t: float, y_now: np.ndarray) -> float:
        """The clipped demand at ``t`` from the solution so far (``y_now``: the state at ``t`` if θ = 0)."""
        if steps.braking(t):
            return braking_demand
        r = t - theta
        y_d = y_now if theta == 0 else steps.lookup(r).follower(r)
        values = laws_from(y_d, _exo_state(steps.track_for(t), r))
        law = select(values)
        return {_LOW: lo, _HIGH: hi}.get(law, values.get(law, 0.0))

    def law_at(t: float) -> str:
        if steps.braking(t):
            return _BRAKING
        r = t - theta
        y_d = y if theta == 0 else steps.lookup(r).follower(r)
        return select(laws_from(y_d, _exo_state(steps.track_for(t), r)))

    t = t_start
    y = steps.history.z_a.copy()
    law = law_at(t)
    stopped = False
    while t < t_end - SNAP:
        if stopped:
            t_b = _restart(demand_at, segments, y, t, t_end, theta)
            y = np.array([y[0], 0.0, 0.0])
            t = t_b
            stopped = False
            if t < t_end - SNAP:
                law = law_at(t)
            continue
        ends = [t_end]
        if law == _BRAKING:
            F, z = steps.braking_system(y, braking_demand)
            rows = {}  # a constant demand from the switch on: nothing else ends the segment
        else:
            F, z, y_cols, exo, more = steps.open_loop(t, y)
            ends += more
            rows = _law_rows(F.shape[0], y_cols, exo, k_f, w_row, kv, v_set, cruising, lo, hi)
            F[:3, :] += np.outer(b, rows[law])
        t_b = min(e for e in ends if e > t + SNAP)
        t_event, event = _first_event(F, z, t, t_b, law, rows, lo, hi, cruising)
        if t_event is not None:
            t_b = t_event
        seg = Segment(t, t_b, F, z, law)
        segments.append(seg)
        y = seg.follower(t_b)
        t_prev, t = t, t_b
        if event == "stop":
            y = np.array([y[0], 0.0, 0.0])
            stopped = True
        elif event is not None:
            law = event
        elif not steps.switched(t_prev) and steps.switched(t) and t < t_end - SNAP:
            law = law_at(t)  # the target changes: u_gap jumps
    return steps.solution(t_end)


def _law_rows(n, y_cols, exo, k_f, w_row, kv, v_set, cruising, lo, hi) -> dict[str, np.ndarray]:
    """Each law's demand as a row acting on the augmented state (the exo block ends with 1)."""
    gap = np.zeros(n)
    gap[y_cols] = k_f
    gap[exo : exo + 4] += w_row
    rows = {_GAP: gap}
    one = exo + 3
    if cruising:
        cruise = np.zeros(n)
        cruise[y_cols[1]] = -kv
        cruise[one] = kv * v_set
        rows[_CRUISE] = cruise
    for name, value in ((_LOW, lo), (_HIGH, hi)):
        row = np.zeros(n)
        if math.isfinite(value):
            row[one] = value
        rows[name] = row
    return rows


def _selected(values: np.ndarray, names: list[str], lo: float, hi: float) -> np.ndarray:
    """The active law (index into ``[*names, low, high]``) per sample from the candidate values."""
    raw_index = np.argmin(values, axis=0)  # gap, or cruise where it is smaller
    raw = values[raw_index, np.arange(values.shape[1])]
    out = raw_index.copy()
    out[raw > hi] = len(names) + 1
    out[raw < lo] = len(names)
    return out


def _first_event(F, z, t_a, t_b, law, rows, lo, hi, cruising) -> tuple[float | None, str | None]:
    """The first event in ``(t_a, t_b]``: a stop (``"stop"``) or the next active law, with its time."""
    h, grid = _scan(F, z, t_a, t_b)
    k_stop = _first_reversing(grid)
    k_law = None
    if law != _BRAKING:
        names = [_GAP, _CRUISE] if cruising else [_GAP]
        values = np.stack([grid @ rows[name] for name in names])
        chosen = _selected(values, names, lo, hi)
        labels = [*names, _LOW, _HIGH]
        current = labels.index(law)
        changed = np.flatnonzero(chosen[1:] != current)
        if changed.size:
            k_law = int(changed[0]) + 1
            new_law = labels[chosen[k_law]]
    if k_stop is None and k_law is None:
        return None, None

    def state(t: float) -> np.ndarray:
        return _propagate(F, z, t - t_a)

    def root(f, k: int) -> float:
        t_lo, t_hi = t_a + (k - 1) * h, t_a + k * h
        f_lo, f_hi = f(t_lo), f(t_hi)
        if f_lo == 0.0:
            return t_lo
        if f_lo * f_hi > 0:  # two crossings inside one scan interval: take its end
            return t_hi
        return _refine(f, t_lo, t_hi)

    candidates = []
    if k_stop is not None:
        candidates.append((root(lambda t: float(state(t)[1]), k_stop), "stop"))
    if k_law is not None and (k_stop is None or k_law <= k_stop):
        candidates.append(
            (root(_switching_function(state, rows, law, new_law, lo, hi, names), k_law), new_law)
        )
    t_event, event = min(candidates, key=lambda c: c[0])
    return t_event, event


def _switching_function(state, rows, law: str, new_law: str, lo: float, hi: float, names: list[str]):
    """A continuous function of time whose zero is the change from ``law`` to ``new_law``."""
    bounds = {_LOW: lo, _HIGH: hi}

    def raw(t: float) -> float:  # the unclipped law: min(u_gap, u_cruise)
        zt = state(t)
        return min(float(zt @ rows[name]) for name in names)

    if law in bounds:
        return lambda t: raw(t) - bounds[law]
    if new_law in bounds:
        return lambda t: raw(t) - bounds[new_law]
    difference = rows[law] - rows[new_law]  # u_gap against u_cruise
    return lambda t: float(state(t) @ difference)


def _restart(
    demand_at, segments: list[Segment], y: np.ndarray, t_a: float, t_end: float, theta: float
) -> float:
    """Append the stopped segment from ``t_a`` to the restart (first positive demand, else ``t_end``)."""
    held = np.array([y[0], 0.0, 0.0])
    stop = Segment(t_a, t_end, np.zeros((3, 3)), held, "stopped")
    segments.append(stop)  # the demand while stopped reads the stopped state θ earlier
    t_restart = _first_positive(lambda t: demand_at(t, held), t_a, t_end)
    segments[-1] = Segment(t_a, t_restart, stop.F, held, "stopped")
    return t_restart
