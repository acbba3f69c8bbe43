"""V2X-Seq map JSON: reading (dedupe, strings, frames), writing, round trips."""

import json

import numpy as np
import pytest

from irujax import geometry
from irujax.errors import DataFormatError
from irujax.io import parse_point, read_v2x_map, write_v2x_map
from irujax.types import FRAME_LIDAR, FRAME_WORLD, MapClass, MapElement, VectorMap
from tests.io.builders import write_json


def pts(a):
    return [f"({x:.6f}, {y:.6f})" for x, y in a]


def line(y, x0=2650.0, n=4):
    return np.c_[x0 + 5.0 * np.arange(n), np.full(n, y) + 0.01 * np.arange(n)]


B = [line(1740.0 + 3.5 * k) for k in range(4)]  # four boundary polylines, 3.5 m apart


def lane(left, right, **kw):
    centre = (left + right) / 2
    return {"has_traffic_control": True, "lane_type": "CITY_DRIVING", "turn_direction": "NONE",
            "is_intersection": False, "l_neighbor_id": "None", "r_neighbor_id": "None",
            "predecessors": [], "successors": ["23179403_1_-5"],
            "centerline": pts(centre), "left_boundary": pts(left), "right_boundary": pts(right),
            **kw}


MAP = {
    "LANE": {
        "23179403_1_-4": lane(B[1], B[0], r_neighbor_id="None", l_neighbor_id="23179403_1_-3"),
        "23179403_1_-3": lane(B[2], B[1], r_neighbor_id="23179403_1_-4"),
        # oncoming lane: its left boundary is lane -3's left boundary reversed
        "23194155a_1_-1": lane(B[2][::-1], B[3][::-1]),
    },
    "STOPLINE": {"sl_1": {"centerline": ["(2660.0, 1735.0)", "(2661.0, 1745.0)"]}},
    "CROSSWALK": {
        "cw_1": {"polygon": pts([(0, 0), (4, 0), (4, 3), (0, 3)])},
        "cw_closed": {"polygon": pts([(10, 0), (14, 0), (14, 3), (10, 0)])},
    },
    "JUNCTION": {"j_1": {"polygon": pts([(0, 0), (50, 0), (50, 50)])}},
}


def test_parse_point():
    assert parse_point("(2650.120000, 1740.330000)") == (2650.12, 1740.33)
    assert parse_point("(-1e3,2)") == (-1000.0, 2.0)
    assert parse_point([1, 2.5]) == (1.0, 2.5)
    for bad in ("2650.1, 1740.3", "(1, 2, 3)", "(a, 2)", "(nan, 1)", "", None, [1], [True, 2]):
        with pytest.raises(DataFormatError):
            parse_point(bad, field="LANE.x.centerline[0]")


def test_reads_layers_and_dedupes_shared_boundaries(tmp_path):
    m = read_v2x_map(write_json(tmp_path / "yizhuang06.json", MAP))
    assert m.frame == FRAME_WORLD and m.meta["intersection"] == "yizhuang06"
    assert m.meta["layers"] == {"LANE": 3, "STOPLINE": 1, "CROSSWALK": 2, "JUNCTION": 1}
    dividers = m.of_class("lane_divider")
    assert len(dividers) == 4  # 6 boundaries, 2 shared (one of them reversed)
    for d, b in zip(dividers, [B[1], B[0], B[2], B[3][::-1]]):
        np.testing.assert_array_equal(d.xy, np.round(b, 6))
    assert [d.element_id for d in dividers] == [
        "23179403_1_-4.left_boundary", "23179403_1_-4.right_boundary",
        "23179403_1_-3.left_boundary", "23194155a_1_-1.right_boundary"]
    assert dividers[0].attributes["lane_ids"] == ("23179403_1_-4", "23179403_1_-3")
    assert dividers[2].attributes["lane_ids"] == ("23179403_1_-3", "23194155a_1_-1")
    (sl,) = m.of_class("stop_line")
    assert sl.element_id == "sl_1" and np.array_equal(sl.xy, [[2660, 1735], [2661, 1745]])
    cws = m.of_class("ped_crossing")
    assert [c.element_id for c in cws] == ["cw_1", "cw_closed"]
    assert len(cws[1].xy) == 3  # the repeated closing vertex was removed
    assert [e.cls for e in m] == [MapClass.LANE_DIVIDER] * 4 + [MapClass.STOP_LINE] + [
        MapClass.PED_CROSSING] * 2


def test_lane_layer_only_subset(tmp_path):
    """Quirk §8.12 / the real TFD subset: only LANE is present."""
    m = read_v2x_map(write_json(tmp_path / "m.json", {"LANE": MAP["LANE"]}))
    assert m.counts() == {"lane_divider": 4, "stop_line": 0, "ped_crossing": 0}


def test_malformed_point_names_element_and_key(tmp_path):
    bad = json.loads(json.dumps(MAP))
    bad["LANE"]["23179403_1_-3"]["right_boundary"][2] = "(2650.1; 1740.3)"
    p = write_json(tmp_path / "m.json", bad)
    with pytest.raises(DataFormatError) as e:
        read_v2x_map(p)
    assert e.value.field == "LANE.23179403_1_-3.right_boundary[2]" and e.value.path == p
    for doc, field in (([], "map"), ({"LANE": []}, "LANE"), ({"LANE": {"a": 3}}, "LANE.a"),
                       ({"STOPLINE": {"s": {"centerline": "x"}}}, "STOPLINE.s.centerline")):
        with pytest.raises(DataFormatError) as e:
            read_v2x_map(write_json(tmp_path / "m.json", doc))
        assert e.value.field == field


