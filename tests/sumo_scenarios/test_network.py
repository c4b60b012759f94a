"""The straight highway network: netconvert from the wheel, geometry as asked, cached by content."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from acc_controller.validation import ParameterError
from sumo_scenarios.network import (
    EDGE_ID,
    HighwaySpec,
    NetworkBuildError,
    build_cached_network,
    highway_network,
)


def _lanes(path):
    root = ET.parse(path).getroot()
    edge = next(e for e in root.iter("edge") if e.get("id") == EDGE_ID)
    return edge.findall("lane")


def test_builds_the_requested_highway(tmp_path):
    spec = HighwaySpec(length=1500.0, lanes=3, speed_limit=33.33, lane_width=3.5)
    path = highway_network(spec, cache_dir=tmp_path)
    lanes = _lanes(path)
    # Reference: the spec itself (netconvert writes lengths and speeds with 2 decimals).
    assert [int(lane.get("index")) for lane in lanes] == [0, 1, 2]
    for lane in lanes:
        assert float(lane.get("length")) == pytest.approx(1500.0, abs=0.01)
        assert float(lane.get("speed")) == pytest.approx(33.33, abs=0.01)
        assert float(lane.get("width")) == pytest.approx(3.5, abs=0.01)


def test_equal_specs_reuse_one_file_and_different_specs_get_their_own(tmp_path):
    a = highway_network(HighwaySpec(length=1000.0), cache_dir=tmp_path)
    mtime = a.stat().st_mtime_ns
    b = highway_network(HighwaySpec(length=1000.0), cache_dir=tmp_path)
    c = highway_network(HighwaySpec(length=2000.0), cache_dir=tmp_path)
    assert a == b and a.stat().st_mtime_ns == mtime
    assert c != a
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([a.name, c.name])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"length": 0.0}, r"length must be > 0 m, got 0.0"),
        ({"lanes": 0}, r"lanes must be an integer >= 1, got 0"),
        ({"lanes": 2.0}, r"lanes must be an integer >= 1, got 2.0"),
        ({"speed_limit": -1.0}, r"speed_limit must be > 0 m/s"),
    ],
)
def test_bad_specs_are_refused(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        HighwaySpec(**kwargs)


TWO_ROADS_NODES = """<nodes>
    <node id="s0" x="0.00" y="0.00" type="priority"/>
    <node id="e0" x="300.00" y="0.00" type="priority"/>
    <node id="s1" x="0.00" y="30.00" type="priority"/>
    <node id="e1" x="300.00" y="30.00" type="priority"/>
</nodes>
"""
TWO_ROADS_EDGES = """<edges>
    <edge id="road0" from="s0" to="e0" numLanes="2" speed="30.0000" width="3.2000" spreadType="right"/>
    <edge id="road1" from="s1" to="e1" numLanes="1" speed="30.0000" width="3.2000" spreadType="right"/>
</edges>
"""


def test_any_nodes_and_edges_are_built_once_under_their_name(tmp_path):
    path = build_cached_network("tworoads", TWO_ROADS_NODES, TWO_ROADS_EDGES, cache_dir=tmp_path)
    mtime = path.stat().st_mtime_ns
    again = build_cached_network("tworoads", TWO_ROADS_NODES, TWO_ROADS_EDGES, cache_dir=tmp_path)
    assert again == path and path.stat().st_mtime_ns == mtime
    assert path.name.startswith("tworoads-") and [p.name for p in tmp_path.iterdir()] == [path.name]
    # Reference: the edge file itself (lane counts, lengths to netconvert's 2 decimals).
    edges = {e.get("id"): e for e in ET.parse(path).getroot().iter("edge") if not e.get("function")}
    assert {name: len(e.findall("lane")) for name, e in edges.items()} == {"road0": 2, "road1": 1}
    assert float(edges["road1"].find("lane").get("length")) == pytest.approx(300.0, abs=0.01)


@pytest.mark.parametrize("name", ["", "../up", "a b", 3])
def test_network_names_that_are_no_plain_file_prefix_are_refused(name, tmp_path):
    with pytest.raises(ParameterError, match="network name must be"):
        build_cached_network(name, TWO_ROADS_NODES, TWO_ROADS_EDGES, cache_dir=tmp_path)


def test_netconvert_errors_are_reported(tmp_path):
    bad_edges = TWO_ROADS_EDGES.replace('to="e1"', 'to="nowhere"')
    with pytest.raises(NetworkBuildError, match="netconvert failed"):
        build_cached_network("broken", TWO_ROADS_NODES, bad_edges, cache_dir=tmp_path)
    assert not list(tmp_path.glob("broken-*.net.xml"))
