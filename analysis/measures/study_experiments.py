"""The study's experiments §3.1-§3.4 that :mod:`analysis.measures.reproduction` does not cover (no I/O).

* §3.1 (Fig. 3): three followers of the study's default cut-in with the
  example set: θ = 0; θ = 0.3 s; θ = 0.3 s with φ = 1 s
  (:func:`three_followers`).
* §3.2 (Figs. 4, 5): stable sets without delay and at θ = 0.3 s by both
  stability methods, and the spacing deviation of one set that loses
  stability between θ = 0.1 and 0.2 s and one that keeps it
  (:func:`stability_census`, :func:`stability_pair`, :func:`spacing_deviation_runs`).
* §3.3 (Figs. 6-10): collision probability over the cut-in grid
  (Δs_c, Δv_c) ∈ [-5, 0]² with Δs_l = Δv_l = 5 and over the leader grid
  (Δs_l, Δv_l) ∈ [0, 5]² with Δs_c = Δv_c = -5, at (θ, φ) = (0, 0),
  (0.3, 0), (0.3, 0.3), (0.3, 0.6), with the reductions by anticipation
  (:func:`grid_experiment`), and the high-risk trajectories (:func:`high_risk_runs`).
* §3.4 (Figs. 11, 12): collision probability over θ × φ for the four
  manoeuvres of :func:`analysis.measures.envelope.study_manoeuvres` at prediction
  accuracy 0.997 (:func:`manoeuvre_surface`) and the distribution of 1/TTC
  (:func:`inverse_ttc_distribution`).

Every value comes from the exact engine (:mod:`analysis.engine.exact`); the pooled
measures are those of :class:`analysis.measures.stochastic.StochasticMeasures`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.parameters import ResponseParams, SensingParams
from analysis.engine.exact import AnalyticSolution, InitialConditions, evaluate_configurations, solve
from analysis.measures.stochastic import StochasticMeasures
from analysis.spectrum.stability import delay_margin, stability_lambertw, stability_spectral
from sumo_scenarios.scenario import Scenario

__all__ = [
    "GRID_CONFIGURATIONS",
    "MANOEUVRE_ACCURACY",
    "three_followers",
    "stability_census",
    "stability_pair",
    "spacing_deviation_runs",
    "grid_conditions",
    "grid_experiment",
    "grid_summary",
    "high_risk_runs",
    "manoeuvre_surface",
    "inverse_ttc_distribution",
    "StabilityCensus",
    "StudyPlan",
    "FULL_STUDY_PLAN",
    "QUICK_STUDY_PLAN",
    "INVERSE_TTC_GRID",
    "run_study",
]

Progress = Callable[[str], None] | None

#: (θ, φ) in s of the §3.3 grids.
GRID_CONFIGURATIONS: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.3, 0.0), (0.3, 0.3), (0.3, 0.6))

#: The study's prediction accuracy p of §3.4.
MANOEUVRE_ACCURACY = 0.997

#: §3.1: the three followers, label -> (θ, φ) in s.
FOLLOWERS: dict[str, tuple[float, float]] = {
    "θ = 0": (0.0, 0.0),
    "θ = 0.3 s": (0.3, 0.0),
    "θ = 0.3 s, φ = 1 s": (0.3, 1.0),
}


def _with_sensing(base: Scenario, delay: float, anticipation: float, accuracy: float = 1.0) -> Scenario:
    return replace(
        base, sensing=SensingParams(delay=delay, anticipation=anticipation, prediction_accuracy=accuracy)
    )


# --------------------------------------------------------------------------- §3.1


def three_followers(base: Scenario) -> dict[str, AnalyticSolution]:
    """§3.1: ``base`` (the study's default cut-in) for the three followers of :data:`FOLLOWERS`.

    Returns
    -------
    dict
        Label -> exact trajectories on ``base``'s time grid (``outcome.min_gap`` is the minimum gap).
    """
    return {label: solve(_with_sensing(base, d, a)) for label, (d, a) in FOLLOWERS.items()}


# --------------------------------------------------------------------------- §3.2


@dataclass(frozen=True)
class StabilityCensus:
    """§3.2: how many sets are stable, by which method, and the delay margins.

    Attributes
    ----------
    delay : float
        θ (s) of the census (the study's 0.3 s).
    stable_without_delay : numpy.ndarray
        Bool ``(M,)``, Routh-Hurwitz at θ = 0.
    stable_spectral, stable_lambertw : numpy.ndarray
        Bool ``(M,)`` at ``delay`` by spectral collocation and by the Lambert W branch rule.
    margin : numpy.ndarray
        Delay margin (s) per set, ``(M,)``.
    """

    delay: float
    stable_without_delay: np.ndarray
    stable_spectral: np.ndarray
    stable_lambertw: np.ndarray
    margin: np.ndarray

    def table(self, catalogue: ParameterCatalogue) -> pd.DataFrame:
        """One row per set: its parameters, the verdicts and the margin."""
        frame = pd.DataFrame(catalogue.as_columns())
        frame["stable_without_delay"] = self.stable_without_delay
        frame["stable_spectral"] = self.stable_spectral
        frame["stable_lambertw"] = self.stable_lambertw
        frame["delay_margin_s"] = self.margin
        return frame


def stability_census(catalogue: ParameterCatalogue, delay: float = 0.3) -> StabilityCensus:
    """§3.2: stable sets without delay (Routh-Hurwitz) and at ``delay`` by both methods."""
    return StabilityCensus(
        delay=float(delay),
        stable_without_delay=stable_without_delay(catalogue),
        stable_spectral=stability_spectral(catalogue, delay).stable,
        stable_lambertw=stability_lambertw(catalogue, delay).stable,
        margin=delay_margin(catalogue).margin,
    )


def stability_pair(catalogue: ParameterCatalogue, margin: np.ndarray) -> tuple[int | None, int]:
    """§3.2 (Fig. 4): a set that loses stability between θ = 0.1 and 0.2 s and one that keeps it.

    The first is the set with margin in (0.1, 0.2) s nearest 0.15 s (``None`` when no
    set has one); the second the set with margin > 0.3 s nearest the catalogue's
    median set (in log gains), or the largest margin when none exceeds 0.3 s.
    """
    losing = np.flatnonzero((margin > 0.1) & (margin < 0.2))
    loses = int(losing[np.argmin(np.abs(margin[losing] - 0.15))]) if losing.size else None
    keeping = np.flatnonzero(margin > 0.3)
    if not keeping.size:
        return loses, int(np.argmax(margin))
    logs = np.stack([np.log(catalogue.ks), np.log(catalogue.kv), catalogue.ka], axis=-1)
    distance = np.linalg.norm(logs[keeping] - np.median(logs, axis=0), axis=-1)
    return loses, int(keeping[np.argmin(distance)])


def spacing_deviation_runs(
    base: Scenario, catalogue: ParameterCatalogue, sets: Sequence[int], delays: Sequence[float]
) -> pd.DataFrame:
    """§3.2 (Fig. 4): the spacing deviation Δs(t) = s - (v_f τ + l0) to the cut-in vehicle.

    Returns
    -------
    pandas.DataFrame
        Columns ``set``, ``delay_s``, ``t_s``, ``spacing_deviation_m`` (for t ≥ 0 on ``base``'s grid).
    """
    frames = []
    for m in sets:
        params = catalogue.params(m)
        for delay in delays:
            sol = solve(_with_sensing(replace(base, controller=params), float(delay), 0.0))
            after = sol.t >= 0
            spacing = sol.cutin_position - sol.follower_position
            desired = sol.follower_speed * params.time_gap + params.standstill
            frames.append(
                pd.DataFrame(
                    {
                        "set": m,
                        "delay_s": float(delay),
                        "t_s": sol.t[after],
                        "spacing_deviation_m": (spacing - desired)[after],
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


# --------------------------------------------------------------------------- §3.3


def grid_conditions(base: Scenario, grid: str, values: Sequence[float]) -> InitialConditions:
    """The §3.3 grids on ``base``'s follower speed.

    ``grid="cutin"``: (Δs_c, Δv_c) = every pair of ``-|values|`` with Δs_l = Δv_l = 5;
    ``grid="leader"``: (Δs_l, Δv_l) = every pair of ``|values|`` with Δs_c = Δv_c = -5.
    Condition ``g = i·n + j`` has spacing deviation ``i`` and speed difference ``j``.
    """
    v = np.abs(np.asarray(values, dtype=float))
    s, d = np.meshgrid(v, v, indexing="ij")
    s, d = s.ravel(), d.ravel()
    if grid == "cutin":
        return InitialConditions(base.follower_speed, 5.0, 5.0, -s, -d)
    if grid == "leader":
        return InitialConditions(base.follower_speed, s, d, -5.0, -5.0)
    raise ValueError(f"grid must be 'cutin' or 'leader', got {grid!r}")


def _pooled_rows(anticipated, plain, p, conditions, grid, extra) -> list[dict]:
    rows = []
    for g in range(len(conditions)):
        m = StochasticMeasures.from_outcomes(anticipated, plain, p, g)
        spacing, speed = (
            (conditions.cutin_spacing_deviation[g], conditions.cutin_speed_difference[g])
            if grid == "cutin"
            else (conditions.leader_spacing_deviation[g], conditions.leader_speed_difference[g])
        )
        rows.append(
            {
                **extra,
                "spacing_deviation_m": float(spacing),
                "speed_difference_mps": float(speed),
                "collision_probability": m.collision_probability,
                "mean_inverse_ttc_per_s": m.mean_inverse_ttc,
            }
        )
    return rows


def grid_experiment(
    base: Scenario,
    catalogue: ParameterCatalogue,
    grid: str,
    values: Sequence[float],
    responses: Sequence[tuple[str, ResponseParams]],
    configurations: Sequence[tuple[float, float]] = GRID_CONFIGURATIONS,
    progress: Progress = None,
) -> pd.DataFrame:
    """§3.3: collision probability on one grid for every response × (θ, φ).

    Returns
    -------
    pandas.DataFrame
        One row per response, (θ, φ) and cell: ``grid``, ``response``, ``delay_s``,
        ``anticipation_s``, ``spacing_deviation_m``, ``speed_difference_mps`` (the
        grid's own axes: the cut-in's or the leader's), ``collision_probability``,
        ``mean_inverse_ttc_per_s``, ``reduction_vs_no_anticipation`` (relative change
        against φ = 0 at the same θ and cell; NaN where φ = 0 or that is 0).
    """
    conditions = grid_conditions(base, grid, values)
    needed = list(dict.fromkeys([*configurations, *((d, 0.0) for d, _ in configurations)]))
    p = base.sensing.prediction_accuracy
    rows = []
    for label, response in responses:
        if progress is not None:
            progress(
                f"{grid} grid: {label}, {len(needed)} (θ, φ) × {len(conditions)} cells × {len(catalogue)} sets"
            )
        sensings = [SensingParams(delay=d, anticipation=a, prediction_accuracy=p) for d, a in needed]
        results = dict(
            zip(
                needed,
                evaluate_configurations(replace(base, response=response), catalogue, conditions, sensings),
            )
        )
        for d, a in configurations:
            extra = {"grid": grid, "response": label, "delay_s": d, "anticipation_s": a}
            rows += _pooled_rows(results[d, a], results[d, 0.0], p, conditions, grid, extra)
    frame = pd.DataFrame(rows)
    keys = ["response", "delay_s", "spacing_deviation_m", "speed_difference_mps"]
    plain = frame[frame.anticipation_s == 0].set_index(keys).collision_probability
    reference = plain.reindex(pd.MultiIndex.from_frame(frame[keys])).to_numpy()
    with np.errstate(divide="ignore", invalid="ignore"):
        change = (frame.collision_probability.to_numpy() - reference) / reference
    frame["reduction_vs_no_anticipation"] = np.where(
        (frame.anticipation_s > 0) & (reference > 0), change, np.nan
    )
    return frame


def grid_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """Per grid, response and (θ, φ): the grid's mean, largest and corner collision probability.

    The corner is the grid's most severe cell: Δs_c = Δv_c = -5 on the cut-in grid,
    Δs_l = Δv_l = 5 on the leader grid (both are the same cut-in).
    """
    rows = []
    for (grid, response, d, a), cells in frame.groupby(
        ["grid", "response", "delay_s", "anticipation_s"], sort=False
    ):
        corner = cells[(cells.spacing_deviation_m.abs() == 5) & (cells.speed_difference_mps.abs() == 5)]
        rows.append(
            {
                "grid": grid,
                "response": response,
                "delay_s": d,
                "anticipation_s": a,
                "mean_collision_probability": float(cells.collision_probability.mean()),
                "max_collision_probability": float(cells.collision_probability.max()),
                "corner_collision_probability": float(corner.collision_probability.iloc[0]),
                "corner_reduction": float(corner.reduction_vs_no_anticipation.iloc[0]),
            }
        )
    return pd.DataFrame(rows)


def high_risk_runs(
    base: Scenario, anticipations: Sequence[float] = (0.0, 0.3, 0.6)
) -> dict[float, AnalyticSolution]:
    """§3.3 (Fig. 10): ``base`` (the grids' corner, the example set) at its delay for each φ (s)."""
    return {float(a): solve(_with_sensing(base, base.sensing.delay, float(a))) for a in anticipations}


# --------------------------------------------------------------------------- §3.4


def _acting_pairs(base: Scenario, delays: Sequence[float], anticipations: Sequence[float]) -> dict:
    """(θ, φ) -> (θ, φ acting): a switch before the run's start acts at the start."""
    return {
        (float(d), float(a)): (
            float(d),
            round(
                SensingParams(delay=float(d), anticipation=float(a)).effective_anticipation(base.time.start),
                9,
            ),
        )
        for d in delays
        for a in anticipations
    }


def manoeuvre_surface(
    base: Scenario,
    catalogue: ParameterCatalogue,
    manoeuvres: dict[str, Scenario],
    delays: Sequence[float],
    anticipations: Sequence[float],
    responses: Sequence[tuple[str, ResponseParams]],
    accuracy: float = MANOEUVRE_ACCURACY,
    progress: Progress = None,
) -> tuple[pd.DataFrame, dict]:
    """§3.4 (Fig. 11): collision probability over θ × φ for each manoeuvre and response.

    Anticipations that act alike (φ ≥ θ - t_start) are computed once.

    Returns
    -------
    pandas.DataFrame
        One row per manoeuvre, response, θ, φ: ``manoeuvre``, ``response``, ``delay_s``,
        ``anticipation_s``, ``effective_anticipation_s``, ``collision_probability``,
        ``mean_inverse_ttc_per_s`` (with prediction accuracy ``accuracy``).
    dict
        (manoeuvre, response, θ, φ acting) -> :class:`StochasticMeasures`, for the 1/TTC distributions.
    """
    acting = _acting_pairs(base, delays, anticipations)
    needed = list(dict.fromkeys([*acting.values(), *((d, 0.0) for d in map(float, delays))]))
    rows, measures = [], {}
    for name, scenario in manoeuvres.items():
        for label, response in responses:
            if progress is not None:
                progress(f"manoeuvres: {name}, {label}, {len(needed)} (θ, φ) × {len(catalogue)} sets")
            sensings = [
                SensingParams(delay=d, anticipation=a, prediction_accuracy=accuracy) for d, a in needed
            ]
            results = dict(
                zip(
                    needed,
                    evaluate_configurations(replace(scenario, response=response), catalogue, None, sensings),
                )
            )
            for (d, a), (_, a_acting) in acting.items():
                m = StochasticMeasures.from_outcomes(results[d, a_acting], results[d, 0.0], accuracy)
                measures[name, label, d, a_acting] = m
                rows.append(
                    {
                        "manoeuvre": name,
                        "response": label,
                        "delay_s": d,
                        "anticipation_s": a,
                        "effective_anticipation_s": a_acting,
                        "collision_probability": m.collision_probability,
                        "mean_inverse_ttc_per_s": m.mean_inverse_ttc,
                    }
                )
    return pd.DataFrame(rows), measures


def inverse_ttc_distribution(measures: dict, gamma: np.ndarray) -> pd.DataFrame:
    """§3.4 (Fig. 12): the CDF ``C(γ) = P(1/t* ≤ γ)`` of every entry of :func:`manoeuvre_surface`'s dict.

    Returns
    -------
    pandas.DataFrame
        Columns ``manoeuvre``, ``response``, ``delay_s``, ``anticipation_s`` (acting),
        ``inverse_ttc_per_s`` (γ), ``cdf``.
    """
    gamma = np.asarray(gamma, dtype=float)
    frames = [
        pd.DataFrame(
            {
                "manoeuvre": name,
                "response": label,
                "delay_s": d,
                "anticipation_s": a,
                "inverse_ttc_per_s": gamma,
                "cdf": m.cdf(gamma),
            }
        )
        for (name, label, d, a), m in measures.items()
    ]
    return pd.concat(frames, ignore_index=True)


# --------------------------------------------------------------------------- one catalogue, every experiment


@dataclass(frozen=True)
class StudyPlan:
    """The grids of :func:`run_study`.

    Attributes
    ----------
    grid_values : tuple of float
        |Δs|, |Δv| on both §3.3 grids (m, m/s); must contain 0, 3 and 5 (the claims' cells).
    surface_delays, surface_anticipations : tuple of float
        θ and φ (s) of the §3.4 surface; the delays must contain 0.1, 0.2 and 0.3, the anticipations 0.
    needed_delays : tuple of float
        θ (s) at which the anticipation needed to remove the risk is computed.
    needed_risk : float
        The risk ε that counts as removed (collision probability ≤ ε).
    needed_scan_step : float
        φ scan step (s) of :func:`analysis.measures.envelope.anticipation_needed`.
    spacing_horizon : float
        ``time.end`` (s) of the Fig. 4 runs.
    high_risk_horizon : float
        ``time.end`` (s) of the Fig. 10 runs (the study's collision is near 5 s).
    n_sets : int or None
        First ``n_sets`` sets of each catalogue (None: all).
    """

    grid_values: tuple[float, ...]
    surface_delays: tuple[float, ...]
    surface_anticipations: tuple[float, ...]
    needed_delays: tuple[float, ...] = (0.1, 0.2)
    needed_risk: float = 0.01
    needed_scan_step: float = 0.05
    spacing_horizon: float = 8.0
    high_risk_horizon: float = 10.0
    n_sets: int | None = None


def _grid(stop: float, step: float) -> tuple[float, ...]:
    return tuple(round(step * k, 9) for k in range(int(round(stop / step)) + 1))


#: The study's grids: steps 0.5 on the §3.3 grids and 0.1 s on the §3.4 surface.
FULL_STUDY_PLAN = StudyPlan(
    grid_values=_grid(5.0, 0.5),
    surface_delays=_grid(0.3, 0.1),
    surface_anticipations=_grid(2.0, 0.1),
)

#: Coarser grids and 20 sets: the same code paths in seconds.
QUICK_STUDY_PLAN = StudyPlan(
    grid_values=(0.0, 1.0, 3.0, 5.0),
    surface_delays=_grid(0.3, 0.1),
    surface_anticipations=(0.0, 0.6, 2.0),
    needed_scan_step=0.1,
    n_sets=20,
)

#: γ (1/s) of the 1/TTC distributions.
INVERSE_TTC_GRID = tuple(round(0.02 * k, 9) for k in range(101))


def _horizon(s: Scenario, end: float) -> Scenario:
    return replace(s, time=replace(s.time, end=end))


def run_study(
    cutin: Scenario,
    default_case: Scenario,
    catalogue: ParameterCatalogue,
    plan: StudyPlan,
    responses: Sequence[tuple[str, ResponseParams]],
    needed_response: tuple[str, ResponseParams],
    progress: Progress = None,
    timings: dict[str, float] | None = None,
    clock: Callable[[], float] | None = None,
) -> dict:
    """Every experiment of §3.1-§3.4 for one catalogue.

    Parameters
    ----------
    cutin : Scenario
        The aggressive cut-in (Δs_c = Δv_c = -5, Δs_l = Δv_l = 5, the cut-in's dip): the
        grids' corner, the base of the §3.4 manoeuvres, the Fig. 10 case.
    default_case : Scenario
        The study's default cut-in with the example set (§3.1, Fig. 4).
    catalogue : ParameterCatalogue
    plan : StudyPlan
    responses : sequence of (label, ResponseParams)
        The responses of the grids and the surface.
    needed_response : (label, ResponseParams)
        The response of the anticipation-needed search.
    progress : callable, optional
    timings : dict, optional
        Filled with the wall time (s) of each part, measured by ``clock``.

    Returns
    -------
    dict
        ``followers`` (§3.1 runs), ``census``, ``pair``, ``spacing`` (§3.2), ``grids``,
        ``grid_summary``, ``high_risk`` (label -> φ -> run) (§3.3), ``surface``,
        ``inverse_ttc``, ``needed`` (manoeuvre -> :class:`analysis.measures.envelope.AnticipationNeeded`) (§3.4).
    """
    from analysis.measures.envelope import anticipation_needed, study_manoeuvres

    if plan.n_sets is not None and plan.n_sets < len(catalogue):
        catalogue = catalogue.subset(slice(0, plan.n_sets))
    out: dict = {}
    marks = [clock() if clock else 0.0]

    def lap(name: str) -> None:
        if clock is not None and timings is not None:
            marks.append(clock())
            timings[name] = marks[-1] - marks[-2]

    out["followers"] = three_followers(default_case)
    lap("3.1 followers")
    out["census"] = census = stability_census(catalogue, 0.3)
    out["pair"] = pair = stability_pair(catalogue, census.margin)
    shown = [m for m in pair if m is not None]
    fig4 = replace(_horizon(default_case, plan.spacing_horizon), cutin=replace(default_case.cutin, accel=()))
    out["spacing"] = spacing_deviation_runs(fig4, catalogue, shown, (0.1, 0.2, 0.3))
    lap("3.2 stability")
    grids = [
        grid_experiment(cutin, catalogue, g, plan.grid_values, responses, progress=progress)
        for g in ("cutin", "leader")
    ]
    out["grids"] = pd.concat(grids, ignore_index=True)
    out["grid_summary"] = grid_summary(out["grids"])
    high = _horizon(cutin, plan.high_risk_horizon)
    out["high_risk"] = {label: high_risk_runs(replace(high, response=r)) for label, r in responses}
    lap("3.3 grids")
    manoeuvres = study_manoeuvres(cutin)
    out["surface"], measures = manoeuvre_surface(
        cutin,
        catalogue,
        manoeuvres,
        plan.surface_delays,
        plan.surface_anticipations,
        responses,
        progress=progress,
    )
    shown_cdf = {
        k: m for k, m in measures.items() if k[2] in (0.0, 0.3) and (k[3] in (0.0, 0.6) or k[3] == k[2] + 1)
    }
    out["inverse_ttc"] = inverse_ttc_distribution(shown_cdf, np.asarray(INVERSE_TTC_GRID))
    lap("3.4 surface")
    label, response = needed_response
    if progress is not None:
        progress(f"anticipation needed: 4 manoeuvres × θ = {plan.needed_delays}, {label}")
    out["needed"] = {
        name: anticipation_needed(
            replace(s, response=response),
            catalogue,
            plan.needed_delays,
            risk=plan.needed_risk,
            prediction_accuracies=(MANOEUVRE_ACCURACY,),
            scan_step=plan.needed_scan_step,
        )
        for name, s in manoeuvres.items()
    }
    lap("3.4 anticipation needed")
    out["n_sets"] = len(catalogue)
    return out
