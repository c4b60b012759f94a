"""SUMO inputs for a cut-in scenario: layout, vehicle types, routes and configuration.

Conventions (they make SUMO's numbers the study's numbers):

* **Time.** SUMO starts at 0 and inserts the three vehicles at 0; SUMO's
  outputs label the state after insertion with time 0, so
  ``paper time = SUMO time + time.start`` (libsumo's ``getTime()`` reads one
  step ahead after ``simulationStep()``; the runner subtracts the step).
  ``time.start`` must be a whole number of steps before the cut-in so that
  paper time 0 is a step.
* **Positions.** SUMO's lane position is the vehicle's front. The follower's
  front starts at ``follower_position`` (m) in lane 0, the original leader's
  at ``follower_position + scenario.initial_spacing("leader")`` in lane 0,
  the cut-in vehicle's at ``follower_position +
  scenario.initial_spacing("cutin")`` in lane 1 (to the left). Speeds are
  ``follower.speed + speed_difference``. ``insertionChecks="none"`` lets
  SUMO insert them exactly there, however close.
* **Length and minGap.** Every vehicle has length ``vehicle.length`` (l')
  and ``minGap = 0``. SUMO's gap to a leader (its ``getLeader``) is then
  exactly the study's gap, front-to-front spacing minus l', and SUMO counts
  a collision (``--collision.mingap-factor 0``) exactly when that gap
  becomes negative: physical overlap.
* **Position update.** ``--step-method.ballistic``: positions advance by
  the mean of the old and new speed, which is exact for piecewise-constant
  accelerations on the step grid and second-order accurate for the lagged
  follower (Euler would add an O(step) position error).
"""

from __future__ import annotations

import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from acc_controller.validation import ParameterError
from sumo_scenarios.network import EDGE_ID, HighwaySpec, highway_network
from sumo_scenarios.scenario import Scenario

__all__ = [
    "ROLES",
    "VTYPE_ID",
    "FOLLOWER_LANE",
    "CUTIN_LANE",
    "MAX_SPEED",
    "ScenarioLayout",
    "SumoInputs",
    "scenario_layout",
    "write_sumo_inputs",
    "scripted_speed_bound",
]

#: Vehicle ids in SUMO, one per role.
ROLES = ("follower", "leader", "cutin")
#: The one vehicle type of the three vehicles.
VTYPE_ID = "cutin-acc"
#: Lane indices (0 = rightmost).
FOLLOWER_LANE = 0
CUTIN_LANE = 1
#: vType maxSpeed (m/s): far above any scenario speed (the speed mode used
#: ignores it anyway; it must only not refuse an insertion).
MAX_SPEED = 100.0
#: Distance (m) from the start of the road to the rearmost vehicle's back.
_REAR_MARGIN = 50.0
#: Road length is rounded up to this (m) so that few networks are cached.
_LENGTH_QUANTUM = 1000.0
_TOL = 1e-9


def _whole_steps(value: float, step: float) -> int | None:
    ratio = value / step
    nearest = round(ratio)
    return int(nearest) if abs(ratio - nearest) <= _TOL * max(1.0, abs(ratio)) else None


def scripted_speed_bound(
    v0: float, accel: tuple[tuple[float, float], ...], start: float, end: float
) -> float:
    """An upper bound (m/s) of a scripted vehicle's speed over ``[start, end]``.

    ``v0`` plus the integral of the positive part of the piecewise-constant
    acceleration.
    """
    bound = v0
    for k, (t_from, a) in enumerate(accel):
        t_to = accel[k + 1][0] if k + 1 < len(accel) else end
        lo, hi = max(t_from, start), min(t_to, end)
        if a > 0 and hi > lo:
            bound += a * (hi - lo)
    return bound


