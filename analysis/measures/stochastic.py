"""Stochastic surrogate safety measures over a catalogue of parameter sets.

For M parameter sets with TTCs ``t*_m`` (``1/t* = 0`` without collision,
``inf`` for a collision at the cut-in instant, ``t* = 0``) the study's measures are

* ``E[1/t*] = (1/M) Σ_m 1/t*_m``,
* the CDF ``C(γ) = #{m : 1/t*_m <= γ} / M`` (so ``C(0) = 1 - P(collision)``),
* the collision probability ``#{m : collision} / M``.

Anticipation relies on a prediction of the cut-in that is right with
probability ``p`` (docs/design.md §2.1): a fraction ``1 - p`` of events gets no
anticipation. The measures are therefore the exact mixture
``p · (anticipated) + (1 - p) · (unanticipated, φ = 0)``, per event, computed
from both outcomes of every set (no sampling).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import SensingParams
from analysis.engine.exact import CatalogueOutcomes, evaluate_catalogue
from analysis.engine.outcome import inverse_ttc
from sumo_scenarios.scenario import Scenario

__all__ = ["StochasticMeasures", "stochastic_measures", "inverse_ttc"]


@dataclass(frozen=True)
class StochasticMeasures:
    """The stochastic measures of one scenario over a catalogue.

    Attributes
    ----------
    inverse_ttc_anticipated, inverse_ttc_unanticipated : numpy.ndarray
        ``1/t*`` (1/s) per set with the scenario's anticipation and with none, ``(M,)``.
    min_gap_anticipated, min_gap_unanticipated : numpy.ndarray
        Minimum gaps (m), ``(M,)``.
    prediction_accuracy : float
        p.
    """

    inverse_ttc_anticipated: np.ndarray
    inverse_ttc_unanticipated: np.ndarray
    min_gap_anticipated: np.ndarray
    min_gap_unanticipated: np.ndarray
    prediction_accuracy: float

    @classmethod
    def from_outcomes(
        cls,
        anticipated: CatalogueOutcomes,
        unanticipated: CatalogueOutcomes,
        prediction_accuracy: float,
        g: int = 0,
    ) -> StochasticMeasures:
        """The measures of initial condition ``g`` from the outcomes with the anticipation and with none."""
        return cls(
            inverse_ttc_anticipated=inverse_ttc(anticipated.ttc[:, g]),
            inverse_ttc_unanticipated=inverse_ttc(unanticipated.ttc[:, g]),
            min_gap_anticipated=anticipated.min_gap[:, g],
            min_gap_unanticipated=unanticipated.min_gap[:, g],
            prediction_accuracy=prediction_accuracy,
        )

    @property
    def n_sets(self) -> int:
        return int(self.inverse_ttc_anticipated.shape[0])

    def _mix(self, anticipated: float, unanticipated: float) -> float:
        """``p·anticipated + (1-p)·unanticipated``, a branch of weight 0 left out (it may be ``inf``)."""
        p = self.prediction_accuracy
        return float(sum(w * x for w, x in ((p, anticipated), (1.0 - p, unanticipated)) if w > 0))

    @property
    def collision_probability(self) -> float:
        """Probability of a collision per cut-in event."""
        return self._mix(
            np.mean(self.inverse_ttc_anticipated > 0), np.mean(self.inverse_ttc_unanticipated > 0)
        )

    @property
    def mean_inverse_ttc(self) -> float:
        """``E[1/t*]`` (1/s)."""
        return self._mix(np.mean(self.inverse_ttc_anticipated), np.mean(self.inverse_ttc_unanticipated))

    def cdf(self, gamma: np.ndarray) -> np.ndarray:
        """``C(γ) = P(1/t* <= γ)`` at each ``γ`` (1/s)."""
        gamma = np.asarray(gamma, dtype=float)[..., None]
        return self.prediction_accuracy * np.mean(self.inverse_ttc_anticipated <= gamma, axis=-1) + (
            1.0 - self.prediction_accuracy
        ) * np.mean(self.inverse_ttc_unanticipated <= gamma, axis=-1)

    def cdf_grid(self, n: int = 21) -> tuple[np.ndarray, np.ndarray]:
        """``(γ, C(γ))`` on ``n`` points from 0 to the largest finite ``1/t*``."""
        values = np.concatenate([self.inverse_ttc_anticipated, self.inverse_ttc_unanticipated])
        finite = values[np.isfinite(values)]
        top = float(finite.max()) if finite.size and finite.max() > 0 else 1.0
        gamma = np.linspace(0.0, top, n)
        return gamma, self.cdf(gamma)

    def to_json(self) -> dict:
        """A JSON-ready summary."""
        gamma, c = self.cdf_grid()
        return {
            "n_sets": self.n_sets,
            "prediction_accuracy": self.prediction_accuracy,
            "collision_probability": self.collision_probability,
            "mean_inverse_ttc": self.mean_inverse_ttc,
            "collision_probability_anticipated": float(np.mean(self.inverse_ttc_anticipated > 0)),
            "collision_probability_unanticipated": float(np.mean(self.inverse_ttc_unanticipated > 0)),
            "min_gap_median": float(np.median(self.min_gap_anticipated)),
            "cdf": {"gamma": gamma.tolist(), "value": c.tolist()},
        }


def stochastic_measures(scenario: Scenario, catalogue: ParameterCatalogue) -> StochasticMeasures:
    """The measures of ``scenario`` (its manoeuvre, sensing and response) over ``catalogue``."""
    anticipated = evaluate_catalogue(scenario, catalogue)
    if scenario.sensing.anticipation == 0:
        unanticipated = anticipated  # both branches are the same
    else:
        plain = replace(scenario, sensing=SensingParams(delay=scenario.sensing.delay, anticipation=0.0))
        unanticipated = evaluate_catalogue(plain, catalogue)
    return StochasticMeasures.from_outcomes(anticipated, unanticipated, scenario.sensing.prediction_accuracy)
