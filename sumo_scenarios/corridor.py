"""A generated test corridor: a motorway with an on-ramp, a lane drop and a signalised exit.

Built with netconvert (cached by content, :func:`~sumo_scenarios.network.build_cached_network`)::

    ramp (1 lane, 16.7 m/s) ─┐
    A ══ 3 lanes, 33.3 m/s ══ B ══ 3 lanes ══ C ══ 2 lanes (lane drop) ══ D ╪ signal ══ E
                   1,000 m            800 m            600 m                       400 m, 13.9 m/s

* ``B``: the on-ramp joins without priority (vehicles from the ramp yield):
  it leads into the motorway's right lane ``BC_0``, and netconvert makes its
  link a foe of all three main-road links, so a ramp vehicle needs a gap in
  every lane at once (the main flows, which depart on the lanes that continue
  past ``C``, use ``AB_1`` and ``AB_2``);
* ``C``: the motorway loses its rightmost lane (``BC_0`` has no connection
  onward): vehicles on it, the ramp's among them, must change lanes before the
  lane ends (a strategic lane change, SUMO's lane-end wait);
* ``D``: a traffic light with netconvert's default programme, then an arterial
  with a lower speed limit.

``on_ramp="acceleration-lane"`` builds the on-ramp as motorways usually have
it instead: ``B`` has no conflict (the ramp's link leads onto lane 0 of a
4-lane edge ``BB2``, its lanes 270 m long, the main road's onto lanes 1-3),
and ``BB2_0`` ends at ``B2`` without a connection onward: an acceleration
lane (netconvert marks it so) from which the ramp's vehicles merge by a lane
change (then ``BC`` from ``B2``, 542 m; the rest as above).

:func:`corridor_config` writes a configuration with flows on both entries,
passenger cars and trucks, for tests and benchmarks of ``cutin-acc plug``.
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType

from acc_controller.validation import ParameterError
from sumo_scenarios.network import build_cached_network

__all__ = ["corridor_network", "corridor_config", "ON_RAMPS", "SATURATED_FLOWS"]

_NODES = """<nodes>
    <node id="A" x="0" y="0"/>
    <node id="R" x="600" y="-150"/>
    <node id="B" x="1000" y="0" type="priority"/>
    <node id="C" x="1800" y="0" type="priority"/>
    <node id="D" x="2400" y="0" type="traffic_light"/>
    <node id="E" x="2800" y="0"/>
    <node id="F" x="2400" y="-300"/>
    <node id="G" x="2400" y="300"/>
</nodes>
"""

_EDGES = """<edges>
    <edge id="AB" from="A" to="B" numLanes="3" speed="33.33" priority="3"/>
    <edge id="RB" from="R" to="B" numLanes="1" speed="16.67" priority="1"/>
    <edge id="BC" from="B" to="C" numLanes="3" speed="33.33" priority="3"/>
    <edge id="CD" from="C" to="D" numLanes="2" speed="33.33" priority="3"/>
    <edge id="DE" from="D" to="E" numLanes="2" speed="13.89" priority="2"/>
    <edge id="FD" from="F" to="D" numLanes="1" speed="13.89" priority="2"/>
    <edge id="DG" from="D" to="G" numLanes="1" speed="13.89" priority="2"/>
