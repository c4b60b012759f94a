"""The generated corridor's two on-ramps, checked in the network file netconvert writes."""

from __future__ import annotations

import re

import pytest

from acc_controller.validation import ParameterError
from sumo_scenarios.corridor import corridor_config, corridor_network

_CONNECTION = re.compile(
    r'<connection from="(\w+)" to="(\w+)" fromLane="(\d+)" toLane="(\d+)" via="[^"]*" dir="\w" state="(\w)"'
)


def _connections(net_xml: str) -> set[tuple[str, str, int, int, str]]:
    return {(a, b, int(i), int(j), state) for a, b, i, j, state in _CONNECTION.findall(net_xml)}


def _foes_at(net_xml: str, junction: str) -> list[str]:
    block = re.search(rf'<junction id="{junction}" .*?</junction>', net_xml, re.S).group(0)
    return re.findall(r'foes="([01]+)"', block)


def test_the_yield_on_ramp_is_a_foe_of_every_main_lane():
    """The default corridor as its docstring says: the ramp's link yields to all three main links at ``B``."""
    net = corridor_network().read_text()
    links = _connections(net)
    assert ("RB", "BC", 0, 0, "m") in links
    assert {("AB", "BC", i, i, "M") for i in range(3)} <= links
    # netconvert's request table at B: the ramp's link (index 0, the first incoming lane) has a
    # foe bit for each of the three main-road links.
    assert _foes_at(net, "B")[0].count("1") == 3
    # The lane drop at C: BC_0 has no connection onward.
    assert not any(a == "BC" and i == 0 for a, _, i, _, _ in links)


def test_the_acceleration_lane_on_ramp_joins_without_conflict_and_ends():
    """``on_ramp="acceleration-lane"``: the ramp's own lane on ``BB2`` has no foe at ``B`` and no link onward."""
    net = corridor_network(on_ramp="acceleration-lane").read_text()
    links = _connections(net)
    assert ("RB", "BB2", 0, 0, "M") in links
    assert {("AB", "BB2", i, i + 1, "M") for i in range(3)} <= links
    assert {("BB2", "BC", i + 1, i, "M") for i in range(3)} <= links
    assert not any(a == "BB2" and i == 0 for a, _, i, _, _ in links)  # the acceleration lane ends
    assert set("".join(_foes_at(net, "B"))) == {"0"}
    lane = re.search(r'<lane id="BB2_0" [^>]*>', net).group(0)
    assert 'acceleration="1"' in lane  # netconvert's own name for it
    # 250 m between the nodes; the lanes begin where B's shape ends, 23.5 m before the node.
    assert 260.0 < float(re.search(r'length="([0-9.]+)"', lane).group(1)) < 280.0


def test_the_routes_follow_the_on_ramp(tmp_path):
    routes = (corridor_config(tmp_path, on_ramp="acceleration-lane").parent / "corridor.rou.xml").read_text()
    assert 'edges="RB BB2 BC CD DE"' in routes and 'edges="AB BB2 BC CD DE"' in routes


def test_an_unknown_on_ramp_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="on_ramp must be one of yield, acceleration-lane"):
        corridor_config(tmp_path, on_ramp="zipper")
