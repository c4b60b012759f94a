"""The result both engines give for one cut-in: collision, TTC and minimum gap.

``gap`` is the bumper-to-bumper distance from the follower to the cut-in
vehicle: front-to-front spacing minus the cut-in vehicle's length ``l'``. The
measures are taken over paper time ``t > 0`` (after the cut-in).

The two rules every report of an outcome shares are defined here once:
:func:`inverse_ttc` (the study's ``1/t*``) and :func:`finite_or_none` (a
measure as JSON, which has no NaN or infinity).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["CutInOutcome", "inverse_ttc", "finite_or_none"]


def inverse_ttc(ttc: np.ndarray) -> np.ndarray:
    """``1/t*`` (1/s) with 0 for no collision (NaN TTC) and ``inf`` for a collision at t = 0.

    Parameters
    ----------
    ttc : array_like
        Times to collision t* (s after the cut-in), NaN where there is no collision.

    Returns
    -------
    numpy.ndarray
        ``1/t*``, of the shape of ``ttc``.

    Examples
    --------
    >>> inverse_ttc([2.0, float("nan"), 0.0]).tolist()
    [0.5, 0.0, inf]
    """
    ttc = np.asarray(ttc, dtype=float)
    with np.errstate(divide="ignore"):
        return np.where(np.isnan(ttc), 0.0, 1.0 / ttc)


def finite_or_none(value: object) -> float | None:
    """``value`` as a float, or ``None`` when it is ``None``, NaN or infinite (strict JSON).

    Examples
    --------
    >>> finite_or_none(np.float64(1.5)), finite_or_none(float("nan")), finite_or_none(None)
    (1.5, None, None)
    """
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


@dataclass(frozen=True)
class CutInOutcome:
    """Safety outcome of one cut-in.

    Attributes
    ----------
    collision : bool
        Whether the gap reaches 0 at some ``0 < t <= end``.
    ttc : float or None
        Time to collision t* (s after the cut-in): the earliest ``t > 0`` with
        gap 0; ``None`` when there is no collision.
    min_gap : float
        Minimum gap (m) over ``0 < t <= end`` (negative after a collision: the
        linear model drives on through the overlap).
    t_min_gap : float
        Paper time (s) of ``min_gap``.
    engine : str
        ``"analytic"`` or ``"sumo"``.
    """

    collision: bool
    ttc: float | None
    min_gap: float
    t_min_gap: float
    engine: str

    def to_json(self) -> dict:
        """A JSON-ready dict with the keys of docs/design.md §4.3."""
        return {
            "engine": self.engine,
            "collision": bool(self.collision),
            "ttc": finite_or_none(self.ttc),
            "min_gap": float(self.min_gap),
            "t_min_gap": float(self.t_min_gap),
        }

    @property
    def inverse_ttc(self) -> float:
        """1/t* (1/s), 0 when there is no collision, ``inf`` for a collision at the cut-in instant."""
        return float(inverse_ttc(math.nan if self.ttc is None else self.ttc))
