"""The same cut-in through both engines: agreement, convergence and ensembles.

The analytic engine is evaluated on SUMO's own steps, so every difference is
the microsimulation's (discrete time, zero-order hold of the demand, delay
interpolation, sampled minima); see README, Results, "Analytic against microsim".
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from acc_controller.catalogue import ParameterCatalogue
from analysis.engine.exact import AnalyticSolution, InitialConditions, evaluate_catalogue, solve
from analysis.measures.comparison import (
    EngineComparison,
    VerdictConfusion,
    compare_engines,
    observed_order,
    verdict_confusion,
)
from runner.sumo.simulation import SumoRun, run_cutin
from sumo_scenarios.scenario import Scenario

__all__ = [
    "ComparisonRun",
    "compare_scenario",
    "ConvergenceStudy",
    "convergence_study",
    "PREDICTED_ORDER",
    "CONVERGENCE_STEPS",
    "EnsembleComparison",
    "ensemble_comparison",
]

#: Steps (s) of the convergence study.
CONVERGENCE_STEPS = (0.1, 0.05, 0.02, 0.01)
#: Order the discretisation predicts for the spacing error: the demand is held
#: constant over each step at the law's value at the step's midpoint (the
#: controller's default ``hold="midpoint"``, readings interpolated at
#: ``t + h/2 - θ``) while the exact demand varies continuously, a midpoint
#: rule: local error O(h³) per step, global O(h²). (The plain hold of the
#: law at the step's start is O(h): half a step of extra delay on average.)
#: The other parts are exact or of higher order: the lag's ZOH
#: discretisation is exact for a held demand, ballistic positions are exact
#: for the scripted piecewise-constant accelerations, events on the step grid
#: act at their sample, and the sampled minimum gap misses the continuous one
#: by O(h²).
PREDICTED_ORDER = 2.0


@dataclass(frozen=True)
class ComparisonRun:
    """One scenario through both engines.

    Attributes
    ----------
    scenario : Scenario
    analytic : AnalyticSolution
        On SUMO's steps.
    sumo : SumoRun
    figures : EngineComparison
    data : pandas.DataFrame
        One row per step: ``time`` and, per engine (``analytic_``/``sumo_``
        prefix), ``spacing``, ``gap``, ``follower_speed``, ``follower_accel``.
    """

    scenario: Scenario
    analytic: AnalyticSolution
    sumo: SumoRun
    figures: EngineComparison
    data: pd.DataFrame

    def to_json(self) -> dict:
        return {
            "scenario": self.scenario.name,
            "step": self.scenario.time.step,
            "analytic": self.analytic.outcome.to_json(),
            "sumo": self.sumo.outcome.to_json(),
            **self.figures.to_json(),
        }


def _sumo_columns(run: SumoRun) -> pd.DataFrame:
    tr = run.trajectories
    wide = tr.pivot(index="time", columns="vehicle", values=["position", "speed", "acceleration"])
    return pd.DataFrame(
        {
            "time": wide.index.to_numpy(dtype=float),
            "spacing": (wide["position"]["cutin"] - wide["position"]["follower"]).to_numpy(),
            "follower_speed": wide["speed"]["follower"].to_numpy(),
            "follower_accel": wide["acceleration"]["follower"].to_numpy(),
        }
    )


def compare_scenario(scenario: Scenario) -> ComparisonRun:
    """Run ``scenario`` in SUMO and analytically on the same steps and compare."""
    sumo = run_cutin(scenario)
    s = _sumo_columns(sumo)
    times = s["time"].to_numpy()
    analytic = solve(scenario, times)
    spacing_a = analytic.cutin_position - analytic.follower_position
    figures = compare_engines(times, spacing_a, s["spacing"].to_numpy(), analytic.outcome, sumo.outcome)
    length = scenario.vehicle.length
    data = pd.DataFrame(
        {
            "time": times,
            "analytic_spacing": spacing_a,
            "sumo_spacing": s["spacing"].to_numpy(),
            "analytic_gap": spacing_a - length,
            "sumo_gap": s["spacing"].to_numpy() - length,
            "analytic_follower_speed": analytic.follower_speed,
            "sumo_follower_speed": s["follower_speed"].to_numpy(),
            "analytic_follower_accel": analytic.follower_accel,
            "sumo_follower_accel": s["follower_accel"].to_numpy(),
        }
    )
    return ComparisonRun(scenario, analytic, sumo, figures, data)


@dataclass(frozen=True)
class ConvergenceStudy:
    """The comparison at several steps and the observed order of convergence.

    Attributes
    ----------
    steps : tuple of float
    runs : tuple of ComparisonRun
    observed_order : float
        Slope of ``log(max spacing difference)`` against ``log(step)``.
    predicted_order : float
    """

    steps: tuple[float, ...]
    runs: tuple[ComparisonRun, ...]
    observed_order: float
    predicted_order: float = PREDICTED_ORDER

    def to_json(self) -> dict:
        return {
            "steps": list(self.steps),
            "max_spacing_difference": [r.figures.max_spacing_difference for r in self.runs],
            "min_gap_difference": [r.figures.min_gap_difference for r in self.runs],
            "verdicts_agree": [r.figures.verdicts_agree for r in self.runs],
            "observed_order": self.observed_order,
            "predicted_order": self.predicted_order,
            "update_rule": "ballistic (positions advance by the mean of old and new speed)",
        }


def convergence_study(scenario: Scenario, steps: tuple[float, ...] = CONVERGENCE_STEPS) -> ConvergenceStudy:
    """:func:`compare_scenario` at each of ``steps`` (s)."""
    runs = tuple(compare_scenario(replace(scenario, time=replace(scenario.time, step=h))) for h in steps)
    errors = np.array([r.figures.max_spacing_difference for r in runs])
    return ConvergenceStudy(tuple(steps), runs, observed_order(np.array(steps), errors))


@dataclass(frozen=True)
class EnsembleComparison:
    """Verdicts and min gaps of both engines over parameter sets × cut-in conditions.

    Attributes
    ----------
    cases : pandas.DataFrame
        One row per case: set index, ``cutin_spacing_deviation``,
        ``cutin_speed_difference``, both engines' ``collision`` and
        ``min_gap``, ``min_gap_difference`` and ``near_boundary``.
    band : float
        Cases with ``|analytic min gap| < band`` (m) are near the boundary.
    """

    cases: pd.DataFrame
    band: float

    def confusion(self, near_boundary: bool | None = None) -> VerdictConfusion:
        """Confusion of verdicts: all cases, or only those in (True) / outside (False) the band."""
        c = self.cases
        if near_boundary is not None:
            c = c[c.near_boundary == near_boundary]
        return verdict_confusion(c.analytic_collision.to_numpy(), c.sumo_collision.to_numpy())

    def to_json(self) -> dict:
        d = self.cases.min_gap_difference
        return {
            "n_cases": int(len(self.cases)),
            "band": self.band,
            "all": self.confusion().to_json(),
            "outside_band": self.confusion(False).to_json(),
            "near_boundary": self.confusion(True).to_json(),
            "min_gap_difference": {
                "mean": float(d.mean()),
                "abs_p50": float(d.abs().median()),
                "abs_p95": float(d.abs().quantile(0.95)),
                "abs_max": float(d.abs().max()),
            },
        }


def ensemble_comparison(
    base: Scenario,
    catalogue: ParameterCatalogue,
    conditions: InitialConditions,
    band: float,
    progress=None,
) -> EnsembleComparison:
    """Both engines on every set of ``catalogue`` × every condition (SUMO one run at a time).

    ``progress``, if given, is called with the number of finished SUMO runs.
    """
    analytic = evaluate_catalogue(base, catalogue, conditions)
    rows = []
    done = 0
    for m in range(len(catalogue)):
        for g in range(len(conditions)):
            case = replace(conditions.apply(base, g), controller=catalogue.params(m))
            sumo = run_cutin(case).outcome
            a_gap = float(analytic.min_gap[m, g])
            rows.append(
                {
                    "set": m,
                    "cutin_spacing_deviation": case.cutin.spacing_deviation,
                    "cutin_speed_difference": case.cutin.speed_difference,
                    "analytic_collision": bool(analytic.collision[m, g]),
                    "sumo_collision": bool(sumo.collision),
                    "analytic_min_gap": a_gap,
                    "sumo_min_gap": sumo.min_gap,
                    "min_gap_difference": sumo.min_gap - a_gap,
                    "near_boundary": abs(a_gap) < band,
                }
            )
            done += 1
            if progress is not None:
                progress(done)
    return EnsembleComparison(pd.DataFrame(rows), band)
