"""irujax.fusion.merge_maps: union of two vector maps with duplicates merged."""

import numpy as np
import pytest
import shapely

from irujax import fusion
from irujax.types import MapClass, MapElement, VectorMap
from tests.reference import vector as ref


def _line(cls, pts, conf=0.8, source="camera", eid="", **attrs):
    return MapElement(
        cls=cls,
        points=np.asarray(pts, dtype=np.float64),
        confidence=conf,
        source=source,
        frames_used=10,
        element_id=eid,
        attributes=attrs,
    )


def _rect(x0, y0, x1, y1, conf=0.8, source="camera", eid=""):
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    return _line(MapClass.PED_CROSSING, ring, conf, source, eid)


def test_same_markings_seen_twice_merge_midway():
    a = VectorMap(
        (
            _line(MapClass.LANE_DIVIDER, [[20.0, 1.75], [50.0, 1.75]], 0.6, "camera", "d"),
            _line(MapClass.STOP_LINE, [[18.0, -6.0], [18.0, 6.0]], 0.7, "camera", "s"),
            _rect(12.0, -7.0, 17.0, 7.0, 0.5, "camera", "c"),
        )
    )
    b = VectorMap(
        (
            _line(
                MapClass.LANE_DIVIDER, [[50.0, 1.95], [20.0, 1.95]], 0.6, "lidar", "d"
            ),  # reversed
            _line(MapClass.STOP_LINE, [[18.2, -6.0], [18.2, 6.0]], 0.7, "lidar", "s"),
            _rect(12.2, -7.0, 17.2, 7.0, 0.5, "lidar", "c"),
        )
    )
    m = fusion.merge_maps(a, b)
    assert m.counts() == {"lane_divider": 1, "stop_line": 1, "ped_crossing": 1}
    assert all(e.source == "fusion" for e in m)
    d = m.of_class("lane_divider")[0]
    # Equal weights: the merged line is the midway line over the union of extents.
    assert ref.hausdorff(d.xy, shapely.LineString([[20.0, 1.85], [50.0, 1.85]])) < 1e-6
    assert d.confidence == pytest.approx(1 - 0.4 * 0.4)
    s = m.of_class("stop_line")[0]
    assert ref.hausdorff(s.xy, shapely.LineString([[18.1, -6.0], [18.1, 6.0]])) < 1e-6
    c = m.of_class("ped_crossing")[0]
    assert ref.polygon_iou(c.xy, shapely.box(12.0, -7.0, 17.2, 7.0)) > 0.999  # union of both
    assert c.confidence == pytest.approx(0.75)
    assert sorted(x[0] for x in d.attributes["merged_from"]) == ["camera", "lidar"]
    assert len({e.element_id for e in m}) == 3


def test_disjoint_maps_give_their_union_and_keep_sources():
    a = VectorMap((_line(MapClass.LANE_DIVIDER, [[20.0, 0.0], [40.0, 0.0]], 0.9, "camera", "x"),))
    b = VectorMap(
        (
            _line(
                MapClass.LANE_DIVIDER, [[20.0, 3.5], [40.0, 3.5]], 0.8, "lidar", "x"
            ),  # neighbour lane
            _line(MapClass.STOP_LINE, [[20.0, 0.0], [20.0, 3.5]], 0.8, "lidar", "s"),  # other class
        )
    )
    m = fusion.merge_maps(a, b)
    assert len(m) == 3
    assert sorted(e.source for e in m) == ["camera", "lidar", "lidar"]
    assert len({e.element_id for e in m}) == 3  # colliding ids made unique
    for e in a.elements + b.elements:
        assert any(np.array_equal(e.xy, f.xy) for f in m)


