"""Anticipation: when the follower's sensor switches to a vehicle that cuts in.

Without anticipation the sensor reports the cut-in vehicle once it is in the
follower's lane (paper time 0). With anticipation φ it reports it from
``-φ`` on (docs/design.md §2.1). Two predictors decide when that happens; both are
pure numpy and never talk to a simulator (the runner collects what they
need).

Scheduled predictor (:class:`ScheduledPredictor`)
    Knows the scripted cut-in time ``t_c`` of every event (the study's
    assumption). With prediction accuracy ``p`` a seeded
    :class:`numpy.random.Generator` decides which events are predicted: a
    predicted event switches the sensor at ``t_c - φ``, a missed one at
    ``t_c`` (no anticipation), so a fraction ``1 - p`` of events is missed
    on average. It foresees any lane change, instant or gradual, because it
    is told when it happens; it models a perfect intent-recognition system
    with a known failure rate, not a sensor.

Intent-based predictor (:class:`IntentPredictor`)
    Sees only what a sensor could: for each leader in an adjacent lane its
    longitudinal spacing, the distance of its centre to the boundary with
    the follower's lane, its lateral speed towards that lane and whether its
    turn signal points that way (SUMO: ``getNeighbors``,
    ``getLateralLanePosition``, ``getLateralSpeed``, ``getSignals``). It
    predicts a cut-in when the vehicle moves towards the follower's lane at
    ``>= min_lateral_speed`` and, extrapolating that lateral speed, its
    centre crosses the boundary within the horizon φ.

    What it can foresee: a gradual lane change (SUMO's
    ``--lanechange.duration`` D, constant lateral speed), from its first
    step of lateral motion; with φ ≤ D/2 it switches at ``-φ`` (to within one
    step), with φ > D/2 at ``-D/2``, the start of the motion. The
    extrapolation is exact for constant lateral speed.

    What it cannot foresee: an instant lane change (SUMO's default model
    moves the vehicle in one step, with neither lateral motion nor a turn
    signal beforehand), so it behaves like φ = 0 there; a manoeuvre that
    starts later than φ before the crossing (it switches at the start); the
    timing of a turn signal without lateral motion (a signal carries intent,
    not time: with ``require_signal=True`` it only gates predictions). Under
    a sublane model with varying lateral speed the extrapolation is
    approximate, and a vehicle drifting towards the boundary inside its own
    lane is a false alarm unless ``require_signal=True``.
"""

from __future__ import annotations

import numpy as np

from acc_controller.validation import ParameterError, require_in_range, require_nonnegative

__all__ = ["ScheduledPredictor", "IntentPredictor", "single_cutin_predicted"]


