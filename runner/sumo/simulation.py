"""One cut-in in SUMO: the scenario's three vehicles, the external ACC on the follower.

:func:`run_cutin` writes the scenario's SUMO inputs, starts SUMO (libsumo),
inserts the follower, the original leader and the cut-in vehicle at their
start states, scripts the leader and the cut-in vehicle
(:mod:`runner.sumo.manoeuvres`) and drives the follower with the plugin
(:mod:`runner.sumo.plugin`) every step, from ``time.start`` to ``time.end``.

How the outcome is measured
---------------------------
* **Collision**: SUMO's own verdict, physical overlap
  (``--collision.mingap-factor 0``) between the follower and the cut-in
  vehicle at some paper time ``t >= 0``, read every step with
  ``simulation.getCollisions()``; its time is :attr:`SumoRun.collision_time`.
* **TTC**: the gap crossing 0 within that collision step, by linear
  interpolation of the gap between the last step before the collision and
  the collision step (0 if the vehicles overlap at the cut-in itself).
* **Minimum gap**: over the steps with ``t >= 0``. The gap is continuous, so
  its infimum over ``t > 0`` is its minimum over ``[0, end]``; the sampled
  minimum misses the continuous one by at most ``step²/8·|Δa|``.

The gap is ``position(cut-in) - position(follower) - vehicle.length`` from
SUMO's lane positions (fronts, same straight edge).

These rules are implemented once in :mod:`runner.sumo.outcome_rules` and the
follower's delay-line history before the start in :func:`delay_line_history`;
the packed runs (:mod:`runner.sumo.packed`) use both.
"""

from __future__ import annotations

import functools
import logging
import math
import tempfile
import threading
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a table is built: batch workers start without it
    import pandas as pd

from acc_controller.anticipation import IntentPredictor
from acc_controller.controller import constant_speed_history
from acc_controller.delay_line import delay_in_steps
from acc_controller.network_profile import NetworkProfile
from acc_controller.validation import ParameterError
from analysis.engine.outcome import CutInOutcome
from runner.sumo.manoeuvres import ScriptedManoeuvres
from runner.sumo.outcome_rules import pair_collision_times, sumo_outcome
from runner.sumo.plugin import AccPlugin
from runner.sumo.session import Session, SumoError, fast_call, sumo_exceptions
from runner.sumo.stepping import SumoCollision, drive_steps
from sumo_scenarios.scenario import Scenario
from sumo_scenarios.sumo_inputs import ROLES, ScenarioLayout, scenario_layout, write_sumo_inputs

__all__ = [
    "SumoRun",
    "SumoCollision",
    "run_cutin",
    "scenario_layout_checked",
    "delay_line_history",
    "switch_in_history",
    "left_the_road",
    "TRAJECTORY_COLUMNS",
    "PREDICTORS",
]

logger = logging.getLogger(__name__)

#: Columns of :attr:`SumoRun.trajectories`.
TRAJECTORY_COLUMNS = ("time", "vehicle", "position", "speed", "acceleration", "lane", "lateral_position")
#: Anticipation predictors :func:`run_cutin` accepts.
PREDICTORS = ("scheduled", "intent")


