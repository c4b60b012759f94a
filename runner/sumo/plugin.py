"""Drive ACC vehicles in any SUMO simulation with the external controller.

Attach the controller to vehicles by id or by vType, then call
:meth:`AccPlugin.step` once after every ``simulationStep()``::

    import libsumo                                  # or: import traci
    from acc_controller import EXAMPLE_CONTROLLER, SensingParams
    from runner.sumo.plugin import AccPlugin

    libsumo.start(["sumo", "-c", "my.sumocfg"])     # traci.start(["sumo-gui", ...]) works too
    plugin = AccPlugin(libsumo, EXAMPLE_CONTROLLER, SensingParams(delay=0.3), vtypes=["acc"])
    while libsumo.simulation.getMinExpectedNumber() > 0:
        libsumo.simulationStep()
        plugin.step()
    libsumo.close()

One step
--------
1. **Read** (one call per controlled vehicle): ``vehicle.getLeader(v,
   sensor_range)`` gives the sensed vehicle and SUMO's gap, "the distance
   from the follower's front + minGap to the leader's back"; the plugin
   converts it once, here, to front-to-front spacing
   ``gap + minGap_follower + length_leader``. The speed of a controlled
   vehicle is the speed the plugin commanded in the previous step: with the
   speed mode below SUMO realises a ``setSpeed`` exactly in the next step
   (the test suite checks this against ``getSpeed`` every step), so reading
   it back would be a redundant call. Speeds (and lengths, cached) are read
   only for leaders the plugin does not control. Every vehicle's reading is
   taken from the same snapshot before any speed is written. (Reading the
   leaders by a variable subscription, ``subscribeLeader`` and one
   ``getAllSubscriptionResults()`` per step, was measured slower under
   libsumo: row d of ``benchmarks/plugin_overhead.py``.)
2. **Compute** all vehicles at once in numpy
   (:class:`acc_controller.controller.AccController`): delay line, feedback
   law, response, exact zero-order-hold actuation lag.
3. **Write** (one call per vehicle whose command changed):
   ``vehicle.setSpeed(v, v_next)``. SUMO keeps a commanded speed until the
   next ``setSpeed``, so an unchanged one (cruising at the set speed,
   standing in a queue) is not sent again.

Per step the plugin also makes three or four calls in total (time,
arrivals, teleports, departures when attached by vType).

Speed mode
----------
Controlled vehicles get speed mode **32**: every check SUMO could apply to
a commanded speed is off (safe speed, maximum acceleration and deceleration,
right of way, red lights; bit 5 disregards right of way within
intersections), so SUMO never overrules the controller: no clamping to the
vType's maxSpeed or the lane's speed limit either. On a junction-free road
mode 0 behaves the same. A collision is then possible and is SUMO's to
detect (``--collision.action``). :meth:`AccPlugin.detach` hands a vehicle
back to SUMO (``setSpeed(v, -1)``, speed mode 31). Lane-change modes are left
as they are.

Cut-in events and anticipation
------------------------------
The sensor counts a *cut-in* when its target changes to a vehicle closer
than the previous target. ``schedule_cutin`` tells the plugin of a scripted
cut-in (:class:`~acc_controller.anticipation.ScheduledPredictor`): from
``t_c - φ`` (``t_c`` if the seeded draw with accuracy p misses it) the
follower senses the cut-in vehicle even though it is still in the
adjacent lane. With ``intent=IntentPredictor(φ)`` every step the plugin
also reads the adjacent-lane leaders (``getNeighbors``) and their lateral
position, lateral speed and turn signals (about six more calls per
candidate), and senses a vehicle predicted to cross into the lane within φ.
"""

from __future__ import annotations

import logging
import math
import warnings
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from itertools import repeat
from operator import itemgetter
from typing import Any, NamedTuple

import numpy as np

from acc_controller.anticipation import IntentPredictor, ScheduledPredictor
from acc_controller.catalogue import ParameterCatalogue
from acc_controller.controller import NO_TARGET, AccController, SensorReadings
from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import EXAMPLE_CONTROLLER, ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError, require_positive
from runner.sumo.fleet import FleetSelection
from runner.sumo.road import RoadWatch
from runner.sumo.session import fast_call, raw_libsumo

__all__ = ["AccPlugin", "PluginError", "SPEED_MODE", "ScheduledCutIn"]

logger = logging.getLogger(__name__)

#: Speed mode of controlled vehicles (see the module notes).
SPEED_MODE = 32
#: SUMO's default speed mode, restored by :meth:`AccPlugin.detach`.
DEFAULT_SPEED_MODE = 31
#: getNeighbors modes: bit 0 right (1) / left (0), bit 1 leaders.
_LEFT_LEADERS, _RIGHT_LEADERS = 0b010, 0b011
#: Turn-signal bits (SUMO VEH_SIGNAL_BLINKER_RIGHT / _LEFT).
_BLINKER_RIGHT, _BLINKER_LEFT = 1, 2
_UNKNOWN = -2  # "no previous reading" (never counts as a cut-in)
_NO_LEADER = ("", -1.0)
#: The two fields of a ``getLeader`` result (leader id, gap in m).
_LEADER_ID, _LEADER_GAP = itemgetter(0), itemgetter(1)


