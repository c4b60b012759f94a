"""Many independent cut-ins in one SUMO simulation ("packing"), for batch throughput.

A SUMO run of one cut-in (:func:`runner.sumo.simulation.run_cutin`) spends most of
its time in per-step Python work for three vehicles and in starting SUMO.
:func:`run_cutins_packed` runs K cut-ins that share the time grid, sensing,
response, vehicle length and lane-change duration in **one** simulation: pair
``i`` drives on its own straight two-lane road ``road<i>`` (the K roads are
parallel, 30 m apart, unconnected), exactly as the single run's three
vehicles do on ``highway``, so no pair senses or touches another. (One
edge with ``2K`` lanes would do too, but SUMO's step then costs O(K²): every
vehicle considers every lane of its edge.) The K followers are
one :class:`~runner.sumo.plugin.AccPlugin` (one vectorized controller step for
all), each with its own controller parameter set, delay-line history and
scheduled cut-in; the scripted vehicles follow the same exact speed
profiles as in ``run_cutin``.

Everything else is taken from the single-run path so that the results are
the same: the SUMO configuration written by
:func:`~sumo_scenarios.sumo_inputs.write_sumo_inputs` (the network and routes
are replaced on the command line), its vType, the vehicles' start states
from :func:`~sumo_scenarios.sumo_inputs.scenario_layout`, the sequence of
reads and commands per step, the delay-line history before the start
(:func:`runner.sumo.simulation.delay_line_history`) and the outcome rules
(:mod:`runner.sumo.outcome_rules`: collision from SUMO's verdict, TTC interpolated
in the collision step, minimum gap over ``t >= 0``). The batch adopts packing
only because the test suite checks that every packed outcome equals the
single-run outcome exactly (``tests/runner/test_batch_sumo.py``).

Only the outcome is returned (no trajectories); the prediction accuracy must
be 1 (the batch resolves missed predictions before a run).
"""

from __future__ import annotations

import functools
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.delay_line import delay_in_steps
from acc_controller.validation import ParameterError
from analysis.engine.outcome import CutInOutcome
from runner.sumo.manoeuvres import ScriptedManoeuvres
from runner.sumo.outcome_rules import pair_collision_times, sumo_outcome
from runner.sumo.plugin import AccPlugin
from runner.sumo.session import Session, fast_call, sumo_exceptions
from runner.sumo.simulation import delay_line_history, left_the_road, switch_in_history
from runner.sumo.stepping import drive_steps
from sumo_scenarios.network import build_cached_network
from sumo_scenarios.scenario import Scenario
from sumo_scenarios.sumo_inputs import ScenarioLayout, scenario_layout, write_sumo_inputs

__all__ = ["PackedRun", "pack_key", "run_cutins_packed", "MAX_PACK"]

#: Most cut-ins per simulation.
MAX_PACK = 256
#: Fewest roads of a packed network: the network has the next power of two of
#: roads at or above the number of cut-ins (spare roads stay empty), so a few
#: cached networks serve every pack size.
_MIN_ROADS = 8
#: Distance (m) between the parallel roads (far beyond any sensor or collision check across roads).
_ROAD_SPACING = 30.0


@dataclass(frozen=True)
class PackedRun:
    """The outcome of one cut-in of a packed simulation.

    Attributes
    ----------
    outcome : CutInOutcome
        ``engine="sumo"``, measured as in :func:`runner.sumo.simulation.run_cutin`.
    sumo_version : str
    """

    outcome: CutInOutcome
    sumo_version: str


def pack_key(scenario: Scenario) -> tuple:
    """What cut-ins of one simulation must share: time grid, sensing, response, length, lane change."""
    return (
        scenario.time,
        scenario.sensing,
        scenario.response,
        scenario.vehicle.length,
        scenario.cutin.lane_change,
    )


def _layouts(scenarios: Sequence[Scenario]) -> list[ScenarioLayout]:
    if not scenarios:
        raise ParameterError("run_cutins_packed needs at least one scenario")
    if len(scenarios) > MAX_PACK:
        raise ParameterError(f"at most {MAX_PACK} cut-ins per simulation, got {len(scenarios)}")
    keys = {pack_key(s) for s in scenarios}
    if len(keys) != 1:
        raise ParameterError(
            "packed cut-ins must share time grid, sensing, response, vehicle length and lane change"
        )
    if scenarios[0].sensing.prediction_accuracy != 1.0:
        raise ParameterError(
            "packed cut-ins need sensing.prediction_accuracy = 1 (resolve missed predictions first)"
        )
    layouts = [scenario_layout(s) for s in scenarios]
    try:
        delay_in_steps(scenarios[0].sensing.delay, layouts[0].step)
    except ParameterError as exc:
        raise ParameterError(f"sensing.{exc}") from None
    return layouts


def _ids(i: int) -> tuple[str, str, str]:
    return f"f{i}", f"l{i}", f"c{i}"


def _road_network(n_roads: int, length: float, speed_limit: float, lane_width: float) -> Path:
    """``n_roads`` parallel straight two-lane roads ``road<i>`` of one length, built once and cached.

    Built with the single-run highway's netconvert options (:func:`~sumo_scenarios.network.build_cached_network`).
    """
    nodes = ["<nodes>"]
    edges = ["<edges>"]
    for i in range(n_roads):
        y = _ROAD_SPACING * i
        nodes.append(f'    <node id="s{i}" x="0.00" y="{y:.2f}" type="priority"/>')
        nodes.append(f'    <node id="e{i}" x="{length:.2f}" y="{y:.2f}" type="priority"/>')
        edges.append(
            f'    <edge id="road{i}" from="s{i}" to="e{i}" numLanes="2" speed="{speed_limit:.4f}" '
            f'width="{lane_width:.4f}" spreadType="right"/>'
        )
    nodes_xml = "\n".join([*nodes, "</nodes>"]) + "\n"
    edges_xml = "\n".join([*edges, "</edges>"]) + "\n"
    return build_cached_network("roads", nodes_xml, edges_xml)


