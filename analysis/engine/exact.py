"""The exact analytic engine: trajectories, minimum gap and TTC of cut-ins.

Public entry points:

* :func:`solve` -- one scenario's trajectories on a time grid;
* :func:`evaluate` -- one scenario's :class:`~analysis.engine.outcome.CutInOutcome`;
* :func:`evaluate_many` -- many scenarios at once (grouped and vectorized);
* :func:`evaluate_catalogue` -- one scenario over M parameter sets and G
  initial conditions, as arrays.

The solution is exact on every linear piece: the vectorized superposition of
:mod:`analysis.engine.superposition` for the common case, and the event-handling
method of steps of :mod:`analysis.engine.chain` where the follower comes to a
standstill under the linear response (or before the switch under
``max-braking``); those cases, of all groups of a call, are solved together
(:func:`analysis.engine.chain.solve_chains`) and measured together. No
fixed-step time stepping is involved; the minimum gap and the TTC are
located by root finding to :data:`analysis.engine.roots.ROOT_XTOL`.

Demand bounds (``demand_bounds=(low, high)``, e.g. ISO 15622's
``(-3.5, 2.0)`` m/s²): the demand is ``clip(K·x(t - θ), low, high)`` (and
``clip(u_b)`` after a max-braking switch). An element whose unbounded demand,
sampled every :data:`SCAN_STEP`, stays at least :data:`BOUND_MARGIN` inside
the bounds keeps its unbounded solution (exact); the others are solved by the
event solver of :mod:`analysis.engine.bounded` (exact events where the demand enters
and leaves a bound and where the follower stops), one element at a time.
Without bounds (the default) nothing changes.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.validation import ParameterError
from analysis.engine.blas import single_blas_thread
from analysis.engine.bounded import UNBOUNDED, require_demand_bounds, solve_bounded
from analysis.engine.chain import ChainSolution, solve_chain, solve_chains
from analysis.engine.chain_taylor import TaylorBank
from analysis.engine.kernel import KernelTable, build_kernel
from analysis.engine.model import feedback_rows
from analysis.engine.outcome import CutInOutcome
from analysis.engine.roots import bracketed_newton
from analysis.engine.superposition import CaseGroup, GroupSolution, forcing_breakpoints, solve_group
from analysis.engine.tracks import Track, TrackBank, build_track
from sumo_scenarios.scenario import Scenario

#: Times this close (s) outside the horizon still count as in it (round-off of time grids).
_HORIZON_SLACK_S = 1e-9

__all__ = [
    "AnalyticSolution",
    "InitialConditions",
    "CatalogueOutcomes",
    "solve",
    "evaluate",
    "evaluate_many",
    "evaluate_catalogue",
    "evaluate_configurations",
    "follower_trajectories",
    "SCAN_STEP",
]

#: Scan step (s) bracketing minima, crossings and stops before root finding.
SCAN_STEP = 0.01
#: Parameter sets per kernel table: larger catalogues are processed in chunks,
#: which bounds memory (about 0.06 MB of kernel tables per set and second of horizon).
SETS_PER_CHUNK = 64
#: Standstill cases solved and measured together (:func:`evaluate_catalogue`): more are taken
#: in chunks, which bounds memory (about 0.3 MB per case: its segments, twice, and its scan).
EVENT_CASES_PER_CHUNK = 512
#: A follower speed below this (m/s) means the linear model would reverse.
REVERSE_TOLERANCE = 1e-9
#: With demand bounds, an element whose sampled unbounded demand comes this close (m/s²) to a
#: bound is solved with bound events. Between samples SCAN_STEP apart a smooth demand exceeds
#: the sampled maximum by at most SCAN_STEP²/8·|u''|: 0.01 m/s² covers |u''| up to 800 m/s⁴.
BOUND_MARGIN = 0.01


@dataclass(frozen=True)
class InitialConditions:
    """G initial conditions of a cut-in, arrays of shape ``(G,)``.

    Attributes
    ----------
    follower_speed : v_f at start (m/s)
    leader_spacing_deviation, leader_speed_difference : Δs_l (m), Δv_l (m/s)
    cutin_spacing_deviation, cutin_speed_difference : Δs_c (m), Δv_c (m/s)
    """

    follower_speed: np.ndarray
    leader_spacing_deviation: np.ndarray
    leader_speed_difference: np.ndarray
    cutin_spacing_deviation: np.ndarray
    cutin_speed_difference: np.ndarray

    def __post_init__(self) -> None:
        arrays = np.broadcast_arrays(
            *(np.atleast_1d(np.asarray(getattr(self, f), dtype=float)) for f in self._fields())
        )
        for name, value in zip(self._fields(), arrays):
            object.__setattr__(self, name, np.array(value, dtype=float))

    @staticmethod
    def _fields() -> tuple[str, ...]:
        return (
            "follower_speed",
            "leader_spacing_deviation",
            "leader_speed_difference",
            "cutin_spacing_deviation",
            "cutin_speed_difference",
        )

    def __len__(self) -> int:
        return int(self.follower_speed.shape[0])

    def apply(self, base: Scenario, g: int) -> Scenario:
        """``base`` with initial condition ``g``."""
        return replace(
            base,
            follower_speed=float(self.follower_speed[g]),
            leader=replace(
                base.leader,
                spacing_deviation=float(self.leader_spacing_deviation[g]),
                speed_difference=float(self.leader_speed_difference[g]),
            ),
            cutin=replace(
                base.cutin,
                spacing_deviation=float(self.cutin_spacing_deviation[g]),
                speed_difference=float(self.cutin_speed_difference[g]),
            ),
        )

    @classmethod
    def cutin_grid(
        cls, scenario: Scenario, spacing_deviations: np.ndarray, speed_differences: np.ndarray
    ) -> InitialConditions:
        """The scenario's follower and leader with every Δs_c × Δv_c of the two axes.

        Condition ``g = i·len(speed_differences) + j`` has ``Δs_c = spacing_deviations[i]`` (m)
        and ``Δv_c = speed_differences[j]`` (m/s).
        """
        ds, dv = np.meshgrid(
            np.asarray(spacing_deviations, dtype=float),
            np.asarray(speed_differences, dtype=float),
            indexing="ij",
        )
        return cls(
            scenario.follower_speed,
            scenario.leader.spacing_deviation,
            scenario.leader.speed_difference,
            ds.ravel(),
            dv.ravel(),
        )

    @classmethod
    def of(cls, scenario: Scenario) -> InitialConditions:
        """The scenario's own initial condition (G = 1)."""
        return cls(
            scenario.follower_speed,
            scenario.leader.spacing_deviation,
            scenario.leader.speed_difference,
            scenario.cutin.spacing_deviation,
            scenario.cutin.speed_difference,
        )


