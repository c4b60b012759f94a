"""Run a user's own SUMO configuration with the external ACC driving chosen vehicles.

:func:`run_plugged` starts the configuration (``sumo -c FILE``), attaches an
:class:`~runner.plugin.AccPlugin` to the given vTypes and vehicle ids, and
steps until the configuration ends (its ``end`` time, or no vehicle left) or
until ``end``. Every ``record_every`` steps it records each controlled
vehicle's speed and acceleration, the sensed vehicle and the spacing to it,
the demand and the commanded speed; SUMO's collisions are collected every
step, each once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from acc_controller.anticipation import IntentPredictor
from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ControllerParams, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from runner.plugin import AccPlugin, PluginError
from runner.session import Session

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["PlugResult", "run_plugged", "STATE_COLUMNS", "COLLISION_COLUMNS"]

#: Columns of :attr:`PlugResult.states`.
STATE_COLUMNS = (
    "time",
    "vehicle",
    "speed_mps",
    "accel_mps2",
    "target",
    "spacing_m",
    "demand_mps2",
    "commanded_speed_mps",
)
#: Columns of :attr:`PlugResult.collisions`.
COLLISION_COLUMNS = ("time", "collider", "victim", "collider_type", "victim_type", "type", "lane", "pos")
_STATE_DTYPES = {"vehicle": object, "target": object}


@dataclass
class PlugResult:
    """What a plugged run produced.

    Attributes
    ----------
    states : pandas.DataFrame
        One row per recorded step and controlled vehicle (:data:`STATE_COLUMNS`),
        all quantities of the state SUMO labels ``time`` (s; its FCD output's
        timestep): the vehicle's speed (m/s) and realised acceleration (m/s²),
        the sensed vehicle (``""`` for none) and the front-to-front spacing to
        it (m, NaN for none); then what the controller made of it: the demand
        (m/s², from the readings θ earlier) and the speed commanded for the
        next step (m/s).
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
    """

    states: pd.DataFrame
    collisions: pd.DataFrame
    n_steps: int
    end_time: float
    controlled: list[str] = field(default_factory=list)
    sumo_version: str = ""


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
        delay / anticipation, response (see :class:`~runner.plugin.AccPlugin`).
    end : float, optional
        Stop at this SUMO time (s), which replaces the configuration's own end
        time (SUMO's ``--end``); default: that end time. Either way the run
        also stops when no vehicle is left or expected.
    sensor_range, desired_speed, intent
        As in :class:`~runner.plugin.AccPlugin`; ``intent`` anticipates the
        cut-ins of adjacent-lane vehicles from their lateral motion.
    record_every : int
        Record the states every this many steps (``>= 1``).
    backend, gui
        ``libsumo`` (default) or ``traci``; ``gui=True`` runs sumo-gui (traci).
    sumo_args : iterable of str
        More SUMO options (they override the configuration's).
    progress : callable, optional
        Called every 100 steps with the SUMO time (s) and the number of controlled vehicles.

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
    if not vtypes and not vehicles:
        raise PluginError("give at least one vType or vehicle id to control")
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
    with Session(args, backend=backend, gui=gui) as session:
        conn = session.conn
        plugin = AccPlugin(
            conn,
            params,
            sensing,
            response,
            vehicles=vehicles,
            vtypes=vtypes,
            sensor_range=sensor_range,
            desired_speed=desired_speed,
            intent=intent,
        )
        config_end = float(conn.simulation.getEndTime())
        stop = config_end if config_end >= 0 else math.inf  # ``end`` is SUMO's --end here
        step = 0
        while conn.simulation.getMinExpectedNumber() > 0 and conn.simulation.getTime() < stop - 1e-9:
            conn.simulationStep()
            commanded = plugin.step().copy()
            step += 1
            state_time = round(float(plugin.readings_time), 6)  # SUMO's times, without float noise
            for c in conn.simulation.getCollisions():
                collisions.setdefault(
                    (c.collider, c.victim),
                    (state_time, c.collider, c.victim, c.colliderType, c.victimType, c.type, c.lane, c.pos),
                )
            ids = plugin.vehicle_ids
            controlled.update(dict.fromkeys(ids))
            if ids and step % record_every == 0:
                readings = plugin.readings
                speed, accel = plugin.controller.last_state()
                n = len(ids)
                columns["time"].append(np.full(n, state_time))
                columns["vehicle"].append(np.asarray(ids, dtype=object))
                columns["speed_mps"].append(speed)
                columns["accel_mps2"].append(accel)
                columns["target"].append(plugin.sensed_ids())
                columns["spacing_m"].append(np.where(readings.target >= 0, readings.spacing, np.nan))
                columns["demand_mps2"].append(plugin.controller.demand.copy())
                columns["commanded_speed_mps"].append(commanded)
            if progress is not None and step % 100 == 0:
                progress(float(conn.simulation.getTime()), len(ids))
        end_time = float(conn.simulation.getTime())
        version = session.version()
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
    )