def _routes(template: str, layouts: list[ScenarioLayout]) -> str:
    """The single run's vType, and the three vehicles of pair ``i`` on ``road<i>``."""
    vtype = next(line for line in template.splitlines() if line.strip().startswith("<vType"))
    vtype_id = vtype.split('id="', 1)[1].split('"', 1)[0]
    lines = ["<routes>", vtype]
    for i, layout in enumerate(layouts):
        lines.append(f'    <route id="r{i}" edges="road{i}"/>')
        for role, vid in zip(("follower", "leader", "cutin"), _ids(i)):
            lines.append(
                f'    <vehicle id="{vid}" type="{vtype_id}" route="r{i}" depart="0" '
                f'departLane="{layout.lanes[role]}" departPos="{float(layout.positions[role])!r}" '
                f'departSpeed="{float(layout.speeds[role])!r}" departPosLat="center" insertionChecks="none"/>'
            )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def run_cutins_packed(scenarios: Sequence[Scenario]) -> list[PackedRun]:
    """Run up to :data:`MAX_PACK` cut-ins that share a :func:`pack_key` in one SUMO simulation.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Same :func:`pack_key`, prediction accuracy 1.

    Returns
    -------
    list of PackedRun
        In the order of ``scenarios``.

    Raises
    ------
    ParameterError
        Scenarios that cannot share a simulation, or bad input for SUMO.
    SumoError
        SUMO refused the inputs or failed during the run.
    """
    scenarios = list(scenarios)
    layouts = _layouts(scenarios)
    first = layouts[0]
    with tempfile.TemporaryDirectory(prefix="cutin-acc-packed-") as tmp:
        directory = Path(tmp)
        inputs = write_sumo_inputs(scenarios[0], directory)
        routes = directory / "packed.rou.xml"
        routes.write_text(_routes(inputs.routes.read_text(), layouts))
        network = _road_network(
            max(_MIN_ROADS, 1 << (len(layouts) - 1).bit_length()),
            max(layout.road.length for layout in layouts),
            max(layout.road.speed_limit for layout in layouts),
            first.road.lane_width,
        )
        args = [*inputs.sumo_args(), "--net-file", str(network), "--route-files", str(routes)]
        with Session(args, error_log=inputs.outputs["errors"]) as session:
            try:
                return _drive(session, scenarios, layouts)
            except sumo_exceptions() as exc:
                raise session.failure(exc, "the packed run") from None


def _drive(session: Session, scenarios: list[Scenario], layouts: list[ScenarioLayout]) -> list[PackedRun]:
    conn = session.conn
    vehicle = conn.vehicle
    first, base = layouts[0], scenarios[0]
    n_pairs = len(scenarios)
    ids = [_ids(i) for i in range(n_pairs)]
    session.insert(v for trio in ids for v in trio)  # the state at time.start
    times = first.times
    scripted = []
    for (follower, leader, cutin), s, layout in zip(ids, scenarios, layouts):
        vehicle.setLaneChangeMode(follower, 0)
        scripted.append(ScriptedManoeuvres(conn, s, layout, leader, cutin))
    plugin = AccPlugin(
        conn,
        ParameterCatalogue.from_params([s.controller for s in scenarios]),
        base.sensing,
        base.response,
        sensor_range=1e4,
        seed=0,
    )
    cutin_sumo_time = -first.start
    switch_times = []
    for follower, _, cutin in ids:
        entry = plugin.schedule_cutin(follower, cutin, cutin_sumo_time)
        switch_time = entry.switch_time + first.start
        if switch_in_history(switch_time, first):
            entry.started = True
        switch_times.append(switch_time)
    for i, ((follower, leader, cutin), layout) in enumerate(zip(ids, layouts)):
        initial = cutin if switch_in_history(switch_times[i], first) else leader
        history = delay_line_history(plugin, layout, switch_times[i], leader=leader, cutin=cutin)
        plugin.attach([follower], history=history, initial_target=initial)

    n = first.n_steps + 1
    follower_pos = np.empty((n, n_pairs))
    cutin_pos = np.empty((n, n_pairs))
    get_pos = fast_call(conn, "vehicle", "getLanePosition")

    def record(k: int) -> None:
        for i, (follower, _, cutin) in enumerate(ids):
            follower_pos[k, i] = get_pos(follower)
            cutin_pos[k, i] = get_pos(cutin)

    def act(k: int) -> None:
        plugin.step()
        for manoeuvres in scripted:
            manoeuvres.command(k)

    collisions = drive_steps(conn, times.tolist(), record, act, functools.partial(left_the_road, first))
    version = session.version().replace("SUMO ", "").strip()
    runs = []
    for i, (follower, _, cutin) in enumerate(ids):
        gap = cutin_pos[:, i] - follower_pos[:, i] - layouts[i].length
        outcome, _ = sumo_outcome(layouts[i], gap, pair_collision_times(collisions, follower, cutin))
        runs.append(PackedRun(outcome, version))
    return runs
