"""The road's rules for ACC vehicles on a network: set speeds, hand-over zones and SUMO's overrides.

Why hand-over zones
-------------------
SUMO applies everything a road imposes on a vehicle (junction right of way,
red lights, the lane-end wait of a strategic lane change, speed limits ahead)
through one quantity, its safe speed vSafe, and a commanded speed is capped by
vSafe only with bit 0 of the speed mode. But vSafe also holds SUMO's own
car-following safe speed toward the leader, which would brake for a delayed
ACC and hide exactly the collisions this project studies. So controlled
vehicles drive with speed mode 32 (nothing of SUMO's) on open road, and
switch to speed mode 25 (safe speed, right of way, red lights; no
acceleration bounds, so that SUMO can brake as hard as a red light needs)
only inside a **hand-over zone**: the last
:meth:`~acc_controller.network_profile.NetworkProfile.handover_range` metres
before a *point of interest* on the vehicle's route, where a comfortable
driver starts to react to it:

* ``lane_end``: the end of the lane sequence the vehicle can follow without a
  lane change, when its route needs one (``getBestLanes``: offset ≠ 0);
* ``junction``: a link without priority (any link state but ``M``);
* ``traffic_light``: a signalised link, whatever its current state;
* ``speed_limit``: a lane or junction lane ahead whose allowed speed is
  lower than the current one (target: that speed).

A row halted at the stop line of a ``junction`` point (a link without
priority) is *released* (:attr:`RoadWatch.released`, profile ``pull_out``):
no speed command (``setSpeed(v, -1)``), SUMO's own driver pulls out, until the
row is on a normal lane again beyond the junction; every released
vehicle-step counts as set by the road (kind ``pull_out``). SUMO's gap
acceptance at a yield line assumes the vehicle's own start (its vType's
``accel`` from the first step on); the ACC's start through its actuation lag
and comfort bound is slower, so SUMO closed the gap it had granted after a
step or two, and each such creep restarted the waiting time from which
SUMO's drivers grow impatient (measured on the generated corridor's on-ramp,
every car controlled, SUMO seed 2: no vehicle passed the yield line from 226 s
to 596 s, and the 38 queued behind its head were teleported).

A row is also handed over, whatever its zones, while SUMO reports its leader
with a negative gap on another lane (:meth:`RoadWatch.hand_over_to_foes`):
that is how ``getLeader`` names a foe already inside a junction whose lanes
merge with the row's; the gap is then not a car-following gap the ACC can
act on, and SUMO's safe speed, which knows the junction's geometry, decides.

Inside a zone, and on a junction's internal lane entered from one, SUMO's
vSafe caps the ACC's command; every step in which it did (the speed SUMO
realised is below the command) is counted per vehicle with the zone's kind,
and the controller is resynchronised to SUMO's speed (after a pull-out also to
the acceleration SUMO's driver realised, within the demand bounds, so the ACC
continues from it). Outside the zones the ACC's command is realised exactly.

Where an adjacent lane ends ahead (an acceleration lane, a lane drop), the
ACC itself lets its vehicles in (:attr:`RoadWatch.merge_side`, used by
:class:`runner.sumo.plugin.AccPlugin`): SUMO's cooperative speed requests never
reach a commanded speed. Such a *merge point* is announced from as far
upstream as the other points: an adjacent lane of the vehicle's own edge
whose lane sequence cannot continue the route (``getBestLanes``), and an
adjacent lane of an edge ahead on the route that has no outgoing link (an
acceleration lane that begins where an on-ramp joins). An on-ramp's merging
vehicles are then followed before the vehicle is beside them, early enough to
stop behind one waiting at the lane's end within the comfort bound.

Cost: per vehicle and step one call (``getLaneID``); the lane position is
read only on a new lane and inside zones (elsewhere it follows from the
commanded speed as SUMO's Euler update computes it); the route look-up
(``getBestLanes``, ``getNextLinks``, ``getAllowedSpeed``) only when a
vehicle's lane changes; ``getSpeed`` for vehicles inside a zone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import compress, count
from operator import ne
from typing import Any

import numpy as np

from acc_controller.network_profile import NetworkProfile
from runner.sumo.session import fast_call

__all__ = ["RoadWatch", "ZONE_KINDS", "FREE_SPEED_MODE", "ZONE_SPEED_MODE", "RoadCounts"]

#: Speed mode on open road: no SUMO check caps the ACC's command.
FREE_SPEED_MODE = 32
#: Speed mode inside a hand-over zone: SUMO's safe speed, right of way and red lights act.
ZONE_SPEED_MODE = 25
#: Kinds of points of interest, in the order of their codes (0 = none).
ZONE_KINDS = ("", "lane_end", "junction", "traffic_light", "speed_limit", "internal", "pull_out")
_LANE_END, _JUNCTION, _TLS, _LIMIT, _INTERNAL, _PULL_OUT = range(1, 7)
#: Points where an adjacent lane ends on the right / left (not zones: the ACC yields itself).
_MERGE_RIGHT, _MERGE_LEFT = 7, 8
#: Speed (m/s) at or below which a vehicle is halted (SUMO's ``SUMO_const_haltingSpeed``).
_HALTING_SPEED = 0.1
#: A halted row at most this far (m) before a ``junction`` point stands at its stop line.
_STOP_LINE_DISTANCE = 2.0
#: Points of interest kept per vehicle (the nearest ones along its route).
_N_POI = 4
#: How far ahead (m) points of interest are looked up.
_LOOKAHEAD = 1000.0
#: Link states of signalised links (SUMO's LinkState letters).
_TLS_STATES = frozenset("GgyYrRuoO")
#: Target speed (m/s) of a merge point: the ACC yields to merging vehicles (:attr:`RoadWatch.merge_side`)
#: within the hand-over range toward this speed before the end of an adjacent ending lane.
MERGE_TARGET_SPEED = 0.0
#: A realised speed this far (m/s) below the command counts as set by the road.
_OVERRIDE_TOLERANCE = 1e-6


@dataclass
class RoadCounts:
    """Vehicle-steps of the controlled vehicles, by who set the speed.

    Attributes
    ----------
    vehicle_steps : int
        Controlled vehicle-steps (a vehicle's speed realised in one step).
    zone_vehicle_steps : int
        Of those, inside a hand-over zone (SUMO's safe speed could act).
    road_vehicle_steps : dict
        Vehicle-steps in which SUMO's safe speed lowered the ACC's command,
        by the zone's kind (:data:`ZONE_KINDS`), and (``pull_out``) in which
        SUMO's own driver drove a vehicle out from a yield line.
    road_steps : int
        Simulation steps with at least one such vehicle.
    takeover_vehicle_steps : int
        Vehicle-steps in which the take-over braking (beyond the comfort
        bound, :attr:`acc_controller.network_profile.NetworkProfile.takeover`)
        set the demand instead of the ACC.
    takeover_steps : int
        Simulation steps with at least one such vehicle.
    yield_vehicle_steps : int
        Vehicle-steps in which the ACC followed a vehicle merging in from an
        ending adjacent lane (its own law, on a target that is not yet in its lane).
    """

    vehicle_steps: int = 0
    zone_vehicle_steps: int = 0
    road_vehicle_steps: dict | None = None
    road_steps: int = 0
    takeover_vehicle_steps: int = 0
    takeover_steps: int = 0
    yield_vehicle_steps: int = 0

    def __post_init__(self) -> None:
        if self.road_vehicle_steps is None:
            self.road_vehicle_steps = dict.fromkeys(ZONE_KINDS[1:], 0)

    @property
    def acc_share(self) -> float:
        """Share of controlled vehicle-steps whose speed the ACC's own law set (NaN before any).

        Neither the road (SUMO's safe speed in a zone) nor the take-over braking.
        """
        if not self.vehicle_steps:
            return float("nan")
        other = sum(self.road_vehicle_steps.values()) + self.takeover_vehicle_steps
        return 1.0 - other / self.vehicle_steps


class RoadWatch:
    """Set speeds, hand-over zones and overrides of the controlled vehicles (one snapshot per step).

    Parameters
    ----------
    conn : module or connection
        libsumo or traci.
    profile : NetworkProfile
    """

    def __init__(self, conn: Any, profile: NetworkProfile) -> None:
        self.conn = conn
        self.profile = profile
        self._vehicle = conn.vehicle
        self._lane = conn.lane
        self._get_lane = fast_call(conn, "vehicle", "getLaneID")
        self._get_pos = fast_call(conn, "vehicle", "getLanePosition")
        self._get_speed = fast_call(conn, "vehicle", "getSpeed")
        self._step = float(conn.simulation.getDeltaT())
        # Outside zones SUMO realises the commanded speed exactly, so the lane position follows
        # from it as SUMO's Euler update computes it (pos += v·h, the same doubles); read from
        # SUMO on a new lane, inside zones and with the ballistic update.
        self._reckon = not _ballistic(conn)
        self._pos = np.zeros(0)
        # handover_range(v, v_t) = (v² - min(v_t, v)²)·c2 + v·T + d, c2 = 1/(2·b)
        self._c2 = 1.0 / (2.0 * -profile.min_accel)
        self._lane_length: dict[str, float] = {}
        self._lane_speed: dict[str, float] = {}
        self.lanes: list[str] = []
        self.allowed = np.zeros(0)
        self._poi_offset = np.zeros((0, _N_POI))
        # Per row and point: a merge point that came within the hand-over range, kept until the
        # row passes it (or changes lanes), so that a row slowing for a merging vehicle keeps it.
        self._merge_latched = np.zeros((0, _N_POI), dtype=bool)
        self._poi_speed = np.zeros((0, _N_POI))
        self._poi_kind = np.zeros((0, _N_POI), dtype=np.int64)
        # Merge points: the ending lane (an index into merge_lanes, -1 elsewhere) and the offset
        # of its start from the start of the row's lane.
        self._poi_lane = np.zeros((0, _N_POI), dtype=np.int64)
        self._poi_start = np.zeros((0, _N_POI))
        #: Ids of the ending lanes of the merge points seen so far (indexed by :attr:`merge_lane`).
        self.merge_lanes: list[str] = []
        self._merge_index: dict[str, int] = {}
        self._ending: dict[str, tuple[tuple[int, str], ...]] = {}
        self._lane_ids: frozenset[str] | None = None
        self._refresh_pois()
        self._handover_time = profile.handover_time
        self._handover_distance = profile.handover_distance
        self._factor = np.zeros(0)
        self._max_speed = np.zeros(0)
        self.zone = np.zeros(0, dtype=bool)
        self._internal = np.zeros(0, dtype=bool)
        # Rows on a junction lane that merges with another junction lane into the same lane.
        self._merging_internal = np.zeros(0, dtype=bool)
        self._merges: dict[str, bool] = {}
        # Rows handed over in the last step because of a foe inside a junction (kept one step).
        self._foe = np.zeros(0, dtype=bool)
        #: Rows SUMO's own driver drives (no speed command): pulling out from a yield line
        #: (profile ``pull_out``), until on a normal lane beyond the junction.
        self.released = np.zeros(0, dtype=bool)
        #: Kind code (:data:`ZONE_KINDS`) of the zone each row is in (0: none).
        self.zone_kind = np.zeros(0, dtype=np.int64)
        #: Per row, the side of an adjacent lane that ends ahead within the hand-over range
        #: (-1 right, +1 left, 0 none): its vehicles merge in front of this one.
        self.merge_side = np.zeros(0, dtype=np.int64)
        #: Whether any row has an adjacent lane ending ahead within its hand-over range
        #: (``merge_side.any()``).
        self.merging = False
        #: Per merging row (:attr:`merge_side` ≠ 0), the ending lane (index into :attr:`merge_lanes`)
        #: of its nearest merge point, and the offset (m) of that lane's start from the row's lane
        #: start; the row's own lane position is :attr:`position`.
        self.merge_lane = np.zeros(0, dtype=np.int64)
        self.merge_start = np.zeros(0)
        #: Lane positions (m) of this step of the rows with a point of interest ahead (else NaN
        #: or stale).
        self.position = np.zeros(0)
        #: Whether the set speeds changed since the last :meth:`update` returned them (rows added,
        #: dropped or on a new lane).
        self.set_speed_changed = True
        #: Kind code of what set each row's current speed (0: the ACC's own law).
        self.road_set = np.zeros(0, dtype=np.int64)
        self.counts = RoadCounts()

    # ------------------------------------------------------------ rows
    def add(self, ids: Sequence[str]) -> None:
        """Append rows for newly controlled vehicles (in the network now)."""
        m = len(ids)
        vehicle = self._vehicle
        self.lanes = [*self.lanes, *([""] * m)]  # "": unknown, looked up on the next step
        self.allowed = np.concatenate([self.allowed, np.full(m, np.inf)])
        self._poi_offset = np.concatenate([self._poi_offset, np.full((m, _N_POI), np.inf)])
        self._poi_speed = np.concatenate([self._poi_speed, np.zeros((m, _N_POI))])
        self._poi_kind = np.concatenate([self._poi_kind, np.zeros((m, _N_POI), dtype=np.int64)])
        self._poi_lane = np.concatenate([self._poi_lane, np.full((m, _N_POI), -1, dtype=np.int64)])
        self._poi_start = np.concatenate([self._poi_start, np.zeros((m, _N_POI))])
        self._merge_latched = np.concatenate([self._merge_latched, np.zeros((m, _N_POI), dtype=bool)])
        self._factor = np.concatenate([self._factor, [vehicle.getSpeedFactor(v) for v in ids]])
        self._max_speed = np.concatenate([self._max_speed, [vehicle.getMaxSpeed(v) for v in ids]])
        self.zone = np.concatenate([self.zone, np.zeros(m, dtype=bool)])
        self._internal = np.concatenate([self._internal, np.zeros(m, dtype=bool)])
        self._merging_internal = np.concatenate([self._merging_internal, np.zeros(m, dtype=bool)])
        self._foe = np.concatenate([self._foe, np.zeros(m, dtype=bool)])
        self.released = np.concatenate([self.released, np.zeros(m, dtype=bool)])
        self.zone_kind = np.concatenate([self.zone_kind, np.zeros(m, dtype=np.int64)])
        self.road_set = np.concatenate([self.road_set, np.zeros(m, dtype=np.int64)])
        self.merge_side = np.concatenate([self.merge_side, np.zeros(m, dtype=np.int64)])
        self._pos = np.concatenate([self._pos, np.full(m, np.nan)])
        self._refresh_pois()

    def keep(self, rows: np.ndarray) -> None:
        """Keep only ``rows`` (an index array, in that order)."""
        self.lanes = [self.lanes[i] for i in rows]
        names = (
            "allowed",
            "_poi_offset",
            "_poi_speed",
            "_poi_kind",
            "_poi_lane",
            "_poi_start",
            "_merge_latched",
            "_factor",
            "_max_speed",
            "zone",
            "_internal",
            "_merging_internal",
            "_foe",
            "released",
        )
        for name in names:
            setattr(self, name, getattr(self, name)[rows])
        self.zone_kind = self.zone_kind[rows]
        self.road_set = self.road_set[rows]
        self.merge_side = self.merge_side[rows]
        self.merging = bool(np.count_nonzero(self.merge_side))
        self._pos = self._pos[rows]
        self._refresh_pois()

    def _refresh_pois(self) -> None:
        """Per-row masks of the points of interest, recomputed whenever they change (not per step)."""
        kinds = self._poi_kind
        merge = kinds >= _MERGE_RIGHT
        #: Rows with at least one point of interest ahead (the points are sorted by offset).
        self._ahead = np.isfinite(self._poi_offset[:, 0])
        self._any_merge = bool(merge.any())
        #: Whether a point has a target speed above 0 (a lower speed limit ahead).
        self._any_limit = bool(np.count_nonzero(self._poi_speed))
        self._not_merge = ~merge
        self._merge_points = merge
        self._merge_right = kinds == _MERGE_RIGHT
        self._merge_left = kinds == _MERGE_LEFT
        self._row_index = np.arange(kinds.shape[0])
        self.set_speed_changed = True

    # ------------------------------------------------------------ per step
    def count_takeovers(self, taking_over: np.ndarray) -> None:
        """Count the rows whose demand the take-over braking set in the step just computed."""
        k = int(np.count_nonzero(taking_over))
        if k:
            self.counts.takeover_vehicle_steps += k
            self.counts.takeover_steps += 1

    def overrides(
        self, ids: Sequence[str], commanded: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Rows whose speed SUMO set in the last step, the speeds it realised, and the accelerations.

        SUMO set the speed where its safe speed lowered the command (inside a zone) and where its
        own driver drove (:attr:`released`).

        Parameters
        ----------
        ids : sequence of str
            Controlled vehicles in row order.
        commanded : ndarray, shape (n,)
            The speeds (m/s) commanded in the last step.

        Returns
        -------
        rows : ndarray of int
        speeds : ndarray, shape (len(rows),)
        accels : ndarray, shape (len(rows),), or None
            Where a row was released, the acceleration (m/s²) SUMO's driver realised (the ACC
            continues from it); 0 elsewhere. ``None`` when no row was released.
        """
        n = len(ids)
        self.counts.vehicle_steps += n
        road_set = self.road_set = np.zeros(n, dtype=np.int64)
        zone_rows = self.zone.nonzero()[0]
        if not zone_rows.size:
            return zone_rows, np.zeros(0), None
        self.counts.zone_vehicle_steps += int(zone_rows.size)
        realised = np.fromiter(
            map(self._get_speed, [ids[i] for i in zone_rows.tolist()]), dtype=float, count=zone_rows.size
        )
        lowered = realised < commanded[zone_rows] - _OVERRIDE_TOLERANCE
        released = self.released[zone_rows]
        lowered |= released  # SUMO's driver set the speed, whatever it was
        rows = zone_rows[lowered]
        accels = None
        if released.any():
            released = released[lowered]
            get_accel = self._vehicle.getAcceleration
            accels = np.zeros(rows.size)
            accels[released] = [get_accel(ids[i]) for i in rows[released].tolist()]
        if rows.size:
            kinds = self.zone_kind[rows]
            road_set[rows] = kinds
            by_kind = self.counts.road_vehicle_steps
            for k in kinds.tolist():
                by_kind[ZONE_KINDS[k]] += 1
            self.counts.road_steps += 1
        return rows, realised[lowered], accels

    def update(self, ids: Sequence[str], speed: np.ndarray) -> np.ndarray:
        """Look at the road ahead of every row; returns the set speeds (m/s, shape ``(n,)``).

        Updates :attr:`zone` and :attr:`zone_kind` and switches speed modes
        where a vehicle enters or leaves a zone.
        """
        lanes = list(map(self._get_lane, ids))
        if lanes != self.lanes:
            self._new_lanes(ids, lanes)
        zone, kind = self._zones(ids, speed)
        previous = self.zone
        sticky = self._internal & previous  # on a junction lane entered from a zone
        sticky |= self._merging_internal  # on a junction lane that merges with another one
        sticky |= self._foe  # handed over to SUMO for a junction foe in the last step
        sticky &= ~zone
        if np.count_nonzero(sticky):
            zone |= sticky
            entered = self.zone_kind[sticky]
            entered[entered == _PULL_OUT] = _JUNCTION  # released no longer: SUMO's safe speed only
            kind[sticky] = np.where(entered > 0, entered, _INTERNAL)
        if self.profile.pull_out:
            self._pull_out(ids, speed, kind)
            released = self.released
            if np.count_nonzero(released):
                zone |= released
                kind[released] = _PULL_OUT
        changed = (zone != previous).nonzero()[0]
        if changed.size:
            set_mode = self._vehicle.setSpeedMode
            for i in changed.tolist():
                set_mode(ids[i], ZONE_SPEED_MODE if zone[i] else FREE_SPEED_MODE)
        self.zone, self.zone_kind = zone, kind
        if self._foe.any():
            self._foe = np.zeros(len(ids), dtype=bool)
        set_speed = self.allowed
        if self.profile.set_speed is not None:
            set_speed = np.minimum(set_speed, self.profile.set_speed)
        return set_speed

    def _pull_out(self, ids: Sequence[str], speed: np.ndarray, kind: np.ndarray) -> None:
        """Release the rows halted at the stop line of a ``junction`` point to SUMO's own driver.

        A row in a zone (``kind``, whatever its nearest point), at most :data:`_HALTING_SPEED`,
        with a ``junction`` point at most :data:`_STOP_LINE_DISTANCE` ahead. Its speed command
        is withdrawn (``setSpeed(v, -1)``) until :meth:`_new_lanes` sees it on a normal lane.
        """
        halted = kind > 0
        halted &= speed <= _HALTING_SPEED
        halted &= ~self.released
        if not np.count_nonzero(halted):
            return
        rows = halted.nonzero()[0]
        ahead = self._poi_offset[rows] - self.position[rows, None]
        at_line = ((self._poi_kind[rows] == _JUNCTION) & (ahead <= _STOP_LINE_DISTANCE)).any(axis=1)
        rows = rows[at_line]
        if rows.size:
            self.released[rows] = True
            set_speed = self._vehicle.setSpeed
            for i in rows.tolist():
                set_speed(ids[i], -1)

    def hand_over_to_foes(self, ids: Sequence[str], rows: np.ndarray) -> None:
        """Hand ``rows`` over to SUMO's safe speed now, for a foe inside a junction.

        Called with the rows whose leader SUMO reports with a negative gap on another lane (a
        vehicle on a merging junction lane); the rows are inside a ``junction`` zone from this
        step's command until the step after the foe's gap is no longer negative.
        """
        self._foe[rows] = True
        rows = rows[~self.zone[rows]]
        if not rows.size:
            return
        self.zone[rows] = True
        self.zone_kind[rows] = _JUNCTION
        set_mode = self._vehicle.setSpeedMode
        for i in rows.tolist():
            set_mode(ids[i], ZONE_SPEED_MODE)

    def _new_lanes(self, ids: Sequence[str], lanes: list[str]) -> None:
        """Look ahead again for the rows whose lane changed (``lanes``: this step's lane ids)."""
        for i in compress(count(), map(ne, lanes, self.lanes)):
            new = lanes[i]
            self._look_ahead(i, ids[i], new)
            self._internal[i] = new[:1] == ":"
            if not self._internal[i]:  # beyond the junction (or another lane): the ACC drives again
                self.released[i] = False
            self._merging_internal[i] = self._internal[i] and self._merges_inside(new)
            self._pos[i] = np.nan
            self._merge_latched[i] = False  # new points
        self.lanes = lanes
        self._refresh_pois()

    def _positions(self, ids: Sequence[str], speed: np.ndarray) -> np.ndarray:
        """Lane positions (m) of the rows with a point of interest ahead (NaN where not needed).

        With the Euler update the position follows from the commanded speed, ``pos += v·h``
        (the same doubles as SUMO's); it is read from SUMO on a new lane (NaN) and inside zones
        (SUMO's safe speed may have lowered the command).
        """
        if self._reckon:
            pos = self._pos
            pos += speed * self._step
            stale = np.isnan(pos)
            stale |= self.zone
            stale &= self._ahead
        else:
            pos = np.full(len(ids), np.nan)
            stale = self._ahead
        rows = stale.nonzero()[0]
        if rows.size:
            pos[rows] = np.fromiter(
                map(self._get_pos, [ids[i] for i in rows.tolist()]), dtype=float, count=rows.size
            )
        return pos

    def _zones(self, ids: Sequence[str], speed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which rows are inside a hand-over zone and its kind; sets :attr:`merge_side`.

        A row is inside the zone of a point of interest when its distance to the point is below
        :meth:`~acc_controller.network_profile.NetworkProfile.handover_range` at its speed; the
        zone's kind is that of the nearest such point. Rows without a point ahead (offset
        ``inf``) are in none. A merge point, once within that range, stays in it until the row
        passes it or changes lanes (it sets :attr:`merge_side`, never a zone).
        """
        pos = self.position = self._positions(ids, speed)
        v = speed[:, None]
        if self._any_limit:
            vt = np.minimum(self._poi_speed, v)
            reach = (v * v - vt * vt) * self._c2 + v * self._handover_time + self._handover_distance
        else:  # every target speed is 0: v² - 0² = v² exactly, one reach per row
            reach = (v * v) * self._c2 + v * self._handover_time + self._handover_distance
        inside = (self._poi_offset - pos[:, None]) < reach
        if self._any_merge:
            # A merge point stays in range from the step it came within it until the row passes
            # it: the range shrinks with the speed, and a row slowing down to let a vehicle in
            # would otherwise drop it (and accelerate past the vehicle it was letting in).
            latched = self._merge_latched
            latched &= self._poi_offset > pos[:, None]
            latched |= inside & self._merge_points
            inside |= latched
            inside_right = inside & self._merge_right
            inside_left = inside & self._merge_left
            right = inside_right.any(axis=1)
            left = inside_left.any(axis=1)
            self.merge_side = np.where(right, -1, np.where(left, 1, 0))
            self.merging = bool(np.count_nonzero(self.merge_side))
            if self.merging:  # the nearest merge point inside the range (the points are sorted)
                slot = np.where(right, inside_right.argmax(axis=1), inside_left.argmax(axis=1))
                self.merge_lane = self._poi_lane[self._row_index, slot]
                self.merge_start = self._poi_start[self._row_index, slot]
            inside &= self._not_merge
        elif self.merging:
            self.merge_side = np.zeros(len(ids), dtype=np.int64)
            self.merging = False
        zone = inside.any(axis=1)
        kind = self._poi_kind[self._row_index, inside.argmax(axis=1)]
        kind *= zone
        return zone, kind

    # ------------------------------------------------------------ route look-up
    def _length(self, lane: str) -> float:
        value = self._lane_length.get(lane)
        if value is None:
            value = self._lane_length[lane] = float(self._lane.getLength(lane))
        return value

    def _limit(self, lane: str) -> float:
        value = self._lane_speed.get(lane)
        if value is None:
            value = self._lane_speed[lane] = float(self._lane.getMaxSpeed(lane))
        return value

    def _look_ahead(self, i: int, vehicle_id: str, lane: str) -> None:
        """Allowed speed and points of interest (offsets from the start of ``lane``) of row ``i``."""
        vehicle = self._vehicle
        allowed = float(vehicle.getAllowedSpeed(vehicle_id))
        self.allowed[i] = allowed
        # (offset of the point, target speed, kind, ending lane of a merge point or -1, its start)
        pois: list[tuple[float, float, int, int, float]] = []
        own = _lane_index(lane)
        for best in vehicle.getBestLanes(vehicle_id):
            if best[0] == lane:
                if best[3] != 0:
                    pois.append((float(best[1]), 0.0, _LANE_END, -1, 0.0))
            elif not best[4] and own >= 0 and abs(_lane_index(best[0]) - own) == 1:
                # The adjacent lane ends beside this one (an acceleration lane, a lane drop): its
                # vehicles must merge in here (see :attr:`merge_side`).
                side = _MERGE_RIGHT if _lane_index(best[0]) < own else _MERGE_LEFT
                pois.append((float(best[1]), MERGE_TARGET_SPEED, side, self._merge_lane_index(best[0]), 0.0))
        merges = {(p[2], p[3]) for p in pois}
        factor, top = self._factor[i], self._max_speed[i]
        offset = self._length(lane)
        for link in vehicle.getNextLinks(vehicle_id):
            if offset > _LOOKAHEAD:
                break
            approached, via, state = link[0], link[4], link[5]
            if state in _TLS_STATES:
                pois.append((offset, 0.0, _TLS, -1, 0.0))
            elif state != "M":
                pois.append((offset, 0.0, _JUNCTION, -1, 0.0))
            for next_lane in (via, approached):
                if not next_lane:
                    continue
                limit = min(self._limit(next_lane) * factor, top)
                if limit < allowed - 1e-9:
                    pois.append((offset, limit, _LIMIT, -1, 0.0))
                if next_lane == via:
                    offset += self._length(via)
            for side, ending in self._ending_neighbours(approached):
                index = self._merge_lane_index(ending)
                if (side, index) not in merges:  # an acceleration lane that begins on an edge ahead
                    merges.add((side, index))
                    pois.append((offset + self._length(ending), MERGE_TARGET_SPEED, side, index, offset))
            offset += self._length(approached)
        pois.sort()
        pois = pois[:_N_POI]
        self._poi_offset[i] = np.inf
        self._poi_speed[i] = 0.0
        self._poi_kind[i] = 0
        self._poi_lane[i] = -1
        self._poi_start[i] = 0.0
        for j, (off, vt, k, merge_lane, start) in enumerate(pois):
            self._poi_offset[i, j], self._poi_speed[i, j], self._poi_kind[i, j] = off, vt, k
            self._poi_lane[i, j], self._poi_start[i, j] = merge_lane, start

    def _merges_inside(self, lane: str) -> bool:
        """Whether the junction lane ``lane`` leads into a lane that another junction lane leads into too."""
        found = self._merges.get(lane)
        if found is None:
            if self._lane_ids is None:
                self._lane_ids = frozenset(self._lane.getIDList())
            junction = lane[1:].rsplit("_", 2)[0]
            prefix = f":{junction}_"
            target = {link[0] for link in self._lane.getLinks(lane)}
            found = any(
                other != lane and target & {link[0] for link in self._lane.getLinks(other)}
                for other in self._lane_ids
                if other.startswith(prefix)
            )
            self._merges[lane] = found
        return found

    def _merge_lane_index(self, lane: str) -> int:
        """The index of an ending lane in :attr:`merge_lanes` (added when new)."""
        index = self._merge_index.get(lane)
        if index is None:
            index = self._merge_index[lane] = len(self.merge_lanes)
            self.merge_lanes.append(lane)
        return index

    def _ending_neighbours(self, lane: str) -> tuple[tuple[int, str], ...]:
        """The adjacent lanes of ``lane`` on its edge that end (no outgoing link), as (kind, lane id).

        Kind :data:`_MERGE_RIGHT` or :data:`_MERGE_LEFT`; lanes closed to passenger cars are left
        out (a sidewalk). Cached per lane.
        """
        found = self._ending.get(lane)
        if found is not None:
            return found
        if self._lane_ids is None:
            self._lane_ids = frozenset(self._lane.getIDList())
        edge, _, _ = lane.rpartition("_")
        index = _lane_index(lane)
        found = ()
        if index >= 0:
            sides = ((_MERGE_RIGHT, f"{edge}_{index - 1}"), (_MERGE_LEFT, f"{edge}_{index + 1}"))
            found = tuple(
                (kind, other)
                for kind, other in sides
                if other in self._lane_ids
                and not self._lane.getLinks(other)
                and "passenger" not in self._lane.getDisallowed(other)
            )
        self._ending[lane] = found
        return found


def _lane_index(lane: str) -> int:
    """The index of a normal lane (``edge_2`` -> 2); -1 for an internal lane or an id without one."""
    if lane.startswith(":"):
        return -1
    _, _, index = lane.rpartition("_")
    return int(index) if index.isdigit() else -1


def _ballistic(conn: Any) -> bool:
    """Whether SUMO moves vehicles with its ballistic update (else Euler: pos += v·h)."""
    try:
        return str(conn.simulation.getOption("step-method.ballistic")).lower() in ("true", "1")
    except Exception:  # an old SUMO without getOption: read the positions
        return True