</edges>
"""


_NODES_ACCELERATION_LANE = _NODES.replace(
    '    <node id="C" x="1800" y="0" type="priority"/>\n',
    '    <node id="B2" x="1250" y="0" type="priority"/>\n    <node id="C" x="1800" y="0" type="priority"/>\n',
)

_EDGES_ACCELERATION_LANE = _EDGES.replace(
    '    <edge id="BC" from="B" to="C" numLanes="3" speed="33.33" priority="3"/>\n',
    '    <edge id="BB2" from="B" to="B2" numLanes="4" speed="33.33" priority="3"/>\n'
    '    <edge id="BC" from="B2" to="C" numLanes="3" speed="33.33" priority="3"/>\n',
)

#: The ways the on-ramp may join at ``B``: its name -> (network name, nodes, edges, the edges from B).
ON_RAMPS = MappingProxyType(
    {
        "yield": ("corridor", _NODES, _EDGES, "BC"),
        "acceleration-lane": (
            "corridor-acceleration-lane",
            _NODES_ACCELERATION_LANE,
            _EDGES_ACCELERATION_LANE,
            "BB2 BC",
        ),
    }
)

#: The traffic benchmark's flows (vehicles/h for :func:`corridor_config`): 6,000 offered, more than
#: the corridor passes (its on-ramp, lane drop and signal saturate; about 1,100 of 2,000 enter in
#: 20 minutes).
SATURATED_FLOWS = MappingProxyType({"main_flow": 4500.0, "ramp_flow": 900.0, "cross_flow": 600.0})


def corridor_network(cache_dir: Path | str | None = None, on_ramp: str = "yield") -> Path:
    """The corridor's ``.net.xml`` (built once per SUMO version, then cached).

    ``on_ramp``: ``"yield"`` (default, a yield line in conflict with all three lanes) or
    ``"acceleration-lane"`` (see the module notes).
    """
    if on_ramp not in ON_RAMPS:
        raise ParameterError(f"on_ramp must be one of {', '.join(ON_RAMPS)}, got {on_ramp!r}")
    name, nodes, edges, _ = ON_RAMPS[on_ramp]
    return build_cached_network(name, nodes, edges, cache_dir)


def corridor_config(
    folder: Path | str,
    *,
    main_flow: float = 2400.0,
    ramp_flow: float = 500.0,
    cross_flow: float = 300.0,
    truck_share: float = 0.1,
    end: float = 600.0,
    step: float = 0.1,
    seed: int = 42,
    on_ramp: str = "yield",
) -> Path:
    """Write ``corridor.sumocfg`` with its routes into ``folder``; returns the configuration's path.

    Parameters
    ----------
    folder : path
        Where the routes and the configuration go (created if needed).
    main_flow, ramp_flow, cross_flow : float
        Vehicles per hour entering at A, on the ramp and on the cross road (``>= 0``).
    truck_share : float
        Share of trucks (vType ``truck``, 12 m) in ``[0, 1)``; the rest are vType ``passenger``.
    end, step : float
        The configuration's end time and step (s).
    seed : int
        SUMO's random seed.
    on_ramp : {"yield", "acceleration-lane"}
        How the on-ramp joins (:func:`corridor_network`).
    """
    for name, value in (("main_flow", main_flow), ("ramp_flow", ramp_flow), ("cross_flow", cross_flow)):
        if not value >= 0:
            raise ParameterError(f"{name} must be >= 0 vehicles/h, got {value!r}")
    if not 0 <= truck_share < 1:
        raise ParameterError(f"truck_share must be in [0, 1), got {truck_share!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    net = corridor_network(on_ramp=on_ramp)
    from_b = ON_RAMPS[on_ramp][3]
    flows = []
    for name, rate in (("main", main_flow), ("ramp", ramp_flow), ("cross", cross_flow)):
        if rate > 0:
            flows.append(
                f'    <flow id="{name}" type="mix" route="{name}" begin="0" end="{end}" '
                f'vehsPerHour="{rate}" departLane="best" departSpeed="max"/>'
            )
    routes = folder / "corridor.rou.xml"
    routes.write_text(
        "<routes>\n"
        '    <vTypeDistribution id="mix">\n'
        f'        <vType id="passenger" probability="{1 - truck_share}" length="5" minGap="2.5" speedDev="0.1"/>\n'
        f'        <vType id="truck" vClass="truck" probability="{truck_share}" length="12" minGap="2.5" '
        'maxSpeed="25" speedDev="0.05"/>\n'
        "    </vTypeDistribution>\n"
        f'    <route id="main" edges="AB {from_b} CD DE"/>\n'
        f'    <route id="ramp" edges="RB {from_b} CD DE"/>\n'
        '    <route id="cross" edges="FD DG"/>\n' + "\n".join(flows) + "\n</routes>\n"
    )
    config = folder / "corridor.sumocfg"
    config.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{net}"/><route-files value="{routes.resolve()}"/></input>\n'
        f'  <time><step-length value="{step}"/><end value="{end}"/></time>\n'
        f'  <random_number><seed value="{seed}"/></random_number>\n'
        "</configuration>\n"
    )
    return config