class ScheduledPredictor:
    """Switch the sensor φ before each scripted cut-in, missing a fraction ``1 - p`` of events.

    Parameters
    ----------
    anticipation : float
        φ (s), ``>= 0``.
    prediction_accuracy : float
        p in [0, 1]: the probability that an event is predicted.
    rng : numpy.random.Generator
        Decides which events are predicted; pass a generator made from a
        recorded seed (``numpy.random.default_rng(seed)``).

    Examples
    --------
    >>> import numpy as np
    >>> predictor = ScheduledPredictor(0.6, 1.0, np.random.default_rng(0))
    >>> switch, predicted = predictor.switch_times(np.array([0.0, 10.0]))
    >>> switch.tolist(), predicted.tolist()
    ([-0.6, 9.4], [True, True])
    """

    def __init__(self, anticipation: float, prediction_accuracy: float, rng: np.random.Generator) -> None:
        self.anticipation = require_nonnegative("anticipation", anticipation, "s")
        self.prediction_accuracy = require_in_range("prediction_accuracy", prediction_accuracy, 0.0, 1.0)
        if not isinstance(rng, np.random.Generator):
            raise ParameterError(f"rng must be a numpy.random.Generator, got {rng!r}")
        self.rng = rng

    def draw(self, n_events: int) -> np.ndarray:
        """Which of ``n_events`` events are predicted, shape ``(n_events,)`` of bool.

        ``p = 1`` predicts all and ``p = 0`` none without consuming random
        numbers; otherwise one uniform draw per event, predicted when
        ``< p``.
        """
        if self.prediction_accuracy == 1.0:
            return np.ones(n_events, dtype=bool)
        if self.prediction_accuracy == 0.0:
            return np.zeros(n_events, dtype=bool)
        return self.rng.random(n_events) < self.prediction_accuracy

    def switch_times(self, cutin_times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """When the sensor switches to each cut-in vehicle.

        Parameters
        ----------
        cutin_times : ndarray, shape (n,)
            Times (s) at which the cut-in vehicles enter the follower's lane.

        Returns
        -------
        switch_times : ndarray, shape (n,)
            ``t_c - φ`` for predicted events, ``t_c`` for missed ones.
        predicted : ndarray of bool, shape (n,)
        """
        cutin_times = np.atleast_1d(np.asarray(cutin_times, dtype=float))
        predicted = self.draw(cutin_times.shape[0])
        return np.where(predicted, cutin_times - self.anticipation, cutin_times), predicted


class IntentPredictor:
    """Predict cut-ins of adjacent-lane leaders from their lateral motion.

    Parameters
    ----------
    horizon : float
        φ (s), ``>= 0``: predict a cut-in whose boundary crossing is at most
        φ ahead. ``0`` never predicts (the sensor waits for the lane change).
    min_lateral_speed : float
        Lateral speed (m/s) towards the follower's lane below which a vehicle
        counts as not changing lanes (filters lateral jitter). Default 0.1.
    require_signal : bool
        Count only vehicles whose turn signal points to the follower's lane.

    Notes
    -----
    Arrays are one entry per (follower, candidate) pair, shape ``(k,)``. The
    predicted crossing time is ``boundary_distance / lateral_speed``.
    """

    def __init__(self, horizon: float, min_lateral_speed: float = 0.1, require_signal: bool = False) -> None:
        self.horizon = require_nonnegative("horizon", horizon, "s")
        if not min_lateral_speed > 0:
            raise ParameterError(f"min_lateral_speed must be > 0 m/s, got {min_lateral_speed!r}")
        self.min_lateral_speed = float(min_lateral_speed)
        self.require_signal = bool(require_signal)

    def time_to_boundary(self, boundary_distance: np.ndarray, lateral_speed: np.ndarray) -> np.ndarray:
        """Predicted time (s) until the candidate's centre crosses into the follower's lane.

        Parameters
        ----------
        boundary_distance : ndarray, shape (k,)
            Distance (m) from the candidate's centre to the lane boundary,
            positive while it is still in its own lane.
        lateral_speed : ndarray, shape (k,)
            Lateral speed (m/s) towards the follower's lane.

        Returns
        -------
        ndarray, shape (k,)
            ``inf`` where the candidate does not move towards the lane fast
            enough; 0 where it is already across.
        """
        distance = np.asarray(boundary_distance, dtype=float)
        speed = np.asarray(lateral_speed, dtype=float)
        moving = speed >= self.min_lateral_speed
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(moving, np.maximum(distance, 0.0) / np.where(moving, speed, 1.0), np.inf)
        return t

    def predict(
        self,
        spacing: np.ndarray,
        boundary_distance: np.ndarray,
        lateral_speed: np.ndarray,
        signalling: np.ndarray,
        current_spacing: np.ndarray,
    ) -> np.ndarray:
        """Whether each candidate is predicted to cut in within the horizon.

        Parameters
        ----------
        spacing : ndarray, shape (k,)
            Front-to-front spacing (m) from the follower to the candidate.
        boundary_distance, lateral_speed : ndarray, shape (k,)
            See :meth:`time_to_boundary`.
        signalling : ndarray of bool, shape (k,)
            Turn signal towards the follower's lane.
        current_spacing : ndarray, shape (k,)
            Spacing (m) to the follower's current target (``inf`` if none):
            only a candidate in front of the follower and closer than its
            current target is a cut-in.

        Returns
        -------
        ndarray of bool, shape (k,)
        """
        if self.horizon == 0.0:
            return np.zeros(np.shape(spacing), dtype=bool)
        spacing = np.asarray(spacing, dtype=float)
        t = self.time_to_boundary(boundary_distance, lateral_speed)
        ok = (t <= self.horizon) & (spacing > 0) & (spacing < np.asarray(current_spacing, dtype=float))
        if self.require_signal:
            ok &= np.asarray(signalling, dtype=bool)
        return ok


def single_cutin_predicted(anticipation: float, prediction_accuracy: float, seed: int) -> bool:
    """Whether the one cut-in of a single run is predicted.

    The first draw of a :class:`ScheduledPredictor` seeded with ``seed``: what
    :meth:`runner.sumo.plugin.AccPlugin.schedule_cutin` draws in ``cutin-acc run
    --seed SEED``, so that an analytic run with the same seed anticipates (or
    not) the same cut-in.

    Examples
    --------
    >>> single_cutin_predicted(0.6, 1.0, seed=0), single_cutin_predicted(0.6, 0.0, seed=0)
    (True, False)
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    predictor = ScheduledPredictor(anticipation, prediction_accuracy, np.random.default_rng(seed))
    return bool(predictor.draw(1)[0])
