"""Intersection layouts: marking dimensions, GT consistency with the paint."""

import math

import numpy as np
import pytest
import shapely

from irujax.sim import layout as L
from irujax.types import MapClass


@pytest.fixture(scope="module", params=list(range(8)))
def lay(request):
    kinds = [L.LayoutParams(kind="cross"), L.LayoutParams(kind="T"),
             L.LayoutParams(kind="cross", crossing_angle_deg=62.0), L.LayoutParams(through_lanes=4)]
    return L.build_layout(np.random.default_rng(1000 + request.param), kinds[request.param % 4])


def test_arms_and_kinds(lay):
    assert len(lay.arms) == (4 if lay.kind == "cross" else 3)
    for a in lay.arms:
        assert 1 <= len(a.entry_widths) <= 7 and 1 <= len(a.exit_widths) <= 4
        assert all(2.8 <= w <= 3.9 for w in a.entry_widths + a.exit_widths)
        assert 3.0 <= a.cross_width <= 8.0 and 0.2 <= a.stop_width <= 0.4
        # stop line 1-3 m behind the crossing
        if a.has_crossing:
            gap = (a.s_stop - a.stop_width / 2) - a.s_cross1
            assert 1.0 - 1e-9 <= gap <= 3.0 + 1e-9
    # the pole stands off the road
    assert not lay.road_polygon.contains(shapely.Point(0.0, 0.0))


def test_marking_dimensions(lay):
    st = lay.style
    assert 0.10 <= st["divider_width"] <= 0.15
    for cls, pts, attrs in lay.gt_elements:
        if cls == MapClass.LANE_DIVIDER:
            assert 0.10 <= attrs["width"] <= 0.2
            if attrs["style"] == "dashed":
                dash, gap = attrs["dash"]
                assert (dash, gap) in {(2.0, 4.0), (4.0, 6.0), (6.0, 9.0), (3.0, 6.0)}
        elif cls == MapClass.STOP_LINE:
            assert 0.2 <= attrs["width"] <= 0.4
        else:
            p = np.asarray(pts)
            sides = np.linalg.norm(np.roll(p, -1, 0) - p, axis=1)
            assert len(p) == 4 and 3.0 - 1e-6 <= min(sides) <= 8.0 + 1e-6
            assert attrs["bar_width"] in (0.40, 0.45) and 0.6 <= attrs["bar_gap"] <= 0.8


def test_every_gt_element_has_its_paint(lay):
    """Each GT element lies on a paint decal of its class: line centres inside the painted
    footprint (dashes: inside the dashed decal's outline), crossings covered by their decal."""
    paint = [(d, shapely.Polygon(d.verts)) for d in lay.decals if d.kind == L.DECAL_PAINT and d.shape == L.SHAPE_POLY]
    for cls, pts, attrs in lay.gt_elements:
        same = [p for d, p in paint if d.label == cls]
        if cls == MapClass.PED_CROSSING:
            poly = shapely.Polygon(pts)
            assert any(p.buffer(1e-6).contains(poly) for p in same)
            continue
        line = shapely.LineString(pts)
        mid = line.interpolate(0.5, normalized=True)
        assert any(p.buffer(1e-6).contains(mid) for p in same), (cls, attrs)
        # the GT polyline runs along the centre of its painted footprint
        host = [p for p in same if p.buffer(1e-6).contains(mid)][0]
        width = attrs["width"]
        assert host.buffer(1e-6).contains(line.buffer(0.25 * width, cap_style="flat"))


def test_dashed_gt_spans_first_to_last_dash(lay):
    for d in lay.decals:
        if d.label != MapClass.LANE_DIVIDER or d.pattern is None:
            continue
        dx, dy, off, per, on = d.pattern
        # sample the decal's axis finely and find where paint is on
        v = d.verts
        a, b = 0.5 * (v[0] + v[3]), 0.5 * (v[1] + v[2])
        t = np.linspace(0, 1, 20000)
        pts = a + t[:, None] * (b - a)
        q = dx * pts[:, 0] + dy * pts[:, 1] - off
        lit = np.mod(q, per) < on
        first, last = pts[lit][0], pts[lit][-1]
        spans = [np.asarray(p) for c, p, at in lay.gt_elements
                 if c == MapClass.LANE_DIVIDER and at.get("style") == "dashed"]
        best = min(spans, key=lambda s: np.linalg.norm(s[0] - first) + np.linalg.norm(s[-1] - last))
        ends = sorted([best[0], best[-1]], key=lambda p: np.linalg.norm(p - first))
        assert np.linalg.norm(ends[0] - first) < 0.05 and np.linalg.norm(ends[1] - last) < 0.05
        return


def test_distractors_are_background(lay):
    kinds = {(d.kind, d.label) for d in lay.decals}
    assert (L.DECAL_PAINT, 0) in kinds  # arrows / glyphs / symbols exist
    assert any(d.kind == L.DECAL_MULTIPLY for d in lay.decals)  # patches, tyre marks, stains
    for d in lay.decals:
        if d.kind != L.DECAL_PAINT:
            assert d.label == 0


def test_vector_map_clipping_keeps_geometry(lay):
    gt = L.layout_vector_map(lay, lambda x, y: np.zeros_like(np.asarray(x, float)))
    x0, y0, x1, y1 = L.MAP_REGION
    box = shapely.box(*L.MAP_REGION)
    for e in gt:
        if e.cls == MapClass.PED_CROSSING:
            continue
        assert np.all(np.diff(e.xy, axis=0).__abs__().sum(1) > 0)
        seg = np.linalg.norm(np.diff(e.xy, axis=0), axis=1)
        assert seg.max() <= 2.0 + 1e-9
    total_in = sum(shapely.LineString(p).intersection(box).length for c, p, a in lay.gt_elements
                   if c != MapClass.PED_CROSSING)
    total_gt = sum(shapely.LineString(e.xy).length for e in gt if e.cls != MapClass.PED_CROSSING)
    assert math.isclose(total_in, total_gt, rel_tol=1e-3, abs_tol=1.0)
