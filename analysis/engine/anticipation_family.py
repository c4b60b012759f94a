"""The exact cut-in outcome of M parameter sets at one delay, each set with its own anticipation.

:func:`analysis.engine.exact.evaluate_catalogue` solves a catalogue for one sensing
configuration: every set switches to the cut-in vehicle at the same time
``t_s = θ - φ``. Root finding on the anticipation needs each set at its own
``φ_m``. By linearity (docs/design.md §2, :mod:`analysis.engine.superposition`) the
follower's solution with the switch at ``t_s`` is

    y(t; t_s) = Y_l(t) + Σ_{β > t_s} Ŷ(t - β)·(c_c(β) - c_l(β)) + Ŷ(t - t_s)·d(t_s),

where ``Y_l`` is the solution that follows the original leader throughout,
``c_l(β)`` and ``c_c(β)`` are the superposition coefficients (jumps of the
forcing ``f``) at the fixed breakpoints ``β`` (start, start + θ, the
manoeuvres' breakpoints + θ) with the leader and with the cut-in vehicle
reported, and ``d(t_s) = f_c(t_s) - f_l(t_s)`` (with its first two
derivatives) is the jump the switch itself adds. ``Y_l`` and the shifted
kernels at the fixed breakpoints are tabulated once per delay; each new set
of switch times costs one kernel evaluation per set. Under ``max-braking`` the
follower obeys ``Y_l`` up to the switch and the closed-form braking law after
it. The minimum gap and the TTC are then located exactly as in
:mod:`analysis.engine.exact` (the same routine); a set whose follower would reverse
under the linear law is re-solved by :func:`analysis.engine.exact.evaluate_catalogue`
(the event-handling solver).

Every value equals :func:`analysis.engine.exact.evaluate_catalogue` at the same
``(θ, φ_m)`` to round-off (tested).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import SensingParams
from analysis.engine import exact as _exact
from analysis.engine import superposition as _sup
from analysis.engine.blas import single_blas_thread
from analysis.engine.exact import InitialConditions
from analysis.engine.kernel import (
    INV_FACTORIAL,
    TAYLOR_ORDER,
    KernelTable,
    build_kernel,
    derivative_windows,
    taylor_sum,
)
from analysis.engine.tracks import TrackBank
from sumo_scenarios.scenario import Scenario

__all__ = ["FamilyOutcomes", "AnticipationFamily"]

#: Times closer than this (s) count as the same breakpoint (as in :mod:`analysis.engine.superposition`).
SNAP = _sup.SNAP


@dataclass(frozen=True)
class FamilyOutcomes:
    """Outcomes of K (set, anticipation) pairs, arrays of shape ``(K,)``.

    Attributes
    ----------
    collision : bool array
    ttc : TTC (s after the cut-in), NaN without collision
    min_gap : minimum gap over ``0 < t <= t_end`` (m)
    t_min_gap : its time (s)
    """

    collision: np.ndarray
    ttc: np.ndarray
    min_gap: np.ndarray
    t_min_gap: np.ndarray


class _Evaluator:
    """The follower of K (set, switch time) pairs behind the interface :func:`analysis.engine.exact._gap_measures` uses."""

    def __init__(self, family: AnticipationFamily, rows: np.ndarray, t_switch: np.ndarray):
        self.family, self.rows, self.t_switch = family, rows, t_switch
        self.superposition_end = family.t_end
        f = family
        if f.mode == "max-braking":
            self.t_eff = np.maximum(t_switch, f.t_start)
            y_sw = f.leader_solution.follower_flat(self.t_eff, rows, np.zeros_like(rows))
            self.y_sw = y_sw
            stop = _sup._braking_stop_time(y_sw[:, None, :], f.catalogue.lag[rows], f.max_braking, 0.0)
            self.stop = stop[:, 0] + self.t_eff
        else:
            # the switch's own jump d(t_s): forcing with the cut-in minus with the leader, right-hand values
            self.d = f.switch_jump(rows, t_switch)  # (K, 6)
            self.after = f.breakpoints[None, :] > t_switch[:, None] + SNAP  # (K, B)
            self.first_after = np.searchsorted(f.breakpoints, t_switch + SNAP, side="right")  # (K,)

    def _linear_flat(self, times: np.ndarray, k: np.ndarray) -> np.ndarray:
        f = self.family
        m = self.rows[k]
        # the fixed breakpoints (leader coefficients, plus the change to the cut-in's after the
        # switch) and the switch itself, in one kernel evaluation
        s = np.concatenate(
            [times[:, None] - f.breakpoints[None, :], (times - self.t_switch[k])[:, None]], axis=1
        )
        coef = f.leader_solution.coefficients[m, 0] + f.delta_coefficients[m] * self.after[k][..., None]
        coef = np.concatenate([coef, self.d[k][:, None, :]], axis=1)  # (K, B + 1, 6)
        # Ŷ(s)·coef as KernelTable.evaluate sums it, with the columns contracted before the series
        a, delta = f.kernel.anchor_of(s)
        sequence = f.kernel.sequence[m[:, None], a] @ coef[..., None]  # (K, B + 1, n+3, 1)
        out = taylor_sum(derivative_windows(sequence)[..., 0, :], delta[..., None])  # (K, B + 1, 3)
        return np.where((s >= 0)[..., None], out, 0.0).sum(axis=1)

    def _braking_flat(self, times: np.ndarray, k: np.ndarray) -> np.ndarray:
        f = self.family
        m = self.rows[k]
        after = times > self.t_eff[k]
        y = np.empty((times.size, 3))
        if (~after).any():
            y[~after] = f.leader_solution.follower_flat(times[~after], m[~after], np.zeros_like(m[~after]))
        if after.any():
            kk = k[after]
            t_stop = self.stop[kk]
            delta = np.minimum(times[after], t_stop) - self.t_eff[kk]
            p0, v0, a0 = self.y_sw[kk].T
            p, v, a = _sup._braking_state(p0, v0, a0, f.catalogue.lag[m[after]], f.max_braking, delta)
            stopped = times[after] >= t_stop
            y[after] = np.stack([p, np.where(stopped, 0.0, v), np.where(stopped, 0.0, a)], axis=-1)
        return y

    def follower_flat(self, times: np.ndarray, k: np.ndarray, g: np.ndarray) -> np.ndarray:
        """``[p_f, v_f, a_f]`` of pairs ``k`` at ``times`` (all ``(K',)``): ``(K', 3)``."""
        times = np.asarray(times, dtype=float)
        if self.family.mode == "max-braking":
            return self._braking_flat(times, k)
        return self._linear_flat(times, k)

    def scan(self) -> tuple[np.ndarray, np.ndarray]:
        """The follower's position and speed on the scan grid: ``(times (n,), y (K, 1, n, 3))``.

        Only ``y[..., :2]`` is filled (the minimum-gap scan reads position and
        speed); the acceleration is NaN.
        """
        f = self.family
        times = f.scan_times
        if f.mode == "max-braking":
            y = f.leader_scan[self.rows]  # (K, n, 3), a copy
            y[..., 2] = np.nan
            after = times[None, :] > self.t_eff[:, None]  # (K, n)
            if after.any():  # the braking law on the whole grid (K, n), kept after the switch
                t_stop = self.stop[:, None]
                delta = np.minimum(times[None, :], t_stop) - self.t_eff[:, None]
                p0, v0, a0 = (self.y_sw[:, i, None] for i in range(3))
                lag = f.catalogue.lag[self.rows][:, None]
                p, v, _ = _sup._braking_state(p0, v0, a0, lag, f.max_braking, delta)
                y[..., 0] = np.where(after, p, y[..., 0])
                y[..., 1] = np.where(after, np.where(times[None, :] >= t_stop, 0.0, v), y[..., 1])
            return times, y[:, None]
        # the fixed breakpoints after the switch are a suffix of them: one gather of the partial sums
        y = f.scan_after_breakpoint[self.rows, self.first_after]
        y[..., 2] = np.nan
        y[..., :2] += f.switch_term_on_scan(self.rows, self.t_switch, self.d)
        return times, y[:, None]


class AnticipationFamily:
    """One cut-in over a catalogue at one delay, evaluated at any anticipation per set.

    Parameters
    ----------
    base : Scenario
        Time grid, manoeuvres, delay θ (``sensing.delay``), response and
        vehicle; its controller is replaced by ``catalogue`` and its
        anticipation by the ones asked for.
    catalogue : ParameterCatalogue
        M parameter sets.
    kernel : KernelTable, optional
        The tabulated fundamental solution of ``catalogue`` at θ (built when omitted).

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> from acc_controller.catalogue import ParameterCatalogue
    >>> s = load_scenario("aggressive")
    >>> family = AnticipationFamily(s, ParameterCatalogue.from_params(s.controller))
    >>> out = family.outcomes(np.array([0.0]))
    >>> bool(out.collision[0]), round(float(out.min_gap[0]), 4)
    (False, 2.2924)
    """

    @single_blas_thread
    def __init__(self, base: Scenario, catalogue: ParameterCatalogue, kernel: KernelTable | None = None):
        self.base = base
        self.catalogue = catalogue
        self.delay = base.sensing.delay
        self.t_start, self.t_end = base.time.start, base.time.end
        self.mode = base.response.mode
        self.max_braking = base.response.max_braking
        self.kernel = (
            build_kernel(catalogue, self.delay, self.t_end - self.t_start) if kernel is None else kernel
        )
        conditions = InitialConditions.of(base)
        ((_, group),) = _exact._group_cases(
            replace(base, sensing=SensingParams(delay=self.delay)), conditions
        )
        # the leader reported throughout, and the cut-in vehicle reported throughout (linear law)
        self.leader_group = replace(group, switch_time=np.inf, mode="linear")
        self.cutin_group = replace(group, switch_time=-np.inf, mode="linear")
        self.leader_solution = _sup.solve_group(catalogue, self.kernel, self.leader_group)
        self.breakpoints = self.leader_solution.breakpoints
        cutin_solution = _sup.solve_group(catalogue, self.kernel, self.cutin_group)
        self.delta_coefficients = (cutin_solution.coefficients - self.leader_solution.coefficients)[:, 0]
        # the scan grid of analysis.engine.superposition.GroupSolution.scan: the anchors from t_start, and t_end
        h = self.kernel.step
        times = self.t_start + h * np.arange(int(np.floor((self.t_end - self.t_start) / h + 1e-9)) + 1)
        self.scan_times = times if times[-1] >= self.t_end - 1e-12 else np.append(times, self.t_end)
        # Ŷ(t - β)·c on it per fixed breakpoint, for the leader's coefficients and the cut-in's change
        both = np.stack([self.leader_solution.coefficients[:, 0], self.delta_coefficients], axis=-1)
        shifted = [self._shifted_on_scan(b, both[:, i]) for i, b in enumerate(self.breakpoints)]
        self.leader_scan = sum(part[..., 0] for part in shifted)  # (M, n, 3): the leader throughout
        self._delta_on_scan = [part[..., 1] for part in shifted]  # B × (M, n, 3)
        self._linear_parts: dict = {}  # shared with with_response's copies
        self.cutin_bank = TrackBank.from_tracks(group.cutin)
        self.spacing = (
            group.cutin_spacing_deviation[0]
            + group.follower_speed[0] * catalogue.time_gap
            + catalogue.standstill
        )
        self.length = group.length
        self.group = group

    def _linear(self) -> tuple[np.ndarray, np.ndarray]:
        """The linear law's tables, built on first use: ``(scan_after_breakpoint, switch_coef)``.

        ``scan_after_breakpoint[m, i]`` is the follower on the scan grid with the
        leader's coefficients at every breakpoint and the cut-in's from breakpoint
        ``i`` on, ``(M, B + 1, n, 3)``; ``switch_coef`` holds the position and speed
        rows of the ``R_2, R_1, R_0`` columns (what the switch's jump weights)
        divided by ``n!``, ``(M, 3, n + 1, 2, A)`` (column, order, row, anchor).
        """
        if not self._linear_parts:
            shifted = self._delta_on_scan
            suffix = np.zeros((len(self.catalogue), len(shifted) + 1) + self.leader_scan.shape[1:])
            suffix[:, -1] = self.leader_scan
            for i in range(len(shifted) - 1, -1, -1):
                suffix[:, i] = suffix[:, i + 1] + shifted[i]
            sequence = self.kernel.sequence  # (M, A, n+3, 6)
            switch_coef = np.empty((len(self.catalogue), 3, TAYLOR_ORDER + 1, 2, sequence.shape[1]))
            for r in range(2):  # row r's n-th derivative is D_{n+r}
                switch_coef[:, :, :, r] = sequence[:, :, r : r + TAYLOR_ORDER + 1, 3:].transpose(0, 3, 2, 1)
            switch_coef *= INV_FACTORIAL[:, None, None]  # the series' 1/n!
            self._linear_parts.update(tables=(suffix, switch_coef))
        return self._linear_parts["tables"]

    @property
    def scan_after_breakpoint(self) -> np.ndarray:
        return self._linear()[0]

    @property
    def switch_coef(self) -> np.ndarray:
        return self._linear()[1]

    def with_response(self, base: Scenario) -> AnticipationFamily:
        """The same family under ``base``'s response (same cut-in, delay and catalogue), sharing every table.

        The tables follow the original leader and the cut-in vehicle under the
        linear law whatever the response, so only the response changes.
        """
        other = copy.copy(self)
        other.base = base
        other.mode = base.response.mode
        other.max_braking = base.response.max_braking
        return other

    @property
    def largest_acting_anticipation(self) -> float:
        """``θ - t_start`` (s): any larger φ switches at the start and gives the same run."""
        return self.delay - self.t_start

    def switch_jump(self, rows: np.ndarray, t_switch: np.ndarray) -> np.ndarray:
        """``[0, 0, 0, Δf'', Δf', Δf]`` of the switch at ``t_switch`` per pair: ``(K, 6)``."""
        t = np.maximum(t_switch, self.t_start)
        qc, ql = (_sup._case_quantities(g, t, +1) for g in (self.cutin_group, self.leader_group))
        d_ds, d_p, d_v, d_a = (qc[k][0] - ql[k][0] for k in ("ds", "p", "v", "a"))
        ks, kv = self.catalogue.ks[rows], self.catalogue.kv[rows]
        # the forcing of analysis.engine.superposition._forcing, cut-in minus leader (the history term cancels)
        jump = np.stack([ks * (d_ds + d_p) + kv * d_v, ks * d_v + kv * d_a, ks * d_a], axis=-1)
        out = np.zeros((rows.size, 6))
        out[:, 3], out[:, 4], out[:, 5] = jump[:, 2], jump[:, 1], jump[:, 0]
        return out

    def _shifted_on_scan(self, beta: float, coefficients: np.ndarray) -> np.ndarray:
        """``Ŷ(t - β)·c`` of every set on the scan grid for one breakpoint ``β`` and ``q`` vectors ``c``.

        ``coefficients`` has shape ``(M, 6, q)``; returns ``(M, n, 3, q)``.
        """
        h = self.kernel.step
        times = self.scan_times
        n_sets, q = coefficients.shape[0], coefficients.shape[-1]
        n_grid = int(np.floor((self.t_end - self.t_start) / h + 1e-9)) + 1
        u = (self.t_start - beta) / h
        base = int(np.floor(u + 1e-7))
        frac = u - base
        frac = 0.0 if abs(frac) < 1e-7 else max(frac, 0.0)
        table = self.kernel.at_offset(frac, coefficients)  # (M, A, 3, q)
        anchors = np.arange(n_grid) + base
        valid = (anchors >= 0) & (anchors < table.shape[1])
        out = np.zeros((n_sets, times.size, 3, q))
        out[:, :n_grid][:, valid] = table[:, anchors[valid]]
        if times.size > n_grid:
            end = self.kernel.evaluate_shared(times[n_grid:] - beta)  # (M, n'', 3, 6)
            out[:, n_grid:] = (end.reshape(n_sets, -1, 6) @ coefficients).reshape(end.shape[:3] + (q,))
        return out

    def switch_term_on_scan(self, rows: np.ndarray, t_switch: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``Ŷ(t - t_s)·d`` (position and speed rows) on the scan grid per pair: ``(K, n, 2)``.

        On the anchor grid ``t_k = t_start + k·h`` every ``t_k - t_s`` has the
        same fractional anchor offset, so each pair's series is summed once per
        anchor and gathered (as in :meth:`analysis.engine.superposition.GroupSolution.scan`).
        """
        h = self.kernel.step
        times = self.scan_times
        n_grid = int(np.floor((self.t_end - self.t_start) / h + 1e-9)) + 1
        u = (self.t_start - t_switch) / h
        base = np.floor(u + 1e-7).astype(int)
        frac = u - base
        frac = np.where(np.abs(frac) < 1e-7, 0.0, np.maximum(frac, 0.0))
        n_terms, n_anchor = self.switch_coef.shape[2], self.switch_coef.shape[4]
        powers = (frac * h)[:, None] ** np.arange(n_terms)[None, :]  # (K, n+1)
        weights = (d[:, 3:, None] * powers[:, None, :]).reshape(rows.size, -1)  # (K, 3·(n+1)): d_c·δ^n
        coef = self.switch_coef.reshape(self.switch_coef.shape[0], 3 * n_terms, n_anchor * 2)
        # the anchors' values Σ_{c,n} switch_coef[c, n, r, a]·d_c·δ^n per pair, between zeros (Ŷ = 0
        # before 0 and past the table): n_grid before, as many after as the latest window needs
        after = max(0, int(base.max(initial=0)) + n_grid - n_anchor)
        table = np.empty((rows.size, 2, n_grid + n_anchor + after))
        table[:, :, :n_grid] = 0.0
        table[:, :, n_grid + n_anchor :] = 0.0
        inner = table[:, :, n_grid : n_grid + n_anchor]
        sets, counts = np.unique(rows, return_counts=True)
        if counts.min() == counts.max():  # every set with as many pairs: one batched product
            order = np.argsort(rows, kind="stable")
            w = weights[order].reshape(sets.size, counts[0], -1)  # (U, c, 3·(n+1))
            product = (w @ (coef if sets.size == coef.shape[0] else coef[sets])).reshape(
                rows.size, 2, n_anchor
            )
            if np.array_equal(order, np.arange(rows.size)):
                inner[...] = product
            else:
                inner[order] = product
        else:
            for m in sets:  # one matrix product per set
                sel = np.flatnonzero(rows == m)
                inner[sel] = (weights[sel] @ coef[m]).reshape(sel.size, 2, n_anchor)
        # pair k reads anchors base_k, ..., base_k + n_grid - 1: one window of the padded table each
        windows = np.lib.stride_tricks.sliding_window_view(table, n_grid, axis=2)  # (K, 2, ·, n_grid)
        out = np.zeros((rows.size, times.size, 2))
        start = n_grid + np.maximum(base, -n_grid)
        out[:, :n_grid] = windows[np.arange(rows.size), :, start].transpose(0, 2, 1)
        if times.size > n_grid:  # the horizon's end, off the anchor grid
            s = times[None, n_grid:] - t_switch[:, None]
            kern = self.kernel.evaluate(s, np.broadcast_to(rows[:, None], s.shape))[..., :2, :]
            out[:, n_grid:] = np.einsum("knrc,kc->knr", kern, d)
        return out

    @single_blas_thread
    def outcomes(self, anticipation: np.ndarray, rows: np.ndarray | None = None) -> FamilyOutcomes:
        """Collision, TTC and minimum gap of sets ``rows`` with anticipations ``anticipation``.

        Parameters
        ----------
        anticipation : numpy.ndarray
            φ (s) per pair, shape ``(K,)``, ``>= 0``; values above
            :attr:`largest_acting_anticipation` act as it.
        rows : numpy.ndarray, optional
            Set index per pair, shape ``(K,)`` (default: every set, ``K = M``).

        Returns
        -------
        FamilyOutcomes
        """
        return self.outcomes_unlimited(anticipation, rows)

    def outcomes_unlimited(
        self, anticipation: np.ndarray, rows: np.ndarray | None = None, *, ttc: bool = True
    ) -> FamilyOutcomes:
        """:meth:`outcomes` without limiting BLAS to one thread (for callers that already do).

        With ``ttc=False`` (the minimum gap alone, for root finding) the TTC is
        not located (NaN), the collision is read off the minimum gap (≤ 0, the
        same verdict) and the minimum's search starts from the closing speeds
        on the scan (values equal to round-off).
        """
        rows = np.arange(len(self.catalogue)) if rows is None else np.asarray(rows, dtype=int)
        anticipation = np.broadcast_to(np.asarray(anticipation, dtype=float), rows.shape)
        if not np.all(anticipation >= 0):
            raise ValueError(f"anticipation must be >= 0, got {anticipation[~(anticipation >= 0)][0]!r}")
        t_switch = np.maximum(self.delay - anticipation, self.t_start)
        evaluator = _Evaluator(self, rows, t_switch)
        c, t, m, tm, reverses = _exact._gap_measures(
            evaluator, self.cutin_bank, self.spacing[rows][:, None], self.length, ttc=ttc, scan_ends=not ttc
        )
        collision, ttc, min_gap, t_min = c[:, 0], t[:, 0], m[:, 0], tm[:, 0]
        for k in np.flatnonzero(reverses[:, 0]):
            # the follower would reverse under the linear law: the event-handling solver
            sensing = SensingParams(delay=self.delay, anticipation=float(anticipation[k]))
            out = _exact.evaluate_catalogue(
                replace(self.base, sensing=sensing), self.catalogue.subset(rows[k : k + 1])
            )
            collision[k], ttc[k] = out.collision[0, 0], out.ttc[0, 0]
            min_gap[k], t_min[k] = out.min_gap[0, 0], out.t_min_gap[0, 0]
        return FamilyOutcomes(collision, ttc, min_gap, t_min)
