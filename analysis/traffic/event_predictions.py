"""The study's surrogate safety measure per traffic cut-in, from its initial state alone (prediction b).

Each event of :func:`analysis.traffic.events.extract_events` gives the study's initial
state at ``t^l``: follower speed, ``Δs_l``, ``Δv_l``, ``Δs_c``, ``Δv_c``. The
prediction puts that state into the study's three-vehicle cut-in with the
study's assumed manoeuvre and asks the exact engine
(:func:`analysis.engine.exact.evaluate_catalogue`) what happens:

* the leader keeps its speed; the cut-in vehicle makes the study's velocity
  dip (:data:`VELOCITY_DIP`: −2 m/s² for 2 s from the cut-in, then +2 m/s²
  for 3 s; ``cutin_manoeuvre="constant"`` keeps its speed instead);
* the follower switches to the cut-in vehicle at ``θ - φ`` and either keeps
  its feedback law (``linear``) or demands its braking bound u_b
  (``max-braking``, the study's worst case).

Two predictions per event, both vectorized over events:

* with the follower's own parameter set: collision, TTC ``t*``, ``1/t*`` and
  the minimum gap (columns ``predicted_*``);
* over a catalogue of M sets (the study's stochastic SSM): ``P(collision)``
  and ``E[1/t*]`` (``predicted_collision_probability``,
  ``predicted_mean_inverse_ttc``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from acc_controller.catalogue import CATALOGUE_COLUMNS, ParameterCatalogue
from acc_controller.parameters import ResponseParams, SensingParams, VehicleParams
from acc_controller.validation import ParameterError
from analysis.engine.exact import InitialConditions, evaluate_catalogue
from analysis.engine.outcome import inverse_ttc
from sumo_scenarios.scenario import Manoeuvre, Scenario, TimeGrid

__all__ = [
    "VELOCITY_DIP",
    "CUTIN_MANOEUVRES",
    "PREDICTION_COLUMNS",
    "prediction_scenario",
    "event_conditions",
    "predict_events",
]

#: The study's cut-in manoeuvre (piecewise-constant acceleration ``[[t_from, a], ...]``, paper time).
VELOCITY_DIP = ((0.0, -2.0), (2.0, 2.0), (5.0, 0.0))
#: Cut-in manoeuvres a prediction may assume.
CUTIN_MANOEUVRES = {"dip": VELOCITY_DIP, "constant": ()}
#: Columns :func:`predict_events` returns.
PREDICTION_COLUMNS = (
    "predicted",
    "predicted_collision",
    "predicted_ttc",
    "predicted_inverse_ttc",
    "predicted_min_gap",
    "predicted_collision_probability",
    "predicted_mean_inverse_ttc",
)
_STATE = (
    "follower_speed",
    "leader_spacing_deviation",
    "leader_speed_difference",
    "cutin_spacing_deviation",
    "cutin_speed_difference",
)


def prediction_scenario(
    sensing: SensingParams,
    response: ResponseParams,
    *,
    cutin_manoeuvre: str = "dip",
    before: float = 1.0,
    horizon: float = 5.0,
    length: float = 3.0,
) -> Scenario:
    """The study's cut-in from ``t^l = -before`` to ``horizon`` (s) with the assumed manoeuvre.

    Examples
    --------
    >>> from acc_controller.parameters import ResponseParams, SensingParams
    >>> from analysis.traffic.event_predictions import prediction_scenario
    >>> s = prediction_scenario(SensingParams(delay=0.3), ResponseParams())
    >>> s.time.start, s.time.end, s.cutin.accel
    (-1.0, 5.0, ((0.0, -2.0), (2.0, 2.0)))
    """
    if cutin_manoeuvre not in CUTIN_MANOEUVRES:
        raise ParameterError(
            f"cutin_manoeuvre must be one of {', '.join(CUTIN_MANOEUVRES)}, got {cutin_manoeuvre!r}"
        )
    accel = tuple(p for p in CUTIN_MANOEUVRES[cutin_manoeuvre] if p[0] < horizon)
    return Scenario(
        name="traffic-cut-in",
        time=TimeGrid(start=-float(before), end=float(horizon), step=0.1),
        cutin=Manoeuvre(accel=accel),
        sensing=SensingParams(delay=sensing.delay, anticipation=sensing.anticipation),
        response=response,
        vehicle=VehicleParams(length=length),
    )


def event_conditions(events: pd.DataFrame) -> tuple[InitialConditions, np.ndarray]:
    """The events' initial states as :class:`~analysis.engine.exact.InitialConditions`, and which events have one.

    An event whose state at ``t^l`` is incomplete (no leader sensed, records
    missing) has none; only the others are in the conditions.
    """
    values = (
        np.column_stack([events[c].to_numpy(dtype=float) for c in _STATE])
        if len(events)
        else np.zeros((0, 5))
    )
    ok = np.isfinite(values).all(axis=1)
    return InitialConditions(*(values[ok, k] for k in range(5))), ok


def predict_events(
    events: pd.DataFrame,
    scenario: Scenario,
    catalogue: ParameterCatalogue | None = None,
) -> pd.DataFrame:
    """The study's SSM for every event, with the follower's set and over ``catalogue``.

    Parameters
    ----------
    events : pandas.DataFrame
        :func:`analysis.traffic.events.extract_events`' table (initial states and the
        follower's parameters :data:`~acc_controller.catalogue.CATALOGUE_COLUMNS`).
    scenario : Scenario
        :func:`prediction_scenario`: horizon, manoeuvre, sensing and response.
    catalogue : ParameterCatalogue, optional
        The sets of the stochastic measure; without it those columns are NaN.

    Returns
    -------
    pandas.DataFrame
        :data:`PREDICTION_COLUMNS`, one row per event (same index): ``predicted``
        (an initial state was available), the follower's set's collision, TTC
        (s after the cut-in, NaN without), ``1/t*`` (1/s, 0 without, ``inf`` at
        once) and minimum gap (m); the catalogue's P(collision) and ``E[1/t*]``.

    Examples
    --------
    The study's aggressive case (Δs_c = Δv_c = −5, Δs_l = Δv_l = 5) at 20 m/s with the
    example controller, θ = 0.3 s: no collision for this set (as ``cutin-acc analytic
    aggressive``, min gap 2.29 m), and the catalogue's P(collision) of the study's case:

    >>> import pandas as pd
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
    >>> from analysis.traffic.event_predictions import prediction_scenario, predict_events
    >>> row = {"follower_speed": 20.0, "leader_spacing_deviation": 5.0, "leader_speed_difference": 5.0,
    ...        "cutin_spacing_deviation": -5.0, "cutin_speed_difference": -5.0,
    ...        **{c: getattr(EXAMPLE_CONTROLLER, c) for c in ("ks", "kv", "ka", "lag", "time_gap", "standstill")}}
    >>> p = predict_events(pd.DataFrame([row]), prediction_scenario(SensingParams(delay=0.3), ResponseParams()))
    >>> bool(p.predicted_collision[0]), round(float(p.predicted_min_gap[0]), 4)
    (False, 2.2924)
    """
    out = pd.DataFrame(index=events.index)
    out["predicted"] = False
    out["predicted_collision"] = False
    for c in PREDICTION_COLUMNS[2:]:
        out[c] = np.nan
    if len(events) == 0:
        return out
    conditions, ok = event_conditions(events)
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return out
    missing = [c for c in CATALOGUE_COLUMNS if c not in events.columns]
    if missing:
        raise ParameterError(f"events lack the follower's parameters {missing}")
    sets = events[list(CATALOGUE_COLUMNS)].to_numpy(dtype=float)[rows]
    unique, which = np.unique(sets, axis=0, return_inverse=True)
    which = which.ravel()
    own = ParameterCatalogue(**{c: unique[:, k] for k, c in enumerate(CATALOGUE_COLUMNS)})
    collision = np.zeros(rows.size, dtype=bool)
    ttc = np.full(rows.size, np.nan)
    min_gap = np.full(rows.size, np.nan)
    over = evaluate_catalogue(scenario, catalogue, conditions) if catalogue is not None else None
    in_catalogue = _rows_in(unique, catalogue) if catalogue is not None else None
    if in_catalogue is not None and (in_catalogue >= 0).all():
        # every follower drives a catalogue set: its own prediction is that set's row
        m = in_catalogue[which]
        cols = np.arange(rows.size)
        collision, ttc, min_gap = over.collision[m, cols], over.ttc[m, cols], over.min_gap[m, cols]
    elif len(own) == 1:
        res = evaluate_catalogue(scenario, own, conditions)
        collision, ttc, min_gap = res.collision[0], res.ttc[0], res.min_gap[0]
    else:
        for m in range(len(own)):  # one call per set over its events
            sel = np.flatnonzero(which == m)
            sub = InitialConditions(*(getattr(conditions, f)[sel] for f in InitialConditions._fields()))
            res = evaluate_catalogue(scenario, own.subset(np.array([m])), sub)
            collision[sel], ttc[sel], min_gap[sel] = res.collision[0], res.ttc[0], res.min_gap[0]
    idx = events.index[rows]
    out.loc[idx, "predicted"] = True
    out.loc[idx, "predicted_collision"] = collision
    out.loc[idx, "predicted_ttc"] = ttc
    out.loc[idx, "predicted_inverse_ttc"] = inverse_ttc(ttc)
    out.loc[idx, "predicted_min_gap"] = min_gap
    if over is not None:
        inv = inverse_ttc(over.ttc)
        out.loc[idx, "predicted_collision_probability"] = over.collision.mean(axis=0)
        with np.errstate(invalid="ignore"):
            out.loc[idx, "predicted_mean_inverse_ttc"] = inv.mean(axis=0)
    return out


def _rows_in(sets: np.ndarray, catalogue: ParameterCatalogue) -> np.ndarray:
    """Row of ``catalogue`` equal to each of ``sets`` (columns :data:`CATALOGUE_COLUMNS`), -1 if none."""
    table = np.column_stack([getattr(catalogue, c) for c in CATALOGUE_COLUMNS])
    equal = (sets[:, None, :] == table[None, :, :]).all(axis=-1)
    return np.where(equal.any(axis=1), np.argmax(equal, axis=1), -1)
