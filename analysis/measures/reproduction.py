"""The study's headline experiments over a parameter catalogue (what ``cutin-acc reproduce`` computes).

Three experiments on a base cut-in (the shipped ``aggressive`` case:
Δs_c = Δv_c = -5, Δs_l = Δv_l = 5), each for three responses (the linear law,
max-braking with u_b = -5 m/s² and with u_b = -3.5 m/s²), every value exact
(:func:`analysis.engine.exact.evaluate_configurations`) and pooled over the
catalogue with the study's measures (:class:`analysis.measures.stochastic.StochasticMeasures`):

* **curves**: collision probability and ``E[1/t*]`` against the sensing
  delay θ for a few anticipations φ (the study's Fig. 6 view), and against φ
  at the headline delay (Fig. 11);
* **headline**: the study's claims (collision probability up to ~0.8 at
  θ = 0.3 s; -91 % with φ = 0.6 s; safe at φ = 2 s) next to ours;
* **severity map**: collision probability over the cut-in's spacing and
  speed deviations at the headline delay, without and with anticipation
  (Fig. 8).

The prediction accuracy p of the base scenario mixes each anticipated outcome
with the unanticipated one, as in :func:`analysis.measures.stochastic.stochastic_measures`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.engine.exact import CatalogueOutcomes, InitialConditions, evaluate_configurations
from analysis.measures.stochastic import StochasticMeasures
from sumo_scenarios.scenario import Scenario

__all__ = [
    "RESPONSES",
    "STUDY_CLAIMS",
    "ReproductionPlan",
    "FULL_PLAN",
    "QUICK_PLAN",
    "collision_curves",
    "headline_table",
    "severity_map",
]

#: The responses compared: label and parameters.
RESPONSES: tuple[tuple[str, ResponseParams], ...] = (
    ("linear", ResponseParams(mode="linear")),
    ("max-braking u_b=-5", ResponseParams(mode="max-braking", max_braking=-5.0)),
    ("max-braking u_b=-3.5", ResponseParams(mode="max-braking", max_braking=-3.5)),
)

#: The study's headline, as reported (aggressive cut-ins): (delay θ (s), anticipation φ (s)) ->
#: (what it reports, the collision probability that implies: -91 % of ~0.8 is ~0.07).
STUDY_CLAIMS: dict[tuple[float, float], tuple[str, float]] = {
    (0.3, 0.0): ("up to ~0.8", 0.8),
    (0.3, 0.6): ("-91 %", 0.8 * 0.09),
    (0.3, 2.0): ("safe", 0.0),
}

#: Rows of the headline table: (θ, φ).
HEADLINE_CASES: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.1, 0.0), (0.3, 0.0), (0.3, 0.6), (0.3, 2.0))


@dataclass(frozen=True)
class ReproductionPlan:
    """The grids of the experiments.

    Attributes
    ----------
    delays : tuple of float
        Sensing delays θ (s) of the delay curves; must contain 0, 0.1 and 0.3 (the
        study's headline cases, :data:`HEADLINE_CASES`).
    delay_curve_anticipations : tuple of float
        Anticipations φ (s), one delay curve each; must contain 0.
    headline_delay : float
        θ (s) of the anticipation curve and the severity map; must be 0.3 (the
        study's headline delay).
    anticipations : tuple of float
        Anticipations φ (s) of the anticipation curve; must contain 0, 0.6 and 2.
    severity_values : tuple of float
        Values of Δs_c (m) and of Δv_c (m/s) on the severity map's axes.
    severity_anticipations : tuple of float
        φ (s), one severity map each.
    n_sets : int or None
        Use the first ``n_sets`` sets of the catalogue (``None``: all).
    """

    delays: tuple[float, ...]
    delay_curve_anticipations: tuple[float, ...]
    headline_delay: float
    anticipations: tuple[float, ...]
    severity_values: tuple[float, ...]
    severity_anticipations: tuple[float, ...]
    n_sets: int | None = None

    def __post_init__(self) -> None:
        for theta, phi in HEADLINE_CASES:
            if phi == 0:
                present = bool(np.any(np.isclose(self.delays, theta)))
            else:
                present = np.isclose(theta, self.headline_delay) and bool(
                    np.any(np.isclose(self.anticipations, phi))
                )
            if not present:
                raise ParameterError(
                    f"the plan must contain the headline case θ={theta:g} s, φ={phi:g} s "
                    f"(delays {self.delays}, anticipations {self.anticipations})"
                )
        if not any(np.isclose(self.delay_curve_anticipations, 0.0)):
            raise ParameterError(
                "the delay curves must include φ = 0 (the unanticipated case every relative change "
                f"refers to), got {self.delay_curve_anticipations}"
            )
        if self.n_sets is not None and not self.n_sets >= 1:
            raise ParameterError(f"n_sets must be >= 1 or None, got {self.n_sets!r}")

    def curve_configurations(self) -> list[tuple[float, float]]:
        """Every (θ, φ) the curves need, each once, in a stable order."""
        pairs = [(d, a) for d in self.delays for a in self.delay_curve_anticipations]
        pairs += [(self.headline_delay, a) for a in self.anticipations]
        return list(dict.fromkeys((round(d, 9), round(a, 9)) for d, a in pairs))


def _steps(stop: float, step: float) -> tuple[float, ...]:
    return tuple(round(step * k, 9) for k in range(int(round(stop / step)) + 1))


#: The full experiment (334 sets: about a minute on one core).
FULL_PLAN = ReproductionPlan(
    delays=_steps(0.3, 0.05),
    delay_curve_anticipations=(0.0, 0.3, 0.6),
    headline_delay=0.3,
    anticipations=_steps(2.0, 0.2),
    severity_values=tuple(round(-5.0 + 0.5 * k, 9) for k in range(11)),
    severity_anticipations=(0.0, 0.6),
)

#: A few seconds: 20 sets and coarse grids (for a first look and for tests).
QUICK_PLAN = ReproductionPlan(
    delays=(0.0, 0.1, 0.2, 0.3),
    delay_curve_anticipations=(0.0, 0.6),
    headline_delay=0.3,
    anticipations=(0.0, 0.6, 1.2, 2.0),
    severity_values=(-5.0, -2.5, 0.0),
    severity_anticipations=(0.0, 0.6),
    n_sets=20,
)


def _measures(
    outcomes: dict[tuple[float, float], CatalogueOutcomes],
    delay: float,
    anticipation: float,
    p: float,
    g: int,
) -> StochasticMeasures:
    return StochasticMeasures.from_outcomes(outcomes[delay, anticipation], outcomes[delay, 0.0], p, g)


def _pooled(m: StochasticMeasures) -> dict[str, float]:
    """The two pooled measures of a table row."""
    return {"collision_probability": m.collision_probability, "mean_inverse_ttc_per_s": m.mean_inverse_ttc}


def _evaluate(
    base: Scenario,
    catalogue: ParameterCatalogue,
    response: ResponseParams,
    pairs: Sequence[tuple[float, float]],
    conditions: InitialConditions | None,
) -> dict[tuple[float, float], CatalogueOutcomes]:
    """Outcomes for each (θ, φ) and for (θ, 0) of each θ (the unanticipated branch)."""
    needed = list(dict.fromkeys([*pairs, *((d, 0.0) for d, _ in pairs)]))
    p = base.sensing.prediction_accuracy
    sensings = [SensingParams(delay=d, anticipation=a, prediction_accuracy=p) for d, a in needed]
    results = evaluate_configurations(replace(base, response=response), catalogue, conditions, sensings)
    return dict(zip(needed, results))


def collision_curves(
    base: Scenario,
    catalogue: ParameterCatalogue,
    plan: ReproductionPlan,
    progress: Callable[[str], None] | None = None,
    responses: Sequence[tuple[str, ResponseParams]] = RESPONSES,
) -> pd.DataFrame:
    """Collision probability and ``E[1/t*]`` for every response × (θ, φ) of the plan's curves.

    ``responses``: (label, parameters) pairs, default :data:`RESPONSES`.

    Returns
    -------
    pandas.DataFrame
        One row per response and (θ, φ): ``response``, ``delay_s``,
        ``anticipation_s``, ``effective_anticipation_s`` (``min(φ, θ - t_start)``:
        a switch before the run's start acts at the start, see
        :attr:`sumo_scenarios.scenario.Scenario.effective_anticipation`),
        ``collision_probability``, ``mean_inverse_ttc_per_s``, ``n_sets``.
    """
    pairs = plan.curve_configurations()
    rows = []
    for label, response in responses:
        if progress is not None:
            progress(f"curves: {label}, {len(pairs)} (θ, φ) × {len(catalogue)} sets")
        outcomes = _evaluate(base, catalogue, response, pairs, None)
        for delay, anticipation in pairs:
            m = _measures(outcomes, delay, anticipation, base.sensing.prediction_accuracy, 0)
            rows.append(
                {
                    "response": label,
                    "delay_s": delay,
                    "anticipation_s": anticipation,
                    "effective_anticipation_s": SensingParams(
                        delay=delay, anticipation=anticipation
                    ).effective_anticipation(base.time.start),
                    **_pooled(m),
                    "n_sets": m.n_sets,
                }
            )
    return pd.DataFrame(rows)


def headline_table(curves: pd.DataFrame) -> pd.DataFrame:
    """The study's headline cases from :func:`collision_curves`, with the study's claims.

    Returns
    -------
    pandas.DataFrame
        One row per response and headline case (θ, φ): ``response``,
        ``delay_s``, ``anticipation_s``, ``effective_anticipation_s``, ``collision_probability``,
        ``change_vs_no_anticipation`` (relative change against φ = 0 at the
        same θ; NaN where φ = 0 or that is 0), ``study_reports``,
        ``study_collision_probability`` (NaN where the study gives no value).
    """
    rows = []
    for label in dict.fromkeys(curves.response):
        mine = curves[curves.response == label]
        for delay, anticipation in HEADLINE_CASES:
            value = _lookup(mine, delay, anticipation)
            plain = _lookup(mine, delay, 0.0)
            change = (value - plain) / plain if anticipation > 0 and plain > 0 else float("nan")
            claim, implied = STUDY_CLAIMS.get((delay, anticipation), ("", float("nan")))
            rows.append(
                {
                    "response": label,
                    "delay_s": delay,
                    "anticipation_s": anticipation,
                    "effective_anticipation_s": _column(
                        mine, delay, anticipation, "effective_anticipation_s"
                    ),
                    "collision_probability": value,
                    "change_vs_no_anticipation": change,
                    "study_reports": claim,
                    "study_collision_probability": implied,
                }
            )
    return pd.DataFrame(rows)


def _lookup(curves: pd.DataFrame, delay: float, anticipation: float) -> float:
    return _column(curves, delay, anticipation, "collision_probability")


def _column(curves: pd.DataFrame, delay: float, anticipation: float, column: str) -> float:
    hit = curves[np.isclose(curves.delay_s, delay) & np.isclose(curves.anticipation_s, anticipation)]
    if hit.empty:
        raise ParameterError(f"the curves hold no value for θ={delay:g} s, φ={anticipation:g} s")
    return float(hit[column].iloc[0])


def severity_map(
    base: Scenario,
    catalogue: ParameterCatalogue,
    plan: ReproductionPlan,
    progress: Callable[[str], None] | None = None,
    responses: Sequence[tuple[str, ResponseParams]] = RESPONSES,
) -> pd.DataFrame:
    """Collision probability over the cut-in's Δs_c × Δv_c at the headline delay (``responses`` as in
    :func:`collision_curves`).

    Returns
    -------
    pandas.DataFrame
        One row per response, φ and grid cell: ``response``, ``anticipation_s``,
        ``cutin_spacing_deviation_m``, ``cutin_speed_difference_mps``,
        ``collision_probability``, ``mean_inverse_ttc_per_s``.
    """
    values = np.asarray(plan.severity_values, dtype=float)
    conditions = InitialConditions.cutin_grid(base, values, values)
    pairs = [(plan.headline_delay, a) for a in plan.severity_anticipations]
    p = base.sensing.prediction_accuracy
    rows = []
    for label, response in responses:
        if progress is not None:
            progress(f"severity map: {label}, {len(conditions)} cut-ins × {len(catalogue)} sets")
        outcomes = _evaluate(base, catalogue, response, pairs, conditions)
        for delay, anticipation in pairs:
            for g in range(len(conditions)):
                m = _measures(outcomes, delay, anticipation, p, g)
                rows.append(
                    {
                        "response": label,
                        "anticipation_s": anticipation,
                        "cutin_spacing_deviation_m": float(conditions.cutin_spacing_deviation[g]),
                        "cutin_speed_difference_mps": float(conditions.cutin_speed_difference[g]),
                        **_pooled(m),
                    }
                )
    return pd.DataFrame(rows)
