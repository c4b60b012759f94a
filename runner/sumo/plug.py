"""Run a user's own SUMO configuration with the external ACC driving chosen vehicles.

:func:`run_plugged` starts the configuration (``sumo -c FILE``), attaches an
:class:`~runner.sumo.plugin.AccPlugin` to the given vTypes and vehicle ids, and
steps until the configuration ends (its ``end`` time, or no vehicle left) or
until ``end``. Every ``record_every`` steps it records each controlled
vehicle's speed and acceleration, the sensed vehicle and the spacing to it,
the demand and the commanded speed; SUMO's collisions are collected every
step, each once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from acc_controller.anticipation import IntentPredictor
from acc_controller.catalogue import ParameterCatalogue
from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from runner.sumo.plugin import AccPlugin, PluginError
from runner.sumo.session import Session, fast_call
from runner.sumo.stepping import step_function

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["PlugResult", "run_plugged", "STATE_COLUMNS", "COLLISION_COLUMNS", "collision_role"]

#: Columns of :attr:`PlugResult.states`.
STATE_COLUMNS = (
    "time",
    "vehicle",
    "speed_mps",
    "accel_mps2",
    "lane",
    "target",
    "spacing_m",
    "target_speed_mps",
    "cutins",
    "demand_mps2",
    "commanded_speed_mps",
    "set_speed_mps",
    "law",
    "road_set",
    "yielding",
)
#: What set a recorded speed (column ``law``): the gap law, speed control, collision avoidance,
#: a demand bound or jerk limit; ``road_set`` names the hand-over zone whose SUMO safe speed
#: lowered the command instead, or ``pull_out`` where SUMO's own driver drove ("" where the
#: ACC's own law set it).
LAWS = ("gap", "cruise", "avoid", "bound", "takeover")
#: Columns of :attr:`PlugResult.collisions`.
COLLISION_COLUMNS = (
    "time",
    "collider",
    "victim",
    "collider_type",
    "victim_type",
    "type",
    "lane",
    "pos",
    "acc_role",
    "acc_vehicle",
    "sensed",
    "spacing_m",
    "demand_mps2",
)
_STATE_DTYPES = {
    "vehicle": object,
    "lane": object,
    "target": object,
    "cutins": np.int64,
    "law": object,
    "road_set": object,
    "yielding": bool,
}


def collision_role(collider_controlled: bool, victim_controlled: bool, kind: str, lane: str) -> str:
    """How a collision involves the ACC: ``rear`` (a controlled vehicle ran into the vehicle ahead in its
    lane: a longitudinal failure), ``victim`` (hit by an uncontrolled one), ``junction`` (on a
    junction's internal lane), ``lateral`` (another kind SUMO reports) or ``none``.

    Examples
    --------
    >>> from runner.sumo.plug import collision_role
    >>> collision_role(True, False, "collision", "e1_0"), collision_role(False, True, "collision", ":j_0_0")
    ('rear', 'junction')
    """
    if not (collider_controlled or victim_controlled):
        return "none"
    if lane.startswith(":") or kind == "junction":
        return "junction"
    if kind != "collision":
        return "lateral"
    return "rear" if collider_controlled else "victim"


@dataclass
class PlugResult:
    """What a plugged run produced.

    Attributes
    ----------
    states : pandas.DataFrame
        One row per recorded step and controlled vehicle (:data:`STATE_COLUMNS`),
        all quantities of the state SUMO labels ``time`` (s; its FCD output's
        timestep): the vehicle's speed (m/s) and realised acceleration (m/s²)
        (the lag's state ``a_f``), its lane, the sensed vehicle (``""`` for
        none), the spacing to it the law sees (m, NaN for none: front-to-front
        with the profile, the measured gap plus its reference length l') and
        its speed (m/s), the sensor's running count of cut-in events; then what
        the controller made of it: the demand (m/s², from the readings θ
        earlier), the speed commanded for the next step (m/s; NaN while SUMO's
        own driver pulls the vehicle out from a yield line), the set speed
        (m/s, ``inf`` for none), which law set the demand and ``road_set``;
        ``yielding``: the sensed vehicle is a merging vehicle the ACC yields to,
        still in the adjacent lane (network profile), not SUMO's leader.
    collisions : pandas.DataFrame
        SUMO's collisions (:data:`COLLISION_COLUMNS`), each once: the first step
        a pair (collider, victim) is reported, with that step's time (s, as
        SUMO's collision output labels it).
    n_steps : int
        Simulation steps run.
    end_time : float
        SUMO time (s) at the end.
    controlled : list of str
        Every vehicle the controller drove at some point.
    sumo_version : str
    traffic : dict
        Whole-run figures: ``arrived``, ``arrived_controlled``, ``teleported``,
        ``emergency_stops`` (SUMO's emergency stops), ``departed``,
        ``mean_travel_time_s`` / ``mean_travel_time_controlled_s`` /
        ``mean_travel_time_uncontrolled_s`` of the arrived vehicles,
        ``stuck`` / ``stuck_controlled`` (vehicles whose SUMO waiting time passed 60 s),
        ``stuck_at_road`` / ``stuck_at_road_controlled`` (of those, the ones the road itself held
        at the sample where they passed 60 s: at a stop line, a red light or a lane end with no
        vehicle within 10 m ahead, not in a queue), ``mean_vehicles_in_network`` (sampled with
        the waiting times, every 5 s at step 0.1 s; NaN without a sample),
        ``max_stopped_s`` (longest SUMO waiting time of a controlled vehicle, sampled every 5 s), and with a network profile ``vehicle_steps``,
        ``zone_vehicle_steps``, ``road_vehicle_steps`` (by zone kind),
        ``road_steps`` and ``acc_law_share``.
    wall_time_s : float
        Wall time (s) of the simulation loop (SUMO's start and the tables excluded).
    sumo_step_time_s : float
        Of that, the wall time (s) inside SUMO's ``simulationStep`` (the rest: the plugin and
        the loop's own queries).
    neighbours : pandas.DataFrame or None
        With ``record_neighbours``: every recorded step's adjacent-lane leaders of
        the controlled vehicles (:class:`runner.sumo.events.NeighbourRecorder`), the
        state of a cut-in vehicle before the sensor reports it.
    """

    states: pd.DataFrame
    collisions: pd.DataFrame
    n_steps: int
    end_time: float
    controlled: list[str] = field(default_factory=list)
    sumo_version: str = ""
    traffic: dict = field(default_factory=dict)
    wall_time_s: float = math.nan
    sumo_step_time_s: float = math.nan
    neighbours: pd.DataFrame | None = None


def run_plugged(
    config: str | Path,
    *,
    vtypes: Iterable[str] = (),
    vehicles: Iterable[str] = (),
    params: ControllerParams | ParameterCatalogue,
    sensing: SensingParams,
    response: ResponseParams,
    end: float | None = None,
    sensor_range: float = 200.0,
    desired_speed: float = math.inf,
    intent: IntentPredictor | None = None,
    record_every: int = 1,
    backend: str = "libsumo",
    gui: bool = False,
    sumo_args: Iterable[str] = (),
    progress: Callable[[float, int], None] | None = None,
    vclasses: Iterable[str] = (),
    penetration: float = 1.0,
    seed: int = 0,
    profile: NetworkProfile | None = None,
    driver: str = "plugin",
    record_neighbours: bool = False,
) -> PlugResult:
    """Run ``config`` with the ACC attached to ``vtypes`` and ``vehicles``.

    Parameters
    ----------
    config : path
        A SUMO configuration file (``.sumocfg``).
    vtypes, vehicles : iterable of str
        vType ids (every vehicle of these types, from its departure) and
        vehicle ids to control; at least one of them. Unknown ones are an error.
    params, sensing, response
        Controller parameters (a catalogue is assigned cyclically), sensing
        delay / anticipation, response (see :class:`~runner.sumo.plugin.AccPlugin`).
    end : float, optional
        Stop at this SUMO time (s), which replaces the configuration's own end
        time (SUMO's ``--end``); default: that end time. Either way the run
        also stops when no vehicle is left or expected.
    sensor_range, desired_speed, intent
        As in :class:`~runner.sumo.plugin.AccPlugin`; ``intent`` anticipates the
        cut-ins of adjacent-lane vehicles from their lateral motion.
    record_every : int
        Record the states every this many steps (``>= 1``).
    backend, gui
        ``libsumo`` (default) or ``traci``; ``gui=True`` runs sumo-gui (traci).
    sumo_args : iterable of str
        More SUMO options (they override the configuration's).
    progress : callable, optional
        Called every 100 steps with the SUMO time (s) and the number of controlled vehicles
        (with ``driver="sumo-acc"`` the chosen vehicles in the network; 0 with ``"sumo"``).
    vclasses, penetration, seed
        Also control the vehicles of these vClasses; a seeded share
        ``penetration`` of the vType / vClass vehicles (:class:`~runner.sumo.fleet.FleetSelection`;
        the seed also assigns catalogue sets per vehicle).
    profile : NetworkProfile, optional
        The network ACC (:mod:`acc_controller.network_profile`); ``None``: the study's law.
    driver : {"plugin", "sumo", "sumo-acc"}
        ``plugin`` (default): the external ACC drives the chosen vehicles; ``sumo``: the
        configuration as it is (SUMO alone); ``sumo-acc``: the same chosen vehicles driven by
        SUMO's own ACC model (:mod:`runner.sumo.native_acc`, ``tau`` = the controller's time gap).
        The figures are the same for all three.
    record_neighbours : bool
        Also record the controlled vehicles' adjacent-lane leaders
        (:attr:`PlugResult.neighbours`; two ``getNeighbors`` calls per vehicle and
        recorded step), for cut-in events (``cutin-acc events``).

    Raises
    ------
    PluginError
        Unknown vType or vehicle; nothing to control.
    ParameterError
        A bad ``end``, ``record_every`` or controller setting.
    FileNotFoundError
        No file at ``config``.
    SumoError
        SUMO refused the configuration.
    """
    import pandas as pd

    vtypes, vehicles = tuple(vtypes), tuple(vehicles)
    vclasses = tuple(vclasses)
    if driver not in DRIVERS:
        raise ParameterError(f"driver must be one of {', '.join(DRIVERS)}, got {driver!r}")
    control = driver == "plugin"
    if driver != "sumo" and not vtypes and not vehicles and not vclasses:
        raise PluginError("give at least one vType, vClass or vehicle id to control")
    if not (isinstance(record_every, int) and record_every >= 1):
        raise ParameterError(f"record_every must be an integer >= 1, got {record_every!r}")
    if end is not None and not end > 0:
        raise ParameterError(f"end must be > 0 s, got {end!r}")
    config = Path(config)
    if not config.is_file():
        raise FileNotFoundError(f"no SUMO configuration at {config}")
    args = [
        "-c",
        str(config),
        "--no-step-log",
        "true",
        *(["--end", repr(float(end))] if end else []),
        *sumo_args,
    ]
    columns: dict[str, list] = {name: [] for name in STATE_COLUMNS}
    collisions: dict[tuple[str, str], tuple] = {}
    controlled: dict[str, None] = {}
    traffic = {"departed": 0, "arrived": 0, "arrived_controlled": 0, "teleported": 0, "emergency_stops": 0}
    departures: dict[str, float] = {}
    travel: dict[str, float] = {}
    stopped_max: dict[str, float] = {}
    stuck: set[str] = set()
    stuck_at_road: set[str] = set()
    in_network: list[int] = []  # vehicles in the network at each waiting-time sample
    native = None
    scratch = None
    recorder = None
    if record_neighbours and control:
        from runner.sumo.events import NeighbourRecorder

        recorder = NeighbourRecorder(profile.reference_length if profile is not None else None)
    if driver == "sumo-acc":
        import tempfile

        from runner.sumo.fleet import FleetSelection
        from runner.sumo.native_acc import TWIN_PREFIX, native_acc_inputs

        time_gap = (
            params.time_gap if isinstance(params, ControllerParams) else float(np.median(params.time_gap))
        )
        scratch = tempfile.TemporaryDirectory(prefix="cutin-acc-native-")
        args = [*args, *native_acc_inputs(config, args, time_gap, Path(scratch.name))]
        native = FleetSelection(vtypes=vtypes, vclasses=vclasses, penetration=penetration, seed=seed)
        explicit = set(vehicles)
    with Session(args, backend=backend, gui=gui) as session:
        conn = session.conn
        sim = conn.simulation
        plugin = None
        if control:
            plugin = AccPlugin(
                conn,
                params,
                sensing,
                response,
                vehicles=vehicles,
                vtypes=vtypes,
                vclasses=vclasses,
                penetration=penetration,
                sensor_range=sensor_range,
                desired_speed=desired_speed,
                intent=intent,
                seed=seed,
                profile=profile,
                assign_sets="seeded" if profile is not None else "cyclic",
            )
            controlled.update(dict.fromkeys(plugin.vehicle_ids))
        config_end = float(sim.getEndTime())
        stop = config_end if config_end >= 0 else math.inf  # ``end`` is SUMO's --end here
        step = 0
        ids: tuple[str, ...] = ()
        # the stepping core's step and collision reads (runner.sumo.stepping: the fast path in one place)
        sumo_step = step_function(conn)
        get_collisions = fast_call(conn, "simulation", "getCollisions")
        clock = time.perf_counter
        sumo_time = 0.0
        started = clock()
        while sim.getMinExpectedNumber() > 0 and sim.getTime() < stop - 1e-9:
            before = clock()
            sumo_step()
            sumo_time += clock() - before
            step += 1
            now = round(float(sim.getTime()), 6)
            departed = sim.getDepartedIDList()
            for v in departed:
                departures[v] = now
            if native is not None and departed:
                chosen = native.choose(departed, conn.vehicle) if native.by_kind else []
                chosen += [v for v in departed if v in explicit and v not in chosen]
                for v in chosen:
                    conn.vehicle.setType(v, TWIN_PREFIX + conn.vehicle.getTypeID(v))
                    controlled[v] = None
            arrived = sim.getArrivedIDList()
            for v in arrived:
                if v in departures:
                    travel[v] = now - departures[v]
            traffic["arrived"] += len(arrived)
            traffic["arrived_controlled"] += sum(1 for v in arrived if v in controlled)
            traffic["teleported"] += sim.getStartingTeleportNumber()
            traffic["emergency_stops"] += len(sim.getEmergencyStoppingVehiclesIDList())
            if step % _WAIT_SAMPLE_STEPS == 0:
                get_wait = conn.vehicle.getWaitingTime
                present = conn.vehicle.getIDList()
                in_network.append(len(present))
                for v in present:
                    wait = get_wait(v)
                    if wait > STUCK_AFTER_S and v not in stuck:  # where it stands when it passes 60 s
                        stuck.add(v)
                        if _held_by_road(conn, v):
                            stuck_at_road.add(v)
                    if wait > 0 and v in controlled:
                        stopped_max[v] = max(stopped_max.get(v, 0.0), wait)
            if plugin is None:
                for c in get_collisions():
                    role = collision_role(c.collider in controlled, c.victim in controlled, c.type, c.lane)
                    acc = (
                        c.collider
                        if c.collider in controlled
                        else (c.victim if c.victim in controlled else "")
                    )
                    collisions.setdefault(
                        (c.collider, c.victim),
                        (now - float(sim.getDeltaT()), c.collider, c.victim, c.colliderType, c.victimType, c.type,
                         c.lane, c.pos, role, acc, "", math.nan, math.nan),
                    )  # fmt: skip
                if progress is not None and step % 100 == 0:  # the chosen vehicles SUMO's ACC drives now
                    progress(
                        float(sim.getTime()), sum(1 for v in conn.vehicle.getIDList() if v in controlled)
                    )
                continue
            commanded = plugin.step().copy()  # NaN where SUMO's own driver drives (pull-out)
            state_time = round(float(plugin.readings_time), 6)  # SUMO's times, without float noise
            ids = plugin.vehicle_ids
            if departed:  # attached by this step (departures are the only way in)
                controlled.update(dict.fromkeys(ids))
            reported = get_collisions()
            rows = {v: i for i, v in enumerate(ids)} if reported else {}
            for c in reported:
                if (c.collider, c.victim) in collisions:
                    continue
                role = collision_role(c.collider in rows, c.victim in rows, c.type, c.lane)
                acc = c.collider if c.collider in rows else (c.victim if c.victim in rows else "")
                sensed, spacing, demand = "", math.nan, math.nan
                if acc:
                    i = rows[acc]
                    sensed = str(plugin.sensed_ids()[i])
                    spacing = (
                        float(plugin.readings.spacing[i]) if plugin.readings.target[i] >= 0 else math.nan
                    )
                    demand = float(plugin.controller.demand[i])
                collisions[(c.collider, c.victim)] = (
                    state_time, c.collider, c.victim, c.colliderType, c.victimType, c.type, c.lane, c.pos,
                    role, acc, sensed, spacing, demand,
                )  # fmt: skip
            if ids and step % record_every == 0:
                readings = plugin.readings
                speed, accel = plugin.controller.last_state()
                n = len(ids)
                columns["time"].append(np.full(n, state_time))
                columns["vehicle"].append(np.asarray(ids, dtype=object))
                columns["speed_mps"].append(speed)
                columns["accel_mps2"].append(accel)
                columns["lane"].append(_lanes(plugin, conn))
                columns["target"].append(plugin.sensed_ids())
                columns["spacing_m"].append(np.where(readings.target >= 0, readings.spacing, np.nan))
                columns["target_speed_mps"].append(
                    np.where(readings.target >= 0, readings.target_speed, np.nan)
                )
                columns["cutins"].append(readings.cutins.copy())
                columns["demand_mps2"].append(plugin.controller.demand.copy())
                columns["commanded_speed_mps"].append(commanded)
                columns["set_speed_mps"].append(plugin.controller.desired_speed.copy())
                columns["law"].append(_law_names(plugin.controller))
                columns["road_set"].append(_road_names(plugin, n))
                columns["yielding"].append(plugin.yielding.copy())
                if recorder is not None:
                    recorder.record(conn.vehicle, ids, state_time)
            if progress is not None and step % 100 == 0:
                progress(float(sim.getTime()), len(ids))
        wall = time.perf_counter() - started
        end_time = float(sim.getTime())
        version = session.version()
        if plugin is not None and plugin.road is not None:
            counts = plugin.road.counts
            traffic.update(
                vehicle_steps=counts.vehicle_steps,
                zone_vehicle_steps=counts.zone_vehicle_steps,
                road_vehicle_steps=dict(counts.road_vehicle_steps),
                road_steps=counts.road_steps,
                takeover_vehicle_steps=counts.takeover_vehicle_steps,
                takeover_steps=counts.takeover_steps,
                yield_vehicle_steps=counts.yield_vehicle_steps,
                acc_law_share=counts.acc_share,
            )
    if scratch is not None:
        scratch.cleanup()
    traffic["departed"] = len(departures)
    times = np.array(list(travel.values()), dtype=float)
    own = np.array([t for v, t in travel.items() if v in controlled], dtype=float)
    others = np.array([t for v, t in travel.items() if v not in controlled], dtype=float)
    traffic.update(
        mean_travel_time_s=float(times.mean()) if times.size else math.nan,
        mean_travel_time_controlled_s=float(own.mean()) if own.size else math.nan,
        mean_travel_time_uncontrolled_s=float(others.mean()) if others.size else math.nan,
        max_stopped_s=max(stopped_max.values(), default=0.0),
        stuck=len(stuck),
        stuck_controlled=len(stuck & set(controlled)),
        stuck_at_road=len(stuck_at_road),
        stuck_at_road_controlled=len(stuck_at_road & set(controlled)),
        mean_vehicles_in_network=float(np.mean(in_network)) if in_network else math.nan,
    )
    states = pd.DataFrame(
        {
            name: np.concatenate(parts) if parts else np.zeros(0, dtype=_STATE_DTYPES.get(name, float))
            for name, parts in columns.items()
        },
        columns=list(STATE_COLUMNS),
    )
    return PlugResult(
        states=states,
        collisions=pd.DataFrame(list(collisions.values()), columns=list(COLLISION_COLUMNS)),
        n_steps=step,
        end_time=end_time,
        controlled=list(controlled),
        sumo_version=version,
        traffic=traffic,
        wall_time_s=wall,
        sumo_step_time_s=sumo_time,
        neighbours=recorder.table() if recorder is not None else None,
    )


#: The drivers :func:`run_plugged` runs a configuration with.
DRIVERS = ("plugin", "sumo", "sumo-acc")

#: A vehicle whose waiting time (SUMO's: time at under 0.1 m/s since it last moved) exceeds this
#: (s) counts as stuck; sampled every :data:`_WAIT_SAMPLE_STEPS` steps for every vehicle.
STUCK_AFTER_S = 60.0
_WAIT_SAMPLE_STEPS = 50
#: A stuck vehicle within this distance (m) of its lane's end and with no vehicle this close ahead
#: waits at the road itself (a yield or stop line, a red light, a lane end), not in a queue.
_HEAD_DISTANCE_M = 10.0


def _held_by_road(conn, vehicle_id: str) -> bool:
    """Whether the road itself holds ``vehicle_id``, not a queue.

    It stands within :data:`_HEAD_DISTANCE_M` of its lane's end (a stop line, a red light, a
    lane end) or inside a junction, with no vehicle within :data:`_HEAD_DISTANCE_M` ahead.
    SUMO's ``getLeader`` may return a leader beyond the distance asked for (that distance is
    its least look-ahead), and no leader as ``None`` or ``("", -1)``: both are checked.
    """
    vehicle = conn.vehicle
    lane = vehicle.getLaneID(vehicle_id)
    to_lane_end_m = conn.lane.getLength(lane) - vehicle.getLanePosition(vehicle_id)
    if not lane.startswith(":") and to_lane_end_m > _HEAD_DISTANCE_M:
        return False
    leader = vehicle.getLeader(vehicle_id, _HEAD_DISTANCE_M)
    return not leader or not leader[0] or leader[1] > _HEAD_DISTANCE_M


def _law_names(controller) -> np.ndarray:
    """Per row, which of :data:`LAWS` set the last demand (``gap`` for the study's unbounded law)."""
    names = np.full(controller.n_vehicles, "gap", dtype=object)
    names[controller.cruising] = "cruise"
    names[controller.avoiding] = "avoid"
    names[controller.limited] = "bound"
    names[controller.taking_over] = "takeover"
    return names


def _lanes(plugin, conn) -> np.ndarray:
    """Lane ids of the controlled vehicles (the road watch's, read this step, or asked of SUMO)."""
    if plugin.road is not None:
        return np.asarray(plugin.road.lanes, dtype=object)
    return np.asarray([conn.vehicle.getLaneID(v) for v in plugin.vehicle_ids], dtype=object)


def _road_names(plugin, n: int) -> np.ndarray:
    from runner.sumo.road import ZONE_KINDS

    if plugin.road is None:
        return np.full(n, "", dtype=object)
    return np.asarray(ZONE_KINDS, dtype=object)[plugin.road.road_set]