@dataclass(frozen=True, eq=False)
class SumoRun:
    """The result of one SUMO cut-in run.

    Attributes
    ----------
    outcome : CutInOutcome
        ``engine="sumo"``; see the module notes for how each field is measured.
    trajectories : pandas.DataFrame
        Built on first access from :attr:`columns`. One row per vehicle and step: ``time`` (paper time, s), ``vehicle``
        (``follower``, ``leader``, ``cutin``), ``position`` (m, the front,
        relative to the follower's front at the start), ``speed`` (m/s),
        ``acceleration`` (m/s², the speed change over the last step divided by
        the step, as SUMO defines it; 0 at the start), ``lane`` (index, 0 =
        the follower's lane), ``lateral_position`` (m, the vehicle's centre
        from the centre of lane 0, to the left).
    columns : dict of ndarray
        The trajectory columns, each of shape ``(3·n_states,)``.
    sumo_version : str
        E.g. ``"1.28.0"``.
    collisions : tuple of SumoCollision
        Every collision SUMO reported (any pair, any time).
    collision_time : float or None
        Paper time of the first follower/cut-in collision at ``t >= 0``.
    switch_time : float
        Paper time from which the follower's sensor reported the cut-in vehicle.
    anticipated : bool
        Whether the prediction hit (scheduled predictor with accuracy p; for
        the intent predictor: whether it switched before t = 0).
    predictor : str
        ``scheduled`` or ``intent``.
    vehicle_length : float
        l' (m), the length subtracted from the spacing to give the gap.
    files : dict
        Paths of the SUMO files used and written (when ``out_dir`` was given).
    fcd, ssm : pandas.DataFrame or None
        SUMO's floating-car data (Parquet columns as SUMO names them) and the
        SSM device's conflicts (one row per conflict and measure), if requested.
    """

    outcome: CutInOutcome
    columns: dict = field(repr=False)
    sumo_version: str
    collisions: tuple[SumoCollision, ...] = ()
    collision_time: float | None = None
    switch_time: float = 0.0
    anticipated: bool = False
    predictor: str = "scheduled"
    vehicle_length: float = 3.0
    files: dict = field(default_factory=dict, repr=False)
    fcd: pd.DataFrame | None = field(default=None, repr=False)
    ssm: pd.DataFrame | None = field(default=None, repr=False)

    @functools.cached_property
    def trajectories(self) -> pd.DataFrame:
        """The recorded states as a tidy table (built on first access)."""
        import pandas as pd

        return pd.DataFrame(self.columns, columns=list(TRAJECTORY_COLUMNS))

    def gap(self) -> pd.Series:
        """Gap (m) follower → cut-in vehicle per paper time: spacing minus the vehicle length."""
        tr = self.trajectories
        f = tr[tr.vehicle == "follower"].set_index("time").position
        c = tr[tr.vehicle == "cutin"].set_index("time").position
        return (c - f - self.vehicle_length).rename("gap")


def delay_line_history(
    plugin: AccPlugin,
    layout: ScenarioLayout,
    switch_time: float,
    *,
    leader: str = "leader",
    cutin: str = "cutin",
) -> tuple[np.ndarray, np.ndarray]:
    """Delay-line history of one follower before the start, for :meth:`AccPlugin.attach`.

    Before ``time.start`` every vehicle drove at its start speed
    (:func:`~acc_controller.controller.constant_speed_history`); the sensor
    reported the original leader, and the cut-in vehicle from the switch time
    on (an anticipation beyond the start puts the switch before it).

    Parameters
    ----------
    plugin : AccPlugin
        The plugin the follower is attached to (its delay line's number of
        slots and its target codes).
    layout : ScenarioLayout
        Start positions and speeds of the three vehicles, start time and step.
    switch_time : float
        Paper time (s) from which the sensor reports the cut-in vehicle.
    leader, cutin : str
        SUMO ids of the original leader and the cut-in vehicle (the roles by
        default, as in :func:`run_cutin`).

    Returns
    -------
    continuous : ndarray, shape (n_slots, 1, 4)
        ``[spacing, target_speed, speed, accel]`` of the sample ``k + 1``
        steps before the start, for ``k`` in ``range(n_slots)``.
    held : ndarray of int, shape (n_slots, 1, 2)
        The sensed vehicle's target code and whether it is the cut-in vehicle.
    """
    n_slots = plugin.controller.delay_line.n_slots
    ages = layout.step * (1.0 + np.arange(n_slots))
    v_f = layout.speeds["follower"]
    cont = {}
    for role in ("leader", "cutin"):
        spacing = layout.positions[role] - layout.follower_position
        cont[role] = constant_speed_history(ages, [spacing], [layout.speeds[role]], [v_f])
    sample_times = layout.start - ages
    on_cutin = sample_times >= switch_time - 1e-9
    continuous = np.where(on_cutin[:, None, None], cont["cutin"], cont["leader"])
    codes = np.where(on_cutin, plugin.target_code(cutin), plugin.target_code(leader))
    held = np.stack([codes, on_cutin.astype(np.int64)], axis=-1)[:, None, :]
    return continuous, held