@dataclass(frozen=True)
class CatalogueOutcomes:
    """Outcomes over M parameter sets × G initial conditions, arrays ``(M, G)``.

    Attributes
    ----------
    collision : bool array
    ttc : TTC (s after the cut-in), NaN without collision
    min_gap : minimum gap over t > 0 (m)
    t_min_gap : its time (s)
    used_events : whether the event-handling solver was needed (follower standstill)
    """

    collision: np.ndarray
    ttc: np.ndarray
    min_gap: np.ndarray
    t_min_gap: np.ndarray
    used_events: np.ndarray

    def outcome(self, m: int, g: int) -> CutInOutcome:
        """One element as a :class:`CutInOutcome`."""
        ttc = float(self.ttc[m, g])
        return CutInOutcome(
            collision=bool(self.collision[m, g]),
            ttc=None if np.isnan(ttc) else ttc,
            min_gap=float(self.min_gap[m, g]),
            t_min_gap=float(self.t_min_gap[m, g]),
            engine="analytic",
        )


@dataclass(frozen=True)
class AnalyticSolution:
    """One scenario's exact trajectories on a time grid, arrays of shape ``(n,)``.

    Positions are fronts (m), with the follower's front at 0 at ``time.start``;
    ``gap`` is the cut-in vehicle's front minus its length minus the follower's
    front (m), defined for all t (before the cut-in it is the gap the follower
    would have if the vehicle were already in its lane).
    """

    t: np.ndarray
    follower_position: np.ndarray
    follower_speed: np.ndarray
    follower_accel: np.ndarray
    leader_position: np.ndarray
    leader_speed: np.ndarray
    cutin_position: np.ndarray
    cutin_speed: np.ndarray
    gap: np.ndarray
    outcome: CutInOutcome


# --------------------------------------------------------------------------- helpers


def _settings_key(s: Scenario) -> tuple:
    return (
        s.time.start,
        s.time.end,
        s.sensing.delay,
        s.sensing.switch_time,
        s.response.mode,
        s.response.max_braking,
        s.vehicle.length,
        s.leader.accel,
        s.cutin.accel,
    )


def _tracks(base: Scenario, conditions: InitialConditions) -> tuple[list[Track], list[Track]]:
    t0, t1 = base.time.start, base.time.end
    leaders, cutins = [], []
    for g in range(len(conditions)):
        v0 = conditions.follower_speed[g]
        leaders.append(
            build_track(0.0, v0 + conditions.leader_speed_difference[g], base.leader.accel, t0, t1)
        )
        cutins.append(build_track(0.0, v0 + conditions.cutin_speed_difference[g], base.cutin.accel, t0, t1))
    return leaders, cutins


def _group_cases(base: Scenario, conditions: InitialConditions) -> list[tuple[np.ndarray, CaseGroup]]:
    """Split conditions into groups sharing the input's breakpoints."""
    leaders, cutins = _tracks(base, conditions)
    by_signature: dict[tuple, list[int]] = defaultdict(list)
    for g in range(len(conditions)):
        sig = forcing_breakpoints(
            leaders[g],
            cutins[g],
            t_start=base.time.start,
            t_end=base.time.end,
            delay=base.sensing.delay,
            switch_time=base.sensing.switch_time,
            mode=base.response.mode,
        )
        by_signature[tuple(round(b, 9) for b in sig)].append(g)
    groups = []
    for indices in by_signature.values():
        idx = np.array(indices)
        groups.append(
            (
                idx,
                CaseGroup(
                    follower_speed=conditions.follower_speed[idx],
                    leader_spacing_deviation=conditions.leader_spacing_deviation[idx],
                    cutin_spacing_deviation=conditions.cutin_spacing_deviation[idx],
                    leader=[leaders[i] for i in idx],
                    cutin=[cutins[i] for i in idx],
                    t_start=base.time.start,
                    t_end=base.time.end,
                    delay=base.sensing.delay,
                    switch_time=base.sensing.switch_time,
                    mode=base.response.mode,
                    max_braking=base.response.max_braking,
                    length=base.vehicle.length,
                ),
            )
        )
    return groups