@dataclass(frozen=True)
class ScenarioLayout:
    """Where and how the three vehicles start in SUMO, and the time grid.

    Attributes
    ----------
    step : float
        SUMO step length (s) = ``scenario.time.step``.
    n_steps : int
        Number of steps after the start state (``len(times) - 1``).
    times : ndarray, shape (n_steps + 1,)
        Paper times of the recorded states.
    start : float
        Paper time (s) of the first state; ``paper = SUMO time + start``.
    follower_position : float
        Lane position (m) of the follower's front at the start; trajectories
        are reported relative to it.
    positions, speeds, lanes : dict
        Initial front lane position (m), speed (m/s) and lane index per role.
    length : float
        Vehicle length l' (m) of all three vehicles.
    lane_change_duration : float
        0 for an instant lane change, else the duration (s) of the lateral
        manoeuvre (SUMO's ``--lanechange.duration``).
    lane_change_command_time : float
        Paper time of the state after which ``changeLane`` is sent: one step
        before 0 for an instant change (the vehicle is in the new lane at
        t = 0); ``-duration/2`` for a gradual one (its centre crosses the
        lane boundary at t = 0).
    road : HighwaySpec
        The network.
    """

    step: float
    n_steps: int
    times: np.ndarray = field(repr=False)
    start: float
    follower_position: float
    positions: dict
    speeds: dict
    lanes: dict
    length: float
    lane_change_duration: float
    lane_change_command_time: float
    road: HighwaySpec

    @property
    def cutin_index(self) -> int:
        """Index into :attr:`times` of paper time 0."""
        return int(round(-self.start / self.step))


def scenario_layout(scenario: Scenario) -> ScenarioLayout:
    """Validate a scenario for SUMO and place its vehicles.

    Raises
    ------
    ParameterError
        If paper time 0 is not on the step grid, a gradual lane change does
        not start on a step, or a speed exceeds :data:`MAX_SPEED`.
    """
    if not isinstance(scenario, Scenario):
        raise ParameterError(f"scenario must be a Scenario, got {scenario!r}")
    t = scenario.time
    h = t.step
    if _whole_steps(-t.start, h) is None:
        raise ParameterError(
            f"time.start ({t.start!r} s) must be a whole number of steps ({h!r} s) before the cut-in "
            "at t = 0, so that the lane change happens on a simulation step"
        )
    times = t.times()
    n_steps = len(times) - 1
    if n_steps < 1:
        raise ParameterError(f"the horizon [{t.start!r}, {t.end!r}] s holds no step of {h!r} s")
    lc = scenario.cutin.lane_change
    if lc == "instant":
        duration, command_time = 0.0, -h
    else:
        duration = float(lc)
        if _whole_steps(duration / 2.0, h) is None:
            raise ParameterError(
                f"cutin.lane_change duration/2 ({duration / 2.0!r} s) must be a whole number of steps "
                f"({h!r} s): SUMO starts the manoeuvre on a step and it is centred on t = 0"
            )
        if not duration / 2.0 <= -t.start + _TOL:
            raise ParameterError(
                f"cutin.lane_change of {duration!r} s starts before time.start ({t.start!r} s)"
            )
        command_time = -duration / 2.0
    speeds = {"follower": scenario.follower_speed}
    for role in ("leader", "cutin"):
        speeds[role] = scenario.follower_speed + getattr(scenario, role).speed_difference
    spacing = {"follower": 0.0, "leader": scenario.initial_spacing("leader")}
    spacing["cutin"] = scenario.initial_spacing("cutin")
    length = scenario.vehicle.length
    rear = min(spacing.values()) - length
    follower_position = _REAR_MARGIN - rear
    positions = {role: follower_position + s for role, s in spacing.items()}
    duration_total = t.end - t.start
    bounds = [
        speeds["follower"],
        scripted_speed_bound(speeds["leader"], scenario.leader.accel, t.start, t.end),
        scripted_speed_bound(speeds["cutin"], scenario.cutin.accel, t.start, t.end),
    ]
    for role, v in speeds.items():
        if not v <= MAX_SPEED:
            raise ParameterError(f"{role} speed {v!r} m/s exceeds the supported {MAX_SPEED} m/s")
    # The follower is bounded by its leaders plus a generous margin for overshoot.
    travel = (max(bounds) + 20.0) * duration_total
    road_length = max(positions.values()) + travel + 200.0
    road_length = _LENGTH_QUANTUM * math.ceil(road_length / _LENGTH_QUANTUM)
    speed_limit = 10.0 * math.ceil(max(40.0, max(speeds.values()) + 1.0) / 10.0)
    road = HighwaySpec(length=road_length, lanes=2, speed_limit=speed_limit)
    return ScenarioLayout(
        step=h,
        n_steps=n_steps,
        times=times,
        start=t.start,
        follower_position=follower_position,
        positions=positions,
        speeds=speeds,
        lanes={"follower": FOLLOWER_LANE, "leader": FOLLOWER_LANE, "cutin": CUTIN_LANE},
        length=length,
        lane_change_duration=duration,
        lane_change_command_time=command_time,
        road=road,
    )


