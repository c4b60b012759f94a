"""How the ACC drives on a road network: set speed, comfort bounds and the hand-over to the road's rules.

The study's three-vehicle law (:class:`~acc_controller.controller.AccController`
without a profile) is unbounded and has no set speed: right for the study's
experiments, not for a vehicle on a road network. A :class:`NetworkProfile`
makes it the standard ACC structure:

* **Speed control and gap control, the smaller demand wins**: the cruise law
  ``u_c = kv·(v_set - v_f)`` toward the set speed and the study's gap law
  ``u_g = ks·Δs + kv·Δv + ka·a_f``; ``u = min(u_c, u_g)``, and ``u = u_c``
  with no vehicle sensed.
* **Collision avoidance**: the demand is also at most
  :func:`~acc_controller.controller.avoidance_demand`, the deceleration that
  keeps the follower behind a braking leader (the study's law, calibrated
  near equilibrium following, barely brakes for a queue's end while its
  spacing is still above the desired one). It acts on the same delayed
  readings as the law.
* **Comfort bounds** on the demand, by default the ISO 15622 envelope
  ``[-3.5, +2.0] m/s²``, an optional jerk limit on the demand, and the speed
  kept in ``[0, v_set]``.
* **The gap, not the leader's length.** The study writes its law in
  front-to-front spacing between vehicles of one length l'. In traffic the
  leader may be a 12 m truck: front-to-front, the law's standstill distance
  l0 = 7.64 m would then ask for a bumper gap of -4.4 m. On a network the
  law is given the measured bumper-to-bumper gap plus ``reference_length``
  l' (the study's vehicle length, 3 m by default), whatever the leader's
  length: the same desired gap ``v·τ + l0 - l'`` behind every vehicle.
* **The road's rules**: within a hand-over distance of a point where the road
  constrains the speed (a junction without priority, a traffic light, a lane
  end the route must leave, a lower speed limit ahead), SUMO's own safe speed
  caps the ACC's command (see :mod:`runner.sumo.road`). Its distance is
  ``(v² - v_poi²)/(2·b) + v·handover_time + handover_distance`` with ``b`` the
  comfort deceleration ``-min_accel``: where a comfortable ACC would begin to
  react to the constraint.
* **The driver pulls out from a yield line**: a vehicle halted at the stop
  line of a junction without priority is driven by SUMO's own driver until it
  is across (``pull_out``): an ACC does not decide right of way, and a
  full-speed-range ACC (ISO 22179) resumes from a stop only with the driver.

Everything here is pure data; the SUMO side lives in :mod:`runner.sumo.road` and
:mod:`runner.sumo.plugin`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from acc_controller.validation import ParameterError, require_nonnegative, require_positive, require_real

__all__ = ["NetworkProfile", "ISO15622_MAX_ACCEL", "ISO15622_MIN_ACCEL"]

#: Largest ACC acceleration ISO 15622 allows (m/s²).
ISO15622_MAX_ACCEL = 2.0
#: Strongest average ACC deceleration ISO 15622 allows above 20 m/s (m/s²).
ISO15622_MIN_ACCEL = -3.5


@dataclass(frozen=True)
class NetworkProfile:
    """The ACC on a road network (the default of ``cutin-acc plug``).

    Parameters
    ----------
    set_speed : float or None
        Cruise set speed v_set (m/s). ``None`` (default): what SUMO's driver
        wants, the lane's speed limit × the vehicle's speedFactor capped by
        the vType's maxSpeed (``vehicle.getAllowedSpeed``), read again on
        every lane. A number is further capped by that allowed speed.
    max_accel : float
        Upper demand bound (m/s², ``> 0``); default +2.0 (ISO 15622).
    min_accel : float
        Lower demand bound (m/s², ``< 0``); default -3.5 (ISO 15622 above 20 m/s).
    jerk_limit : float
        Largest change of the demand per second (m/s³, ``> 0``); ``inf``
        (default): none.
    handover_time : float
        Reaction-time part (s, ``>= 0``) of the hand-over distance; default 2 s.
    handover_distance : float
        Constant part (m, ``>= 0``) of the hand-over distance; default 10 m.
    reference_length : float
        The vehicle length l' (m, ``> 0``) the law's spacing assumes: the law
        sees ``gap + reference_length``; default 3 m (the scenarios' ``vehicle.length``).
    stop_gap : float
        Bumper gap (m, ``>= 0``) the collision-avoidance demand
        (:func:`acc_controller.controller.avoidance_demand`) stops at; default 2 m.
    takeover : bool
        Take-over braking (default on): where the collision-avoidance demand
        needs more deceleration than ``-min_accel``, the ACC's authority is
        not enough (ISO 15622's take-over request) and the vehicle brakes as
        that demand asks, beyond the comfort bound, at most ``takeover_decel``;
        from the same delayed readings, counted per vehicle-step. ``False``:
        the comfort bound holds always.
    takeover_decel : float or None
        Strongest take-over deceleration (m/s², ``> 0``); ``None`` (default):
        the vehicle's own ``emergencyDecel`` (SUMO's vType; 9 m/s² for a
        passenger car by default).
    pull_out : bool
        The driver pulls out from a yield line (default on): a vehicle halted
        (at most 0.1 m/s) within 2 m of a link without priority ahead is
        driven by SUMO's own driver (no speed command) until it reaches the
        lane beyond the junction, counted per vehicle-step as set by the road
        (kind ``pull_out``). The ACC's own start (lag and comfort bound) is
        slower than the start SUMO's gap acceptance assumes: SUMO then closes
        the gap it had granted, and each creep restarts the waiting time from
        which its drivers grow impatient. ``False``: the ACC starts itself.

    Examples
    --------
    >>> from acc_controller.network_profile import NetworkProfile
    >>> profile = NetworkProfile(min_accel=-3.0)
    >>> profile.demand_bounds
    (-3.0, 2.0)
    >>> float(profile.handover_range(speed=30.0, target_speed=0.0))  # 30²/(2·3) + 30·2 + 10
    220.0
    """

    set_speed: float | None = None
    max_accel: float = ISO15622_MAX_ACCEL
    min_accel: float = ISO15622_MIN_ACCEL
    jerk_limit: float = math.inf
    handover_time: float = 2.0
    handover_distance: float = 10.0
    reference_length: float = 3.0
    stop_gap: float = 2.0
    takeover: bool = True
    takeover_decel: float | None = None
    pull_out: bool = True

    def __post_init__(self) -> None:
        if self.set_speed is not None:
            value = require_real("set_speed", self.set_speed)
            if not (value > 0 and math.isfinite(value)):
                raise ParameterError(
                    f"set_speed must be a finite speed > 0 m/s or None, got {self.set_speed!r}"
                )
        hi = require_real("max_accel", self.max_accel)
        lo = require_real("min_accel", self.min_accel)
        if not (hi > 0 and math.isfinite(hi)):
            raise ParameterError(f"max_accel must be a finite acceleration > 0 m/s², got {self.max_accel!r}")
        if not (lo < 0 and math.isfinite(lo)):
            raise ParameterError(f"min_accel must be a finite deceleration < 0 m/s², got {self.min_accel!r}")
        jerk = self.jerk_limit
        if isinstance(jerk, bool) or not isinstance(jerk, (int, float)) or not jerk > 0:
            raise ParameterError(f"jerk_limit must be > 0 m/s³ (inf for none), got {self.jerk_limit!r}")
        require_nonnegative("handover_time", self.handover_time, "s")
        require_nonnegative("handover_distance", self.handover_distance, "m")
        require_positive("reference_length", self.reference_length, "m")
        require_nonnegative("stop_gap", self.stop_gap, "m")
        if not isinstance(self.takeover, bool):
            raise ParameterError(f"takeover must be True or False, got {self.takeover!r}")
        if not isinstance(self.pull_out, bool):
            raise ParameterError(f"pull_out must be True or False, got {self.pull_out!r}")
        if self.takeover_decel is not None:
            decel = require_real("takeover_decel", self.takeover_decel)
            if not (decel > 0 and math.isfinite(decel)):
                raise ParameterError(
                    f"takeover_decel must be a finite deceleration > 0 m/s² or None, got {self.takeover_decel!r}"
                )
        if not (math.isfinite(self.handover_time) and math.isfinite(self.handover_distance)):
            raise ParameterError("handover_time and handover_distance must be finite")

    @property
    def avoidance_spacing(self) -> float:
        """Front-to-front spacing (m) of the law at which the collision avoidance stops: ``stop_gap + reference_length``."""
        return float(self.stop_gap + self.reference_length)

    @property
    def demand_bounds(self) -> tuple[float, float]:
        """``(min_accel, max_accel)`` (m/s²)."""
        return (float(self.min_accel), float(self.max_accel))

    def handover_range(self, speed, target_speed=0.0):
        """Distance (m) ahead of a road constraint from which SUMO's safe speed applies.

        Parameters
        ----------
        speed : float or ndarray
            The vehicle's speed (m/s).
        target_speed : float or ndarray
            The speed (m/s) the constraint asks for at its position (0 for a
            stop line or a lane end, the new limit for a lower speed limit).

        Returns
        -------
        float or ndarray
            ``max(v² - v_poi², 0)/(2·b) + v·handover_time + handover_distance``.
        """
        v = np.asarray(speed, dtype=float)
        vt = np.minimum(np.asarray(target_speed, dtype=float), v)
        return (v * v - vt * vt) / (2.0 * -self.min_accel) + v * self.handover_time + self.handover_distance
