"""The straight highway network: netconvert from the wheel, geometry as asked, cached by content."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from acc_controller.validation import ParameterError
from sumo_scenarios.network import EDGE_ID, HighwaySpec, highway_network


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