@dataclass(frozen=True)
class SumoInputs:
    """The files of one SUMO run and the arguments that start it.

    Attributes
    ----------
    directory : Path
        Where the route and configuration files are.
    network, routes, config : Path
        ``.net.xml`` (cached, or copied into ``directory``), ``.rou.xml``,
        ``.sumocfg``.
    outputs : dict
        Output files requested (``fcd``, ``ssm``, ``collisions``, ``errors``).
    layout : ScenarioLayout
    """

    directory: Path
    network: Path
    routes: Path
    config: Path
    outputs: dict
    layout: ScenarioLayout

    def sumo_args(self) -> list[str]:
        """Arguments after the binary name: ``["-c", config]``."""
        return ["-c", str(self.config)]


def _f(x: float) -> str:
    return repr(float(x))


def _routes_xml(scenario: Scenario, layout: ScenarioLayout, ssm: bool) -> str:
    lines = [
        "<routes>",
        f'    <vType id="{VTYPE_ID}" length="{_f(layout.length)}" minGap="0" maxSpeed="{_f(MAX_SPEED)}" '
        'accel="10" decel="10" emergencyDecel="100" apparentDecel="10" sigma="0" tau="1" '
        'speedFactor="1" speedDev="0" carFollowModel="Krauss" laneChangeModel="LC2013"/>',
        f'    <route id="{EDGE_ID}" edges="{EDGE_ID}"/>',
    ]
    for role in ROLES:
        lines.append(
            f'    <vehicle id="{role}" type="{VTYPE_ID}" route="{EDGE_ID}" depart="0" '
            f'departLane="{layout.lanes[role]}" departPos="{_f(layout.positions[role])}" '
            f'departSpeed="{_f(layout.speeds[role])}" departPosLat="center" insertionChecks="none"'
            + (">" if role == "follower" and ssm else "/>")
        )
        if role == "follower" and ssm:
            lines.append('        <param key="has.ssm.device" value="true"/>')
            lines.append("    </vehicle>")
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def _config_xml(
    scenario: Scenario, layout: ScenarioLayout, network: str, routes: str, outputs: dict[str, str]
) -> str:
    t = scenario.time
    end = (t.end - t.start) + 2 * layout.step
    options = [
        ("input", "net-file", network),
        ("input", "route-files", routes),
        ("time", "begin", "0"),
        ("time", "end", _f(end)),
        ("time", "step-length", _f(layout.step)),
        ("processing", "step-method.ballistic", "true"),
        ("processing", "lanechange.duration", _f(layout.lane_change_duration)),
        ("processing", "collision.action", "warn"),
        ("processing", "collision.mingap-factor", "0"),
        ("processing", "collision.check-junctions", "false"),
        ("processing", "time-to-teleport", "-1"),
        ("processing", "default.speeddev", "0"),
        ("report", "no-step-log", "true"),
        ("report", "no-warnings", "true"),
        ("report", "duration-log.disable", "true"),
        ("report", "xml-validation", "never"),
        ("report", "xml-validation.net", "never"),
        ("report", "xml-validation.routes", "never"),
        ("random_number", "seed", "0"),
    ]
    if "errors" in outputs:
        options.append(("report", "error-log", outputs["errors"]))
    if "fcd" in outputs:
        options.append(("output", "fcd-output", outputs["fcd"]))
        options.append(("output", "fcd-output.acceleration", "true"))
    if "collisions" in outputs:
        options.append(("output", "collision-output", outputs["collisions"]))
    if "ssm" in outputs:
        options.extend(
            [
                ("processing", "device.ssm.file", outputs["ssm"]),
                ("processing", "device.ssm.measures", "TTC DRAC PET"),
                ("processing", "device.ssm.range", "100"),
                ("processing", "device.ssm.trajectories", "true"),
            ]
        )
    sections: dict[str, list[str]] = {}
    for section, key, value in options:
        sections.setdefault(section, []).append(f"        <{key} value={quoteattr(value)}/>")
    body = "\n".join(f"    <{s}>\n" + "\n".join(lines) + f"\n    </{s}>" for s, lines in sections.items())
    header = (
        f"<!-- cutin-acc scenario {scenario.name!r}: SUMO time 0 = paper time {t.start!r} s; "
        "the follower's speed is set every step by the cutin-acc plugin. -->"
    )
    return f"{header}\n<configuration>\n{body}\n</configuration>\n"