def _scan_times(t_from: float, t_to: float) -> np.ndarray:
    n = max(2, int(np.ceil((t_to - t_from) / SCAN_STEP - 1e-9)) + 1)
    return np.linspace(t_from, t_to, n)


class _ChainEvaluator:
    """:class:`ChainSolution` objects behind the evaluation interface of a group (M = 1, G = their number).

    All share the horizon; element ``g`` is ``solutions[g]``. Solutions in
    Taylor form are evaluated together (one :class:`TaylorBank`).
    """

    def __init__(self, *solutions: ChainSolution):
        self.solutions = solutions
        self.solution = solutions[0]
        self.superposition_end = self.solution.t_end
        in_taylor_form = all(s.in_taylor_form for s in solutions)
        self.bank = TaylorBank([s.segments for s in solutions]) if in_taylor_form else None

    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        times = _scan_times(self.solution.t_start, self.solution.t_end)
        return times, self.follower_shared(times)

    def follower_shared(self, times: np.ndarray) -> np.ndarray:
        if self.bank is not None:
            return self.bank.follower_on(times)[None]
        return np.stack([s.follower_on(times) for s in self.solutions])[None]

    def follower_flat(self, times: np.ndarray, m: np.ndarray, g: np.ndarray) -> np.ndarray:
        times = np.asarray(times, dtype=float)
        if self.bank is not None:
            return self.bank.follower_at(times, g)
        out = np.empty((times.size, 3))
        for k in np.unique(g):
            sel = g == k
            out[sel] = self.solutions[k].follower_on(times[sel])
        return out


class _IntervalState:
    """The follower on per-element scan intervals ``[t0, t0 + width]``, evaluated at offsets δ."""

    def __init__(self, evaluator, t0: np.ndarray, j: np.ndarray | None, m: np.ndarray, g: np.ndarray):
        self.evaluator, self.t0, self.m, self.g = evaluator, t0, m, g
        self.poly = None
        self.t_braking = np.inf  # from then on (s) the follower brakes at u_b: the polynomials do not hold
        if j is not None and isinstance(evaluator, GroupSolution) and evaluator.anchor_offsets() is not None:
            self.poly = evaluator.interval_polynomials(j, m, g)
            if evaluator.group.mode == "max-braking":
                self.t_braking = evaluator.t_switch_effective - 1e-12

    def __call__(self, delta: np.ndarray, idx: np.ndarray) -> np.ndarray:
        t = self.t0[idx] + delta
        if self.poly is None:
            return self.evaluator.follower_flat(t, self.m[idx], self.g[idx])
        poly = self.poly[idx]
        y = poly[:, -1]
        for n in range(poly.shape[1] - 2, -1, -1):
            y = y * delta[:, None] + poly[:, n]
        brake = t >= self.t_braking  # also inside an interval that holds the switch
        if brake.any():
            y[brake] = self.evaluator._braking(t[brake], self.m[idx][brake], self.g[idx][brake])
        return y


