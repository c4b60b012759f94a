"""The inverse questions of a cut-in: critical anticipation, critical delay, the safe region.

* :func:`critical_anticipation` -- per parameter set, the least anticipation
  φ* ≥ 0 that makes the cut-in collision-free at the scenario's delay θ, and
  every φ where the minimum gap changes sign;
* :func:`critical_delay` -- per set, the largest delay θ* ≥ 0 up to which the
  cut-in stays collision-free at the scenario's anticipation, and every θ
  where the minimum gap changes sign;
* :func:`anticipation_needed` -- over a catalogue, the least φ that keeps the
  collision probability ≤ ε, against θ, with prediction accuracy p (exact
  mixture);
* :func:`safe_boundary` -- for one set, the boundary (minimum gap = 0) of the
  safe region in the cut-in's (Δs_c, Δv_c) plane;
  :func:`collision_probability_levels` -- over a catalogue, the level curves
  of the collision probability there.

Every value is found by root finding on the exact minimum gap
(:mod:`analysis.engine.exact`, :mod:`analysis.engine.anticipation_family`), not read off a
grid: a scan on a coarse grid brackets each sign change, then a vectorized
Illinois (regula falsi) iteration, safeguarded by bisection, shrinks every
bracket below ``xtol``. A pair of sign changes closer together than the scan
step can be missed (the minimum gap dips below zero and back between two
scan points); the scan steps are parameters.

The anticipation saturates: the controller acts on the cut-in vehicle from
``θ - φ``, and a switch before the run's start acts at the start, so
``φ = θ - t_start`` is the largest anticipation that acts in the run
(:meth:`acc_controller.parameters.SensingParams.effective_anticipation`).
φ* is searched on ``[0, θ - t_start]`` and is NaN when none exists there.

A collision is a minimum gap ≤ 0 over ``0 < t <= t_end``: the sign of the
minimum gap decides, so the roots are where the minimum gap is 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import contourpy
import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.engine.anticipation_family import AnticipationFamily
from analysis.engine.blas import single_blas_thread
from analysis.engine.exact import SETS_PER_CHUNK, InitialConditions, evaluate_catalogue
from analysis.engine.kernel import build_kernel
from sumo_scenarios.scenario import Scenario

__all__ = [
    "XTOL",
    "STUDY_POINTS",
    "Crossings",
    "CriticalAnticipation",
    "CriticalDelay",
    "AnticipationNeeded",
    "SafeBoundary",
    "CollisionLevels",
    "critical_anticipation",
    "critical_delay",
    "anticipation_needed",
    "safe_boundary",
    "collision_probability_levels",
    "study_manoeuvres",
    "bracket_roots",
    "min_gap_at_delays",
]

#: Default width (s, or m for the safe boundary) of the final bracket of every root:
#: ten times below the 1e-4 s the values are reported to.
XTOL = 1e-5
#: Most sets whose φ* are found together by :func:`critical_anticipation` (bounds memory: about
#: 100 MB of tables per chunk and delay); a catalogue is split into equal chunks of at most this
#: many (334 sets: two of 167, measured about 10 % faster than 128 + 128 + 78 or one of 334 in
#: ``benchmarks/envelope.py``, results identical).
ENVELOPE_SETS_PER_CHUNK = 3 * SETS_PER_CHUNK
#: The study's reading of its sweeps: (delay θ (s), anticipation φ (s) it calls necessary).
STUDY_POINTS: tuple[tuple[float, float], ...] = ((0.1, 0.4), (0.2, 0.6))


# --------------------------------------------------------------------------- root finding


def bracket_roots(
    func: Callable[[np.ndarray, np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    f_lo: np.ndarray,
    f_hi: np.ndarray,
    *,
    xtol: float = XTOL,
    max_iter: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """Shrink brackets ``[lo, hi]`` of a sign change of ``f > 0`` below ``xtol``, all at once.

    Parameters
    ----------
    func : callable
        ``func(x, index) -> f``: values at ``x`` for the brackets ``index``
        (integer array into the brackets, shape ``(K',)``); only brackets still
        wider than ``xtol`` are evaluated.
    lo, hi : numpy.ndarray
        Brackets, shape ``(K,)``, with ``(f_lo > 0) != (f_hi > 0)``.
    f_lo, f_hi : numpy.ndarray
        ``func`` at ``lo`` and ``hi``.
    xtol : float
        Largest final bracket width, ``> 0``.

    Returns
    -------
    (lo, hi) : tuple of numpy.ndarray
        The final brackets, ``hi - lo <= xtol``; each end keeps its side of the sign change.

    Notes
    -----
    Illinois iteration (regula falsi halving the retained end's value when the
    same end is kept twice); a step that fails to halve the bracket over two
    iterations is followed by a bisection, so the width falls at least as fast
    as bisection's every third step.

    Examples
    --------
    >>> lo, hi = bracket_roots(lambda x, i: x**2 - 2.0, np.array([1.0]), np.array([2.0]),
    ...                        np.array([-1.0]), np.array([2.0]), xtol=1e-12)
    >>> bool(abs(hi[0] - np.sqrt(2)) < 1e-12)
    True
    """
    if not xtol > 0:
        raise ValueError(f"xtol must be > 0, got {xtol!r}")
    lo, hi = np.array(lo, dtype=float), np.array(hi, dtype=float)
    f_lo, f_hi = np.array(f_lo, dtype=float), np.array(f_hi, dtype=float)
    if np.any((f_lo > 0) == (f_hi > 0)):
        raise ValueError("every bracket must hold a sign change of f > 0")
    width0 = hi - lo
    kept = np.zeros(lo.size, dtype=int)  # +1: lo kept last time, -1: hi kept
    slow = np.zeros(lo.size, dtype=int)
    for _ in range(max_iter):
        active = np.flatnonzero(hi - lo > xtol)
        if active.size == 0:
            break
        a, b, fa, fb = lo[active], hi[active], f_lo[active], f_hi[active]
        # values on the safe side are > 0; map to a strict sign change for regula falsi
        x = b - fb * (b - a) / np.where(fb != fa, fb - fa, 1.0)
        bisect = (slow[active] >= 2) | ~np.isfinite(x) | (x <= a) | (x >= b)
        x = np.where(bisect, 0.5 * (a + b), x)
        # keep x strictly inside, at least xtol/4 from either end
        x = np.clip(x, a + 0.25 * xtol, b - 0.25 * xtol)
        fx = np.asarray(func(x, active), dtype=float)
        same_as_lo = (fx > 0) == (fa > 0)
        old_width = b - a
        lo[active] = np.where(same_as_lo, x, a)
        f_lo[active] = np.where(same_as_lo, fx, fa)
        hi[active] = np.where(same_as_lo, b, x)
        f_hi[active] = np.where(same_as_lo, fb, fx)
        # Illinois: the end kept twice in a row has its value halved
        side = np.where(same_as_lo, -1, 1)
        twice = kept[active] == side
        f_hi[active] = np.where(twice & (side == -1), 0.5 * f_hi[active], f_hi[active])
        f_lo[active] = np.where(twice & (side == 1), 0.5 * f_lo[active], f_lo[active])
        kept[active] = side
        halved = (hi[active] - lo[active]) <= 0.5 * old_width
        slow[active] = np.where(halved | bisect, 0, slow[active] + 1)
    if np.any(hi - lo > xtol):
        raise RuntimeError(f"brackets did not shrink below {xtol:g} (start widths up to {width0.max():g})")
    return lo, hi


@dataclass(frozen=True)
class Crossings:
    """Sign changes of the minimum gap along a swept variable, for K brackets.

    Attributes
    ----------
    owner : numpy.ndarray
        Index of the set (or ray) each crossing belongs to, ``(K,)``, sorted, then by ``at``.
    at : numpy.ndarray
        The first value of the swept variable on the new side (to ``xtol``), ``(K,)``.
    before : numpy.ndarray
        The last value on the old side, ``(K,)``; ``at - before <= xtol``.
    becomes_safe : numpy.ndarray
        Bool ``(K,)``: the minimum gap turns positive (True) or non-positive (False) at ``at``.
    """

    owner: np.ndarray
    at: np.ndarray
    before: np.ndarray
    becomes_safe: np.ndarray

    def of(self, i: int) -> list[tuple[float, bool]]:
        """``(at, becomes_safe)`` of owner ``i``, in increasing order."""
        sel = self.owner == i
        return [(float(a), bool(s)) for a, s in zip(self.at[sel], self.becomes_safe[sel])]


def _scan_grid(stop: float, step: float) -> np.ndarray:
    """``0, step, ..., stop`` with ``stop`` included (the last step may be shorter)."""
    n = int(np.ceil(stop / step - 1e-9))
    return np.unique(np.append(np.minimum(step * np.arange(n + 1), stop), stop))


def _crossings(grid: np.ndarray, values: np.ndarray, func: Callable, xtol: float) -> Crossings:
    """All sign changes of ``values > 0`` (``(N, n)`` on ``grid``), refined by :func:`bracket_roots`.

    ``func(x, owner) -> values`` evaluates owner ``owner[k]`` at ``x[k]``.
    """
    safe = values > 0
    owner, k = np.nonzero(safe[:, 1:] != safe[:, :-1])
    if owner.size == 0:
        empty = np.zeros(0)
        return Crossings(owner.astype(int), empty, empty, np.zeros(0, dtype=bool))
    lo, hi = bracket_roots(
        lambda x, idx: func(x, owner[idx]),
        grid[k],
        grid[k + 1],
        values[owner, k],
        values[owner, k + 1],
        xtol=xtol,
    )
    return Crossings(owner, hi, lo, ~safe[owner, k])


def _first_safe(crossings: Crossings, safe_at_zero: np.ndarray) -> np.ndarray:
    """Per owner: 0 if safe at 0, else the first ``at`` where it becomes safe, else NaN."""
    out = np.where(safe_at_zero, 0.0, np.nan)
    for i in np.flatnonzero(~safe_at_zero):
        ups = crossings.at[(crossings.owner == i) & crossings.becomes_safe]
        if ups.size:
            out[i] = ups.min()
    return out


def _first_unsafe(crossings: Crossings, safe_at_zero: np.ndarray) -> np.ndarray:
    """Per owner: NaN if unsafe at 0, else the last safe value before the first loss, else NaN."""
    out = np.full(safe_at_zero.shape, np.nan)
    for i in np.flatnonzero(safe_at_zero):
        downs = crossings.before[(crossings.owner == i) & ~crossings.becomes_safe]
        if downs.size:
            out[i] = downs.min()
    return out


def _one_set(base: Scenario, catalogue: ParameterCatalogue | None) -> ParameterCatalogue:
    return ParameterCatalogue.from_params(base.controller) if catalogue is None else catalogue


# --------------------------------------------------------------------------- anticipation


@dataclass(frozen=True)
class CriticalAnticipation:
    """The critical anticipation of M sets at one delay.

    Attributes
    ----------
    delay : float
        θ (s).
    largest_acting : float
        ``θ - t_start`` (s), the largest anticipation that acts in the run (the search range's end).
    value : numpy.ndarray
        φ* (s) per set, ``(M,)``: 0 if collision-free without anticipation,
        NaN if no φ up to :attr:`largest_acting` is collision-free; else the
        least collision-free φ, to ``xtol`` (the value itself is collision-free).
    min_gap_at_zero : numpy.ndarray
        Minimum gap (m) at φ = 0, ``(M,)``.
    crossings : Crossings
        Every sign change of the minimum gap in φ, owner = set index.
    scan : numpy.ndarray
        The scan grid of φ (s), ``(n,)``.
    scan_min_gap : numpy.ndarray
        Minimum gap (m) on it, ``(M, n)``.
    """

    delay: float
    largest_acting: float
    value: np.ndarray
    min_gap_at_zero: np.ndarray
    crossings: Crossings
    scan: np.ndarray
    scan_min_gap: np.ndarray

    def unsafe_at(self, anticipation: float) -> np.ndarray:
        """Bool ``(M,)``: the set collides at ``anticipation`` (from the crossings, to ``xtol``)."""
        unsafe = ~(self.min_gap_at_zero > 0)
        flips = np.bincount(self.crossings.owner[self.crossings.at <= anticipation], minlength=unsafe.size)
        return unsafe ^ (flips % 2 == 1)


@single_blas_thread
def critical_anticipation(
    base: Scenario,
    catalogue: ParameterCatalogue | None = None,
    *,
    scan_step: float = 0.1,
    xtol: float = XTOL,
    chunk_size: int = ENVELOPE_SETS_PER_CHUNK,
    kernel_cache: dict | None = None,
) -> CriticalAnticipation:
    """Least anticipation φ* ≥ 0 that makes the cut-in collision-free, per set, at ``base``'s delay.

    Parameters
    ----------
    base : Scenario
        The cut-in, its delay θ and response; its anticipation is swept.
    catalogue : ParameterCatalogue, optional
        M parameter sets (default: the scenario's controller, M = 1).
    scan_step : float
        Step (s) of the scan that brackets the sign changes, ``> 0``.
    xtol : float
        Width (s) of every final bracket, ``> 0``.
    chunk_size : int
        Most sets solved together, in equal chunks (bounds memory: :data:`ENVELOPE_SETS_PER_CHUNK`).
    kernel_cache : dict, optional
        A dict owned by the caller, filled with the tabulated fundamental
        solutions (:func:`analysis.engine.kernel.build_kernel`) per chunk and delay, and
        with the per-set evaluator's tables (:class:`analysis.engine.anticipation_family.AnticipationFamily`,
        which do not depend on the response), reused by later calls with the
        same catalogue, chunk size and horizon (e.g. the other response). It
        holds about 30 MB per 64 sets and delay: a caller sweeping delays can
        start a new one per delay.

    Returns
    -------
    CriticalAnticipation

    Examples
    --------
    >>> from dataclasses import replace
    >>> from acc_controller.parameters import SensingParams
    >>> from sumo_scenarios.files import load_scenario
    >>> s = load_scenario("aggressive", {"cutin.spacing_deviation": -10.0})
    >>> r = critical_anticipation(s)
    >>> float(r.min_gap_at_zero[0]) <= 0 < float(r.value[0]) < r.largest_acting
    True
    """
    if not scan_step > 0:
        raise ParameterError(f"scan_step must be > 0 s, got {scan_step!r}")
    catalogue = _one_set(base, catalogue)
    delay = base.sensing.delay
    largest = delay - base.time.start
    grid = _scan_grid(largest, scan_step)
    plain = replace(base, sensing=SensingParams(delay=delay))
    values, parts = [], []
    n_chunks = max(1, math.ceil(len(catalogue) / chunk_size))
    chunk_size = max(1, math.ceil(len(catalogue) / n_chunks))  # equal chunks: no small remainder
    for start in range(0, len(catalogue), chunk_size):
        chunk = catalogue.subset(slice(start, start + chunk_size))
        kernel = None
        if kernel_cache is not None:
            key = (start, chunk_size, delay, base.time.end - base.time.start)
            if key not in kernel_cache:
                kernel_cache[key] = build_kernel(chunk, delay, base.time.end - base.time.start)
            kernel = kernel_cache[key]
        if kernel_cache is not None:
            # the family's tables do not depend on the response: shared with the other response's call
            family_key = ("family", key, replace(plain, response=ResponseParams()))
            if family_key not in kernel_cache:
                kernel_cache[family_key] = AnticipationFamily(plain, chunk, kernel)
            family = kernel_cache[family_key].with_response(plain)
        else:
            family = AnticipationFamily(plain, chunk, kernel)

        def min_gap(x, rows, family=family):
            return family.outcomes_unlimited(x, rows, ttc=False).min_gap

        # the whole scan in one call: every set at every grid point
        rows = np.repeat(np.arange(len(chunk)), grid.size)
        scan = min_gap(np.tile(grid, len(chunk)), rows).reshape(len(chunk), grid.size)
        found = _crossings(grid, scan, min_gap, xtol)
        values.append(scan)
        parts.append(replace(found, owner=found.owner + start))
    scan = np.concatenate(values, axis=0)
    crossings = Crossings(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in Crossings.__dataclass_fields__)
    )
    safe0 = scan[:, 0] > 0
    return CriticalAnticipation(
        delay=delay,
        largest_acting=largest,
        value=_first_safe(crossings, safe0),
        min_gap_at_zero=scan[:, 0],
        crossings=crossings,
        scan=grid,
        scan_min_gap=scan,
    )


# --------------------------------------------------------------------------- delay


@dataclass(frozen=True)
class CriticalDelay:
    """The critical delay of M sets at one anticipation.

    Attributes
    ----------
    anticipation : float
        φ (s); at delay θ it acts as ``min(φ, θ - t_start)``.
    max_delay : float
        End (s) of the searched range ``[0, max_delay]``.
    value : numpy.ndarray
        θ* (s) per set, ``(M,)``: the largest θ such that every delay in
        ``[0, θ*]`` is collision-free, to ``xtol`` (the value itself is
        collision-free); NaN if the cut-in collides at θ = 0 or stays
        collision-free over the whole range (see :attr:`safe_to_limit`).
    safe_to_limit : numpy.ndarray
        Bool ``(M,)``: collision-free at every delay of the range.
    min_gap_at_zero : numpy.ndarray
        Minimum gap (m) at θ = 0, ``(M,)``.
    crossings : Crossings
        Every sign change of the minimum gap in θ, owner = set index.
    scan, scan_min_gap : numpy.ndarray
        The scan grid of θ (s), ``(n,)``, and the minimum gap on it (m), ``(M, n)``.
    """

    anticipation: float
    max_delay: float
    value: np.ndarray
    safe_to_limit: np.ndarray
    min_gap_at_zero: np.ndarray
    crossings: Crossings
    scan: np.ndarray
    scan_min_gap: np.ndarray


def min_gap_at_delays(
    base: Scenario, catalogue: ParameterCatalogue, delays: np.ndarray, rows: np.ndarray
) -> np.ndarray:
    """Minimum gap (m) of set ``rows[k]`` at delay ``delays[k]``, at ``base``'s anticipation.

    One exact solve (:func:`analysis.engine.exact.evaluate_catalogue`, its own kernel
    table) per element: the delay changes the fundamental solution.

    Parameters
    ----------
    base : Scenario
    catalogue : ParameterCatalogue
    delays : numpy.ndarray
        θ (s), shape ``(K,)``.
    rows : numpy.ndarray
        Set index per element, shape ``(K,)``.

    Returns
    -------
    numpy.ndarray
        Shape ``(K,)``.

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> s = load_scenario("aggressive")
    >>> c = ParameterCatalogue.from_params(s.controller)
    >>> [round(float(g), 4) for g in min_gap_at_delays(s, c, np.array([0.3]), np.array([0]))]
    [2.2924]
    """
    phi = base.sensing.anticipation
    out = np.empty(delays.size)
    for k, (theta, m) in enumerate(zip(delays, rows)):
        s = replace(base, sensing=SensingParams(delay=float(theta), anticipation=phi))
        out[k] = evaluate_catalogue(s, catalogue.subset(np.array([m]))).min_gap[0, 0]
    return out


@single_blas_thread
def critical_delay(
    base: Scenario,
    catalogue: ParameterCatalogue | None = None,
    *,
    max_delay: float = 1.0,
    scan_step: float = 0.05,
    xtol: float = XTOL,
) -> CriticalDelay:
    """Largest delay θ* up to which the cut-in stays collision-free, per set, at ``base``'s anticipation.

    Parameters
    ----------
    base : Scenario
        The cut-in, its anticipation φ and response; its delay is swept over ``[0, max_delay]``.
    catalogue : ParameterCatalogue, optional
        M parameter sets (default: the scenario's controller).
    max_delay : float
        End of the search range (s), ``> 0``. Beyond a set's delay margin
        (:func:`analysis.spectrum.stability.delay_margin`) the follower is unstable;
        its outcome on the finite horizon is still defined.
    scan_step, xtol : float
        Scan step and final bracket width (s), ``> 0``.

    Returns
    -------
    CriticalDelay

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> r = critical_delay(load_scenario("aggressive"))
    >>> round(float(r.value[0]), 3)  # collision-free for every θ up to 0.845 s
    0.845
    """
    if not max_delay > 0:
        raise ParameterError(f"max_delay must be > 0 s, got {max_delay!r}")
    if not scan_step > 0:
        raise ParameterError(f"scan_step must be > 0 s, got {scan_step!r}")
    catalogue = _one_set(base, catalogue)
    grid = _scan_grid(max_delay, scan_step)
    phi = base.sensing.anticipation
    sensings = [SensingParams(delay=float(theta), anticipation=phi) for theta in grid]
    outcomes = [evaluate_catalogue(replace(base, sensing=s), catalogue).min_gap[:, 0] for s in sensings]
    scan = np.stack(outcomes, axis=1)
    crossings = _crossings(grid, scan, lambda x, rows: min_gap_at_delays(base, catalogue, x, rows), xtol)
    safe0 = scan[:, 0] > 0
    downs = np.bincount(crossings.owner[~crossings.becomes_safe], minlength=len(catalogue))
    return CriticalDelay(
        anticipation=phi,
        max_delay=float(grid[-1]),
        value=_first_unsafe(crossings, safe0),
        safe_to_limit=safe0 & (downs == 0),
        min_gap_at_zero=scan[:, 0],
        crossings=crossings,
        scan=grid,
        scan_min_gap=scan,
    )


# --------------------------------------------------------------------------- catalogue risk


@dataclass(frozen=True)
class AnticipationNeeded:
    """The anticipation a catalogue needs for a collision probability ≤ ε, against θ.

    Attributes
    ----------
    risk : float
        ε.
    delays : numpy.ndarray
        θ (s), ``(D,)``.
    prediction_accuracies : numpy.ndarray
        p, ``(P,)``.
    needed : numpy.ndarray
        φ_needed (s), ``(P, D)``: the least φ ≥ 0 whose collision probability
        ``p·P(φ) + (1 - p)·P(0)`` is ≤ ε (to ``xtol``); NaN if none up to θ - t_start.
    probability_at_needed : numpy.ndarray
        That collision probability, ``(P, D)`` (NaN where none).
    probability_without : numpy.ndarray
        P(0), the collision probability without anticipation, ``(D,)``.
    probability_at_largest : numpy.ndarray
        P at the largest acting anticipation θ - t_start (p = 1), ``(D,)``.
    per_delay : tuple of CriticalAnticipation
        The per-set results each row comes from.
    """

    risk: float
    delays: np.ndarray
    prediction_accuracies: np.ndarray
    needed: np.ndarray
    probability_at_needed: np.ndarray
    probability_without: np.ndarray
    probability_at_largest: np.ndarray
    per_delay: tuple[CriticalAnticipation, ...]


def _needed(result: CriticalAnticipation, risk: float, p: float) -> tuple[float, float]:
    """Least φ with ``p·P(φ) + (1-p)·P(0) <= risk`` and that probability (NaN, NaN if none)."""
    p0 = float(np.mean(result.unsafe_at(0.0)))
    candidates = np.concatenate([[0.0], np.unique(result.crossings.at)])
    for phi in candidates:
        prob = p * float(np.mean(result.unsafe_at(phi))) + (1.0 - p) * p0
        if prob <= risk:
            return float(phi), prob
    return float("nan"), float("nan")


@single_blas_thread
def anticipation_needed(
    base: Scenario,
    catalogue: ParameterCatalogue,
    delays: Sequence[float],
    *,
    risk: float = 0.01,
    prediction_accuracies: Sequence[float] = (1.0,),
    scan_step: float = 0.05,
    xtol: float = XTOL,
) -> AnticipationNeeded:
    """φ_needed(θ): the least anticipation with collision probability ≤ ε over ``catalogue``.

    Parameters
    ----------
    base : Scenario
        The cut-in and response; its delay and anticipation are swept.
    catalogue : ParameterCatalogue
        M parameter sets; each event draws one set, equally likely.
    delays : sequence of float
        θ (s), non-empty, each ``>= 0``.
    risk : float
        ε, in (0, 1).
    prediction_accuracies : sequence of float
        p, each in (0, 1]: a fraction ``1 - p`` of events gets no anticipation.
    scan_step, xtol : float
        As in :func:`critical_anticipation`.

    Returns
    -------
    AnticipationNeeded

    Notes
    -----
    ``P(φ)`` is the share of sets that collide at φ, a step function whose
    steps are the sets' crossings (:attr:`CriticalAnticipation.crossings`), so
    the least φ meeting the bound is 0 or one of them: exact to ``xtol``. It
    need not be monotone in φ; the least φ is reported, and larger φ may
    exceed ε again (check ``per_delay``).

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario, load_catalogue
    >>> r = anticipation_needed(load_scenario("aggressive"), load_catalogue().subset(slice(0, 8)), [0.1])
    >>> r.needed.shape
    (1, 1)
    """
    delays = np.asarray(delays, dtype=float).ravel()
    accuracies = np.asarray(prediction_accuracies, dtype=float).ravel()
    if delays.size == 0:
        raise ParameterError("the delay grid is empty: give at least one delay θ (s)")
    if not np.all(delays >= 0):
        raise ParameterError(f"delays must be >= 0 s, got {delays[~(delays >= 0)][0]!r}")
    if not 0 < risk < 1:
        raise ParameterError(f"risk ε must be in (0, 1), got {risk!r}")
    if accuracies.size == 0 or not np.all((accuracies > 0) & (accuracies <= 1)):
        raise ParameterError(f"prediction accuracies must be in (0, 1], got {accuracies.tolist()!r}")
    results = []
    for theta in delays:
        s = replace(base, sensing=SensingParams(delay=float(theta)))
        results.append(critical_anticipation(s, catalogue, scan_step=scan_step, xtol=xtol))
    needed = np.full((accuracies.size, delays.size), np.nan)
    prob = np.full_like(needed, np.nan)
    for j, r in enumerate(results):
        for i, p in enumerate(accuracies):
            needed[i, j], prob[i, j] = _needed(r, risk, float(p))
    return AnticipationNeeded(
        risk=float(risk),
        delays=delays,
        prediction_accuracies=accuracies,
        needed=needed,
        probability_at_needed=prob,
        probability_without=np.array([np.mean(r.unsafe_at(0.0)) for r in results]),
        probability_at_largest=np.array([np.mean(r.unsafe_at(r.largest_acting)) for r in results]),
        per_delay=tuple(results),
    )


def study_manoeuvres(base: Scenario) -> dict[str, Scenario]:
    """The study's four cut-in manoeuvres (§3.4) on ``base`` (the shipped ``aggressive`` case).

    Our reading: the cut-in vehicle enters Δs_c = -5 or -10 m too close,
    Δv_c = -5 m/s slower, and either dips (``base``'s profile: -2 m/s² for 2 s,
    then +2 m/s² for 3 s) or keeps its speed (no acceleration); the original
    leader, follower, time grid and vehicle are ``base``'s.

    Returns
    -------
    dict
        Label -> scenario, in the order (-5, dip), (-5, no dip), (-10, dip), (-10, no dip).
    """
    out = {}
    for ds in (-5.0, -10.0):
        for dip in (True, False):
            cutin = replace(base.cutin, spacing_deviation=ds, accel=base.cutin.accel if dip else ())
            label = f"Δs_c={ds:g} m, {'with' if dip else 'without'} dip"
            out[label] = replace(base, name=f"{base.name} {label}", cutin=cutin)
    return out


# --------------------------------------------------------------------------- safe region


@dataclass(frozen=True)
class SafeBoundary:
    """The boundary of the safe region of one set in the (Δs_c, Δv_c) plane.

    Along each line Δv_c = const the boundary points are the Δs_c where the
    minimum gap changes sign.

    Attributes
    ----------
    speed_differences : numpy.ndarray
        Δv_c (m/s) of the lines, ``(L,)``.
    spacing_range : tuple of float
        Searched Δs_c range (m).
    crossings : Crossings
        Boundary points, owner = line index, ``at`` = Δs_c (m) on the new side.
    scan, scan_min_gap : numpy.ndarray
        Δs_c scan grid (m), ``(n,)``, and the minimum gap on it (m), ``(L, n)``.
    """

    speed_differences: np.ndarray
    spacing_range: tuple[float, float]
    crossings: Crossings
    scan: np.ndarray
    scan_min_gap: np.ndarray

    def points(self) -> np.ndarray:
        """Boundary points ``[Δs_c, Δv_c, becomes_safe]``, shape ``(K, 3)`` (Δs_c increasing along each line)."""
        c = self.crossings
        return np.column_stack([c.at, self.speed_differences[c.owner], c.becomes_safe.astype(float)])


def _spacing_floor(base: Scenario) -> float:
    """Least Δs_c (m) that starts the cut-in vehicle ahead of the follower (a positive gap)."""
    c = base.controller
    return base.vehicle.length - base.follower_speed * c.time_gap - c.standstill


@single_blas_thread
def safe_boundary(
    base: Scenario,
    speed_differences: Sequence[float],
    spacing_range: tuple[float, float] = (-30.0, 5.0),
    *,
    scan_step: float = 0.5,
    xtol: float = XTOL,
) -> SafeBoundary:
    """Where the minimum gap of ``base``'s set is 0 in the cut-in's (Δs_c, Δv_c) plane.

    Parameters
    ----------
    base : Scenario
        The cut-in at its (θ, φ) and response; its Δs_c and Δv_c are swept.
    speed_differences : sequence of float
        Δv_c (m/s) of the lines searched, each ``> -v_f`` (the cut-in vehicle moves).
    spacing_range : (float, float)
        Δs_c range (m); its lower end is raised to keep a positive initial gap.
    scan_step : float
        Δs_c scan step (m), ``> 0``.
    xtol : float
        Final bracket width (m).

    Returns
    -------
    SafeBoundary

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> b = safe_boundary(load_scenario("aggressive"), [-5.0])
    >>> [(round(ds, 2), safe) for ds, safe in b.crossings.of(0)]  # safe from Δs_c = -8.14 m on
    [(-8.14, True)]
    """
    dv = np.asarray(speed_differences, dtype=float).ravel()
    if dv.size == 0:
        raise ParameterError("speed_differences is empty: give at least one Δv_c (m/s)")
    if not np.all(dv > -base.follower_speed):
        raise ParameterError(f"every Δv_c must be > -v_f = {-base.follower_speed:g} m/s, got {dv.tolist()!r}")
    low, high = float(spacing_range[0]), float(spacing_range[1])
    low = max(low, _spacing_floor(base) + 1e-6)
    if not high > low:
        raise ParameterError(f"spacing_range must be increasing above {low:g} m, got {spacing_range!r}")
    if not scan_step > 0:
        raise ParameterError(f"scan_step must be > 0 m, got {scan_step!r}")
    grid = low + _scan_grid(high - low, scan_step)
    catalogue = ParameterCatalogue.from_params(base.controller)
    conditions = InitialConditions.cutin_grid(base, grid, dv)
    gap = evaluate_catalogue(base, catalogue, conditions).min_gap[0].reshape(grid.size, dv.size).T

    def func(ds: np.ndarray, line: np.ndarray) -> np.ndarray:
        c = InitialConditions(
            base.follower_speed, base.leader.spacing_deviation, base.leader.speed_difference, ds, dv[line]
        )
        return evaluate_catalogue(base, catalogue, c).min_gap[0]

    crossings = _crossings(grid, gap, func, xtol)
    return SafeBoundary(dv, (low, high), crossings, grid, gap)


@dataclass(frozen=True)
class CollisionLevels:
    """Collision probability of a catalogue on the (Δs_c, Δv_c) plane and its level curves.

    Attributes
    ----------
    spacing_deviations, speed_differences : numpy.ndarray
        Grid axes Δs_c (m), ``(I,)``, and Δv_c (m/s), ``(J,)``.
    probability : numpy.ndarray
        Collision probability (exact mixture with the scenario's p), ``(I, J)``.
    levels : tuple of float
        The levels drawn.
    curves : dict
        Level -> list of polylines, each ``(n, 2)`` with columns Δs_c, Δv_c
        (linear interpolation of the grid values, ``contourpy``).
    """

    spacing_deviations: np.ndarray
    speed_differences: np.ndarray
    probability: np.ndarray
    levels: tuple[float, ...]
    curves: dict


@single_blas_thread
def collision_probability_levels(
    base: Scenario,
    catalogue: ParameterCatalogue,
    spacing_deviations: Sequence[float],
    speed_differences: Sequence[float],
    levels: Sequence[float] = (0.01, 0.1, 0.5),
) -> CollisionLevels:
    """Collision probability over Δs_c × Δv_c for ``catalogue``, and its level curves.

    The probability is exact at every grid node (one exact solve per set and
    node, prediction accuracy mixed as in :mod:`analysis.measures.stochastic`); the level
    curves interpolate between the nodes.
    """
    ds = np.asarray(spacing_deviations, dtype=float).ravel()
    dv = np.asarray(speed_differences, dtype=float).ravel()
    if ds.size < 2 or dv.size < 2:
        raise ParameterError("the Δs_c and Δv_c axes need at least two values each")
    if not np.all((np.asarray(levels) > 0) & (np.asarray(levels) < 1)):
        raise ParameterError(f"levels must be in (0, 1), got {list(levels)!r}")
    conditions = InitialConditions.cutin_grid(base, ds, dv)
    p = base.sensing.prediction_accuracy
    with_phi = evaluate_catalogue(base, catalogue, conditions).collision.mean(axis=0)
    if p < 1 and base.sensing.anticipation > 0:
        plain = replace(base, sensing=SensingParams(delay=base.sensing.delay))
        without = evaluate_catalogue(plain, catalogue, conditions).collision.mean(axis=0)
        prob = p * with_phi + (1 - p) * without
    else:
        prob = with_phi
    prob = prob.reshape(ds.size, dv.size)
    gen = contourpy.contour_generator(dv, ds, prob)
    curves = {float(level): [line[:, ::-1] for line in gen.lines(level)] for level in levels}
    return CollisionLevels(ds, dv, prob, tuple(float(v) for v in levels), curves)
