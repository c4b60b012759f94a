"""The exact analytic engine: trajectories, minimum gap and TTC of cut-ins.

Public entry points:

* :func:`solve` -- one scenario's trajectories on a time grid;
* :func:`evaluate` -- one scenario's :class:`~analysis.outcome.CutInOutcome`;
* :func:`evaluate_many` -- many scenarios at once (grouped and vectorized);
* :func:`evaluate_catalogue` -- one scenario over M parameter sets and G
  initial conditions, as arrays.

The solution is exact on every linear piece: the vectorized superposition of
:mod:`analysis.superposition` for the common case, and the event-handling
method of steps of :mod:`analysis.chain` where the follower comes to a
standstill under the linear response (or before the switch under
``max-braking``). No fixed-step time stepping is involved; the minimum gap and
the TTC are located by root finding to :data:`analysis.roots.ROOT_XTOL`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from analysis.blas import single_blas_thread
from analysis.chain import ChainSolution, solve_chain
from analysis.kernel import KernelTable, build_kernel
from analysis.outcome import CutInOutcome
from analysis.roots import bracketed_newton
from analysis.superposition import CaseGroup, forcing_breakpoints, solve_group
from analysis.tracks import Track, TrackBank, build_track
from sumo_scenarios.scenario import Scenario

__all__ = [
    "AnalyticSolution",
    "InitialConditions",
    "CatalogueOutcomes",
    "solve",
    "evaluate",
    "evaluate_many",
    "evaluate_catalogue",
    "SCAN_STEP",
]

#: Scan step (s) bracketing minima, crossings and stops before root finding.
SCAN_STEP = 0.01
#: A follower speed below this (m/s) means the linear model would reverse.
REVERSE_TOLERANCE = 1e-9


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
    """A :class:`ChainSolution` behind the evaluation interface of a group (M = G = 1)."""

    def __init__(self, solution: ChainSolution):
        self.solution = solution
        self.superposition_end = solution.t_end

    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        times = _scan_times(self.solution.t_start, self.solution.t_end)
        return times, self.solution.follower_on(times)[None, None]

    def follower_shared(self, times: np.ndarray) -> np.ndarray:
        return self.solution.follower_on(times)[None, None]

    def follower_flat(self, times: np.ndarray, m: np.ndarray, g: np.ndarray) -> np.ndarray:
        return self.solution.follower_on(times)


def _gap_measures(evaluator, cutin_bank: TrackBank, cutin_spacing: np.ndarray, length: float):
    """Min gap, its time, collision and TTC over ``0 < t <= t_end``; arrays ``(M, G)``.

    Also returns whether the follower would reverse where the superposition
    applies (such elements are re-solved with events). ``cutin_spacing`` is
    the cut-in vehicle's initial front-to-front spacing, ``(M, G)``.
    """
    shape = cutin_spacing.shape
    m_idx, g_idx = (a.ravel() for a in np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij"))
    spacing = cutin_spacing.ravel()
    times_all, y_all = evaluator.scan()
    y_all = y_all.reshape((-1,) + y_all.shape[2:])  # (K, n, 3)
    moving = times_all <= evaluator.superposition_end + 1e-12
    reverses = (y_all[:, moving, 1] < -REVERSE_TOLERANCE).any(axis=-1)
    after = times_all > 0
    y0 = evaluator.follower_flat(np.zeros(m_idx.size), m_idx, g_idx)
    times = np.concatenate([[0.0], times_all[after]])
    y = np.concatenate([y0[:, None, :], y_all[:, after]], axis=1)
    pc, vc, _ = cutin_bank.state(np.broadcast_to(times[:, None], (times.size, cutin_bank.starts.shape[0])))
    gap = spacing[:, None] + pc.T[g_idx] - y[..., 0] - length
    rel_speed = vc.T[g_idx] - y[..., 1]

    def gap_and_slope(t, idx):
        yy = evaluator.follower_flat(t, m_idx[idx], g_idx[idx])
        p, v, _ = cutin_bank.state_of(t, g_idx[idx])
        return spacing[idx] + p - yy[:, 0] - length, v - yy[:, 1]

    def slope_and_curvature(t, idx):
        yy = evaluator.follower_flat(t, m_idx[idx], g_idx[idx])
        _, v, a = cutin_bank.state_of(t, g_idx[idx])
        return v - yy[:, 1], a - yy[:, 2]

    # Minimum: the stationary point next to the sampled minimum.
    n = times.size
    k = np.argmin(gap, axis=-1)
    rows = np.arange(k.size)
    k_lo, k_hi = np.clip(k - 1, 0, n - 1), np.clip(k + 1, 0, n - 1)
    interior = (rel_speed[rows, k_lo] < 0) & (rel_speed[rows, k_hi] > 0)
    lo = np.where(interior, times[k_lo], times[k])
    hi = np.where(interior, times[k_hi], times[k])
    t_min = bracketed_newton(slope_and_curvature, lo, hi)
    sampled = gap[rows, k]
    g_min = sampled.copy()
    if interior.any():
        sel = np.flatnonzero(interior)
        g_ref, _ = gap_and_slope(t_min[sel], sel)
        better = g_ref < sampled[sel]
        g_min[sel] = np.where(better, g_ref, sampled[sel])
        t_min[sel] = np.where(better, t_min[sel], times[k[sel]])
    t_min = np.where(interior, t_min, times[k])
    # Collision: the first crossing of zero.
    below = gap <= 0
    crossed = below.any(axis=-1)
    first = np.argmax(below, axis=-1)
    collision = crossed | (g_min <= 0)
    at_start = crossed & (first == 0)
    c_hi = np.where(crossed, times[first], t_min)
    c_lo = np.where(crossed, times[np.maximum(first - 1, 0)], times[np.maximum(k - 1, 0)])
    c_lo = np.where(collision & ~at_start, c_lo, 0.0)
    c_hi = np.where(collision & ~at_start, c_hi, 0.0)
    ttc = bracketed_newton(gap_and_slope, c_lo, c_hi)
    ttc = np.where(collision, np.where(at_start, 0.0, ttc), np.nan)
    return tuple(a.reshape(shape) for a in (collision, ttc, g_min, t_min, reverses))


def _solve_event_case(params: ParameterCatalogue, base: Scenario, group: CaseGroup, g: int) -> ChainSolution:
    v0 = group.follower_speed[g]
    c = params
    s_l = group.leader_spacing_deviation[g] + v0 * c.time_gap[0] + c.standstill[0]
    leader = replace(group.leader[g], positions=group.leader[g].positions + s_l)
    s_c = group.cutin_spacing_deviation[g] + v0 * c.time_gap[0] + c.standstill[0]
    cutin = replace(group.cutin[g], positions=group.cutin[g].positions + s_c)
    return solve_chain(
        params,
        v0,
        leader,
        cutin,
        t_start=group.t_start,
        t_end=group.t_end,
        delay=group.delay,
        switch_time=group.switch_time,
        mode=group.mode,
        max_braking=group.max_braking,
    )


# --------------------------------------------------------------------------- public API


@single_blas_thread
def evaluate_catalogue(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions | None = None,
    *,
    kernel: KernelTable | None = None,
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
        A table built by :func:`analysis.kernel.build_kernel` for this catalogue
        and delay (reuse it across calls that share them).

    Returns
    -------
    CatalogueOutcomes
        Arrays of shape ``(M, G)``.
    """
    conditions = InitialConditions.of(base) if conditions is None else conditions
    horizon = base.time.end - base.time.start
    if kernel is None:
        kernel = build_kernel(catalogue, base.sensing.delay, horizon)
    n_sets, n_cases = len(catalogue), len(conditions)
    collision = np.zeros((n_sets, n_cases), dtype=bool)
    ttc = np.full((n_sets, n_cases), np.nan)
    min_gap = np.zeros((n_sets, n_cases))
    t_min_gap = np.zeros((n_sets, n_cases))
    used_events = np.zeros((n_sets, n_cases), dtype=bool)
    for idx, group in _group_cases(base, conditions):
        solution = solve_group(catalogue, kernel, group)
        bank = TrackBank.from_tracks(group.cutin)
        spacing = (
            group.cutin_spacing_deviation[None]
            + group.follower_speed[None] * catalogue.time_gap[:, None]
            + catalogue.standstill[:, None]
        )
        c, t, m, tm, events = _gap_measures(solution, bank, spacing, group.length)
        for mi, gi in zip(*np.nonzero(events)):
            params = catalogue.subset(np.array([mi]))
            chain = _solve_event_case(params, base, group, gi)
            sub_bank = TrackBank.from_tracks([group.cutin[gi]])
            out = _gap_measures(
                _ChainEvaluator(chain), sub_bank, spacing[mi : mi + 1, gi : gi + 1], group.length
            )
            c[mi, gi], t[mi, gi], m[mi, gi], tm[mi, gi] = (o[0, 0] for o in out[:4])
        collision[:, idx], ttc[:, idx], min_gap[:, idx], t_min_gap[:, idx] = c, t, m, tm
        used_events[:, idx] = events
    return CatalogueOutcomes(collision, ttc, min_gap, t_min_gap, used_events)