def _gap_measures(
    evaluator,
    cutin_bank: TrackBank,
    cutin_spacing: np.ndarray,
    length: float,
    ttc: bool = True,
    scan_ends: bool = False,
):
    """Min gap, its time, collision and TTC over ``0 < t <= t_end``; arrays ``(M, G)``.

    The follower is sampled on the scan grid; the minimum (a zero of the closing
    speed) and the first zero of the gap are then located by bracketed Newton
    iterations inside one scan interval, on the exact solution (``ttc=False``:
    the minimum only, TTC NaN, collision = minimum gap <= 0; ``scan_ends``: the
    closing speed at the minimum's scan interval ends is taken from the scan
    instead of evaluated again). Also returns
    whether the follower would reverse where the superposition applies (such
    elements are re-solved with events). ``cutin_spacing`` is the cut-in
    vehicle's initial front-to-front spacing, ``(M, G)``.
    """
    shape = cutin_spacing.shape
    m_idx, g_idx = (a.ravel() for a in np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"))
    spacing = cutin_spacing.ravel()
    times_all, y_all = evaluator.scan()
    y_all = y_all.reshape((-1,) + y_all.shape[2:])  # (K, n, 3)
    moving = times_all <= evaluator.superposition_end + 1e-12
    n_moving = int(np.count_nonzero(moving))
    moving = slice(0, n_moving) if moving[:n_moving].all() else moving  # the scan is in time order
    reverses = (y_all[:, moving, 1] < -REVERSE_TOLERANCE).any(axis=-1)
    zero = np.flatnonzero(np.abs(times_all) < 1e-9)
    if zero.size:  # t = 0 is a scan point: scan intervals are anchor intervals
        first_scan = int(zero[0])
        times, y = times_all[first_scan:], y_all[:, first_scan:]
    else:
        first_scan = None
        after = times_all > 0
        y0 = evaluator.follower_flat(np.zeros(m_idx.size), m_idx, g_idx)
        times = np.concatenate([[0.0], times_all[after]])
        y = np.concatenate([y0[:, None, :], y_all[:, after]], axis=1)
    n = times.size
    pc, vc, _ = cutin_bank.state(np.broadcast_to(times[:, None], (n, cutin_bank.starts.shape[0])))
    gap = spacing[:, None] + pc.T[g_idx] - y[..., 0] - length
    rel_speed = vc.T[g_idx] - y[..., 1]
    rows = np.arange(m_idx.size)

    def local(q: np.ndarray) -> _IntervalState:
        j = None if first_scan is None else q + first_scan
        return _IntervalState(evaluator, times[q], j, m_idx, g_idx)

    def gap_functions(state: _IntervalState):
        def gap_and_slope(delta, idx):
            yy = state(delta, idx)
            p, v, _ = cutin_bank.state_of(state.t0[idx] + delta, g_idx[idx])
            return spacing[idx] + p - yy[:, 0] - length, v - yy[:, 1]

        def slope_and_curvature(delta, idx):
            yy = state(delta, idx)
            _, v, a = cutin_bank.state_of(state.t0[idx] + delta, g_idx[idx])
            return v - yy[:, 1], a - yy[:, 2]

        return gap_and_slope, slope_and_curvature

    # Minimum: the zero of the closing speed in the scan interval next to the sampled minimum.
    k = np.argmin(gap, axis=-1)
    before = (k > 0) & (rel_speed[rows, k] > 0) & (rel_speed[rows, np.maximum(k - 1, 0)] < 0)
    after_k = (k < n - 1) & (rel_speed[rows, k] < 0) & (rel_speed[rows, np.minimum(k + 1, n - 1)] > 0)
    interior = before | after_k
    q = np.where(before, k - 1, k).clip(0, n - 2)
    state = local(q)
    gap_and_slope, slope_and_curvature = gap_functions(state)
    width = np.where(interior, times[q + 1] - times[q], 0.0)
    ends = {}
    if scan_ends:
        ends = {"f_lo": rel_speed[rows, q], "f_hi": rel_speed[rows, np.minimum(q + 1, n - 1)]}
    delta = bracketed_newton(slope_and_curvature, np.zeros(k.size), width, **ends)
    t_min = np.where(interior, times[q] + delta, times[k])
    g_min = gap[rows, k].copy()
    if interior.any():
        sel = np.flatnonzero(interior)
        g_ref, _ = gap_and_slope(delta[sel], sel)
        better = g_ref < g_min[sel]
        g_min[sel] = np.where(better, g_ref, g_min[sel])
        t_min[sel] = np.where(better, t_min[sel], times[k[sel]])
    if not ttc:  # the minimum gap alone: a sampled gap <= 0 is also a minimum <= 0
        out = (g_min <= 0, np.full(k.size, np.nan), g_min, t_min, reverses)
        return tuple(a.reshape(shape) for a in out)
    # Collision: the first zero of the gap.
    below = gap <= 0
    crossed = below.any(axis=-1)
    first = np.argmax(below, axis=-1)
    collision = crossed | (g_min <= 0)
    at_start = crossed & (first == 0)
    # bracket: the scan interval of the first sampled crossing, or (a dip between
    # samples) from the minimum's interval start to the minimum
    q_c = np.where(crossed, np.maximum(first - 1, 0), q)
    hi = np.where(crossed, times[q_c + 1] - times[q_c], t_min - times[q_c])
    hi = np.where(collision & ~at_start, hi, 0.0)
    state_c = local(q_c)
    gap_c, _ = gap_functions(state_c)
    delta_c = bracketed_newton(gap_c, np.zeros(k.size), hi)
    ttc = np.where(collision, np.where(at_start, 0.0, times[q_c] + delta_c), np.nan)
    return tuple(a.reshape(shape) for a in (collision, ttc, g_min, t_min, reverses))


def _event_case(params: ParameterCatalogue, group: CaseGroup, g: int) -> tuple:
    """Case ``g`` of ``group`` for one parameter set: ``(params, v_f, leader, cutin)`` with absolute positions."""
    v0 = group.follower_speed[g]
    c = params
    s_l = group.leader_spacing_deviation[g] + v0 * c.time_gap[0] + c.standstill[0]
    leader = replace(group.leader[g], positions=group.leader[g].positions + s_l)
    s_c = group.cutin_spacing_deviation[g] + v0 * c.time_gap[0] + c.standstill[0]
    cutin = replace(group.cutin[g], positions=group.cutin[g].positions + s_c)
    return params, v0, leader, cutin


def _timing(group: CaseGroup) -> dict:
    """The event solvers' timing and response keywords of ``group``."""
    return {
        "t_start": group.t_start,
        "t_end": group.t_end,
        "delay": group.delay,
        "switch_time": group.switch_time,
        "mode": group.mode,
        "max_braking": group.max_braking,
    }


def _solve_event_case(
    params: ParameterCatalogue,
    base: Scenario,
    group: CaseGroup,
    g: int,
    bounds: tuple[float, float] | None = None,
) -> ChainSolution:
    """Case ``g`` of ``group`` for one parameter set by an event solver.

    :func:`analysis.engine.chain.solve_chain`, or with ``bounds`` (``(low, high)``,
    m/s²) :func:`analysis.engine.bounded.solve_bounded` under those demand bounds.
    """
    case = _event_case(params, group, g)
    if bounds is None:
        return solve_chain(*case, **_timing(group))
    return solve_bounded(*case, **_timing(group), demand_bounds=bounds)


def _solve_event_cases(
    catalogue: ParameterCatalogue, cases: list[tuple[CaseGroup, int, int]]
) -> list[ChainSolution]:
    """Cases ``(group, m, g)`` (groups of one scenario: the same timing) by the event solver, together.

    :func:`analysis.engine.chain.solve_chains` on parameter set ``m`` and case ``g`` of ``group`` each.
    """
    sets = {m: catalogue.subset(np.array([m])) for m in sorted({m for _, m, _ in cases})}
    inputs = [_event_case(sets[m], group, g) for group, m, g in cases]
    return solve_chains(inputs, **_timing(cases[0][0]))


# --------------------------------------------------------------------------- public API


@single_blas_thread
def evaluate_catalogue(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions | None = None,
    *,
    kernel: KernelTable | None = None,
    demand_bounds: tuple[float, float] = UNBOUNDED,
) -> CatalogueOutcomes:
    """Outcomes of ``base`` for every parameter set × initial condition.

    Parameters
    ----------
    base : Scenario
        Time grid, manoeuvres, sensing, response and vehicle; its controller and
        initial state are replaced by ``catalogue`` and ``conditions``.
    catalogue : ParameterCatalogue
        M parameter sets.
    conditions : InitialConditions, optional
        G initial conditions; the scenario's own when omitted.
    kernel : KernelTable, optional
        A table built by :func:`analysis.engine.kernel.build_kernel` for this catalogue
        and delay (reuse it across calls that share them).
    demand_bounds : (float, float)
        ``(low, high)`` (m/s²), ``low < 0 < high``: the demand is clipped to
        them (module notes); unbounded by default. ``used_events`` is then
        also true where a bound was reached.

    Returns
    -------
    CatalogueOutcomes
        Arrays of shape ``(M, G)``.

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> s = load_scenario("aggressive")
    >>> sets = ParameterCatalogue.from_params(s.controller)
    >>> free = evaluate_catalogue(s, sets)
    >>> iso = evaluate_catalogue(s, sets, demand_bounds=(-3.5, 2.0))
    >>> bool(iso.used_events[0, 0]), bool(iso.min_gap[0, 0] < free.min_gap[0, 0])  # braking capped: closer
    (True, True)
    """
    conditions = InitialConditions.of(base) if conditions is None else conditions
    if tuple(demand_bounds) != UNBOUNDED:
        return _evaluate_bounded(base, catalogue, conditions, kernel, require_demand_bounds(demand_bounds))
    horizon = base.time.end - base.time.start
    if kernel is None and len(catalogue) > SETS_PER_CHUNK:
        parts = [
            evaluate_catalogue(base, catalogue.subset(slice(i, i + SETS_PER_CHUNK)), conditions)
            for i in range(0, len(catalogue), SETS_PER_CHUNK)
        ]
        return _concatenate(parts)
    if kernel is None:
        kernel = build_kernel(catalogue, base.sensing.delay, horizon)
    n_sets, n_cases = len(catalogue), len(conditions)
    collision = np.zeros((n_sets, n_cases), dtype=bool)
    ttc = np.full((n_sets, n_cases), np.nan)
    min_gap = np.zeros((n_sets, n_cases))
    t_min_gap = np.zeros((n_sets, n_cases))
    used_events = np.zeros((n_sets, n_cases), dtype=bool)
    event_cases, event_columns, event_spacing = [], [], []
    for idx, group in _group_cases(base, conditions):
        solution = solve_group(catalogue, kernel, group)
        bank = TrackBank.from_tracks(group.cutin)
        spacing = (
            group.cutin_spacing_deviation[None]
            + group.follower_speed[None] * catalogue.time_gap[:, None]
            + catalogue.standstill[:, None]
        )
        c, t, m, tm, events = _gap_measures(solution, bank, spacing, group.length)
        collision[:, idx], ttc[:, idx], min_gap[:, idx], t_min_gap[:, idx] = c, t, m, tm
        used_events[:, idx] = events
        for a, b in zip(*np.nonzero(events)):
            event_cases.append((group, a, b))
            event_columns.append(idx[b])
            event_spacing.append(spacing[a, b])
    for start in range(0, len(event_cases), EVENT_CASES_PER_CHUNK):  # the groups' event cases together
        chunk = slice(start, start + EVENT_CASES_PER_CHUNK)
        out = _event_measures(catalogue, event_cases[chunk], np.array(event_spacing[chunk]))
        rows, columns = np.array([a for _, a, _ in event_cases[chunk]]), np.array(event_columns[chunk])
        for array, values in zip((collision, ttc, min_gap, t_min_gap), out):
            array[rows, columns] = values
    return CatalogueOutcomes(collision, ttc, min_gap, t_min_gap, used_events)


def _event_measures(
    catalogue: ParameterCatalogue, cases: list[tuple[CaseGroup, int, int]], spacing: np.ndarray
):
    """Collision, TTC, minimum gap and its time of event cases ``(group, m, g)``, each ``(len(cases),)``.

    Solved together by :func:`_solve_event_cases` and measured together;
    ``spacing`` is each case's initial front-to-front spacing to the cut-in vehicle (m).
    """
    chains = _solve_event_cases(catalogue, cases)
    bank = TrackBank.from_tracks([group.cutin[g] for group, _, g in cases])
    out = _gap_measures(_ChainEvaluator(*chains), bank, spacing[None], cases[0][0].length)
    return tuple(values[0] for values in out[:4])


def _bounded_base(base: Scenario, bounds: tuple[float, float]) -> Scenario:
    """``base`` with its braking bound clipped to the demand bounds (a constant demand, clipped)."""
    lo, hi = bounds
    u_b = min(max(base.response.max_braking, lo), hi)
    if u_b == base.response.max_braking:
        return base
    return replace(base, response=replace(base.response, max_braking=u_b))


def _sampled_demand(
    catalogue: ParameterCatalogue, group: CaseGroup, solution, times: np.ndarray
) -> np.ndarray:
    """The unbounded linear demand ``K·x(t - θ)`` of every element at ``times``: ``(M, G, n)``.

    Under ``max-braking`` only the times before the switch are asked for.
    """
    r = times - group.delay
    moving = r >= group.t_start
    y = np.empty((len(catalogue), group.size, times.size, 3))
    if moving.any():
        y[:, :, moving] = solution.follower_shared(r[moving])
    if (~moving).any():  # the constant-speed history
        v0 = group.follower_speed[None, :, None]
        y[:, :, ~moving, 0] = v0 * (r[~moving] - group.t_start)
        y[:, :, ~moving, 1] = v0
        y[:, :, ~moving, 2] = 0.0
    k_f, w_row = feedback_rows(catalogue)
    u = np.einsum("mgnk,mk->mgn", y, k_f)
    on_cutin = times >= group.switch_time - 1e-11
    for g in range(group.size):
        v_f0 = group.follower_speed[g]
        for tracks, deviation, sel in (
            (group.leader, group.leader_spacing_deviation, ~on_cutin),
            (group.cutin, group.cutin_spacing_deviation, on_cutin),
        ):
            if not sel.any():
                continue
            p, v, _ = tracks[g].state(r[sel])
            spacing0 = deviation[g] + v_f0 * catalogue.time_gap + catalogue.standstill  # (M,)
            p_abs = spacing0[:, None] + p[None, :]
            u[:, g, sel] += w_row[:, 0:1] * p_abs + w_row[:, 1:2] * v[None, :] + w_row[:, 3:4]
    return u


def _bound_reached(catalogue, group, solution, used_events, bounds) -> np.ndarray:
    """Elements ``(M, G)`` whose unbounded solution does not hold under the bounds."""
    lo, hi = bounds
    last = group.t_end
    if group.mode == "max-braking":
        last = min(group.t_end, max(group.switch_time, group.t_start))
    times = _scan_times(group.t_start, last) if last > group.t_start else np.array([group.t_start])
    if group.mode == "max-braking":
        times = times[times < group.switch_time - 1e-11]
    if group.t_start < group.switch_time < last and group.mode != "max-braking":
        times = np.union1d(times, [group.switch_time])
    need = used_events.copy()
    if times.size:
        u = _sampled_demand(catalogue, group, solution, times)
        need |= (u.max(axis=-1) >= hi - BOUND_MARGIN) | (u.min(axis=-1) <= lo + BOUND_MARGIN)
    return need


def _evaluate_bounded(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions,
    kernel: KernelTable | None,
    bounds: tuple[float, float],
) -> CatalogueOutcomes:
    """:func:`evaluate_catalogue` under demand bounds (see the module notes)."""
    base = _bounded_base(base, bounds)
    if kernel is None and len(catalogue) > SETS_PER_CHUNK:
        parts = [
            _evaluate_bounded(base, catalogue.subset(slice(i, i + SETS_PER_CHUNK)), conditions, None, bounds)
            for i in range(0, len(catalogue), SETS_PER_CHUNK)
        ]
        return _concatenate(parts)
    if kernel is None:
        kernel = build_kernel(catalogue, base.sensing.delay, base.time.end - base.time.start)
    free = evaluate_catalogue(base, catalogue, conditions, kernel=kernel)
    out = {f: getattr(free, f).copy() for f in CatalogueOutcomes.__dataclass_fields__}
    for idx, group in _group_cases(base, conditions):
        solution = solve_group(catalogue, kernel, group)
        need = _bound_reached(catalogue, group, solution, free.used_events[:, idx], bounds)
        spacing = (
            group.cutin_spacing_deviation[None]
            + group.follower_speed[None] * catalogue.time_gap[:, None]
            + catalogue.standstill[:, None]
        )
        for mi, gi in zip(*np.nonzero(need)):
            chain = _solve_event_case(catalogue.subset(np.array([mi])), base, group, gi, bounds)
            sub_bank = TrackBank.from_tracks([group.cutin[gi]])
            measures = _gap_measures(
                _ChainEvaluator(chain), sub_bank, spacing[mi : mi + 1, gi : gi + 1], group.length
            )
            col = idx[gi]
            for name, value in zip(("collision", "ttc", "min_gap", "t_min_gap"), measures[:4]):
                out[name][mi, col] = value[0, 0]
            out["used_events"][mi, col] = True
    return CatalogueOutcomes(**out)


@single_blas_thread
def evaluate_configurations(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions | None,
    sensings: Sequence,
) -> list[CatalogueOutcomes]:
    """:func:`evaluate_catalogue` for several sensing configurations, one kernel per distinct delay.

    Parameters
    ----------
    sensings : sequence of SensingParams
        The (θ, φ, p) configurations; configurations with the same θ share the
        tabulated fundamental solution.
    """
    horizon = base.time.end - base.time.start
    chunks: list[list[CatalogueOutcomes]] = []
    for i in range(0, len(catalogue), SETS_PER_CHUNK):
        chunk = catalogue.subset(slice(i, i + SETS_PER_CHUNK))
        kernels: dict[float, KernelTable] = {}
        results = []
        for sensing in sensings:
            if sensing.delay not in kernels:
                kernels[sensing.delay] = build_kernel(chunk, sensing.delay, horizon)
            results.append(
                evaluate_catalogue(
                    replace(base, sensing=sensing), chunk, conditions, kernel=kernels[sensing.delay]
                )
            )
        chunks.append(results)
    return [_concatenate([c[k] for c in chunks]) for k in range(len(sensings))]


def _concatenate(parts: list[CatalogueOutcomes]) -> CatalogueOutcomes:
    """Stack outcomes of consecutive chunks of parameter sets."""
    if len(parts) == 1:
        return parts[0]
    return CatalogueOutcomes(
        *(
            np.concatenate([getattr(p, f) for p in parts], axis=0)
            for f in CatalogueOutcomes.__dataclass_fields__
        )
    )


def _require_resolved_prediction(scenario: Scenario) -> None:
    if scenario.sensing.prediction_accuracy < 1.0:
        raise ParameterError(
            f"sensing.prediction_accuracy is {scenario.sensing.prediction_accuracy:g}: one run either "
            "anticipates its cut-in or not; draw it first with Scenario.resolve_prediction(seed) (the "
            "draw of `cutin-acc run --seed`), or use analysis.measures.stochastic, which mixes both outcomes exactly"
        )


def evaluate(scenario: Scenario, *, demand_bounds: tuple[float, float] = UNBOUNDED) -> CutInOutcome:
    """The exact outcome of one scenario (prediction accuracy 1: see :meth:`Scenario.resolve_prediction`).

    ``demand_bounds``: ``(low, high)`` (m/s²) clip the demand (see :func:`evaluate_catalogue`).
    """
    _require_resolved_prediction(scenario)
    sets = ParameterCatalogue.from_params(scenario.controller)
    return evaluate_catalogue(scenario, sets, demand_bounds=demand_bounds).outcome(0, 0)


@single_blas_thread
def evaluate_many(scenarios: Sequence[Scenario]) -> list[CutInOutcome]:
    """Outcomes of many scenarios, grouped by shared settings and vectorized.

    Scenarios that share time grid, sensing, response, vehicle and manoeuvre
    profiles are solved together: one kernel table for their distinct
    parameter sets, then either one call over the product of distinct sets and
    distinct initial conditions (when the pairs fill most of it) or one call
    per distinct initial condition over the sets that use it.
    """
    results: list[CutInOutcome | None] = [None] * len(scenarios)
    by_settings: dict[tuple, list[int]] = defaultdict(list)
    for i, s in enumerate(scenarios):
        by_settings[_settings_key(s)].append(i)
    for indices in by_settings.values():
        base = scenarios[indices[0]]
        controllers = list(dict.fromkeys(scenarios[i].controller for i in indices))
        ctrl_pos = {c: k for k, c in enumerate(controllers)}
        conds = list(dict.fromkeys(_condition_key(scenarios[i]) for i in indices))
        cond_pos = {c: k for k, c in enumerate(conds)}
        catalogue = ParameterCatalogue.from_params(controllers)
        pairs = [
            (ctrl_pos[scenarios[i].controller], cond_pos[_condition_key(scenarios[i])], i) for i in indices
        ]
        if len(controllers) * len(conds) <= 2 * len(pairs):
            out = evaluate_catalogue(base, catalogue, _conditions_of(conds))
            for m, g, i in pairs:
                results[i] = out.outcome(m, g)
        elif len(controllers) <= len(conds):
            # one call per parameter set over its initial conditions
            by_set: dict[int, list[tuple[int, int]]] = defaultdict(list)
            for m, g, i in pairs:
                by_set[m].append((g, i))
            for m, members in by_set.items():
                out = evaluate_catalogue(
                    base, catalogue.subset(np.array([m])), _conditions_of([conds[g] for g, _ in members])
                )
                for col, (_, i) in enumerate(members):
                    results[i] = out.outcome(0, col)
        else:
            # one call per initial condition over the parameter sets that use it
            by_condition: dict[int, list[tuple[int, int]]] = defaultdict(list)
            for m, g, i in pairs:
                by_condition[g].append((m, i))
            for g, members in by_condition.items():
                sets = np.array([m for m, _ in members])
                out = evaluate_catalogue(base, catalogue.subset(sets), _conditions_of([conds[g]]))
                for row, (_, i) in enumerate(members):
                    results[i] = out.outcome(row, 0)
    return results  # type: ignore[return-value]


def _condition_key(s: Scenario) -> tuple[float, ...]:
    return (
        s.follower_speed,
        s.leader.spacing_deviation,
        s.leader.speed_difference,
        s.cutin.spacing_deviation,
        s.cutin.speed_difference,
    )


def _conditions_of(keys: list[tuple[float, ...]]) -> InitialConditions:
    return InitialConditions(*(np.array(column) for column in zip(*keys)))


@single_blas_thread
def follower_trajectories(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions,
    times: np.ndarray,
) -> np.ndarray:
    """Exact follower states ``[p_f, v_f, a_f]`` for every set × condition on shared ``times``.

    Returns
    -------
    numpy.ndarray
        Shape ``(M, G, n, 3)``; positions with the follower's front at 0 at the start.
    """
    times = np.asarray(times, dtype=float)
    horizon = base.time.end - base.time.start
    out = np.empty((len(catalogue), len(conditions), times.size, 3))
    for start in range(0, len(catalogue), SETS_PER_CHUNK):
        chunk = catalogue.subset(slice(start, start + SETS_PER_CHUNK))
        rows = slice(start, start + len(chunk))
        kernel = build_kernel(chunk, base.sensing.delay, horizon)
        outcomes = evaluate_catalogue(base, chunk, conditions, kernel=kernel)
        for idx, group in _group_cases(base, conditions):
            solution = solve_group(chunk, kernel, group)
            block = solution.follower_shared(times)
            cases = [(group, mi, gi) for mi, gi in zip(*np.nonzero(outcomes.used_events[:, idx]))]
            if cases:
                for (_, mi, gi), chain in zip(cases, _solve_event_cases(chunk, cases)):
                    block[mi, gi] = chain.follower_on(times)
            out[rows, idx] = block
    return out


@single_blas_thread
def solve(
    scenario: Scenario, times: np.ndarray | None = None, *, demand_bounds: tuple[float, float] = UNBOUNDED
) -> AnalyticSolution:
    """Exact trajectories of one scenario on ``times`` (default: its time grid).

    ``demand_bounds``: ``(low, high)`` (m/s²) clip the demand (see :func:`evaluate_catalogue`).

    Raises
    ------
    ParameterError
        A time outside the scenario's horizon ``[time.start, time.end]``, or
        a prediction accuracy below 1 (see :meth:`Scenario.resolve_prediction`).
    """
    _require_resolved_prediction(scenario)
    times = scenario.time.times() if times is None else np.asarray(times, dtype=float)
    start, end = scenario.time.start, scenario.time.end
    outside = ~((times >= start - _HORIZON_SLACK_S) & (times <= end + _HORIZON_SLACK_S))
    if np.any(outside):
        raise ParameterError(
            f"times must lie in the scenario's horizon [{start!r}, {end!r}] s, got {times[outside][0]!r}; "
            "set time.start / time.end to cover them"
        )
    catalogue = ParameterCatalogue.from_params(scenario.controller)
    conditions = InitialConditions.of(scenario)
    bounded = tuple(demand_bounds) != UNBOUNDED
    if bounded:
        demand_bounds = require_demand_bounds(demand_bounds)
        scenario = _bounded_base(scenario, demand_bounds)
    kernel = build_kernel(catalogue, scenario.sensing.delay, scenario.time.end - scenario.time.start)
    ((_, group),) = _group_cases(scenario, conditions)
    solution = solve_group(catalogue, kernel, group)
    outcomes = evaluate_catalogue(scenario, catalogue, conditions, kernel=kernel, demand_bounds=demand_bounds)
    evaluator = solution
    if outcomes.used_events[0, 0]:
        chain = _solve_event_case(catalogue, scenario, group, 0, demand_bounds if bounded else None)
        evaluator = _ChainEvaluator(chain)
    y = evaluator.follower_shared(times)[0, 0]
    s_l = scenario.initial_spacing("leader")
    s_c = scenario.initial_spacing("cutin")
    pl, vl, _ = group.leader[0].state(times)
    pc, vc, _ = group.cutin[0].state(times)
    outcome = outcomes.outcome(0, 0)
    return AnalyticSolution(
        t=times,
        follower_position=y[:, 0],
        follower_speed=y[:, 1],
        follower_accel=y[:, 2],
        leader_position=s_l + pl,
        leader_speed=vl,
        cutin_position=s_c + pc,
        cutin_speed=vc,
        gap=s_c + pc - y[:, 0] - scenario.vehicle.length,
        outcome=outcome,
    )
