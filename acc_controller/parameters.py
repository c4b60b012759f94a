"""Parameter objects of the ACC follower, its sensor, its response and vehicle.

All quantities are SI (m, s, m/s, m/s²). The objects are frozen dataclasses
validated on construction; variants are made with :func:`dataclasses.replace`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from acc_controller.validation import (
    require_choice,
    require_in_range,
    require_negative,
    require_nonnegative,
    require_positive,
    require_real,
)

__all__ = [
    "ControllerParams",
    "SensingParams",
    "ResponseParams",
    "VehicleParams",
    "RESPONSE_MODES",
    "DEFAULT_MAX_BRAKING",
    "EXAMPLE_CONTROLLER",
]

RESPONSE_MODES = ("linear", "max-braking")

#: Default braking bound u_b (m/s²) of the ``max-braking`` response. The
#: source study does not state it. ISO 15622 limits ACC deceleration to about
#: -3.5 m/s² above 20 m/s and allows up to -5 m/s² at low speed; the
#: ``max-braking`` response is the study's worst case, so the default is the
#: strongest deceleration an ISO 15622 ACC may command. Every result command
#: accepts another value (``--set response.max_braking=-3.5``).
DEFAULT_MAX_BRAKING = -5.0


@dataclass(frozen=True)
class ControllerParams:
    """Constant-time-gap ACC feedback ``u = ks·Δs + kv·Δv + ka·a_f``.

    Parameters
    ----------
    ks : float
        Spacing-error gain (1/s²).
    kv : float
        Speed-difference gain (1/s).
    ka : float
        Follower-acceleration gain (dimensionless).
    time_gap : float
        Desired time gap τ (s), ``>= 0``.
    standstill : float
        Standstill distance l0 (m), ``>= 0``: the desired front-to-front
        spacing is ``s* = v_f·τ + l0``.
    lag : float
        First-order actuation lag T_L (s), ``> 0``.
    """

    ks: float
    kv: float
    ka: float
    time_gap: float
    standstill: float
    lag: float

    def __post_init__(self) -> None:
        for name in ("ks", "kv", "ka"):
            object.__setattr__(self, name, require_real(name, getattr(self, name)))
        object.__setattr__(self, "time_gap", require_nonnegative("time_gap", self.time_gap, "s"))
        object.__setattr__(self, "standstill", require_nonnegative("standstill", self.standstill, "m"))
        object.__setattr__(self, "lag", require_positive("lag", self.lag, "s"))

    @property
    def gains(self) -> np.ndarray:
        """The feedback row ``K = [ks, kv, ka]``, shape ``(3,)``."""
        return np.array([self.ks, self.kv, self.ka])


@dataclass(frozen=True)
class SensingParams:
    """The follower's sensor.

    Parameters
    ----------
    delay : float
        Sensing delay θ (s), ``>= 0``: the controller acts on measurements
        θ seconds old.
    anticipation : float
        Anticipation φ (s), ``>= 0``: the sensor switches to the cut-in
        vehicle φ seconds before the cut-in (paper time ``-φ``).
    prediction_accuracy : float
        Probability p in [0, 1] that the cut-in is predicted; a fraction
        ``1 - p`` of events gets no anticipation (φ = 0).
    """

    delay: float = 0.0
    anticipation: float = 0.0
    prediction_accuracy: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "delay", require_nonnegative("delay", self.delay, "s"))
        object.__setattr__(self, "anticipation", require_nonnegative("anticipation", self.anticipation, "s"))
        object.__setattr__(
            self,
            "prediction_accuracy",
            require_in_range("prediction_accuracy", self.prediction_accuracy, 0.0, 1.0),
        )

    @property
    def switch_time(self) -> float:
        """Paper time ``θ - φ`` (s) from which the controller acts on the cut-in vehicle."""
        return self.delay - self.anticipation

    def effective_anticipation(self, t_start: float) -> float:
        """The anticipation (s) that acts in a run starting at paper time ``t_start``: ``min(φ, θ - t_start)``.

        A switch before the run's start acts at the start (the sensor reports
        the cut-in vehicle from the first reading on), so any
        ``φ >= θ - t_start`` gives the run of ``φ = θ - t_start``.
        """
        return min(self.anticipation, self.delay - t_start)


@dataclass(frozen=True)
class ResponseParams:
    """What the follower does once it acts on the cut-in vehicle.

    Parameters
    ----------
    mode : {"linear", "max-braking"}
        ``linear``: the feedback law goes on with the cut-in vehicle as
        leader. ``max-braking``: the demand is the constant braking bound.
    max_braking : float
        Braking bound u_b (m/s²), ``< 0``; see :data:`DEFAULT_MAX_BRAKING`.
    """

    mode: str = "linear"
    max_braking: float = DEFAULT_MAX_BRAKING

    def __post_init__(self) -> None:
        object.__setattr__(self, "mode", require_choice("mode", self.mode, RESPONSE_MODES))
        object.__setattr__(self, "max_braking", require_negative("max_braking", self.max_braking, "m/s²"))


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle geometry.

    Parameters
    ----------
    length : float
        Length l' (m) of the vehicle ahead: a collision is front-to-front
        spacing minus ``length`` reaching 0.
    """

    length: float = 3.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", require_positive("length", self.length, "m"))


#: The study's example parameter set.
EXAMPLE_CONTROLLER = ControllerParams(ks=0.26, kv=0.71, ka=-1.31, time_gap=1.18, standstill=7.64, lag=0.37)
