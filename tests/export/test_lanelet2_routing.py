"""Lanelet2 export of simulated intersections: lanelets match the simulator's lanes, every
approach lane ends at its stop line and routes through the junction into outbound lanes."""

import numpy as np
import pytest

from irujax.export import write_lanelet2_osm
from irujax.sim import layout as L
from irujax.sim import scene_by_name
from irujax.sim.suite import BENCHMARK
from irujax.types import MapClass

lanelet2 = pytest.importorskip("lanelet2")
shapely = pytest.importorskip("shapely")
from lanelet2.io import Origin  # noqa: E402
from lanelet2.projection import LocalCartesianProjector  # noqa: E402
from lanelet2.routing import RoutingGraph  # noqa: E402
from lanelet2.traffic_rules import Locations, Participants, create  # noqa: E402

ORIGIN = (39.9, 116.4)
WHOLE = (-300.0, -300.0, 300.0, 300.0)  # every arm, not only the sensor's view


@pytest.fixture(scope="module")
def scenes():
    return {n: scene_by_name(n, frames=1, image_size=(64, 36)) for n in BENCHMARK}


def _xy(ls) -> np.ndarray:
    return np.array([[p.x, p.y] for p in ls])


def _kind(lt) -> str:
    d = lt.attributes["irujax:derived"]
    return "in" if "end at a stop line" in d else "out" if "leaving" in d else "junction"


def _export(tmp_path, vmap):
    p = write_lanelet2_osm(tmp_path / "m.osm", vmap, origin_latlon=ORIGIN)
    proj = LocalCartesianProjector(Origin(*ORIGIN))
    lanelet2.io.load(str(p), proj)  # raises on any error
    lmap, errors = lanelet2.io.loadRobust(str(p), proj)
    assert errors == []
    return lmap, RoutingGraph(lmap, create(Locations.Germany, Participants.Vehicle))


def _lane_of(layout, lt):
    """The simulator lane (arm, entry?, index) whose centre and width the lanelet has."""
    i = -1 if _kind(lt) == "in" else 0  # the junction-side ends
    left, right = _xy(lt.leftBound)[i], _xy(lt.rightBound)[i]
    best = None
    for k, lane in enumerate(layout.lanes):
        a = layout.arms[lane.arm]
        vl, vr = ((p - layout.center) @ a.n - a.lateral for p in (left, right))
        s = float((0.5 * (left + right) - layout.center) @ a.u)
        if s > 0 and abs(0.5 * (vl + vr) - lane.v) < 0.5 and abs(abs(vl - vr) - lane.width) < 0.6:
            best = (lane.arm, lane.entry, k)
    return best


def _check_geometry(lt):
    """What lanelet2_validation would check that matters here: bounds run the same way, the
    right bound on the right, neither bound crosses itself or the other."""
    left, right = _xy(lt.leftBound), _xy(lt.rightBound)
    assert np.dot(left[-1] - left[0], right[-1] - right[0]) > 0
    ll, rr = shapely.LineString(left), shapely.LineString(right)
    assert ll.is_simple and rr.is_simple
    assert not ll.intersects(rr)
    drive = (left[-1] - left[0]) + (right[-1] - right[0])
    d = right.mean(0) - left.mean(0)
    assert drive[0] * d[1] - drive[1] * d[0] < 0


