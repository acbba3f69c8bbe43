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


def _four_arm_intersection(n_in: int = 2):
    """Four arms around (40, 0), right-hand traffic: ``n_in`` incoming lanes each, left of the
    arm's outward axis (``n_in + 1`` dividers ending 0.5 m before the stop line, the centre
    line at the axis, dashed between incoming lanes), one outgoing lane each between the centre
    line and an edge line that starts 2 m behind the stop line."""
    from irujax.types import MapElement, VectorMap

    els = []
    c = np.array([40.0, 0.0])
    for k in range(4):
        ang = np.radians(90.0 * k)
        out = np.array([np.cos(ang), np.sin(ang)])  # from the centre along the arm
        left = np.array([-out[1], out[0]])
        stop_at = 12.0
        for j in range(n_in + 1):  # incoming: left of the outward axis
            v = 3.5 * j
            a = c + out * (stop_at + 0.5) + left * v
            b = c + out * 40.0 + left * v
            style = "dashed" if 0 < j < n_in else "solid"
            els.append(MapElement(MapClass.LANE_DIVIDER, [b, (a + b) / 2, a],
                                  element_id=f"in{k}-{j}", attributes={"style": style}))
        a = c + out * 14.0 - left * 3.5  # the outgoing lane's edge line
        els.append(MapElement(MapClass.LANE_DIVIDER, [a, c + out * 40.0 - left * 3.5],
                              element_id=f"out{k}"))
        p0 = c + out * stop_at
        els.append(MapElement(MapClass.STOP_LINE, [p0 - left * 0.2, p0 + left * (3.5 * n_in + 0.2)],
                              element_id=f"stop{k}"))
    return VectorMap(tuple(els))


def _xy(ls) -> np.ndarray:
    return np.array([[q.x, q.y] for q in ls])


def _derived(lt) -> str:
    d = lt.attributes["irujax:derived"]
    return "in" if "end at a stop line" in d else "out" if "leaving" in d else "junction"


def _arm(lt) -> int:
    """The arm of an approach or outgoing lanelet, from its bounds' element ids."""
    ids = {b.attributes["irujax:element_id"] for b in (lt.leftBound, lt.rightBound)}
    (arm,) = {int(i[len("in") if i.startswith("in") else len("out")]) for i in ids}
    return arm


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
    by_kind = {k: [lt for lt in lanelets if _derived(lt) == k] for k in ("in", "out", "junction")}
    # 4 approaches x 2 lanes, 4 outgoing lanes; the left lane turns left or goes straight on,
    # the right lane goes straight on or turns right: 4 connectors per approach
    assert [len(by_kind[k]) for k in ("in", "out", "junction")] == [8, 4, 16]
    rules = list(lmap.regulatoryElementLayer)
    assert len(rules) == 1 and rules[0].attributes["subtype"] == "all_way_stop"
    refs = {ls.id for ls in rules[0].parameters["ref_line"]}
    stop_ids = {ls.id for ls in lmap.lineStringLayer if ls.attributes["type"] == "stop_line"}
    assert refs == stop_ids and len(stop_ids) == 4
    for lt in lanelets:
        assert lt.attributes["subtype"] == "road" and lt.attributes["one_way"] == "yes"
        left, right = _xy(lt.leftBound), _xy(lt.rightBound)
        drive = left[-1] - left[0]
        # an approach lane ends at the stop line, nearer the centre than it starts
        towards = np.hypot(*(left[-1] - [40, 0])) < np.hypot(*(left[0] - [40, 0]))
        assert towards == (_derived(lt) == "in") or _derived(lt) == "junction"
        d = right.mean(0) - left.mean(0)
        assert drive[0] * d[1] - drive[1] * d[0] < 0  # right bound on the right
    rules_de = create(Locations.Germany, Participants.Vehicle)
    graph = RoutingGraph(lmap, rules_de)
    assert graph.checkValidity() == []  # the wheel has no lanelet2.validation module
    # the two lanes of an approach are neighbours across the dashed divider
    pairs = 0
    for lt in by_kind["in"]:
        for other in graph.lefts(lt):
            pairs += 1
            assert other.rightBound.id == lt.leftBound.id
            assert lt.leftBound.attributes["subtype"] == "dashed"
    assert pairs == 4
    # and the map reads back to the same elements
    back = read_lanelet2_osm(p)
    assert back.counts() == vm.counts()


def test_one_lane_arms_route_left_straight_and_right(tmp_path):
    """One lane each way on four arms at right angles: every approach lanelet has three
    successors through the junction (no U-turn), turning right into the next arm
    counter-clockwise, straight on into the opposite one and left into the remaining one; each
    junction lanelet starts on the approach's end nodes and ends on the outgoing lane's start
    nodes, and Lanelet2 routes approach -> junction -> outgoing lanelet."""
    from lanelet2.routing import RoutingGraph
    from lanelet2.traffic_rules import Locations, Participants, create

    p = write_lanelet2_osm(tmp_path / "x.osm", _four_arm_intersection(n_in=1), origin_latlon=ORIGIN)
    lmap, errors = _load(p)
    assert errors == []
    graph = RoutingGraph(lmap, create(Locations.Germany, Participants.Vehicle))
    assert graph.checkValidity() == []
    lanelets = list(lmap.laneletLayer)
    inbound = {_arm(lt): lt for lt in lanelets if _derived(lt) == "in"}
    outbound = {_arm(lt): lt for lt in lanelets if _derived(lt) == "out"}
    assert sorted(inbound) == sorted(outbound) == [0, 1, 2, 3] and len(lanelets) == 4 + 4 + 12
    # arms at 0, 90, 180, 270 degrees: arriving from arm k, right is k + 1, left k + 3
    want = {"right": 1, "straight": 2, "left": 3}
    for k, lt in inbound.items():
        got = {}
        for c in graph.following(lt):
            assert _derived(c) == "junction" and c.leftBound.attributes["type"] == "virtual"
            (nxt,) = graph.following(c)
            assert _derived(nxt) == "out"
            got[c.attributes["turn_direction"]] = _arm(nxt)
            # Lanelet2's successor rule: shared end/start nodes
            assert c.leftBound[0].id == lt.leftBound[len(lt.leftBound) - 1].id
            assert c.rightBound[0].id == lt.rightBound[len(lt.rightBound) - 1].id
            assert c.leftBound[len(c.leftBound) - 1].id == nxt.leftBound[0].id
            assert c.rightBound[len(c.rightBound) - 1].id == nxt.rightBound[0].id
            # the bounds stay apart: the lane keeps its 3.5 m width within 10 %
            left, right = _xy(c.leftBound), _xy(c.rightBound)
            gap = [np.min(np.hypot(*(right - q).T)) for q in left]
            assert 0.9 * 3.5 < min(gap) and max(gap) < 1.1 * 3.5
            route = graph.shortestPath(lt, nxt)
            assert [x.id for x in route] == [lt.id, c.id, nxt.id]
        assert got == {kind: (k + d) % 4 for kind, d in want.items()}
        assert graph.previous(lt) == []
