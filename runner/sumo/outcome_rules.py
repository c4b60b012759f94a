"""The outcome of a SUMO cut-in from its recorded gap and SUMO's collisions.

One implementation of the rules stated in :mod:`runner.sumo.simulation` ("How the
outcome is measured"), used by the single run
(:func:`runner.sumo.simulation.run_cutin`) and the packed runs
(:func:`runner.sumo.packed.run_cutins_packed`), which must give the same outcome
for the same cut-in:

* **Collision**: SUMO's verdict, a collision between the follower and the
  cut-in vehicle (either of them the collider) at paper time ``t >= 0``
  (:func:`pair_collision_times`).
* **TTC**: the gap crossing 0 within the first such collision step, by
  linear interpolation between the step before and the collision step; 0
  (or the collision step's time) when there is no positive gap before it.
* **Minimum gap**: the smallest sampled gap over ``t >= 0`` and its time.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from typing import Protocol

import numpy as np

from analysis.engine.outcome import CutInOutcome
from runner.sumo.session import SumoError
from sumo_scenarios.sumo_inputs import ScenarioLayout

__all__ = ["pair_collision_times", "sumo_outcome"]

#: Slack (s) of "at paper time t >= 0" for step times that carry rounding.
_TIME_SLACK = 1e-9


class _Collision(Protocol):
    time: float
    collider: str
    victim: str


def pair_collision_times(collisions: Iterable[_Collision], follower: str, cutin: str) -> list[float]:
    """Paper times (s) of SUMO's collisions between ``follower`` and ``cutin`` at ``t >= 0``.

    Parameters
    ----------
    collisions : iterable of SumoCollision
        Anything with ``time`` (paper time, s), ``collider`` and ``victim``
        (SUMO ids), e.g. :class:`runner.sumo.simulation.SumoCollision`, in the
        order SUMO reported them.
    follower, cutin : str
        SUMO ids of the follower and the cut-in vehicle.

    Returns
    -------
    list of float
        In the order of ``collisions``.
    """
    pair = {follower, cutin}
    return [c.time for c in collisions if {c.collider, c.victim} == pair and c.time >= -_TIME_SLACK]


def sumo_outcome(
    layout: ScenarioLayout, gap: np.ndarray, hit_times: Sequence[float]
) -> tuple[CutInOutcome, float | None]:
    """The cut-in outcome of one SUMO run.

    Parameters
    ----------
    layout : ScenarioLayout
        The run's time grid (:attr:`~ScenarioLayout.times`, start, step).
    gap : ndarray, shape (n_steps + 1,)
        Gap (m) follower → cut-in vehicle at each recorded state (spacing of
        the fronts minus the vehicle length).
    hit_times : sequence of float
        Paper times of SUMO's follower/cut-in collisions at ``t >= 0``, in
        the order reported (:func:`pair_collision_times`); empty if none.

    Returns
    -------
    outcome : CutInOutcome
        ``engine="sumo"``.
    collision_time : float or None
        ``hit_times[0]``, or None without a collision.

    Raises
    ------
    SumoError
        If the gap gives no finite time to collision (non-finite positions).

    Warns
    -----
    RuntimeWarning
        If the gap became negative without a collision reported by SUMO, or
        SUMO reported a collision at a step where the gap is positive.
    """
    times = layout.times
    k0 = layout.cutin_index
    after = gap[k0:]
    i_min = int(np.argmin(after))
    min_gap, t_min_gap = float(after[i_min]), float(times[k0 + i_min])
    if not hit_times:
        if np.any(after < 0):
            warnings.warn(
                f"the gap follower→cut-in became {after.min():.3g} m but SUMO reported no collision",
                RuntimeWarning,
                stacklevel=3,
            )
        return CutInOutcome(False, None, min_gap, t_min_gap, "sumo"), None
    t_hit = hit_times[0]
    kc = int(round((t_hit - layout.start) / layout.step))
    if kc <= k0 or not gap[kc - 1] > 0:
        ttc = max(0.0, float(times[kc]))
    else:
        g0, g1 = gap[kc - 1], gap[kc]
        fraction = g0 / (g0 - g1) if g1 < g0 else 1.0
        ttc = float(times[kc - 1] + min(max(fraction, 0.0), 1.0) * layout.step)
    if not math.isfinite(ttc):  # pragma: no cover - defensive
        raise SumoError(f"no time to collision from the gap {gap[kc - 1]!r} -> {gap[kc]!r}")
    if not gap[kc] < 1e-9:
        warnings.warn(
            f"SUMO reported a follower/cut-in collision at t = {t_hit:.3f} s with a gap of {gap[kc]:.3g} m",
            RuntimeWarning,
            stacklevel=3,
        )
    return CutInOutcome(True, ttc, min_gap, t_min_gap, "sumo"), t_hit