@pytest.mark.parametrize("name", sorted(BENCHMARK))
def test_benchmark_intersection_routes_through_the_junction(tmp_path, scenes, name):
    scene = scenes[name]
    vm = L.layout_vector_map(scene.layout, scene.ground_z, region=WHOLE)
    lmap, graph = _export(tmp_path, vm)
    assert graph.checkValidity() == []
    lts = list(lmap.laneletLayer)
    kinds = {lt.id: _kind(lt) for lt in lts}
    inbound = [lt for lt in lts if kinds[lt.id] == "in"]
    outbound = [lt for lt in lts if kinds[lt.id] == "out"]
    for lt in lts:
        assert lt.attributes["subtype"] == "road" and lt.attributes["one_way"] == "yes"
        _check_geometry(lt)
    # every approach/outbound lanelet is one of the simulator's lanes, each lane at most once
    lanes = [_lane_of(scene.layout, lt) for lt in inbound + outbound]
    assert None not in lanes and len(set(lanes)) == len(lanes)
    for lt, lane in zip(inbound + outbound, lanes, strict=True):
        assert lane[1] == (kinds[lt.id] == "in")
    # every arm whose lanes are bounded on both sides near its stop line has them all
    for a in scene.layout.arms:
        n_in = sum(1 for lane in lanes if lane[0] == a.index and lane[1])
        assert n_in >= len(a.entry_widths) - 2  # the innermost and outermost may lack a line
    # the approach lanelets end at their stop line, which is the rule's ref_line
    stops = {ls.id: _xy(ls) for ls in lmap.lineStringLayer if ls.attributes["type"] == "stop_line"}
    approached = set()
    for lt in inbound:
        (rule,) = lt.regulatoryElements
        assert rule.attributes["subtype"] == "all_way_stop"
        mine = [ls for ls in rule.parameters["ref_line"]
                if any(y.id == lt.id for y in rule.parameters["yield"])]
        end = 0.5 * (_xy(lt.leftBound)[-1] + _xy(lt.rightBound)[-1])
        dist = {k: shapely.LineString(v).distance(shapely.Point(end)) for k, v in stops.items()}
        nearest = min(dist, key=dist.get)
        assert dist[nearest] < 3.0
        approached.add(nearest)
        assert len(rule.parameters["ref_line"]) == len(rule.parameters["yield"])
        assert mine  # the lanelet is one of the rule's yield lanelets
    assert len(approached) == len({lane[0] for lane in lanes if lane[1]})
    # through the junction: each approach lane has successors, and they lead into outbound
    # lanes of other arms (whenever another arm has an outbound lane that is no U-turn)
    out_ids = {lt.id for lt in outbound}
    for lt in inbound:
        d_in = _xy(lt.leftBound)[-1] - _xy(lt.leftBound)[-2]
        reachable = []
        for o in outbound:
            d_out = _xy(o.leftBound)[1] - _xy(o.leftBound)[0]
            ang = np.degrees(np.arctan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in @ d_out))
            if abs(ang) < 150 and _lane_of(scene.layout, o)[0] != _lane_of(scene.layout, lt)[0]:
                reachable.append(o)
        succ = graph.following(lt)
        if not reachable:
            assert succ == []
            continue
        assert succ, f"{name}: approach lanelet {lt.id} has no successor"
        for c in succ:
            assert kinds[c.id] == "junction"
            nxt = graph.following(c)
            assert len(nxt) == 1 and nxt[0].id in out_ids
            # shared nodes: the connector starts where the lane ends and ends where the
            # outbound lane starts (Lanelet2's successor rule)
            assert c.leftBound[0].id == lt.leftBound[len(lt.leftBound) - 1].id
            assert c.rightBound[0].id == lt.rightBound[len(lt.rightBound) - 1].id
            route = graph.shortestPath(lt, nxt[0])
            assert route is not None and [x.id for x in route] == [lt.id, c.id, nxt[0].id]


@pytest.mark.parametrize("name", sorted(BENCHMARK))
def test_benchmark_ground_truth_as_distributed(tmp_path, scenes, name):
    """The sensor's cropped GT: loads, each lanelet is a simulator lane, ends at a stop line."""
    scene = scenes[name]
    lmap, graph = _export(tmp_path, scene.gt_map)
    assert graph.checkValidity() == []
    lts = list(lmap.laneletLayer)
    stops = [_xy(ls) for ls in lmap.lineStringLayer if ls.attributes["type"] == "stop_line"]
    for lt in lts:
        _check_geometry(lt)
        if _kind(lt) == "in":
            assert _lane_of(scene.layout, lt) is not None
            end = shapely.Point(0.5 * (_xy(lt.leftBound)[-1] + _xy(lt.rightBound)[-1]))
            assert min(shapely.LineString(s).distance(end) for s in stops) < 3.0
            for c in graph.following(lt):
                assert _kind(c) == "junction" and len(graph.following(c)) == 1
