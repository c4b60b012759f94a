"""Analytic engine against microsimulation: agreement figures, convergence, ensembles.

Pure functions on arrays: the caller runs both engines (``runner``) and hands
over their trajectories on SUMO's time grid and their outcomes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from analysis.engine.outcome import CutInOutcome

__all__ = [
    "EngineComparison",
    "compare_engines",
    "observed_order",
    "VerdictConfusion",
    "verdict_confusion",
]


@dataclass(frozen=True)
class EngineComparison:
    """How closely two engines agree on one cut-in.

    Attributes
    ----------
    max_spacing_difference : float
        ``max |s_sumo(t) - s_analytic(t)|`` (m) over the horizon, front-to-front
        spacing from the follower to the cut-in vehicle, on SUMO's steps.
    time_of_max_difference : float
        Paper time (s) of that maximum.
    min_gap_difference : float
        ``min_gap_sumo - min_gap_analytic`` (m).
    ttc_difference : float or None
        ``ttc_sumo - ttc_analytic`` (s) when both collide; None otherwise
        (then :attr:`verdicts_agree` tells whether exactly one collided).
    verdicts_agree : bool
        Both collide or neither does.
    """

    max_spacing_difference: float
    time_of_max_difference: float
    min_gap_difference: float
    ttc_difference: float | None
    verdicts_agree: bool

    def to_json(self) -> dict:
        return {
            "max_spacing_difference": float(self.max_spacing_difference),
            "time_of_max_difference": float(self.time_of_max_difference),
            "min_gap_difference": float(self.min_gap_difference),
            "ttc_difference": None if self.ttc_difference is None else float(self.ttc_difference),
            "verdicts_agree": bool(self.verdicts_agree),
        }


def compare_engines(
    times: np.ndarray,
    spacing_analytic: np.ndarray,
    spacing_sumo: np.ndarray,
    analytic: CutInOutcome,
    sumo: CutInOutcome,
) -> EngineComparison:
    """Agreement of two engines' spacings (same ``times``, shape ``(n,)``) and outcomes."""
    times = np.asarray(times, dtype=float)
    diff = np.abs(np.asarray(spacing_sumo, dtype=float) - np.asarray(spacing_analytic, dtype=float))
    if diff.shape != times.shape or not diff.size:
        raise ValueError(f"spacings must have the shape of times {times.shape}, got {diff.shape}")
    k = int(np.argmax(diff))
    both = analytic.ttc is not None and sumo.ttc is not None
    return EngineComparison(
        max_spacing_difference=float(diff[k]),
        time_of_max_difference=float(times[k]),
        min_gap_difference=float(sumo.min_gap - analytic.min_gap),
        ttc_difference=float(sumo.ttc - analytic.ttc) if both else None,
        verdicts_agree=bool(analytic.collision) == bool(sumo.collision),
    )


def observed_order(steps: np.ndarray, errors: np.ndarray) -> float:
    """Least-squares slope of ``log(error)`` against ``log(step)``: the observed order p in ``e ≈ C h^p``."""
    steps = np.asarray(steps, dtype=float)
    errors = np.asarray(errors, dtype=float)
    if steps.size < 2 or steps.shape != errors.shape:
        raise ValueError("need at least two (step, error) pairs of equal length")
    if not (np.all(steps > 0) and np.all(errors > 0)):
        raise ValueError("steps and errors must be > 0 to take logarithms")
    slope, _ = np.polyfit(np.log(steps), np.log(errors), 1)
    return float(slope)


@dataclass(frozen=True)
class VerdictConfusion:
    """Counts of collision verdicts, analytic (rows) against SUMO (columns).

    Attributes
    ----------
    both, analytic_only, sumo_only, neither : int
    """

    both: int
    analytic_only: int
    sumo_only: int
    neither: int

    @property
    def total(self) -> int:
        return self.both + self.analytic_only + self.sumo_only + self.neither

    @property
    def agreement(self) -> float:
        """Fraction of cases with the same verdict (NaN for no cases)."""
        return (self.both + self.neither) / self.total if self.total else float("nan")

    def to_json(self) -> dict:
        return {
            "both_collide": self.both,
            "analytic_only": self.analytic_only,
            "sumo_only": self.sumo_only,
            "neither": self.neither,
            "total": self.total,
            "agreement": self.agreement,
        }


def verdict_confusion(analytic_collision: np.ndarray, sumo_collision: np.ndarray) -> VerdictConfusion:
    """The confusion matrix of two boolean verdict arrays of the same shape."""
    a = np.asarray(analytic_collision, dtype=bool)
    s = np.asarray(sumo_collision, dtype=bool)
    if a.shape != s.shape:
        raise ValueError(f"verdict arrays differ in shape: {a.shape} vs {s.shape}")
    return VerdictConfusion(
        both=int(np.sum(a & s)),
        analytic_only=int(np.sum(a & ~s)),
        sumo_only=int(np.sum(~a & s)),
        neither=int(np.sum(~a & ~s)),
    )
