"""The ACC controller of N vehicles at once: readings → delay line → law → lag → next speed.

One call of :meth:`AccController.step` advances every controlled vehicle by
one simulation step from one snapshot of sensor readings (a synchronous
update). The pipeline per vehicle:

1. **Readings** at time ``t``: front-to-front spacing ``s`` to the sensed
   vehicle, its speed ``v_t``, which vehicle it is (an integer code, ``-1``
   for none) and the sensor's running count of cut-in events. The
   controller adds its own speed ``v_f`` and realised acceleration ``a_f``.
2. **Delay line** (:class:`~acc_controller.delay_line.DelayLine`): the law
   uses the readings from ``t - θ``. By default (``hold="midpoint"``) the
   continuous readings are taken at the midpoint of the step the demand is
   held over, ``t + h/2 - θ`` (interpolated between two samples), so that
   the held demand is the law's value at the step's midpoint: a plain
   zero-order hold of ``K·x(t - θ)`` would add ``h/2`` of delay on average,
   an O(h) error against the continuous law, which the max-braking response
   freezes into the state at its start (no feedback corrects it later).
   The events (a change of the sensed vehicle, a cut-in count) are read from
   the sample ``ceil(θ/h)`` steps old either way: one on a sample acts at
   that sample, an off-grid one at the next. ``hold="start"`` gives the
   plain hold; with ``θ = 0`` both are the same.
3. **Feedback law** (docs/design.md §2.1) on the delayed readings::

       Δs = s - (v_f·τ + l0),  Δv = v_t - v_f,  u = ks·Δs + kv·Δv + ka·a_f

   With a finite desired speed ``v_des`` the demand is capped by the cruise
   law ``kv·(v_des - v_f)`` (ordinary ACC behaviour); with no sensed vehicle
   the cruise law alone applies (``u = 0`` when ``v_des`` is infinite, the
   default, which leaves the study's linear law untouched).
   ``response.mode = "max-braking"``: from the step at which the delayed
   reading contains a new cut-in event, the demand is the braking bound
   ``u_b`` (the study's worst case), held for ``max_braking_hold`` seconds
   (default: to the end). Optional ``demand_bounds`` clip the demand.
4. **Actuation lag** ``da_f/dt = (u - a_f)/T_L`` with ``u`` held over the
   step (exact zero-order-hold discretisation)::

       a_f[k+1] = u + (a_f[k] - u)·e,            e = exp(-h/T_L)
       v_f[k+1] = v_f[k] + u·h + (a_f[k] - u)·T_L·(1 - e)

5. **Never reverse**: a speed that would become negative is set to 0 with
   ``a_f = 0``; the vehicle stays stopped while the demand is not positive.

The controller never talks to a simulator: the caller supplies readings and
applies the returned speeds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.delay_line import DelayLine
from acc_controller.parameters import ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError, require_positive

__all__ = ["SensorReadings", "AccController", "NO_TARGET", "HOLDS", "constant_speed_history"]

#: Target code of "no vehicle sensed".
NO_TARGET = -1
#: Values of :class:`AccController`'s ``hold``.
HOLDS = ("midpoint", "start")

# Channels of the delay line.
_SPACING, _TARGET_SPEED, _SPEED, _ACCEL = range(4)
_TARGET, _CUTINS = range(2)

# Constants of the per-step arithmetic as one-element arrays: numpy combines an
# array with an array faster than with a Python scalar (same values, same results).
_NO_TARGET_ARRAY = np.array([NO_TARGET], dtype=np.int64)
_ZERO = np.zeros(1)
_INF = np.array([np.inf])


class SensorReadings(NamedTuple):
    """What the sensors of N vehicles report at one instant.

    Attributes
    ----------
    spacing : ndarray, shape (n,)
        Front-to-front spacing (m) to the sensed vehicle; ignored (give 0)
        where ``target == NO_TARGET``.
    target_speed : ndarray, shape (n,)
        Speed (m/s) of the sensed vehicle (0 where none).
    target : ndarray of int64, shape (n,)
        Integer code of the sensed vehicle, :data:`NO_TARGET` for none.
    cutins : ndarray of int64, shape (n,)
        Running count of cut-in events the sensor has flagged (a new
        vehicle became the target in front of the previous one, or a
        predictor declared a cut-in).
    """

    spacing: np.ndarray
    target_speed: np.ndarray
    target: np.ndarray
    cutins: np.ndarray


def constant_speed_history(
    ages: np.ndarray,
    spacing: np.ndarray,
    target_speed: np.ndarray,
    speed: np.ndarray,
) -> np.ndarray:
    """Readings before the start when every vehicle drove at constant speed.

    Parameters
    ----------
    ages : ndarray, shape (k,)
        How long before the start each sample was taken (s, ``>= 0``).
    spacing, target_speed, speed : ndarray, shape (n,)
        Spacing (m), target speed and own speed (m/s) at the start.

    Returns
    -------
    ndarray, shape (k, n, 4)
        Continuous channels ``[spacing, target_speed, speed, accel]`` per
        sample: the spacing is extrapolated linearly backwards,
        ``s(-age) = s - (v_t - v_f)·age``, speeds are constant and the
        acceleration is 0 (docs/design.md §2.3, history before ``t_start``).
    """
    ages = np.asarray(ages, dtype=float)[:, None]
    spacing = np.asarray(spacing, dtype=float)[None, :]
    target_speed = np.asarray(target_speed, dtype=float)[None, :]
    speed = np.asarray(speed, dtype=float)[None, :]
    s = spacing - (target_speed - speed) * ages
    shape = np.broadcast(s, ages).shape
    return np.stack(
        [s, np.broadcast_to(target_speed, shape), np.broadcast_to(speed, shape), np.zeros(shape)], axis=-1
    )


_minimum = np.minimum.reduce


def avoidance_demand(
    room: np.ndarray,
    speed: np.ndarray,
    target_speed: np.ndarray,
    target_accel: np.ndarray,
    lag: np.ndarray | float = 0.0,
) -> np.ndarray:
    """The constant deceleration (m/s², ``<= 0``) that keeps a follower behind a braking leader.

    Parameters
    ----------
    room : ndarray, shape (n,)
        Spacing (m) left before the stopping spacing.
    speed, target_speed : ndarray, shape (n,)
        Follower and leader speeds (m/s).
    target_accel : ndarray, shape (n,)
        Leader's acceleration (m/s²); a positive one is not counted on.
    lag : float or ndarray, shape (n,)
        Actuation lag T_L (s): a demand is realised about T_L late, which
        costs ``(v_f - v_l)·T_L`` of room in (a) and ``v_f·T_L`` in (b).

    Returns
    -------
    ndarray, shape (n,)
        Where the follower closes in, (a) the deceleration that brings it down
        to the leader's speed within ``room`` while the leader keeps braking,
        ``a_l - (v_f - v_l)²/(2·room)``; where the leader brakes and stops
        before that (its stop time ``v_l/|a_l|`` is shorter than
        ``2·room/(v_f - v_l)``), (b) the one that stops the follower within
        ``room`` plus the leader's stopping distance,
        ``-v_f²/(2·(room + v_l²/(2·|a_l|)))``; else 0. ``-inf`` where no room is left.

    Notes
    -----
    The network profile's collision avoidance: the study's linear law,
    calibrated near equilibrium following, barely brakes for a leader that
    stops ahead (a queue's end, a red light's queue) while its spacing is
    still above the desired one; the demand is then the smaller of the law
    and this one, inside the comfort bounds.

    Examples
    --------
    >>> import numpy as np
    >>> from acc_controller.controller import avoidance_demand
    >>> avoidance_demand(np.array([20.0]), np.array([20.0]), np.array([10.0]), np.array([0.0]))
    array([-2.5])
    """
    room = np.asarray(room, dtype=float)
    lag = np.asarray(lag, dtype=float)
    lead_accel = np.minimum(np.asarray(target_accel, dtype=float), 0.0)
    closing = np.maximum(speed - target_speed, 0.0)
    braking = lead_accel < 0
    closing_in = closing > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        # (a) down to the leader's speed within the room while it keeps braking: only when closing in.
        match_room = room - closing * lag
        match = np.where(closing_in, lead_accel - closing**2 / (2.0 * match_room), 0.0)
        match = np.where(match_room > 0, match, -np.inf)
        # (b) the leader stops first (before the speeds would match, at 2·room/closing): stop
        # within the room plus its stopping distance (divisions by 0 only in the rows masked out).
        stop_time = np.where(braking, target_speed / -lead_accel, np.inf)
        match_time = np.where(closing_in, 2.0 * room / closing, np.inf)
        stop_room = room + np.where(braking, target_speed * stop_time / 2.0, 0.0) - speed * lag
        stop = np.where(stop_room > 0, -(speed**2) / (2.0 * stop_room), -np.inf)
    demand = np.where(braking & (stop_time < match_time), stop, match)
    return np.where(room > 0, np.minimum(demand, 0.0), -np.inf)


_PARAM_NAMES = ("ks", "kv", "ka", "time_gap", "standstill", "lag")


def _as_rows(params: ControllerParams | ParameterCatalogue, n: int) -> dict[str, np.ndarray]:
    if isinstance(params, ControllerParams):
        return {name: np.full(n, float(getattr(params, name))) for name in _PARAM_NAMES}
    if isinstance(params, ParameterCatalogue):
        if len(params.ks) != n:
            raise ParameterError(f"a catalogue of {len(params.ks)} sets was given for {n} vehicles")
        return {name: np.asarray(getattr(params, name), dtype=float).copy() for name in _PARAM_NAMES}
    raise ParameterError(f"params must be ControllerParams or a ParameterCatalogue, got {params!r}")


class AccController:
    """ACC followers with sensing delay, first-order actuation lag and a response mode.

    Parameters
    ----------
    step : float
        Simulation step h (s), ``> 0``.
    sensing : SensingParams, optional
        Sensing delay θ (``0`` or ``>= step``). Anticipation and prediction
        accuracy are applied upstream by the predictors
        (:mod:`acc_controller.anticipation`), which decide what the sensor
        reports.
    response : ResponseParams, optional
        ``linear`` (default) or ``max-braking`` with the braking bound ``u_b``.
    demand_bounds : (float, float)
        Lower and upper bound (m/s²) of the demand; ``(-inf, inf)`` (the
        study's linear law) by default.
    max_braking_hold : float
        How long (s) a ``max-braking`` response lasts; ``inf`` (default) holds
        it to the end, as in the study.
    jerk_limit : float
        Largest change of the demand per second (m/s³); ``inf`` (default): none.
    cap_at_desired_speed : bool
        Never command a speed above :attr:`desired_speed` (the network
        profile's set speed); off by default, as in the study.
    avoidance_spacing : float or None
        Network profile: front-to-front spacing (m) at which the collision
        avoidance (:func:`avoidance_demand`) stops; ``None`` (default): no
        collision avoidance, as in the study.
    avoidance_onset : float
        The avoidance sets the demand only where it asks for more than this
        deceleration (m/s², default 0.2).
    takeover : bool
        Network profile: where the avoidance demand is below the lower demand
        bound, brake as it asks beyond the bound, at most each row's
        ``takeover_decel`` (:meth:`add`); :attr:`taking_over` marks those rows.
        Off by default.
    hold : {"midpoint", "start"}
        Which instant of the coming step the held demand evaluates the law at
        (continuous readings ``t + h/2 - θ`` or ``t - θ``; see the module
        notes). ``"midpoint"`` (default) converges as O(h²) to the
        continuous law, ``"start"`` (the plain zero-order hold) as O(h).

    Notes
    -----
    Vehicles are rows; :meth:`add` appends rows, :meth:`keep` drops rows.
    Per-row arrays (shape ``(n,)``): :attr:`speed`, :attr:`accel`,
    :attr:`demand`, :attr:`braking`, :attr:`desired_speed` and the gains.
    With demand bounds, a jerk limit or the speed cap, :attr:`cruising`
    (speed control, not gap control, set the demand) and :attr:`limited`
    (a bound or the jerk limit clipped it) tell which law acted in the last step.
    """

    def __init__(
        self,
        step: float,
        sensing: SensingParams | None = None,
        response: ResponseParams | None = None,
        *,
        demand_bounds: tuple[float, float] = (-math.inf, math.inf),
        max_braking_hold: float = math.inf,
        jerk_limit: float = math.inf,
        cap_at_desired_speed: bool = False,
        avoidance_spacing: float | None = None,
        avoidance_onset: float = 0.2,
        takeover: bool = False,
        hold: str = "midpoint",
    ) -> None:
        self.step_length = require_positive("step", step, "s")
        if hold not in HOLDS:
            raise ParameterError(f"hold must be one of {', '.join(HOLDS)}, got {hold!r}")
        self.hold = hold
        sensing = SensingParams() if sensing is None else sensing
        response = ResponseParams() if response is None else response
        if not isinstance(sensing, SensingParams):
            raise ParameterError(f"sensing must be SensingParams, got {sensing!r}")
        if not isinstance(response, ResponseParams):
            raise ParameterError(f"response must be ResponseParams, got {response!r}")
        self.sensing = sensing
        self.response = response
        lo, hi = (float(b) for b in demand_bounds)
        if not lo < hi or math.isnan(lo) or math.isnan(hi):
            raise ParameterError(f"demand_bounds must be (low, high) with low < high, got {demand_bounds!r}")
        self.demand_bounds = (lo, hi)
        if not max_braking_hold > 0:
            raise ParameterError(f"max_braking_hold must be > 0 s, got {max_braking_hold!r}")
        self.max_braking_hold = float(max_braking_hold)
        if math.isnan(jerk_limit) or not jerk_limit > 0:
            raise ParameterError(f"jerk_limit must be > 0 m/s³ (inf for none), got {jerk_limit!r}")
        self.jerk_limit = float(jerk_limit)
        self._jerk_step = self.jerk_limit * self.step_length
        self.cap_at_desired_speed = bool(cap_at_desired_speed)
        if avoidance_spacing is not None and not (
            avoidance_spacing >= 0 and math.isfinite(avoidance_spacing)
        ):
            raise ParameterError(f"avoidance_spacing must be >= 0 m or None, got {avoidance_spacing!r}")
        self.avoidance_spacing = avoidance_spacing
        if not (avoidance_onset >= 0 and math.isfinite(avoidance_onset)):
            raise ParameterError(f"avoidance_onset must be >= 0 m/s², got {avoidance_onset!r}")
        self.avoidance_onset = float(avoidance_onset)
        #: Rows whose demand the collision-avoidance term set in the last step.
        self.avoiding = np.zeros(0, dtype=bool)
        if takeover and avoidance_spacing is None:
            raise ParameterError("takeover needs the collision avoidance (avoidance_spacing)")
        self.takeover = bool(takeover)
        #: Rows whose demand the take-over braking set in the last step (beyond the lower bound).
        self.taking_over = np.zeros(0, dtype=bool)
        self._takeover_decel = np.zeros(0)
        self._last_delayed = None
        self.delay_line = DelayLine(
            0, 4, 2, sensing.delay, self.step_length, target_channel=_TARGET, midpoint=hold == "midpoint"
        )
        self._p = {name: np.zeros(0) for name in _PARAM_NAMES}
        self._e = np.zeros(0)
        self._g = np.zeros(0)
        self.desired_speed = np.zeros(0)
        self.speed = np.zeros(0)
        self.accel = np.zeros(0)
        self.demand = np.zeros(0)
        self.braking = np.zeros(0, dtype=bool)
        self.cruising = np.zeros(0, dtype=bool)
        self.limited = np.zeros(0, dtype=bool)
        self._braking_steps = np.zeros(0, dtype=np.int64)
        self._cutins_acted = np.zeros(0, dtype=np.int64)
        self._primed = np.zeros(0, dtype=bool)
        self._all_primed = True
        self._max_braking = response.mode == "max-braking"
        self._hold_finite = math.isfinite(self.max_braking_hold)
        self._bounded = lo > -math.inf or hi < math.inf or math.isfinite(self.jerk_limit)
        # Which law set each demand (:attr:`cruising`, :attr:`limited`): tracked by the network
        # profile only, so that the study's unbounded law keeps its per-step cost.
        self._track_law = self._bounded or self.cap_at_desired_speed or avoidance_spacing is not None
        self._refresh()

    # ------------------------------------------------------------------ rows
    @property
    def n_vehicles(self) -> int:
        """Number of controlled vehicles (rows)."""
        return self.speed.shape[0]

    def add(
        self,
        speed: np.ndarray,
        params: ControllerParams | ParameterCatalogue,
        *,
        accel: np.ndarray | None = None,
        desired_speed: np.ndarray | float = math.inf,
        history: tuple[np.ndarray, np.ndarray] | None = None,
        takeover_decel: np.ndarray | float = math.inf,
    ) -> slice:
        """Append vehicles; returns the slice of their rows.

        Parameters
        ----------
        speed : ndarray, shape (m,)
            Current speeds (m/s), ``>= 0``.
        params : ControllerParams or ParameterCatalogue
            One set for all new rows, or one set per row.
        accel : ndarray, shape (m,), optional
            Current realised accelerations (m/s²); 0 by default.
        desired_speed : float or ndarray, shape (m,)
            Cruise set speed (m/s); ``inf``: no cruise cap.
        history : (continuous, held), optional
            Delay-line history, shapes ``(n_slots, m, 4)`` and
            ``(n_slots, m, 2)``: entry ``k`` is the sample taken ``k + 1``
            steps before the first readings given to :meth:`step` (see
            :func:`constant_speed_history`). Without it those first readings
            are held constant over the whole history.
        takeover_decel : float or ndarray, shape (m,)
            With ``takeover``: the strongest deceleration (m/s², ``> 0``) the
            take-over braking may demand of each new row (SUMO: the vType's
            ``emergencyDecel``); ``inf``: none.
        """
        speed = np.atleast_1d(np.asarray(speed, dtype=float))
        m = speed.shape[0]
        if not np.all(speed >= 0):
            raise ParameterError(f"speed must be >= 0 m/s, got {speed!r}")
        rows = _as_rows(params, m)
        if not np.all(rows["lag"] > 0):
            raise ParameterError(f"lag must be > 0 s, got {rows['lag']!r}")
        accel = np.zeros(m) if accel is None else np.broadcast_to(np.asarray(accel, float), (m,))
        desired = np.broadcast_to(np.asarray(desired_speed, dtype=float), (m,))
        if np.any(np.isnan(desired)) or not np.all(desired >= 0):
            raise ParameterError(f"desired_speed must be >= 0 m/s, got {desired_speed!r}")
        takeover_decel = np.broadcast_to(np.asarray(takeover_decel, dtype=float), (m,))
        if not np.all(takeover_decel > 0):
            raise ParameterError(f"takeover_decel must be > 0 m/s², got {takeover_decel!r}")
        e = np.exp(-self.step_length / rows["lag"])
        for name, value in rows.items():
            self._p[name] = np.concatenate([self._p[name], value])
        self._e = np.concatenate([self._e, e])
        self._g = np.concatenate([self._g, rows["lag"] * (1.0 - e)])
        self.desired_speed = np.concatenate([self.desired_speed, desired])
        self.speed = np.concatenate([self.speed, speed])
        self.accel = np.concatenate([self.accel, accel])
        self.demand = np.concatenate([self.demand, np.zeros(m)])
        self.braking = np.concatenate([self.braking, np.zeros(m, dtype=bool)])
        self.cruising = np.concatenate([self.cruising, np.zeros(m, dtype=bool)])
        self.limited = np.concatenate([self.limited, np.zeros(m, dtype=bool)])
        self.avoiding = np.concatenate([self.avoiding, np.zeros(m, dtype=bool)])
        self.taking_over = np.concatenate([self.taking_over, np.zeros(m, dtype=bool)])
        self._takeover_decel = np.concatenate([self._takeover_decel, takeover_decel])
        if self._last_delayed is not None:  # new rows have no previous reading (no target)
            last_speed, last_target = self._last_delayed
            self._last_delayed = (
                np.concatenate([last_speed, np.zeros(m)]),
                np.concatenate([last_target, np.full(m, NO_TARGET, dtype=np.int64)]),
            )
        self._braking_steps = np.concatenate([self._braking_steps, np.zeros(m, dtype=np.int64)])
        new = self.delay_line.append(m)
        if history is None:
            self._primed = np.concatenate([self._primed, np.zeros(m, dtype=bool)])
            self._all_primed = False
            self._cutins_acted = np.concatenate([self._cutins_acted, np.zeros(m, dtype=np.int64)])
        else:
            continuous, held = history
            self.delay_line.fill(new, continuous, held)
            self._primed = np.concatenate([self._primed, np.ones(m, dtype=bool)])
            # A given history counts cut-in events from 0: an event anywhere in it is
            # acted on once the delayed reading reaches it (at once if it is older than θ).
            self._cutins_acted = np.concatenate([self._cutins_acted, np.zeros(m, dtype=np.int64)])
        self._refresh()
        return new

    def keep(self, rows: np.ndarray) -> None:
        """Keep only ``rows`` (an index array, in that order); the others are dropped."""
        rows = np.asarray(rows, dtype=np.int64)
        for name in self._p:
            self._p[name] = self._p[name][rows]
        names = (
            "_e",
            "_g",
            "desired_speed",
            "speed",
            "accel",
            "demand",
            "braking",
            "cruising",
            "limited",
            "avoiding",
            "taking_over",
            "_takeover_decel",
        )
        for name in names:
            setattr(self, name, getattr(self, name)[rows])
        self._braking_steps = self._braking_steps[rows]
        self._cutins_acted = self._cutins_acted[rows]
        self._primed = self._primed[rows]
        self._all_primed = bool(self._primed.all())
        self.delay_line.select(rows)
        if self._last_delayed is not None:  # the kept rows' previous readings stay theirs
            self._last_delayed = tuple(a[rows] for a in self._last_delayed)
        self._refresh()

    def set_speed(self, rows: np.ndarray, speed: np.ndarray, accel: np.ndarray | None = None) -> None:
        """Overwrite the speed of some rows (after the simulator moved a vehicle).

        Parameters
        ----------
        rows : ndarray of int
        speed : ndarray
            The speeds (m/s, ``>= 0``) the simulator realised.
        accel : ndarray, optional
            The accelerations (m/s²) it realised, from which the lag's state ``a_f`` continues,
            clipped to the demand bounds; ``None`` (default): ``a_f`` is reset to 0.
        """
        speed = np.asarray(speed, dtype=float)
        if speed.size and not speed.min() >= 0:  # NaN fails too
            raise ParameterError(f"speed must be >= 0 m/s, got {speed!r}")
        self.speed[rows] = speed
        self.accel[rows] = 0.0 if accel is None else np.clip(accel, *self.demand_bounds)

    def set_desired_speed(self, desired_speed: np.ndarray) -> None:
        """Replace every row's cruise set speed (m/s, shape ``(n,)``, ``>= 0``; ``inf``: none).

        For set speeds that follow the road (the lane's limit), called before
        :meth:`step` whenever they change.
        """
        desired = np.asarray(desired_speed, dtype=float)
        if desired.shape == self.desired_speed.shape and np.array_equal(desired, self.desired_speed):
            return  # unchanged (the usual step)
        if desired.shape != self.speed.shape:
            raise ParameterError(f"desired_speed must have shape {self.speed.shape}, got {desired.shape}")
        if np.any(np.isnan(desired)) or not np.all(desired >= 0):
            raise ParameterError(f"desired_speed must be >= 0 m/s, got {desired!r}")
        self.desired_speed = desired.copy()
        self._cruise_rows()

    # ------------------------------------------------------------------ law
    def _cruise_rows(self) -> None:
        """Which rows have a set speed (finite :attr:`desired_speed`), after it changed."""
        self._finite_desired = np.isfinite(self.desired_speed)
        n_cruise = int(np.count_nonzero(self._finite_desired))
        self._any_cruise = n_cruise > 0
        self._all_cruise = n_cruise == self._finite_desired.shape[0]
        self._cruise_speed = np.where(self._finite_desired, self.desired_speed, 0.0)

    def _refresh(self) -> None:
        """Precompute the law's row weights after rows changed."""
        p = self._p
        # u = ks·(s - v_f·τ - l0) + kv·(v_t - v_f) + ka·a_f as one weighted sum of the channels
        # [s, v_t, v_f, a_f] plus a constant.
        weights = np.stack([p["ks"], p["kv"], -(p["ks"] * p["time_gap"] + p["kv"]), p["ka"]], axis=1)
        offset = -p["ks"] * p["standstill"]
        # One parameter set for all rows (the usual case): a matrix-vector product.
        self._shared = bool(len(offset)) and bool(
            (weights == weights[0]).all() and (offset == offset[0]).all()
        )
        self._weights = weights[0].copy() if self._shared else weights
        self._offset = offset[:1].copy() if self._shared else offset
        self._hg = self.step_length - self._g
        self._max_braking_demand = np.array([self.response.max_braking], dtype=float)
        self._cruise_rows()

    def _law(self, delayed: np.ndarray, no_target: np.ndarray) -> np.ndarray:
        """The gap law, capped by the cruise law where a set speed is given (rows without a target: cruise)."""
        if self._shared:
            follow = delayed @ self._weights
        else:
            follow = (delayed * self._weights).sum(axis=1)
        follow += self._offset  # a new array: fused in place
        if not self._any_cruise:
            np.copyto(follow, _ZERO, where=no_target)
            return follow
        if self._all_cruise:
            # Every row has a set speed: without a target the gap law is out (inf) and the cruise
            # law alone acts, min(inf, cruise) = cruise exactly.
            cruise = self._p["kv"] * (self._cruise_speed - delayed[:, _SPEED])
            np.copyto(follow, _INF, where=no_target)
            if self._track_law:
                self.cruising = cruise < follow
                self.cruising |= no_target
            return np.minimum(follow, cruise)
        cruise = np.where(
            self._finite_desired, self._p["kv"] * (self._cruise_speed - delayed[:, _SPEED]), np.inf
        )
        if self._track_law:
            self.cruising = no_target | (cruise < follow)
        return np.where(no_target, np.where(self._finite_desired, cruise, 0.0), np.minimum(follow, cruise))

    def step(self, readings: SensorReadings) -> np.ndarray:
        """Advance every vehicle by one step from the readings at the current time.

        Parameters
        ----------
        readings : SensorReadings
            Arrays of shape ``(n_vehicles,)`` taken now.

        Returns
        -------
        ndarray, shape (n_vehicles,)
            Speeds (m/s) at the end of the step; apply them to the
            simulator, e.g. with SUMO's ``vehicle.setSpeed``.
        """
        n = self.speed.shape[0]
        target = readings.target
        shape = target.shape if isinstance(target, np.ndarray) else np.shape(target)
        if shape != (n,):
            raise ParameterError(f"readings must have shape ({n},), got {shape}")
        line = self.delay_line
        line.push(
            (readings.spacing, readings.target_speed, self.speed, self.accel),
            (target, readings.cutins),
        )
        if not self._all_primed:
            rows = np.flatnonzero(~self._primed)
            continuous, held = line.newest()
            line.fill(rows, continuous[rows], held[rows])
            self._cutins_acted[rows] = held[rows, _CUTINS]
            self._primed[rows] = True
            self._all_primed = True
        delayed, delayed_held = line.read()
        target = delayed_held[:, _TARGET]
        no_target = target == _NO_TARGET_ARRAY
        u = self._law(delayed, no_target)
        avoid = None
        if self.avoidance_spacing is not None:
            avoid = self._avoidance(delayed, target, no_target)
            self.avoiding = avoid < u
            u = np.minimum(u, avoid)
        if self._max_braking:
            new_event = delayed_held[:, _CUTINS] > self._cutins_acted
            if new_event.any():
                self._braking_steps[new_event] = 0
                self.braking |= new_event
                self._cutins_acted = np.maximum(self._cutins_acted, delayed_held[:, _CUTINS])
            if self._hold_finite:
                self.braking &= self._braking_steps * self.step_length < self.max_braking_hold - 1e-12
            u = np.where(self.braking, self._max_braking_demand, u)
            self._braking_steps += self.braking
        if self._bounded:
            wanted = u
            u = np.clip(u, *self.demand_bounds)
            if self._jerk_step < math.inf:
                u = np.clip(u, self.demand - self._jerk_step, self.demand + self._jerk_step)
            self.limited = u != wanted
        if self.takeover:
            u = self._take_over(u, avoid)
        return self._advance(u)

    def _avoidance(self, delayed: np.ndarray, target: np.ndarray, no_target: np.ndarray) -> np.ndarray:
        """The collision-avoidance demand per row (``inf`` where it does not act), from the delayed readings.

        The sensed vehicle's acceleration is the change of its delayed speed over one step while the
        target stays the same (else 0); only rows closing in on, or behind a braking, sensed vehicle
        are evaluated (:func:`avoidance_demand`), and only a deceleration stronger than
        ``avoidance_onset`` acts.
        """
        target_speed = delayed[:, _TARGET_SPEED]
        last = self._last_delayed
        if last is None:
            accel = np.zeros(target.shape[0])
        else:
            same = target == last[1]
            same &= ~no_target
            accel = np.where(same, (target_speed - last[0]) / self.step_length, 0.0)
        self._last_delayed = (target_speed.copy(), target.copy())
        avoid = np.full(target.shape[0], np.inf)
        candidate = delayed[:, _SPEED] > target_speed
        candidate |= accel < 0
        candidate &= ~no_target
        rows = candidate.nonzero()[0]
        if rows.size:
            need = avoidance_demand(
                delayed[rows, _SPACING] - self.avoidance_spacing,
                delayed[rows, _SPEED],
                target_speed[rows],
                accel[rows],
                self._p["lag"][rows],
            )
            # Only a deceleration the law would not reach on its own sets the demand: a
            # small requirement (a slowly braking leader far ahead) leaves the law alone.
            avoid[rows] = np.where(need > -self.avoidance_onset, np.inf, need)
        return avoid

    def _take_over(self, u: np.ndarray, avoid: np.ndarray) -> np.ndarray:
        """Brake beyond the lower demand bound where the collision avoidance needs more than it.

        A real ACC asks its driver to take over when its braking authority is
        not enough (ISO 15622's take-over request), and the driver or an
        emergency brake then brakes harder. Where the avoidance demand (from the
        same delayed readings) is below the lower bound, the demand is that
        avoidance demand, at most the row's ``takeover_decel``. :attr:`taking_over`
        marks those rows and the rows whose lag state is still beyond the bound
        (the take-over deceleration being realised), the only steps in which
        the realised deceleration can pass the bound.
        """
        lo = self.demand_bounds[0]
        take = avoid < lo
        # The lag's state still beyond the bound (a take-over demand being realised): the step's
        # realised deceleration may exceed the bound although its demand does not.
        realising = self.accel < lo
        if not (np.count_nonzero(take) or np.count_nonzero(realising)):
            self.taking_over = take
            return u
        braking = np.maximum(avoid, -self._takeover_decel)
        take &= braking < u
        self.taking_over = take | realising
        if self._track_law:
            self.limited &= ~self.taking_over
        return np.where(take, braking, u)

    def _advance(self, u: np.ndarray) -> np.ndarray:
        # v[k+1] = v + u·h + (a - u)·g = v + a·g + u·(h - g);  a[k+1] = u + (a - u)·e
        a = self.accel
        v_next = self.speed + a * self._g + u * self._hg
        a_next = u + (a - u) * self._e
        if v_next.size and _minimum(v_next) <= 0.0:
            stopped = v_next <= 0.0
            v_next[stopped] = 0.0
            a_next[stopped] = 0.0
        if self.cap_at_desired_speed and self._any_cruise:
            # Never above the set speed: a speed that would pass it is held at it, and the lag's
            # state follows (no acceleration left to realise).
            over = v_next > self.desired_speed
            if np.count_nonzero(over):
                v_next[over] = self.desired_speed[over]
                a_next[over] = np.minimum(a_next[over], 0.0)
        self.speed = v_next
        self.accel = a_next
        self.demand = u
        return v_next

    # ------------------------------------------------------------------ views
    def last_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Own speed (m/s) and realised acceleration (m/s²) when the last readings were taken, ``(n,)`` each.

        The state the last :meth:`step` started from (its newest delay-line
        sample), as opposed to :attr:`speed` and :attr:`accel`, which are the
        state at the end of that step.
        """
        newest, _ = self.delay_line.newest()
        return newest[:, _SPEED].copy(), newest[:, _ACCEL].copy()

    def gains(self) -> np.ndarray:
        """Feedback gains ``[ks, kv, ka]`` per row, shape ``(n, 3)``."""
        return np.stack([self._p["ks"], self._p["kv"], self._p["ka"]], axis=1)

    def param(self, name: str) -> np.ndarray:
        """One controller parameter per row, shape ``(n,)`` (``time_gap``, ``standstill``, ``lag``, ...)."""
        if name not in self._p:
            raise ParameterError(f"unknown controller parameter {name!r}; known: {', '.join(self._p)}")
        return self._p[name].copy()