def test_a_divider_split_in_one_branch_merges_into_one():
    a = VectorMap((_line(MapClass.LANE_DIVIDER, [[20.0, 0.0], [60.0, 0.0]], 0.8, "lidar"),))
    b = VectorMap(
        (
            _line(MapClass.LANE_DIVIDER, [[18.0, 0.1], [35.0, 0.1]], 0.8, "camera"),
            _line(MapClass.LANE_DIVIDER, [[41.0, 0.1], [58.0, 0.1]], 0.8, "camera"),
        )
    )
    m = fusion.merge_maps(a, b)
    assert len(m) == 1
    v = m.elements[0].xy
    x = np.sort(v[:, 0])
    assert len(v) == 2  # straight: one least-squares segment
    assert x[0] == pytest.approx(18.0, abs=1e-3) and x[-1] == pytest.approx(60.0, abs=1e-3)
    assert np.all(np.abs(v[:, 1]) < 0.1)


def test_heavier_member_pulls_the_merged_line():
    a = VectorMap(
        (_line(MapClass.LANE_DIVIDER, [[20.0, 0.0], [40.0, 0.0]], 0.9, "lidar", support=300.0),)
    )
    b = VectorMap(
        (_line(MapClass.LANE_DIVIDER, [[20.0, 0.3], [40.0, 0.3]], 0.9, "camera", support=100.0),)
    )
    m = fusion.merge_maps(a, b)
    y = float(np.mean(m.elements[0].xy[:, 1]))
    assert y == pytest.approx(0.3 * 100.0 / 400.0, abs=1e-6)


def test_matching_thresholds():
    a = VectorMap((_line(MapClass.LANE_DIVIDER, [[20.0, 0.0], [40.0, 0.0]]),))
    far = VectorMap((_line(MapClass.LANE_DIVIDER, [[20.0, 1.0], [40.0, 1.0]], source="lidar"),))
    assert len(fusion.merge_maps(a, far)) == 2
    assert len(fusion.merge_maps(a, far, params=fusion.MergeParams(max_distance=1.2))) == 1
    # A short piece that overlaps only at its tip is not a duplicate.
    tip = VectorMap((_line(MapClass.LANE_DIVIDER, [[39.0, 0.0], [45.0, 0.0]], source="lidar"),))
    assert len(fusion.merge_maps(a, tip)) == 2
    # Crossings: small overlap stays apart, a contained part merges.
    ca = VectorMap((_rect(0.0, 0.0, 5.0, 10.0),))
    cb = VectorMap((_rect(4.0, 0.0, 9.0, 10.0, source="lidar"),))
    cc = VectorMap((_rect(1.0, 2.0, 4.0, 6.0, source="lidar"),))
    assert len(fusion.merge_maps(ca, cb)) == 2
    merged = fusion.merge_maps(ca, cc)
    assert (
        len(merged) == 1
        and ref.polygon_iou(merged.elements[0].xy, shapely.box(0, 0, 5, 10)) > 0.999
    )


def test_frames_must_agree_and_params_validate():
    with pytest.raises(ValueError, match="frames"):
        fusion.merge_maps(VectorMap(frame="virtual_lidar"), VectorMap(frame="world"))
    with pytest.raises(ValueError):
        fusion.MergeParams(min_iou=1.5)
    assert len(fusion.merge_maps(VectorMap(), VectorMap())) == 0


def test_merging_vectorized_branches(rng):
    from irujax import vectorize as vz

    _, g = ref.dashes((20.0, 0.23), (60.0, 0.23))
    p = ref.cells_in(g, rng=rng, jitter=0.04)
    cam = vz.vectorize(p, np.full(len(p), 1), source="camera")
    lid = vz.vectorize(p + np.array([0.0, 0.1]), np.full(len(p), 1), source="lidar")
    m = fusion.merge_maps(cam, lid)
    assert len(m) == 1 and m.elements[0].source == "fusion"
    assert m.elements[0].attributes["style"] == "dashed"
    y = float(np.mean(m.elements[0].xy[:, 1]))
    want = 0.5 * (np.mean(cam.elements[0].xy[:, 1]) + np.mean(lid.elements[0].xy[:, 1]))
    assert y == pytest.approx(want, abs=0.01)
