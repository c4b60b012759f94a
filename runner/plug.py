"""Run a user's own SUMO configuration with the external ACC driving chosen vehicles.

:func:`run_plugged` starts the configuration (``sumo -c FILE``), attaches an
:class:`~runner.plugin.AccPlugin` to the given vTypes and vehicle ids, and
steps until the configuration ends (no vehicle left, or its ``end`` time) or
until ``end``. Every ``record_every`` steps it records each controlled
vehicle's commanded speed, realised acceleration, demand, the sensed vehicle
and the spacing to it; SUMO's collisions are collected every step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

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
    "demand_mps2",
    "target",
    "spacing_m",
)
#: Columns of :attr:`PlugResult.collisions`.
COLLISION_COLUMNS = ("time", "collider", "victim", "collider_type", "victim_type", "type", "lane", "pos")


@dataclass
class PlugResult:
    """What a plugged run produced.

    Attributes
    ----------
    states : pandas.DataFrame
        One row per recorded step and controlled vehicle (:data:`STATE_COLUMNS`):
        SUMO time (s, ``simulation.getTime()`` after the step), vehicle id,
        commanded speed for the next step (m/s), realised acceleration and
        demand (m/s²), the sensed vehicle (``""`` for none) and the
        front-to-front spacing to it (m, NaN for none).
    collisions : pandas.DataFrame
        SUMO's collisions (:data:`COLLISION_COLUMNS`), with the SUMO time of the step.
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
        Stop at this SUMO time (s); default: when the configuration ends.
    sensor_range, desired_speed
        As in :class:`~runner.plugin.AccPlugin`.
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
    args = ["-c", str(config), "--no-step-log", "true", *sumo_args]
    columns: dict[str, list] = {name: [] for name in STATE_COLUMNS}
    collisions: list[tuple] = []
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
        )
        step = 0
        while conn.simulation.getMinExpectedNumber() > 0:
            if end is not None and conn.simulation.getTime() >= end - 1e-9:
                break
            conn.simulationStep()
            speeds = plugin.step()
            step += 1
            now = float(conn.simulation.getTime())
            for c in conn.simulation.getCollisions():
                collisions.append(
                    (now, c.collider, c.victim, c.colliderType, c.victimType, c.type, c.lane, c.pos)
                )
            ids = plugin.vehicle_ids
            controlled.update(dict.fromkeys(ids))
            if ids and step % record_every == 0:
                readings = plugin.readings
                ctl = plugin.controller
                sensed = plugin.sensed()
                n = len(ids)
                columns["time"].append(np.full(n, now))
                columns["vehicle"].append(np.asarray(ids, dtype=object))
                columns["speed_mps"].append(np.asarray(speeds, dtype=float))
                columns["accel_mps2"].append(ctl.accel.copy())
                columns["demand_mps2"].append(ctl.demand.copy())
                columns["target"].append(np.asarray([sensed[v] for v in ids], dtype=object))
                spacing = np.where(readings.target >= 0, readings.spacing, np.nan)
                columns["spacing_m"].append(spacing)
            if progress is not None and step % 100 == 0:
                progress(now, len(ids))
        end_time = float(conn.simulation.getTime())
        version = session.version()
    states = pd.DataFrame(
        {name: np.concatenate(parts) if parts else np.zeros(0) for name, parts in columns.items()},
        columns=list(STATE_COLUMNS),
    )
    return PlugResult(
        states=states,
        collisions=pd.DataFrame(collisions, columns=list(COLLISION_COLUMNS)),
        n_steps=step,
        end_time=end_time,
        controlled=list(controlled),
        sumo_version=version,
    )
