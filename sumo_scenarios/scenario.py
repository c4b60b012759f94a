"""The cut-in scenario: pure data, validated on construction.

A scenario holds everything both engines need: the time grid (paper time, the
cut-in at t = 0), the follower's initial speed, the original leader's and the
cut-in vehicle's initial states relative to the follower's equilibrium and
their piecewise-constant accelerations, and the follower's controller, sensor,
response and vehicle parameters. See docs/design.md §4.1 for the file format.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from acc_controller.anticipation import single_cutin_predicted
from acc_controller.parameters import (
    EXAMPLE_CONTROLLER,
    ControllerParams,
    ResponseParams,
    SensingParams,
    VehicleParams,
)
from acc_controller.validation import ParameterError, require_positive, require_real

__all__ = ["TimeGrid", "Manoeuvre", "Scenario", "accel_profile"]


#: Longest run (s): a cut-in plays out in seconds and the follower settles within a minute;
#: the analytic kernel's memory grows with the horizon (5.8 GB for the 334-set catalogue at 600 s).
MAX_HORIZON_S = 300.0
#: Most steps of a run's time grid.
MAX_STEPS = 1_000_000


@dataclass(frozen=True)
class TimeGrid:
    """Paper time of a run: the cut-in happens at t = 0.

    Parameters
    ----------
    start : float
        Start time t^l (s), usually negative.
    end : float
        End time (s), ``> 0``; ``end - start <=`` :data:`MAX_HORIZON_S`.
    step : float
        Output (and SUMO) step (s), ``> 0``; at most :data:`MAX_STEPS` steps.
    """

    start: float = -1.0
    end: float = 5.0
    step: float = 0.1

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", require_real("start", self.start))
        object.__setattr__(self, "end", require_real("end", self.end))
        object.__setattr__(self, "step", require_positive("step", self.step, "s"))
        if not self.end > self.start:
            raise ParameterError(f"end must be > start ({self.start!r}), got {self.end!r}")
        if not self.start < 0 < self.end:
            raise ParameterError(
                f"start must be < 0 and end > 0 (the cut-in happens at t = 0), got [{self.start!r}, {self.end!r}]"
            )
        if not self.end - self.start <= MAX_HORIZON_S:
            raise ParameterError(
                f"end - start must be <= {MAX_HORIZON_S:g} s (a run's horizon), got {self.end - self.start!r} s"
            )
        if not (self.end - self.start) / self.step <= MAX_STEPS:
            raise ParameterError(
                f"step {self.step!r} s gives {(self.end - self.start) / self.step:.3g} steps over "
                f"[{self.start!r}, {self.end!r}]; at most {MAX_STEPS:,}"
            )

    def times(self) -> np.ndarray:
        """The grid ``start, start + step, ...`` up to ``end`` (inclusive within 1e-9 s)."""
        n = int(np.floor((self.end - self.start) / self.step + 1e-9))
        return self.start + self.step * np.arange(n + 1)


def accel_profile(name: str, value: object) -> tuple[tuple[float, float], ...]:
    """Validate a piecewise-constant acceleration profile ``[[t_from, a], ...]``.

    The acceleration is ``a_k`` from ``t_from_k`` until the next ``t_from``,
    zero before the first entry; entries must be strictly increasing in time.
    Entries before the run's start apply from the start (before the start
    every vehicle drives at constant speed).
    """
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ParameterError(f"{name} must be a list of [t_from, a] pairs, got {value!r}")
    pieces = []
    for k, entry in enumerate(value):
        if isinstance(entry, (str, bytes)) or not hasattr(entry, "__len__") or len(entry) != 2:
            raise ParameterError(f"{name}[{k}] must be a pair [t_from, a], got {entry!r}")
        t_from = require_real(f"{name}[{k}][0] (t_from)", entry[0])
        accel = require_real(f"{name}[{k}][1] (a)", entry[1])
        if pieces and not t_from > pieces[-1][0]:
            raise ParameterError(
                f"{name} times must increase strictly, got {t_from!r} after {pieces[-1][0]!r}"
            )
        pieces.append((t_from, accel))
    return tuple(pieces)


@dataclass(frozen=True)
class Manoeuvre:
    """Initial state and scripted motion of the original leader or the cut-in vehicle.

    Parameters
    ----------
    spacing_deviation : float
        Δs at the start (m): front-to-front spacing to the follower minus the
        follower's desired spacing ``v_f·τ + l0``.
    speed_difference : float
        Δv at the start (m/s): this vehicle's speed minus the follower's.
    accel : tuple of (float, float)
        Piecewise-constant acceleration ``((t_from, a), ...)`` in m/s²; see
        :func:`accel_profile`. Vehicles never reverse: a vehicle whose speed
        reaches 0 stays stopped until its scripted acceleration is positive.
    lane_change : str or float
        Cut-in vehicle only: ``"instant"`` (lane change at t = 0) or the
        duration (s) of the lateral manoeuvre, centred on t = 0 (the
        vehicle's centre crosses the lane boundary at the cut-in).
    """

    spacing_deviation: float = 0.0
    speed_difference: float = 0.0
    accel: tuple[tuple[float, float], ...] = ()
    lane_change: str | float = "instant"

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "spacing_deviation", require_real("spacing_deviation", self.spacing_deviation)
        )
        object.__setattr__(self, "speed_difference", require_real("speed_difference", self.speed_difference))
        object.__setattr__(self, "accel", accel_profile("accel", self.accel))
        if self.lane_change != "instant":
            if isinstance(self.lane_change, str):
                raise ParameterError(
                    f"lane_change must be 'instant' or a duration in s, got {self.lane_change!r}"
                )
            object.__setattr__(self, "lane_change", require_positive("lane_change", self.lane_change, "s"))


@dataclass(frozen=True)
class Scenario:
    """A complete cut-in case (docs/design.md §4.1).

    Parameters
    ----------
    name : str
        Label of the case.
    time : TimeGrid
    follower_speed : float
        Follower speed v_f at the start (m/s), ``> 0``.
    leader, cutin : Manoeuvre
    controller : ControllerParams
    sensing : SensingParams
    response : ResponseParams
    vehicle : VehicleParams
    """

    name: str = "scenario"
    time: TimeGrid = field(default_factory=TimeGrid)
    follower_speed: float = 20.0
    leader: Manoeuvre = field(default_factory=Manoeuvre)
    cutin: Manoeuvre = field(default_factory=Manoeuvre)
    controller: ControllerParams = EXAMPLE_CONTROLLER
    sensing: SensingParams = field(default_factory=SensingParams)
    response: ResponseParams = field(default_factory=ResponseParams)
    vehicle: VehicleParams = field(default_factory=VehicleParams)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "follower_speed", require_positive("follower.speed", self.follower_speed, "m/s")
        )
        for name in ("leader", "cutin"):
            m = getattr(self, name)
            v0 = self.follower_speed + m.speed_difference
            if not v0 >= 0:
                raise ParameterError(f"{name}.speed_difference gives a negative initial speed {v0!r} m/s")
            spacing = self.initial_spacing(name)
            if not spacing - self.vehicle.length > 0:
                raise ParameterError(
                    f"{name}.spacing_deviation {m.spacing_deviation!r} m gives a gap of "
                    f"{spacing - self.vehicle.length:.4g} m at the start (spacing {spacing:.4g} m minus "
                    f"vehicle.length {self.vehicle.length:g} m): the vehicle must start ahead of the follower"
                )
            if isinstance(m.lane_change, float):
                half = 0.5 * m.lane_change
                if not (half <= -self.time.start and half <= self.time.end):
                    raise ParameterError(
                        f"{name}.lane_change of {m.lane_change!r} s does not fit the horizon "
                        f"[{self.time.start!r}, {self.time.end!r}]: the manoeuvre is centred on t = 0"
                    )

    def resolve_prediction(self, seed: int = 0) -> tuple[Scenario, bool]:
        """This scenario with the prediction of its cut-in drawn, as one run makes it.

        With prediction accuracy ``p < 1`` a single run anticipates its cut-in
        with probability ``p`` (:func:`acc_controller.anticipation.single_cutin_predicted`,
        the draw of ``cutin-acc run --seed SEED``). Returns the scenario with
        ``p = 1`` and the anticipation φ if predicted, 0 if not, and whether it was.
        """
        s = self.sensing
        predicted = single_cutin_predicted(s.anticipation, s.prediction_accuracy, seed)
        sensing = SensingParams(s.delay, s.anticipation if predicted else 0.0, 1.0)
        return replace(self, sensing=sensing), predicted

    @property
    def effective_anticipation(self) -> float:
        """The anticipation (s) that acts in this run: ``min(φ, θ - t_start)``.

        See :meth:`acc_controller.parameters.SensingParams.effective_anticipation`
        (1.3 s for θ = 0.3 s and the default start of -1 s). To anticipate
        earlier, start the run earlier: the initial deviations are those at the start.
        """
        return self.sensing.effective_anticipation(self.time.start)

    def initial_spacing(self, which: str) -> float:
        """Front-to-front spacing (m) at the start from the follower to ``leader`` or ``cutin``."""
        m = getattr(self, which)
        c = self.controller
        return m.spacing_deviation + self.follower_speed * c.time_gap + c.standstill