def switch_in_history(switch_time: float, layout: ScenarioLayout) -> bool:
    """Whether the sensor's switch to the cut-in vehicle lies in the delay line's history.

    Strictly before the start (an anticipation beyond ``-time.start``), the
    history holds the switch (:func:`delay_line_history`) and the follower
    starts sensing the cut-in vehicle, the switch already counted. A switch
    *at* the start is the first sample's: the plugin's schedule counts it
    there, like any later switch (a history without it and a switch counted
    nowhere would leave a max-braking follower on its linear law).
    """
    return switch_time < layout.start - 1e-9


def _parse_ssm(path: Path, start: float) -> pd.DataFrame:
    import pandas as pd

    rows = []
    if path.exists():
        for conflict in ET.parse(path).getroot().iter("conflict"):
            base = {
                "begin": float(conflict.get("begin")) + start,
                "end": float(conflict.get("end")) + start,
                "ego": conflict.get("ego"),
                "foe": conflict.get("foe"),
            }
            for child in conflict:
                if child.tag in ("minTTC", "maxDRAC", "PET", "maxMDRAC"):
                    value = child.get("value")
                    t = child.get("time")
                    rows.append(
                        {
                            **base,
                            "measure": child.tag,
                            "value": float(value) if value not in (None, "NA") else math.nan,
                            "time": float(t) + start if t not in (None, "NA") else math.nan,
                        }
                    )
    return pd.DataFrame(rows, columns=["begin", "end", "ego", "foe", "measure", "value", "time"])


def _getters(conn) -> tuple:
    """Per-vehicle getters of the recorded state (the SWIG functions under libsumo)."""
    names = ("getLanePosition", "getSpeed", "getLaneIndex", "getLateralLanePosition")
    return tuple(fast_call(conn, "vehicle", name) for name in names)


