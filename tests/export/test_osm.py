"""Lanelet2 OSM export: loads with lanelet2.io.load and zero errors, tags, round trip."""

import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from irujax.errors import IrujaxError
from irujax.export import read_map, write_lanelet2_osm
from irujax.export.osm import read_lanelet2_osm
from irujax.types import MapClass
from tests.export.conftest import ORIGIN, T_world_lidar, sample_map

lanelet2 = pytest.importorskip("lanelet2")
from lanelet2.io import Origin  # noqa: E402
from lanelet2.projection import LocalCartesianProjector  # noqa: E402


def _load(path):
    proj = LocalCartesianProjector(Origin(*ORIGIN))
    lanelet2.io.load(str(path), proj)  # raises on any error
    return lanelet2.io.loadRobust(str(path), proj)


def test_loads_with_zero_errors_and_spec_tags(tmp_path, vmap):
    p = write_lanelet2_osm(tmp_path / "m.osm", vmap, origin_latlon=ORIGIN)
    lmap, errors = _load(p)
    assert errors == []
    areas = list(lmap.areaLayer)
    assert len(areas) == 1
    a = areas[0]
    assert a.attributes["type"] == "multipolygon" and a.attributes["subtype"] == "crosswalk"
    assert a.outerBound[0].attributes["type"] == "zebra_marking"
    bound_ids = {b.id for b in a.outerBound}
    free = [ls for ls in lmap.lineStringLayer if ls.id not in bound_ids]
    kinds = sorted(
        (ls.attributes["type"], ls.attributes["subtype"] if "subtype" in ls.attributes else "")
        for ls in free
    )
    assert kinds == [("line_thin", "dashed"), ("line_thin", "solid"), ("stop_line", "")]
    for ls in free:
        assert ls.attributes["irujax:source"] in ("fusion", "lidar", "camera")
    # Lanelet2's metres are the east/north offsets from the origin (here: sensor x/y).
    ids = {ls.attributes["irujax:element_id"]: ls for ls in free}
    got = np.array([[q.x, q.y] for q in ids["stop_line-0"]])
    np.testing.assert_allclose(got, vmap.elements[2].xy, atol=1e-3)


def test_round_trip_through_lat_lon(tmp_path):
    T = T_world_lidar()
    vm = sample_map(with_3d=True)
    p = write_lanelet2_osm(tmp_path / "m.osm", vm, origin_latlon=ORIGIN, T_world_lidar=T)
    assert _load(p)[1] == []
    back = read_lanelet2_osm(p, origin_latlon=ORIGIN, T_world_lidar=T)
    assert back.frame == "virtual_lidar"
    assert back.counts() == vm.counts()
    by_id = {e.element_id: e for e in back}
    for e in vm:
        b = by_id[e.element_id]
        assert (
            b.cls == e.cls and b.source == e.source and b.confidence == pytest.approx(e.confidence)
        )
        want = e.points if e.points.shape[1] == 3 else np.c_[e.points, np.zeros(len(e.points))]
        np.testing.assert_allclose(b.points, want, atol=1e-3, rtol=0)
        if e.cls == MapClass.LANE_DIVIDER:
            assert b.attributes["style"] == e.attributes["style"]
    same = read_map(p, origin_latlon=ORIGIN, T_world_lidar=T)
    assert same.counts() == vm.counts()


def test_file_is_osm_xml_with_lat_lon(tmp_path, vmap):
    p = write_lanelet2_osm(tmp_path / "m.osm", vmap, origin_latlon=ORIGIN)
    root = ET.parse(p).getroot()
    assert root.tag == "osm"
    nodes = root.findall("node")
    lats = np.array([float(n.get("lat")) for n in nodes])
    lons = np.array([float(n.get("lon")) for n in nodes])
    assert np.all(np.abs(lats - ORIGIN[0]) < 0.001) and np.all(np.abs(lons - ORIGIN[1]) < 0.001)
    assert any(
        r.find("tag[@k='subtype'][@v='crosswalk']") is not None for r in root.findall("relation")
    )