class PluginError(ParameterError):
    """Bad use of the plugin: unknown vehicle or vType, a step out of order."""


def _bindings(conn: Any) -> tuple[Any, Any, bool]:
    """``getLeader`` and ``setSpeed`` for the hot loop.

    With libsumo the SWIG functions are called directly (they return
    ``("", -1.0)`` for "no leader" instead of ``None``), which saves a Python
    wrapper call per vehicle and step; with traci the public methods are used.
    """
    raw = raw_libsumo(conn) is not None
    return fast_call(conn, "vehicle", "getLeader"), fast_call(conn, "vehicle", "setSpeed"), raw


class _SimulationCalls:
    """The per-step ``simulation`` queries, as SWIG functions under libsumo (same values, no wrapper)."""

    def __init__(self, conn: Any) -> None:
        self.time = fast_call(conn, "simulation", "getTime")
        self.arrived = fast_call(conn, "simulation", "getArrivedIDList")
        self.starting_teleport = fast_call(conn, "simulation", "getStartingTeleportIDList")


@dataclass
class ScheduledCutIn:
    """A scripted cut-in the sensor may anticipate.

    Attributes
    ----------
    follower, cutin : str
        Vehicle ids.
    time : float
        SUMO time (s) at which the cut-in vehicle enters the follower's lane.
    switch_time : float
        When the sensor switches to it: ``time - φ`` if predicted, else ``time``.
    predicted : bool
        Whether the seeded draw predicted the event.
    started, merged : bool
        The sensor has switched; SUMO's own leader search returns the cut-in
        vehicle (the override is no longer needed).
    """

    follower: str
    cutin: str
    time: float
    switch_time: float
    predicted: bool
    started: bool = False
    merged: bool = False


class _LeaderMap(NamedTuple):
    """Who leads whom in one step, mapped to rows (see :meth:`AccPlugin._map_leaders`).

    Attributes
    ----------
    lid : tuple of str
        Leader id per row ('' for none): the key the map is reused for.
    lrow : ndarray of int64
        Row of the leader (-1: not controlled, or none).
    code : ndarray of int64, read-only
        Target code per row (:data:`NO_TARGET` for none).
    length : ndarray
        Leader length (m) per row (0 for none).
    none : ndarray of intp
        Rows without a leader.
    other_rows : ndarray of intp
        Rows led by a vehicle the plugin does not control.
    other_ids : tuple of str
        Those leaders, each once.
    other_index : ndarray of intp
        Per entry of ``other_rows``, its leader's position in ``other_ids``.
    """

    lid: tuple[str, ...]
    lrow: np.ndarray
    code: np.ndarray
    length: np.ndarray
    none: np.ndarray
    other_rows: np.ndarray
    other_ids: tuple[str, ...]
    other_index: np.ndarray


