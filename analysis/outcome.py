"""The result both engines give for one cut-in: collision, TTC and minimum gap.

``gap`` is the bumper-to-bumper distance from the follower to the cut-in
vehicle: front-to-front spacing minus the cut-in vehicle's length ``l'``. The
measures are taken over paper time ``t > 0`` (after the cut-in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["CutInOutcome"]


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
            "ttc": None if self.ttc is None or not math.isfinite(self.ttc) else float(self.ttc),
            "min_gap": float(self.min_gap),
            "t_min_gap": float(self.t_min_gap),
        }

    @property
    def inverse_ttc(self) -> float:
        """1/t* (1/s), 0 when there is no collision, ``inf`` for a collision at the cut-in instant."""
        if self.ttc is None:
            return 0.0
        return math.inf if self.ttc == 0 else 1.0 / self.ttc