def test_missing_lanelet2_is_a_clear_error(tmp_path, vmap, monkeypatch):
    for name in [m for m in sys.modules if m == "lanelet2" or m.startswith("lanelet2.")]:
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(IrujaxError, match="irujax\\[lanelet2\\]"):
        write_lanelet2_osm(tmp_path / "m.osm", vmap, origin_latlon=ORIGIN)
    assert not (tmp_path / "m.osm").exists()


def _four_arm_intersection():
    """Four arms around (40, 0), two incoming lanes each (three dividers ending 0.5 m before the
    stop line, dashed between the lanes), two outgoing lanes each that do not touch it."""
    from irujax.types import MapElement, VectorMap

    els = []
    c = np.array([40.0, 0.0])
    for k in range(4):
        ang = np.radians(90.0 * k)
        out = np.array([np.cos(ang), np.sin(ang)])  # from the centre along the arm
        left = np.array([-out[1], out[0]])
        stop_at = 12.0
        for j, v in enumerate((0.0, -3.5, -7.0)):  # incoming: right of the arm's axis
            a = c + out * (stop_at + 0.5) + left * v
            b = c + out * 40.0 + left * v
            style = "dashed" if j == 1 else "solid"
            els.append(MapElement(MapClass.LANE_DIVIDER, [b, (a + b) / 2, a],
                                  element_id=f"in{k}-{j}", attributes={"style": style}))
        for j, v in enumerate((3.5, 7.0)):  # outgoing lanes' dividers
            a = c + out * 14.0 + left * v
            els.append(MapElement(MapClass.LANE_DIVIDER, [a, c + out * 40.0 + left * v],
                                  element_id=f"out{k}-{j}"))
        p0 = c + out * stop_at
        els.append(MapElement(MapClass.STOP_LINE, [p0 + left * 0.2, p0 - left * 7.2],
                              element_id=f"stop{k}"))
    return VectorMap(tuple(els))


def test_lanelets_routing_graph_and_stop_lines(tmp_path):
    """Lanelets between neighbouring approach dividers, driving towards their stop line,
    each stop line the ref_line of the all-way-stop rule; Lanelet2 routes over them."""
    from lanelet2.routing import RoutingGraph
    from lanelet2.traffic_rules import Locations, Participants, create

    vm = _four_arm_intersection()
    p = write_lanelet2_osm(tmp_path / "x.osm", vm, origin_latlon=ORIGIN)
    lmap, errors = _load(p)
    assert errors == []
    lanelets = list(lmap.laneletLayer)
    assert len(lanelets) == 8  # 4 approaches x 2 lanes; outgoing lanes have no stop line
    rules = list(lmap.regulatoryElementLayer)
    assert len(rules) == 1 and rules[0].attributes["subtype"] == "all_way_stop"
    refs = {ls.id for ls in rules[0].parameters["ref_line"]}
    stop_ids = {ls.id for ls in lmap.lineStringLayer if ls.attributes["type"] == "stop_line"}
    assert refs == stop_ids and len(stop_ids) == 4
    for lt in lanelets:
        assert lt.attributes["subtype"] == "road" and lt.attributes["one_way"] == "yes"
        left = np.array([[q.x, q.y] for q in lt.leftBound])
        right = np.array([[q.x, q.y] for q in lt.rightBound])
        drive = left[-1] - left[0]
        # the lane ends at the stop line, nearer the centre than it starts
        assert np.hypot(*(left[-1] - [40, 0])) < np.hypot(*(left[0] - [40, 0]))
        d = right.mean(0) - left.mean(0)
        assert drive[0] * d[1] - drive[1] * d[0] < 0  # right bound on the right
    rules_de = create(Locations.Germany, Participants.Vehicle)
    graph = RoutingGraph(lmap, rules_de)
    assert graph.checkValidity() == []  # the wheel has no lanelet2.validation module
    # the two lanes of an approach are neighbours across the dashed divider
    pairs = 0
    for lt in lanelets:
        for other in graph.lefts(lt):
            pairs += 1
            assert other.rightBound.id == lt.leftBound.id
            assert lt.leftBound.attributes["subtype"] == "dashed"
    assert pairs == 4
    # and the map reads back to the same elements
    back = read_lanelet2_osm(p)
    assert back.counts() == vm.counts()