class AccPlugin:
    """The external ACC controller attached to SUMO vehicles.

    Parameters
    ----------
    conn : module or connection
        ``libsumo``, the ``traci`` module, a ``traci.Connection`` or a
        :class:`runner.sumo.session.Session` (its ``conn`` is used).
    params : ControllerParams or ParameterCatalogue
        Controller parameters: one set for all vehicles (default the study's
        example). A catalogue assigns its sets to attached vehicles in turn
        (cyclically), for heterogeneous fleets.
    sensing : SensingParams, optional
        Delay θ (``0`` or at least one step), anticipation φ and prediction
        accuracy p (used by :meth:`schedule_cutin`; φ is the horizon of
        ``intent``).
    response : ResponseParams, optional
        ``linear`` (default) or ``max-braking`` after a cut-in event.
    vehicles : iterable of str
        Vehicle ids to control (in the network now, or loaded and departing later).
    vtypes : iterable of str
        vType ids: every vehicle of these types is controlled from its departure on.
    vclasses : iterable of str
        vClasses (e.g. ``"passenger"``): every vehicle of these classes is
        controlled from its departure on.
    penetration : float
        Share in ``[0, 1]`` of the vehicles of ``vtypes`` / ``vclasses`` that
        the ACC drives, chosen per vehicle id by a seeded draw
        (:class:`~runner.sumo.fleet.FleetSelection`); ids in ``vehicles`` are
        always controlled. Default 1.
    sensor_range : float
        Look-ahead (m) of the leader search; beyond it nothing is sensed. Default 200 m.
    desired_speed : float
        Cruise set speed (m/s); ``inf`` (default): no cruise cap and, without a
        sensed vehicle, the speed is held.
    demand_bounds : (float, float)
        Limits (m/s²) of the demand; unbounded by default, as in the study.
    max_braking_hold : float
        Duration (s) of a ``max-braking`` response; default ``inf``.
    intent : IntentPredictor, optional
        Read adjacent-lane leaders every step and anticipate their cut-ins.
    seed : int
        Seed of the generator that decides missed predictions, and of the
        penetration draw and the seeded catalogue assignment.
    profile : NetworkProfile, optional
        Drive as an ACC on a road network (set speed, comfort bounds, the
        road's rules through hand-over zones: :mod:`runner.sumo.road`). ``None``
        (default): the study's unbounded law, speed mode 32 everywhere.
    assign_sets : {"cyclic", "seeded"}
        How a catalogue's sets go to vehicles: in turn, or by a seeded draw
        per vehicle id (the same seed gives every vehicle the same set,
        whatever the order of departures).
    """

    def __init__(
        self,
        conn: Any,
        params: ControllerParams | ParameterCatalogue = EXAMPLE_CONTROLLER,
        sensing: SensingParams | None = None,
        response: ResponseParams | None = None,
        *,
        vehicles: Iterable[str] = (),
        vtypes: Iterable[str] = (),
        vclasses: Iterable[str] = (),
        penetration: float = 1.0,
        sensor_range: float = 200.0,
        desired_speed: float = math.inf,
        demand_bounds: tuple[float, float] = (-math.inf, math.inf),
        max_braking_hold: float = math.inf,
        intent: IntentPredictor | None = None,
        seed: int = 0,
        profile: NetworkProfile | None = None,
        assign_sets: str = "cyclic",
    ) -> None:
        conn = getattr(conn, "conn", conn)  # a Session
        for domain in ("vehicle", "simulation", "vehicletype"):
            if not hasattr(conn, domain):
                raise PluginError(f"conn must be libsumo, traci or a traci connection, got {conn!r}")
        self.conn = conn
        self._vehicle = conn.vehicle
        self._lane_domain = conn.lane
        self._sim = conn.simulation
        self._get_leader, self._set_speed, self._raw = _bindings(conn)
        self._get_speed = fast_call(conn, "vehicle", "getSpeed")
        self._calls = _SimulationCalls(conn)
        if not isinstance(params, (ControllerParams, ParameterCatalogue)):
            raise PluginError(f"params must be ControllerParams or a ParameterCatalogue, got {params!r}")
        self.params = params
        self._next_set = 0
        self.sensor_range = require_positive("sensor_range", sensor_range, "m")
        if math.isnan(desired_speed) or not desired_speed >= 0:
            raise PluginError(f"desired_speed must be >= 0 m/s, got {desired_speed!r}")
        self.desired_speed = float(desired_speed)
        if intent is not None and not isinstance(intent, IntentPredictor):
            raise PluginError(f"intent must be an IntentPredictor, got {intent!r}")
        self.intent = intent
        sensing = SensingParams() if sensing is None else sensing
        response = ResponseParams() if response is None else response
        self.step_length = float(self._sim.getDeltaT())
        if profile is not None and not isinstance(profile, NetworkProfile):
            raise PluginError(f"profile must be a NetworkProfile or None, got {profile!r}")
        if assign_sets not in ("cyclic", "seeded"):
            raise PluginError(f"assign_sets must be 'cyclic' or 'seeded', got {assign_sets!r}")
        self.assign_sets = assign_sets
        self.profile = profile
        if profile is not None:
            if demand_bounds != (-math.inf, math.inf):
                raise PluginError("give the demand bounds in the profile (min_accel, max_accel), not both")
            demand_bounds = profile.demand_bounds
        self.controller = AccController(
            self.step_length,
            sensing,
            response,
            demand_bounds=demand_bounds,
            max_braking_hold=max_braking_hold,
            jerk_limit=math.inf if profile is None else profile.jerk_limit,
            cap_at_desired_speed=profile is not None,
            avoidance_spacing=None if profile is None else profile.avoidance_spacing,
            takeover=profile is not None and profile.takeover,
        )
        #: The road's rules (network profile only), else None.
        self.road = RoadWatch(conn, profile) if profile is not None else None
        self.sensing = sensing
        self._scheduler = ScheduledPredictor(
            sensing.anticipation, sensing.prediction_accuracy, np.random.default_rng(seed)
        )
        self.seed = seed
        self._ids: list[str] = []
        #: The same ids as an object array (selections by mask without a Python loop).
        self._id_array = np.zeros(0, dtype=object)
        self._row: dict[str, int] = {}
        self._min_gap = np.zeros(0)
        self._length = np.zeros(0)
        self._row_code = np.zeros(0, dtype=np.int64)
        self._last_target = np.zeros(0, dtype=np.int64)
        self._last_spacing = np.zeros(0)
        #: The speeds (m/s) last sent to SUMO per row (NaN: none yet).
        self._sent = np.zeros(0)
        self._cutins = np.zeros(0, dtype=np.int64)
        #: Per row, whether the sensed vehicle of the last step is a merging vehicle the ACC yields
        #: to (network profile, still in the adjacent lane), not SUMO's leader.
        self.yielding = np.zeros(0, dtype=bool)
        self._codes: dict[str, int] = {"": NO_TARGET}
        self._names: list[str] = []
        self._name_array = np.array([""], dtype=object)  # _names and "" (sensed_ids' lookup)
        self._lengths: dict[str, float] = {}
        self._pending: set[str] = set()
        self._suspended: set[str] = set()
        self._schedules: dict[str, ScheduledCutIn] = {}
        self._last_time: float | None = None
        # Who led whom in the last step; reused while the leader ids do not change.
        self._leader_cache: _LeaderMap | None = None
        self._warned: set[str] = set()
        #: The sensor readings of the last :meth:`step` (row order of :attr:`vehicle_ids`) and
        #: the SUMO time (s) of the state they were taken from (``simulation.getTime()`` minus one step).
        self.readings: SensorReadings | None = None
        self.readings_time: float | None = None
        #: Network profile: the measured bumper-to-bumper gaps (m) of the last readings, ``(n,)``.
        self.gap = np.zeros(0)
        self.vtypes = tuple(vtypes)
        known_types = set(conn.vehicletype.getIDList())
        for vtype in self.vtypes:
            if vtype not in known_types:
                raise PluginError(f"unknown vType {vtype!r}: not defined in the simulation")
        self.fleet = FleetSelection(
            vtypes=self.vtypes, vclasses=tuple(vclasses), penetration=penetration, seed=seed
        )
        running = list(self._vehicle.getIDList())
        running_set = set(running)
        loaded: set[str] | None = None
        attach_now: list[str] = []
        for v in dict.fromkeys(vehicles):  # unique, in the given order
            if v in running_set:
                attach_now.append(v)
                continue
            if loaded is None:
                loaded = set(self._vehicle.getLoadedIDList())
            if v not in loaded:
                raise PluginError(f"unknown vehicle {v!r}: neither in the network nor loaded")
            self._pending.add(v)  # attached when it departs
        if self.fleet.by_kind:
            chosen = set(attach_now)
            attach_now += self.fleet.choose([v for v in running if v not in chosen], self._vehicle)
        self.attach(attach_now)

    # ---------------------------------------------------------------- membership
    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        """Ids of the controlled vehicles, in row order."""
        return tuple(self._ids)

    @property
    def speeds(self) -> np.ndarray:
        """Speeds (m/s) commanded for the next step, shape ``(n,)``, in row order."""
        return self.controller.speed.copy()

    def target_code(self, vehicle_id: str) -> int:
        """The integer code the sensor uses for a vehicle (assigned on first use)."""
        code = self._codes.get(vehicle_id)
        if code is None:
            code = len(self._names)
            self._codes[vehicle_id] = code
            self._names.append(vehicle_id)
        return code

    def _params_for(self, ids: list[str]) -> ControllerParams | ParameterCatalogue:
        if isinstance(self.params, ControllerParams):
            return self.params
        size = len(self.params.ks)
        m = len(ids)
        if self.assign_sets == "seeded":
            return self.params.subset(np.array([self.fleet.set_index(v, size) for v in ids], dtype=np.int64))
        idx = (self._next_set + np.arange(m)) % size
        self._next_set = int((self._next_set + m) % size)
        return self.params.subset(idx)

    def attach(
        self,
        vehicle_ids: Iterable[str],
        *,
        history: tuple[np.ndarray, np.ndarray] | None = None,
        initial_target: str | None = None,
    ) -> None:
        """Control more vehicles (already in the network).

        Parameters
        ----------
        vehicle_ids : iterable of str
        history : (continuous, held), optional
            Delay-line history for these vehicles (see
            :meth:`acc_controller.controller.AccController.add`); default: the
            first readings held.
        initial_target : str, optional
            The vehicle the sensor saw just before (so that the first
            reading is not counted as a cut-in; with ``history``).
        """
        ids = [v for v in vehicle_ids if v not in self._row]
        if not ids:
            return
        vehicle = self._vehicle
        running = set(vehicle.getIDList())
        for v in ids:
            if v not in running:
                raise PluginError(f"unknown vehicle {v!r}: not in the network")
        speeds = np.array([vehicle.getSpeed(v) for v in ids], dtype=float)
        min_gaps = np.array([vehicle.getMinGap(v) for v in ids], dtype=float)
        lengths = np.array([vehicle.getLength(v) for v in ids], dtype=float)
        for v in ids:
            vehicle.setSpeedMode(v, SPEED_MODE)

        takeover_decel = math.inf
        if self.controller.takeover:
            takeover_decel = self.profile.takeover_decel or np.array(
                [vehicle.getEmergencyDecel(v) for v in ids], dtype=float
            )
        self.controller.add(
            np.maximum(speeds, 0.0),
            self._params_for(ids),
            desired_speed=self.desired_speed,
            history=history,
            takeover_decel=takeover_decel,
        )
        start = len(self._ids)
        self._ids.extend(ids)
        self._id_array = np.array(self._ids, dtype=object)
        self._row.update({v: start + k for k, v in enumerate(ids)})
        self._min_gap = np.concatenate([self._min_gap, min_gaps])
        self._length = np.concatenate([self._length, lengths])
        self._row_code = np.concatenate(
            [self._row_code, np.array([self.target_code(v) for v in ids], dtype=np.int64)]
        )
        first = _UNKNOWN if initial_target is None else self.target_code(initial_target)
        self._last_target = np.concatenate([self._last_target, np.full(len(ids), first, dtype=np.int64)])
        self._last_spacing = np.concatenate([self._last_spacing, np.full(len(ids), np.inf)])
        self._sent = np.concatenate([self._sent, np.full(len(ids), np.nan)])  # nothing sent yet
        cutins = np.zeros(len(ids), dtype=np.int64)
        if history is not None:
            held = np.asarray(history[1])
            cutins = (held[0] if held.ndim == 3 else held)[:, 1].astype(np.int64)
        self._cutins = np.concatenate([self._cutins, cutins])
        self._pending.difference_update(ids)
        self._leader_cache = None
        if self.road is not None:
            self.road.add(ids)

    def _drop(self, gone: set[str]) -> None:
        keep = [i for i, v in enumerate(self._ids) if v not in gone]
        if len(keep) == len(self._ids):
            return
        rows = np.asarray(keep, dtype=np.int64)
        self.controller.keep(rows)
        self._ids = [self._ids[i] for i in keep]
        self._id_array = self._id_array[rows]
        self._row = {v: i for i, v in enumerate(self._ids)}
        self._min_gap = self._min_gap[rows]
        self._length = self._length[rows]
        self._row_code = self._row_code[rows]
        self._leader_cache = None
        self._last_target = self._last_target[rows]
        self._last_spacing = self._last_spacing[rows]
        self._sent = self._sent[rows]
        self._cutins = self._cutins[rows]
        if self.road is not None:
            self.road.keep(rows)

    def resync(self, vehicle_ids: Iterable[str] | None = None) -> None:
        """Re-read the speed of controlled vehicles from SUMO (resetting their ``a_f`` to 0).

        Needed only if something other than the plugin changed their speed
        (another ``setSpeed``, ``moveTo``, a teleport handled outside the
        plugin); the plugin itself relies on SUMO realising its commands.
        """
        ids = self._ids if vehicle_ids is None else [v for v in vehicle_ids if v in self._row]
        if not ids:
            return
        rows = np.array([self._row[v] for v in ids])
        self.controller.set_speed(rows, np.array([self._vehicle.getSpeed(v) for v in ids], dtype=float))
        self._sent[rows] = np.nan  # whatever changed the speed may have sent its own command

    def detach(self, vehicle_ids: Iterable[str]) -> None:
        """Hand vehicles back to SUMO (``setSpeed(v, -1)``, speed mode 31)."""
        gone = {v for v in vehicle_ids if v in self._row}
        for v in gone:
            self._vehicle.setSpeed(v, -1)
            self._vehicle.setSpeedMode(v, DEFAULT_SPEED_MODE)
        self._drop(gone)

    def _update_membership(self) -> None:
        sim, calls = self._sim, self._calls
        arrived = calls.arrived()
        teleporting = calls.starting_teleport()
        if arrived or teleporting:
            gone = set(arrived)
            suspended = {v for v in teleporting if v in self._row}
            self._suspended |= suspended
            self._drop(gone | suspended)
            self._pending -= gone
            for key, entry in list(self._schedules.items()):
                if key in gone or entry.cutin in gone:
                    del self._schedules[key]
        back = []
        if self._suspended:
            back = [v for v in sim.getEndingTeleportIDList() if v in self._suspended]
        if self._pending or self.fleet.by_kind:
            departed = sim.getDepartedIDList()
            if departed:
                back += [v for v in departed if v in self._pending]
                if self.fleet.by_kind:
                    back += self.fleet.choose([v for v in departed if v not in self._pending], self._vehicle)
        if back:
            self._suspended.difference_update(back)
            self.attach(back)

    # ---------------------------------------------------------------- cut-ins
    def schedule_cutin(self, follower: str, cutin: str, time: float) -> ScheduledCutIn:
        """Tell the sensor of ``follower`` that ``cutin`` enters its lane at SUMO time ``time``.

        With anticipation φ the sensor reports ``cutin`` from ``time - φ`` on
        (from ``time`` if the seeded draw with accuracy p misses it) and counts
        a cut-in event then; the override ends once SUMO's leader search
        returns ``cutin`` itself.
        """
        if follower not in self._row and follower not in self._pending:
            if follower not in self._vehicle.getIDList():
                raise PluginError(f"unknown vehicle {follower!r}: not in the network")
        (switch,), (predicted,) = self._scheduler.switch_times(np.array([float(time)]))
        entry = ScheduledCutIn(follower, cutin, float(time), float(switch), bool(predicted))
        self._schedules[follower] = entry
        return entry

    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, RuntimeWarning, stacklevel=3)

    def _measure(self, follower: str, target: str) -> tuple[float, float] | None:
        """Front-to-front spacing and speed of a vehicle outside the follower's lane."""
        vehicle = self._vehicle
        if target not in self._lengths:
            self._lengths[target] = vehicle.getLength(target)
        if vehicle.getRoadID(follower) == vehicle.getRoadID(target):
            spacing = vehicle.getLanePosition(target) - vehicle.getLanePosition(follower)
            return spacing, vehicle.getSpeed(target)
        for mode in (_LEFT_LEADERS, _RIGHT_LEADERS):
            for other, dist in vehicle.getNeighbors(follower, mode):
                if other == target:
                    length = self._lengths[target] if self.profile is None else self.profile.reference_length
                    spacing = dist + self._min_gap[self._row[follower]] + length
                    return spacing, vehicle.getSpeed(target)
        return None

    def _apply_schedules(
        self,
        t: float,
        lid: list[str],
        code: np.ndarray,
        spacing: np.ndarray,
        speed: np.ndarray,
        forced: np.ndarray,
    ) -> None:
        for follower, entry in self._schedules.items():
            if entry.merged or t < entry.switch_time - 1e-9 or follower not in self._row:
                continue
            i = self._row[follower]
            if lid[i] == entry.cutin:
                entry.merged = True
                if not entry.started:
                    entry.started = True
                    if code[i] != self._last_target[i]:
                        forced.append(i)
                continue
            measured = self._measure(follower, entry.cutin)
            if measured is None:
                self._warn_once(
                    entry.cutin,
                    f"cannot measure the spacing from {follower!r} to the scheduled cut-in vehicle "
                    f"{entry.cutin!r} (not on the same edge nor an adjacent-lane leader): not anticipated",
                )
                continue
            spacing[i], speed[i] = measured
            code[i] = self.target_code(entry.cutin)
            if not entry.started:
                entry.started = True
                forced.append(i)

    def _apply_intent(self, lid: list[str], code: np.ndarray, spacing: np.ndarray, speed: np.ndarray) -> None:
        vehicle = self._vehicle
        rows, cand, gaps, sides = [], [], [], []
        for i, v in enumerate(self._ids):
            for side, mode in ((+1, _LEFT_LEADERS), (-1, _RIGHT_LEADERS)):
                for other, dist in vehicle.getNeighbors(v, mode):
                    if other != lid[i]:
                        rows.append(i)
                        cand.append(other)
                        gaps.append(dist)
                        sides.append(side)
        if not rows:
            return
        lane = self.conn.lane
        k = len(rows)
        boundary = np.empty(k)
        lateral = np.empty(k)
        signal = np.empty(k, dtype=bool)
        cand_speed = np.empty(k)
        cand_len = np.empty(k)
        widths: dict[str, float] = {}
        for j, (other, side) in enumerate(zip(cand, sides)):
            lane_id = vehicle.getLaneID(other)
            if lane_id not in widths:
                widths[lane_id] = lane.getWidth(lane_id)
            lat = vehicle.getLateralLanePosition(other)
            # A candidate on the left (side +1) must move right (negative lateral speed).
            boundary[j] = 0.5 * widths[lane_id] + side * lat
            lateral[j] = -side * vehicle.getLateralSpeed(other)
            signals = vehicle.getSignals(other)
            signal[j] = bool(signals & (_BLINKER_RIGHT if side > 0 else _BLINKER_LEFT))
            cand_speed[j] = vehicle.getSpeed(other)
            if other not in self._lengths:
                self._lengths[other] = vehicle.getLength(other)
            cand_len[j] = self._lengths[other]
        rows_a = np.asarray(rows)
        if self.profile is not None:
            cand_len[:] = self.profile.reference_length
        cand_spacing = np.asarray(gaps) + self._min_gap[rows_a] + cand_len
        current = np.where(code[rows_a] != NO_TARGET, spacing[rows_a], np.inf)
        hit = self.intent.predict(cand_spacing, boundary, lateral, signal, current)
        for j in np.flatnonzero(hit):
            i = rows_a[j]
            if cand_spacing[j] < (spacing[i] if code[i] != NO_TARGET else np.inf):
                spacing[i] = cand_spacing[j]
                speed[i] = cand_speed[j]
                code[i] = self.target_code(cand[j])

    def _hand_over_to_foes(self, ids: list[str], lid: tuple[str, ...], negative: np.ndarray) -> None:
        """Network profile: rows whose leader is a foe inside a junction go to SUMO's safe speed.

        SUMO's ``getLeader`` names a vehicle on a junction lane that merges with the row's path
        with a negative gap (it is beside, not ahead): no car-following gap. A negative gap on the
        row's own lane (an overlap after a collision) stays the ACC's. One ``getLaneID`` per
        such row's uncontrolled leader.
        """
        lanes = self.road.lanes
        foes = []
        for i in np.flatnonzero(negative).tolist():
            leader = lid[i]
            row = self._row.get(leader)
            leader_lane = lanes[row] if row is not None else self._vehicle.getLaneID(leader)
            if leader_lane != lanes[i]:
                foes.append(i)
        if foes:
            self.road.hand_over_to_foes(ids, np.asarray(foes, dtype=np.int64))

    def _yield_to_mergers(self, lid, code: np.ndarray, spacing: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """Network profile: let in the vehicles that merge from an ending adjacent lane.

        Where an adjacent lane ends ahead (:attr:`runner.sumo.road.RoadWatch.merge_side`, on this
        edge or, for an acceleration lane, on an edge ahead), the nearest vehicle on that ending
        lane whose back is at least this vehicle's minGap ahead of its front and whose turn signal
        points toward this lane is sensed as the target if it is closer than the current one: the
        ACC follows it and so opens the gap it needs, as SUMO's cooperative drivers do (their
        speed requests do not reach the command of a controlled vehicle in any speed mode). Per
        ending lane and step one ``getLastStepVehicleIDs`` and per vehicle on it
        ``getLanePosition``; per merging row ``getSignals`` of the vehicles ahead of it there up to
        the first that signals, ``getSpeed`` of the one followed.

        Returns
        -------
        ndarray of bool, shape (n,)
            The rows whose reading is now a merging vehicle (``code``, ``spacing``, ``speed``
            changed in place).
        """
        vehicle, road = self._vehicle, self.road
        sides = road.merge_side
        rows = sides.nonzero()[0]
        if road.released.any():
            rows = rows[~road.released[rows]]  # SUMO's own driver drives these
        lanes = road.merge_lane[rows]
        # Per ending lane: its vehicles as (front position (m), back position (m), id), in lane order.
        on_lane: dict[int, list[tuple[float, float, str]]] = {}
        lengths = self._lengths
        for index in set(lanes.tolist()):
            found = on_lane[index] = []
            for other in self._lane_domain.getLastStepVehicleIDs(road.merge_lanes[index]):
                if other not in lengths:
                    lengths[other] = vehicle.getLength(other)
                front = vehicle.getLanePosition(other)
                found.append((front, front - lengths[other], other))
            found.sort()
        reference = self.profile.reference_length
        lane_start = road.merge_start[rows] - road.position[rows]  # the ending lane's start - own front (m)
        yielded = 0
        yielding = np.zeros(len(self._ids), dtype=bool)
        for i, index, offset in zip(rows.tolist(), lanes.tolist(), lane_start.tolist()):
            # The nearest vehicle on that lane, at least minGap ahead, signalling toward this lane.
            blinker = _BLINKER_LEFT if sides[i] < 0 else _BLINKER_RIGHT
            min_gap, own_leader = self._min_gap[i], lid[i]
            merger = next(
                (
                    (back, other)
                    for _, back, other in on_lane[index]
                    if offset + back >= min_gap
                    and other != own_leader
                    and vehicle.getSignals(other) & blinker
                ),
                None,
            )
            if merger is None:
                continue
            back, other = merger
            gap = offset + back  # own front to its back
            merger_spacing = gap + reference
            if code[i] == NO_TARGET or merger_spacing < spacing[i]:
                spacing[i] = merger_spacing
                speed[i] = vehicle.getSpeed(other)
                code[i] = self.target_code(other)
                yielding[i] = True
                yielded += 1
        road.counts.yield_vehicle_steps += yielded
        return yielding

    # ---------------------------------------------------------------- step
    def _map_leaders(self, lid: tuple[str, ...]) -> _LeaderMap:
        """Rows, target codes and lengths of this step's leaders (reused while the leaders stay)."""
        n = len(lid)
        lrow_list = list(map(self._row.get, lid, repeat(-1, n)))
        lrow = np.array(lrow_list, dtype=np.int64)
        outside = [i for i, r in enumerate(lrow_list) if r < 0]
        none = [i for i in outside if not lid[i]]
        others = [i for i in outside if lid[i]]
        code = self._row_code[lrow]
        for i in others:
            code[i] = self.target_code(lid[i])
        code[none] = NO_TARGET
        length = self._length[lrow]
        lengths = self._lengths
        for i in others:
            if lid[i] not in lengths:
                lengths[lid[i]] = self._vehicle.getLength(lid[i])
            length[i] = lengths[lid[i]]
        length[none] = 0.0
        code.flags.writeable = False  # shared by the steps that hit the cache
        other_ids = tuple(dict.fromkeys(lid[i] for i in others))
        position = {v: k for k, v in enumerate(other_ids)}
        return _LeaderMap(
            lid,
            lrow,
            code,
            length,
            np.array(none, dtype=np.intp),
            np.array(others, dtype=np.intp),
            other_ids,
            np.array([position[lid[i]] for i in others], dtype=np.intp),
        )

    def read(self) -> tuple[SensorReadings, float]:
        """Sense every controlled vehicle's target (one snapshot); returns the readings and the state time."""
        t = float(self._calls.time()) - self.step_length
        if self._last_time is not None:
            elapsed = t - self._last_time
            if elapsed < 0.5 * self.step_length:
                raise PluginError(
                    f"step() called twice at SUMO time {t!r} s: call simulationStep() between steps"
                )
            if abs(elapsed - self.step_length) > 1e-6:
                self._warn_once(
                    "cadence",
                    f"step() skipped {elapsed / self.step_length - 1:.0f} simulation step(s) at {t!r} s: "
                    "the delay line assumes one call per step",
                )
        self._last_time = t
        self._update_membership()
        ids = self._ids
        n = len(ids)
        if self.road is not None and n:
            self._follow_road(ids)
        if n == 0:
            self.yielding = np.zeros(0, dtype=bool)
            empty = np.zeros(0)
            return SensorReadings(empty, empty, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)), t
        get_leader, sensor_range = self._get_leader, self.sensor_range
        leaders = list(map(get_leader, ids, repeat(sensor_range, n)))  # map: no bytecode per call
        if not self._raw:
            leaders = [ld or _NO_LEADER for ld in leaders]
        lid = tuple(map(_LEADER_ID, leaders))
        gap = np.fromiter(map(_LEADER_GAP, leaders), dtype=float, count=n)
        cache = self._leader_cache
        if cache is None or cache.lid != lid:
            cache = self._leader_cache = self._map_leaders(lid)  # who leads whom changed (rare)
        lrow, code, length, none = cache.lrow, cache.code, cache.length, cache.none
        speed = self.controller.speed[lrow]
        if cache.other_ids:
            # Uncontrolled leaders: one getSpeed per vehicle (a vehicle may lead several rows).
            read = np.fromiter(map(self._get_speed, cache.other_ids), dtype=float, count=len(cache.other_ids))
            speed[cache.other_rows] = read[cache.other_index]
        if self.profile is not None:
            # On a network the law acts on the measured gap as the study's front-to-front spacing
            # between vehicles of its reference length l' (see NetworkProfile.reference_length).
            self.gap = gap + self._min_gap
            spacing = self.gap + self.profile.reference_length
            if self.road is not None:
                negative = gap < 0.0
                negative[none] = False  # ("", -1): no leader
                if negative.any():
                    self._hand_over_to_foes(ids, lid, negative)
        else:
            spacing = gap + self._min_gap + length
        if none.size:
            spacing[none] = 0.0
            speed[none] = 0.0
        forced = None
        pending = self._schedules and not all(entry.merged for entry in self._schedules.values())
        merging = self.road is not None and self.road.merging
        if pending or self.intent is not None or merging:
            # The predictors may override readings: work on a copy of the cached codes.
            code = code.copy()
        yielding = np.zeros(n, dtype=bool)
        overriding = pending or self.intent is not None  # may override what the yielding sensed
        if merging:
            yielding = self._yield_to_mergers(lid, code, spacing, speed)
            if overriding:
                yield_codes = code.copy()
        if pending:
            forced_rows: list[int] = []
            self._apply_schedules(t, lid, code, spacing, speed, forced_rows)
            if forced_rows:
                forced = np.zeros(n, dtype=bool)
                forced[forced_rows] = True
        if self.intent is not None:
            self._apply_intent(lid, code, spacing, speed)
        if merging and overriding:  # rows still sensing the merging vehicle they yield to
            yielding &= code == yield_codes
        self.yielding = yielding
        last = self._last_target
        # ``code is last``: the cached codes of the previous step, unchanged (the
        # usual case); neither array is ever modified in place.
        if forced is not None or (code is not last and (code != last).any()):
            changed = code != last
            # A cut-in: the sensed vehicle changed to one closer than the previous one
            # (or a predictor declared it).
            last_spacing = np.where(last != NO_TARGET, self._last_spacing, np.inf)
            cutin = changed & (last >= 0) & (code != NO_TARGET) & (spacing < last_spacing)
            if forced is not None:
                cutin |= forced
            self._cutins = self._cutins + cutin
        self._last_target = code
        self._last_spacing = spacing
        return SensorReadings(spacing, speed, code, self._cutins), t

    def _follow_road(self, ids: list[str]) -> None:
        """Network profile: take SUMO's speed where its safe speed overrode a command, then look ahead."""
        road, controller = self.road, self.controller
        rows, realised, accels = road.overrides(ids, controller.speed)
        if rows.size:
            controller.set_speed(rows, realised, accels)
        set_speed = road.update(ids, controller.speed)
        if road.set_speed_changed:  # else the controller holds these set speeds already
            controller.set_desired_speed(set_speed)
            road.set_speed_changed = False

    def step(self) -> np.ndarray:
        """Read, compute and write every controlled vehicle once; call after each ``simulationStep()``.

        Returns
        -------
        ndarray, shape (n,)
            The speeds (m/s) commanded for the next step, in the order of
            :attr:`vehicle_ids`; NaN (nothing sent) for the rows SUMO's own
            driver pulls out from a yield line (``road.released``, network profile).
        """
        readings, self.readings_time = self.read()
        self.readings = readings
        if not self._ids:
            return np.zeros(0)
        speeds = self.controller.step(readings)
        released = None
        if self.road is not None:
            taking_over = self.controller.taking_over
            if self.road.released.any():
                # SUMO's own driver drives these (pulling out from a yield line): no command.
                released = self.road.released
                taking_over = taking_over & ~released
            self.road.count_takeovers(taking_over)
        # SUMO keeps a commanded speed until the next setSpeed: only changed ones are sent (a
        # vehicle cruising at its set speed or standing in a queue needs no call).
        changed = speeds != self._sent
        if released is not None:
            changed &= ~released
        k = np.count_nonzero(changed)
        if k == len(self._ids):
            # map() drives the calls from C, consumed by a zero-length deque: no bytecode per vehicle.
            deque(map(self._set_speed, self._ids, speeds.tolist()), 0)
        elif k:
            deque(map(self._set_speed, self._id_array[changed], speeds[changed].tolist()), 0)
        self._sent = speeds.copy()  # the controller changes its own array in place (overrides)
        if released is not None:
            self._sent[released] = np.nan  # the first command after the release is always sent
            return self._sent.copy()  # NaN: not commanded
        return speeds

    def sensed_ids(self) -> np.ndarray:
        """Ids of the vehicles the sensors currently report, in row order ('' for none), object array ``(n,)``."""
        names = self._name_array
        if names.shape[0] != len(self._names) + 1:  # codes were added since: rebuild the lookup
            names = self._name_array = np.array([*self._names, ""], dtype=object)
        codes = self._last_target  # negative: no target, or no reading yet
        return names[np.where(codes >= 0, codes, len(self._names))]

    def sensed(self) -> dict[str, str]:
        """The vehicle each controlled vehicle's sensor currently reports ('' for none)."""
        return dict(zip(self._ids, self.sensed_ids().tolist()))