def evaluate(scenario: Scenario) -> CutInOutcome:
    """The exact outcome of one scenario."""
    return evaluate_catalogue(scenario, ParameterCatalogue.from_params(scenario.controller)).outcome(0, 0)


@single_blas_thread
def evaluate_many(scenarios: Sequence[Scenario]) -> list[CutInOutcome]:
    """Outcomes of many scenarios, grouped by shared settings and vectorized.

    Scenarios that share time grid, sensing, response, vehicle and manoeuvre
    profiles are solved together: one kernel table for their distinct
    parameter sets, one contraction per set for their initial conditions.
    """
    results: list[CutInOutcome | None] = [None] * len(scenarios)
    by_settings: dict[tuple, list[int]] = defaultdict(list)
    for i, s in enumerate(scenarios):
        by_settings[_settings_key(s)].append(i)
    for indices in by_settings.values():
        base = scenarios[indices[0]]
        controllers = sorted({scenarios[i].controller for i in indices}, key=repr)
        position = {c: k for k, c in enumerate(controllers)}
        catalogue = ParameterCatalogue.from_params(controllers)
        kernel = build_kernel(catalogue, base.sensing.delay, base.time.end - base.time.start)
        by_controller: dict[int, list[int]] = defaultdict(list)
        for i in indices:
            by_controller[position[scenarios[i].controller]].append(i)
        for k, members in by_controller.items():
            sub_kernel = KernelTable(kernel.coef[k : k + 1], kernel.step, kernel.delay, kernel.horizon)
            conditions = InitialConditions(
                *(
                    np.array([getattr(InitialConditions.of(scenarios[i]), f)[0] for i in members])
                    for f in InitialConditions._fields()
                )
            )
            out = evaluate_catalogue(base, catalogue.subset(np.array([k])), conditions, kernel=sub_kernel)
            for g, i in enumerate(members):
                results[i] = out.outcome(0, g)
    return results  # type: ignore[return-value]


@single_blas_thread
def solve(scenario: Scenario, times: np.ndarray | None = None) -> AnalyticSolution:
    """Exact trajectories of one scenario on ``times`` (default: its time grid)."""
    times = scenario.time.times() if times is None else np.asarray(times, dtype=float)
    catalogue = ParameterCatalogue.from_params(scenario.controller)
    conditions = InitialConditions.of(scenario)
    kernel = build_kernel(catalogue, scenario.sensing.delay, scenario.time.end - scenario.time.start)
    ((_, group),) = _group_cases(scenario, conditions)
    solution = solve_group(catalogue, kernel, group)
    outcomes = evaluate_catalogue(scenario, catalogue, conditions, kernel=kernel)
    evaluator = solution
    if outcomes.used_events[0, 0]:
        evaluator = _ChainEvaluator(_solve_event_case(catalogue, scenario, group, 0))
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