def write_sumo_inputs(
    scenario: Scenario,
    directory: Path | str,
    *,
    fcd: bool = False,
    ssm: bool = False,
    collisions: bool = False,
    copy_network: bool = False,
    cache_dir: Path | str | None = None,
) -> SumoInputs:
    """Write the routes and configuration of a scenario (and build or reuse its network).

    Parameters
    ----------
    scenario : Scenario
    directory : path
        Created if missing; files ``cutin.rou.xml``, ``cutin.sumocfg`` and
        the requested outputs (``fcd.parquet``, ``ssm.xml``,
        ``collisions.xml``) plus ``sumo-errors.log`` go there.
    fcd, ssm, collisions : bool
        Request SUMO's floating-car-data output (Parquet), the SSM device on
        the follower (TTC, DRAC, PET; XML), the collision output (XML).
    copy_network : bool
        Copy the cached network next to the other files (for a
        self-contained record); otherwise the configuration points to the
        cache.
    cache_dir : path, optional
        Network cache (see :func:`sumo_scenarios.network.highway_network`).

    Returns
    -------
    SumoInputs
    """
    layout = scenario_layout(scenario)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    network = highway_network(layout.road, cache_dir=cache_dir)
    if copy_network:
        local = directory / "highway.net.xml"
        shutil.copyfile(network, local)
        network = local
    outputs: dict[str, Path] = {"errors": directory / "sumo-errors.log"}
    if fcd:
        outputs["fcd"] = directory / "fcd.parquet"
    if ssm:
        outputs["ssm"] = directory / "ssm.xml"
    if collisions:
        outputs["collisions"] = directory / "collisions.xml"
    routes = directory / "cutin.rou.xml"
    config = directory / "cutin.sumocfg"
    # Remove files of an earlier run first: on ext4 (auto_da_alloc) truncating an
    # existing file forces a flush of its data, ~4 ms per file, 30 times the cost of
    # writing a new one; SUMO's outputs (error log, FCD, ...) would hit the same.
    for stale in (routes, config, *outputs.values()):
        stale.unlink(missing_ok=True)
    routes.write_text(_routes_xml(scenario, layout, ssm))

    def rel(path: Path) -> str:
        return path.name if path.parent == directory else str(path.resolve())

    config.write_text(
        _config_xml(scenario, layout, rel(network), rel(routes), {k: rel(v) for k, v in outputs.items()})
    )
    return SumoInputs(
        directory=directory, network=network, routes=routes, config=config, outputs=outputs, layout=layout
    )