def run_cutin(
    scenario: Scenario,
    *,
    out_dir: Path | str | None = None,
    fcd: bool = False,
    ssm: bool = False,
    predictor: str = "scheduled",
    seed: int = 0,
    backend: str = "libsumo",
    gui: bool = False,
    profile: NetworkProfile | None = None,
) -> SumoRun:
    """Run one cut-in scenario in SUMO with the external ACC on the follower.

    Parameters
    ----------
    scenario : Scenario
    out_dir : path, optional
        Keep the SUMO files (network, routes, configuration, error log,
        collision output and requested outputs) in ``out_dir/sumo``; by default
        they go to a per-thread temporary directory, overwritten by the next
        run and removed when the process ends.
    fcd : bool
        Also record SUMO's floating-car data (:attr:`SumoRun.fcd`).
    ssm : bool
        Equip the follower with SUMO's SSM device (TTC, DRAC, PET;
        :attr:`SumoRun.ssm`). Its TTC is instantaneous (gap/closing speed),
        not the trajectory TTC of the outcome.
    predictor : {"scheduled", "intent"}
        How anticipation φ is realised: ``scheduled`` (the sensor knows the
        scripted cut-in time; prediction accuracy p decides misses with a
        generator seeded by ``seed``) or ``intent`` (predicted from the cut-in
        vehicle's lateral motion; sees nothing before an instant lane change).
    seed : int
        Seed (>= 0) of the missed-prediction draw.
    backend : {"libsumo", "traci"}
        ``libsumo`` (in-process, fast; default) or ``traci`` (SUMO as a
        subprocess; same results, slower).
    gui : bool
        Watch the run in ``sumo-gui`` (implies ``backend="traci"``; the GUI
        starts playing at once and closes at the end).
    profile : NetworkProfile, optional
        Drive the follower with the network ACC profile
        (:mod:`acc_controller.network_profile`) instead of the study's
        unbounded law: to check that its bounds, set speed, collision avoidance
        and hand-over zones do not change what the study's model predicts on a
        straight road.

    Returns
    -------
    SumoRun

    Raises
    ------
    ParameterError
        Bad input found before SUMO starts: not a Scenario, paper time 0 or a
        gradual lane change off the step grid, a delay in ``(0, step)``, an
        unknown predictor.
    SessionError
        libsumo already runs another simulation in this process.
    SumoError
        SUMO refused the inputs or failed during the run (SUMO's message included).
    """
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario must be a Scenario, got {type(scenario).__name__}")
    if predictor not in PREDICTORS:
        raise ParameterError(f"predictor must be one of {', '.join(PREDICTORS)}, got {predictor!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not seed >= 0:
        raise ParameterError(f"seed must be an integer >= 0, got {seed!r}")
    if backend not in ("libsumo", "traci"):
        raise ParameterError(f"backend must be 'libsumo' or 'traci', got {backend!r}")
    if predictor == "intent" and scenario.sensing.prediction_accuracy < 1.0:
        warnings.warn(
            "sensing.prediction_accuracy applies to the scheduled predictor only; the intent predictor "
            "misses what it cannot see instead",
            UserWarning,
            stacklevel=2,
        )
    layout = scenario_layout_checked(scenario)
    if profile is not None and not isinstance(profile, NetworkProfile):
        raise ParameterError(f"profile must be a NetworkProfile or None, got {profile!r}")
    how = {
        "predictor": predictor,
        "seed": seed,
        "backend": "traci" if gui else backend,
        "gui": bool(gui),
        "profile": profile,
    }
    if out_dir is not None:
        return _run_in(scenario, layout, Path(out_dir) / "sumo", True, fcd, ssm, **how)
    return _run_in(scenario, layout, _scratch_directory(), False, fcd, ssm, **how)


_SCRATCH = threading.local()


def _scratch_directory() -> Path:
    """A temporary directory for this thread's SUMO files, reused by its runs and removed at exit."""
    scratch = getattr(_SCRATCH, "directory", None)
    if scratch is None or not Path(scratch.name).exists():
        scratch = _SCRATCH.directory = tempfile.TemporaryDirectory(prefix="cutin-acc-run-")
    return Path(scratch.name)


def left_the_road(layout: ScenarioLayout, time: float) -> SumoError:
    """The error of a run in which a vehicle drove off the end of the scenario's road."""
    return SumoError(
        f"a vehicle left the {layout.road.length:.0f} m road at t = {time:.3f} s (speeds beyond the network's bound)"
    )


def scenario_layout_checked(scenario: Scenario) -> ScenarioLayout:
    """:func:`~sumo_scenarios.sumo_inputs.scenario_layout` plus the controller's own checks."""
    layout = scenario_layout(scenario)
    try:
        delay_in_steps(scenario.sensing.delay, layout.step)
    except ParameterError as exc:
        raise ParameterError(f"sensing.{exc}") from None
    return layout


def _run_in(
    scenario: Scenario,
    layout: ScenarioLayout,
    directory: Path,
    keep: bool,
    fcd: bool,
    ssm: bool,
    predictor: str,
    seed: int,
    backend: str,
    gui: bool,
    profile: NetworkProfile | None,
) -> SumoRun:
    inputs = write_sumo_inputs(scenario, directory, fcd=fcd, ssm=ssm, collisions=keep, copy_network=keep)
    args = inputs.sumo_args() + (["--start", "true", "--quit-on-end", "true"] if gui else [])
    with Session(args, backend=backend, gui=gui, error_log=inputs.outputs["errors"]) as session:
        try:
            result = _drive(session, scenario, layout, predictor, seed, profile)
        except sumo_exceptions() as exc:
            raise session.failure(exc, "the run") from None
    files = {}
    if keep:
        files.update(
            {"network": inputs.network, "routes": inputs.routes, "config": inputs.config, **inputs.outputs}
        )
    if fcd:
        import pandas as pd

        fcd_frame = pd.read_parquet(inputs.outputs["fcd"])
    else:
        fcd_frame = None
    ssm_frame = _parse_ssm(inputs.outputs["ssm"], layout.start) if ssm else None
    return SumoRun(**result, vehicle_length=layout.length, files=files, fcd=fcd_frame, ssm=ssm_frame)


def _drive(
    session: Session,
    scenario: Scenario,
    layout: ScenarioLayout,
    predictor: str,
    seed: int,
    profile: NetworkProfile | None = None,
) -> dict:
    conn = session.conn
    vehicle = conn.vehicle
    session.insert(ROLES)  # the state at time.start
    vehicle.setLaneChangeMode("follower", 0)
    manoeuvres = ScriptedManoeuvres(conn, scenario, layout)
    phi = scenario.sensing.anticipation
    intent = IntentPredictor(phi) if predictor == "intent" else None
    plugin = AccPlugin(
        conn,
        scenario.controller,
        scenario.sensing,
        scenario.response,
        sensor_range=1e4,
        intent=intent,
        seed=seed,
        profile=profile,
    )
    # SUMO time of paper time 0 (SUMO's state labels: paper = SUMO + start).
    cutin_sumo_time = -layout.start
    if predictor == "scheduled":
        entry = plugin.schedule_cutin("follower", "cutin", cutin_sumo_time)
        switch_time = entry.switch_time + layout.start
        anticipated = entry.predicted and phi > 0
        if switch_in_history(switch_time, layout):
            entry.started = True
    else:
        switch_time, anticipated = 0.0, False
    initial = "cutin" if switch_in_history(switch_time, layout) else "leader"
    plugin.attach(
        ["follower"], history=delay_line_history(plugin, layout, switch_time), initial_target=initial
    )

    n = layout.n_steps + 1
    state: list[float] = []  # per step and role: position, speed, lane, lateral offset
    # The recorded state of a step: each getter for each role, in this order.
    reads = [(g, v) for v in ROLES for g in _getters(conn)]
    lane_width = layout.road.lane_width
    times = layout.times.tolist()
    sensed_cutin_at = None

    def record(k: int) -> None:
        state.extend([g(v) for g, v in reads])

    def act(k: int) -> None:
        nonlocal sensed_cutin_at
        plugin.step()
        if intent is not None and sensed_cutin_at is None and plugin.sensed()["follower"] == "cutin":
            sensed_cutin_at = times[k]
        manoeuvres.command(k)

    collisions = drive_steps(conn, times, record, act, functools.partial(left_the_road, layout))
    recorded = np.array(state).reshape(n, 3, 4)
    position, speed = recorded[:, :, 0], recorded[:, :, 1]
    lane, lateral = recorded[:, :, 2].astype(np.int64), recorded[:, :, 3]
    if predictor == "intent":
        switch_time = sensed_cutin_at if sensed_cutin_at is not None else math.inf
        anticipated = switch_time < -1e-9

    gap = position[:, 2] - position[:, 0] - layout.length
    outcome, t_hit = sumo_outcome(layout, gap, pair_collision_times(collisions, "follower", "cutin"))
    accel = np.zeros_like(speed)
    accel[1:] = np.diff(speed, axis=0) / layout.step
    columns = {
        "time": np.repeat(layout.times, 3),
        "vehicle": np.tile(np.array(ROLES, dtype=object), n),
        "position": (position - layout.follower_position).ravel(),
        "speed": speed.ravel(),
        "acceleration": accel.ravel(),
        "lane": lane.ravel(),
        "lateral_position": (lane * lane_width + lateral).ravel(),
    }
    return {
        "outcome": outcome,
        "columns": columns,
        "sumo_version": session.version().replace("SUMO ", "").strip(),
        "collisions": tuple(collisions),
        "collision_time": t_hit,
        "switch_time": float(switch_time),
        "anticipated": bool(anticipated),
        "predictor": predictor,
    }