def test_degenerate_elements_are_skipped_with_warning(tmp_path):
    doc = {"STOPLINE": {"s": {"centerline": ["(1, 2)"]}},
           "CROSSWALK": {"c": {"polygon": ["(0, 0)", "(1, 0)"]}}}
    m = read_v2x_map(write_json(tmp_path / "m.json", doc))
    assert len(m) == 0 and len(m.meta["warnings"]) == 2


def test_tfd_frame_is_flagged(tmp_path):
    """Quirk §8.5: TFD maps sit ~(415837, 4730400) m away from the SPD world frame."""
    tfd = [(419849.0, 4730993.0), (419850.0, 4730994.0)]
    shifted = {"STOPLINE": {"s": {"centerline": pts(tfd)}}}
    m = read_v2x_map(write_json(tmp_path / "m.json", shifted))
    assert any("TFD" in w for w in m.meta["warnings"])


def test_world_to_sensor_uses_rigid_inverse_on_ground_plane(tmp_path, rng):
    """Sensor-frame points on z = g, mapped by the rigid pose to world x/y, come back exactly."""
    R_raw = geometry.rotation_z(0.5) @ np.array([[1.0, 0.0, 0.01], [0.0, 1.0, -0.008],
                                                 [-0.01, 0.008, 1.0]]) * 1.02  # non-orthonormal
    T_raw = geometry.make_transform(R_raw, [3390.14, 2087.31, 20.67])
    T_rigid = geometry.rigidify(T_raw)
    g = -1.7
    local = np.c_[rng.uniform(10, 70, 6), rng.uniform(-30, 30, 6), np.full(6, g)]
    world = geometry.apply(T_rigid, local)  # float64 reference path
    doc = {"STOPLINE": {f"s{k}": {"centerline": pts(world[2 * k:2 * k + 2, :2])} for k in range(3)}}
    p = write_json(tmp_path / "m.json", doc)
    m = read_v2x_map(p, T_world_lidar=T_raw, ground_z=g)
    assert m.frame == FRAME_LIDAR and m.meta["ground_z"] == g
    got = np.concatenate([e.xy for e in m])
    np.testing.assert_allclose(got, local[:, :2], atol=2e-6)  # %.6f rounding of world points
    # lifting the 2-D world points to world z = 0 instead would be wrong by decimetres
    naive = geometry.apply(geometry.invert(T_rigid), np.c_[world[:, :2], np.zeros(6)])[:, :2]
    assert np.max(np.abs(naive - local[:, :2])) > 0.1


def test_write_read_round_trip_exact_and_idempotent(tmp_path, rng):
    def r6(a):
        return np.round(a, 6)

    vmap = VectorMap((
        MapElement("stop_line", r6(rng.uniform(0, 3000, (2, 2))), element_id="s1"),
        MapElement("lane_divider", r6(rng.uniform(0, 3000, (5, 2))), element_id="div_a"),
        MapElement("ped_crossing", r6(rng.uniform(0, 3000, (4, 2)))),
        MapElement("lane_divider", r6(np.c_[rng.uniform(0, 3000, (3, 2))]), confidence=0.5),
        MapElement("lane_divider", np.array([[-0.0, 1.0], [2.0, 3.0]]), element_id="z"),
    ), frame=FRAME_WORLD)
    p1 = write_v2x_map(tmp_path / "a.json", vmap)
    back = read_v2x_map(p1)
    order = [1, 3, 4, 0, 2]  # dividers, stop lines, crossings; each in the given order
    assert [e.cls for e in back] == [vmap.elements[k].cls for k in order]
    assert [e.element_id for e in back] == ["div_a", "lane_divider_0001", "z", "s1",
                                            "ped_crossing_0000"]
    for e, k in zip(back, order):
        assert np.array_equal(e.xy, vmap.elements[k].xy)
    p2 = write_v2x_map(tmp_path / "b.json", back)
    assert p1.read_bytes() == p2.read_bytes()
    doc = json.loads(p1.read_text())
    assert set(doc) == {"LANE", "STOPLINE", "CROSSWALK", "JUNCTION"}
    lane_ = doc["LANE"]["div_a"]
    assert lane_["left_boundary"] == lane_["right_boundary"] == lane_["centerline"]
    assert lane_["l_neighbor_id"] == "None" and lane_["is_intersection"] is False
    assert lane_["lane_type"] == "CITY_DRIVING"  # a type UniV2X's converter maps
    assert all(s.startswith("(") and ", " in s for s in lane_["centerline"])
    # UniV2X's converter parses points as s.split(", ") with [0][1:] / [1][:-1] and builds the
    # lane polygon from left + reversed right boundary: its outline is our divider
    univ2x = [(float(a[1:]), float(b[:-1])) for a, b in
              (q.split(", ") for q in lane_["left_boundary"] + lane_["right_boundary"][::-1])]
    n = len(lane_["left_boundary"])
    assert np.array_equal(univ2x[:n], vmap.elements[1].xy)
    assert np.array_equal(univ2x[n:], vmap.elements[1].xy[::-1])
    with pytest.raises(ValueError, match="world frame"):
        write_v2x_map(tmp_path / "c.json", VectorMap(vmap.elements, frame=FRAME_LIDAR))
    dup = VectorMap((vmap.elements[0], vmap.elements[0]), frame=FRAME_WORLD)
    with pytest.raises(ValueError, match="duplicate"):
        write_v2x_map(tmp_path / "d.json", dup)
