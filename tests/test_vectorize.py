"""irujax.vectorize on synthetic markings with known answers (shapely-computed references)."""

import dataclasses

import numpy as np
import pytest
import shapely
import shapely.ops

from irujax import vectorize as vz
from irujax.vectorize.lines import polyline_length as lines_length
from irujax.types import MapClass
from tests.reference import vector as ref

DIV, STOP, CROSS = int(MapClass.LANE_DIVIDER), int(MapClass.STOP_LINE), int(MapClass.PED_CROSSING)
# Endpoint tolerance: with one point per 10 cm cell, the cell centre nearest a marking's end
# lies up to about a cell inside it (more for thin lines at 45 degrees, where the end's corner
# region holds no centre), centroids are jittered by up to 4 cm, and the vectorizer pushes the
# ends out by half a cell. Measured over random angles, offsets and widths (0.10-0.15 m): mean
# error about 1 cm, max about one cell. Hausdorff to the truth segment is bounded the same way.
TOL_END = 0.10


def _scene(*parts):
    """Concatenate (points, class) parts into the vectorizer's input."""
    pts = np.concatenate([p for p, _ in parts])
    cls = np.concatenate([np.full(len(p), c, dtype=np.int64) for p, c in parts])
    return pts, cls


def _ends_close(v, a, b, tol):
    e = {tuple(v[0]), tuple(v[-1])}
    e = np.array(sorted(e))
    want = np.array(sorted([tuple(a), tuple(b)]))
    d1 = np.linalg.norm(v[0] - a) + np.linalg.norm(v[-1] - b)
    d2 = np.linalg.norm(v[0] - b) + np.linalg.norm(v[-1] - a)
    return min(d1, d2) / 2.0 <= tol, e, want


# --------------------------------------------------------------------------------------------
# Clustering
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [0, 1, 7, 255, 2000])
def test_euclidean_clusters_match_dbscan(n, rng):
    p = rng.uniform(0, 12, (n, 2))
    got = vz.euclidean_clusters(p, eps=0.5)
    if n == 0:
        assert got.shape == (0,)
        return
    assert ref.same_partition(got, ref.euclidean_clusters(p, 0.5))
    # Labels are numbered by first appearance.
    _, first = np.unique(got, return_index=True)
    assert np.all(np.diff(got[np.sort(first)]) == 1)


def test_euclidean_clusters_min_size(rng):
    p = rng.uniform(0, 12, (400, 2))
    lab = vz.euclidean_clusters(p, eps=0.5, min_cluster_size=4)
    full = ref.euclidean_clusters(p, 0.5)
    sizes = np.bincount(full)
    assert np.array_equal(lab == -1, sizes[full] < 4)
    assert ref.same_partition(lab[lab >= 0], full[lab >= 0])


# --------------------------------------------------------------------------------------------
# Lane dividers
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.4, 2.1])
@pytest.mark.parametrize("width", [0.10, 0.15])
def test_dashed_divider_is_one_polyline_with_the_right_ends(angle, width, rng):
    ends, geom = ref.dashes((20.0, 0.23), (62.0, 0.23), dash=2.0, gap=4.0, width=width, phase=0.7)
    geom = ref.rigid(geom, angle, 0.0, 0.0)
    a = ref.rigid_points(ends[0][0][None], angle, 0.0, 0.0)[0]
    b = ref.rigid_points(ends[-1][1][None], angle, 0.0, 0.0)[0]
    pts, cls = _scene((ref.cells_in(geom, rng=rng, jitter=0.04), DIV))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1
    e = vm.elements[0]
    assert e.cls == MapClass.LANE_DIVIDER and e.attributes["style"] == "dashed"
    ok, got, want = _ends_close(e.xy, a, b, TOL_END)
    assert ok, (got, want)
    assert ref.hausdorff(e.xy, shapely.LineString([a, b])) < TOL_END
    # Lines run away from the sensor (frame origin).
    assert np.linalg.norm(e.xy[0]) <= np.linalg.norm(e.xy[-1])
    assert e.confidence > 0.8 and e.source == "fusion"


def test_result_does_not_depend_on_point_order_or_drawing_direction(rng):
    _, geom = ref.dashes((20.0, -3.0), (55.0, 6.0), width=0.15)
    p = ref.cells_in(geom, rng=rng, jitter=0.04)
    pts, cls = _scene((p, DIV))
    a = vz.vectorize(pts, cls)
    perm = rng.permutation(len(pts))
    b = vz.vectorize(pts[perm], cls[perm])
    assert len(a) == len(b) == 1
    np.testing.assert_allclose(a.elements[0].xy, b.elements[0].xy, atol=1e-9)
    assert a.elements[0].confidence == pytest.approx(b.elements[0].confidence, abs=1e-12)


@pytest.mark.parametrize("spacing", [3.0, 3.5, 3.75])
def test_parallel_dashed_dividers_give_two_polylines(spacing, rng):
    e1, g1 = ref.dashes((20.0, 0.0), (60.0, 0.0), phase=0.0)
    e2, g2 = ref.dashes((20.0, spacing), (60.0, spacing), phase=3.0)
    pts, cls = _scene(
        (ref.cells_in(g1, rng=rng, jitter=0.04), DIV), (ref.cells_in(g2, rng=rng, jitter=0.04), DIV)
    )
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 2
    truths = [shapely.LineString([e1[0][0], e1[-1][1]]), shapely.LineString([e2[0][0], e2[-1][1]])]
    for e in vm:
        assert min(ref.hausdorff(e.xy, t) for t in truths) < TOL_END
    ys = sorted(float(np.mean(e.xy[:, 1])) for e in vm)
    assert ys == pytest.approx([0.0, spacing], abs=0.03)


@pytest.mark.parametrize("radius", [15.0, 25.0])
@pytest.mark.parametrize("dashed", [False, True])
def test_bent_divider_is_a_polyline_along_the_arc(radius, dashed, rng):
    arc = ref.arc_line((30.0, -radius), radius, np.pi / 2, np.pi / 2 - np.pi / 2 * 0.9)
    if dashed:
        # 2 m dashes, 4 m gaps along the arc; the truth runs from the first to the last dash end
        length = arc.length
        starts = np.arange(0.0, length, 6.0)
        parts = [shapely.ops.substring(arc, s, min(s + 2.0, length)) for s in starts]
        geom = shapely.union_all([p.buffer(0.075, cap_style="flat") for p in parts])
        truth = shapely.ops.substring(arc, 0.0, min(starts[-1] + 2.0, length))
    else:
        geom = arc.buffer(0.075, cap_style="flat")
        truth = arc
    pts, cls = _scene((ref.cells_in(geom, rng=rng, jitter=0.04), DIV))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1
    e = vm.elements[0]
    assert len(e.xy) > 3  # not one straight segment
    assert ref.hausdorff(e.xy, truth) < 0.15
    assert e.attributes["style"] == ("dashed" if dashed else "solid")


# --------------------------------------------------------------------------------------------
# Stop lines
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("width", [0.2, 0.4])
def test_stop_line_is_one_segment(width, rng):
    a, b = np.array([18.0, -7.0]), np.array([18.5, 6.0])
    geom = ref.stripe(a, b, width)
    pts, cls = _scene((ref.cells_in(geom, rng=rng, jitter=0.04), STOP))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1
    e = vm.elements[0]
    assert e.cls == MapClass.STOP_LINE and e.xy.shape == (2, 2)
    assert _ends_close(e.xy, a, b, TOL_END)[0]
    assert e.confidence > 0.8


def test_stop_line_hidden_in_the_middle_stays_one_segment(rng):
    a, b = np.array([18.0, -7.0]), np.array([18.0, 7.0])
    left = ref.stripe(a, (18.0, -1.5), 0.4)
    right = ref.stripe((18.0, 1.5), b, 0.4)  # a 3 m gap: a queued car
    pts, cls = _scene((ref.cells_in(shapely.union(left, right), rng=rng, jitter=0.04), STOP))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1 and vm.elements[0].attributes["pieces"] == 2
    assert _ends_close(vm.elements[0].xy, a, b, TOL_END)[0]


def test_blobs_cannot_be_lines(rng):
    blob = shapely.box(20.0, 0.0, 22.0, 2.0)  # 2 m x 2 m of "stop line"
    pts, cls = _scene(
        (ref.cells_in(blob, rng=rng, jitter=0.04), STOP),
        (ref.cells_in(shapely.box(30, 0, 31.5, 1.5)), DIV),
    )
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 0
    assert vm.meta["dropped"]["stop_line"] and vm.meta["dropped"]["lane_divider"]


# --------------------------------------------------------------------------------------------
# Crossings
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 0.5])
@pytest.mark.parametrize("hide_bar", [None, 5])
def test_zebra_bars_give_one_polygon(angle, hide_bar, rng):
    bars, envelope = ref.zebra(0.0, 6.0, -8.0, 15)
    if hide_bar is not None:
        parts = shapely.get_parts(bars)
        bars = shapely.union_all([b for k, b in enumerate(parts) if k != hide_bar])
    bars, envelope = ref.rigid(bars, angle, 14.0, 2.0), ref.rigid(envelope, angle, 14.0, 2.0)
    pts, cls = _scene((ref.cells_in(bars, rng=rng, jitter=0.04), CROSS))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1
    e = vm.elements[0]
    assert e.cls == MapClass.PED_CROSSING and len(e.xy) >= 4
    assert not np.array_equal(e.xy[0], e.xy[-1])
    assert shapely.Polygon(e.xy).exterior.is_ccw
    assert ref.polygon_iou(e.xy, envelope) >= 0.9
    assert e.confidence > 0.8


def test_two_crossings_on_perpendicular_legs_stay_two(rng):
    a, env_a = ref.zebra(0.0, 6.0, 0.0, 12)
    b, env_b = ref.zebra(0.0, 6.0, 0.0, 12)
    b, env_b = ref.rigid(b, np.pi / 2, 17.0, 13.2), ref.rigid(env_b, np.pi / 2, 17.0, 13.2)
    pts, cls = _scene(
        (ref.cells_in(a, rng=rng, jitter=0.04), CROSS),
        (ref.cells_in(b, rng=rng, jitter=0.04), CROSS),
    )
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 2
    ious = sorted(max(ref.polygon_iou(e.xy, env) for env in (env_a, env_b)) for e in vm)
    assert ious[0] >= 0.9


# --------------------------------------------------------------------------------------------
# Noise, confidence, equivariance, inputs
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("density", [0.3, 1.0])
def test_uniform_noise_gives_no_confident_elements(density, rng):
    area = 40.0 * 40.0
    n = int(density * area)
    pts = rng.uniform([10.0, -20.0], [50.0, 20.0], (n, 2))
    cls = rng.integers(1, 4, n)
    vm = vz.vectorize(pts, cls, params=vz.VectorizeParams(min_confidence=0.0))
    assert all(e.confidence < 0.35 for e in vm), sorted(e.confidence for e in vm)[-3:]
    assert len(vz.vectorize(pts, cls)) <= n // 500  # the default threshold drops nearly all


def _full_scene(rng, angle=0.0, dx=0.0, dy=0.0):
    g = [
        (ref.dashes((20.0, 1.75), (60.0, 1.75), phase=0.5)[1], DIV),
        (ref.dashes((20.0, -1.75), (60.0, -1.75), phase=2.5)[1], DIV),
        (ref.stripe((20.0, 5.25), (60.0, 5.25), 0.15), DIV),
        (ref.arc_line((20.0, -20.0), 16.0, 0.0, 1.2).buffer(0.075, cap_style="flat"), DIV),
        (ref.stripe((18.6, -6.0), (18.6, 7.0), 0.4), STOP),
        (ref.zebra(12.0, 17.0, -7.0, 14)[0], CROSS),
    ]
    parts = [
        (ref.cells_in(ref.rigid(geom, angle, dx, dy), rng=rng, jitter=0.04), c) for geom, c in g
    ]
    return _scene(*parts)


def test_full_scene_counts_and_confidences(rng):
    pts, cls = _full_scene(rng)
    vm = vz.vectorize(pts, cls, frames_used=12, source="lidar")
    assert vm.counts() == {"lane_divider": 4, "stop_line": 1, "ped_crossing": 1}
    assert all(e.frames_used == 12 and e.source == "lidar" for e in vm)
    assert all(0.8 < e.confidence <= 1.0 for e in vm)
    assert len({e.element_id for e in vm}) == len(vm)
    styles = sorted(e.attributes["style"] for e in vm.of_class("lane_divider"))
    assert styles == ["dashed", "dashed", "solid", "solid"]


def test_rigid_motion_equivariance():
    angle, dx, dy = 0.9, -5.0, 31.0
    pts, cls = _full_scene(np.random.default_rng(3))
    moved = ref.rigid_points(pts, angle, dx, dy)
    a = vz.vectorize(pts, cls)
    b = vz.vectorize(moved, cls)
    assert a.counts() == b.counts()
    for c in ("lane_divider", "stop_line", "ped_crossing"):
        ea, eb = a.of_class(c), b.of_class(c)
        for e in ea:
            want = ref.rigid_points(e.xy, angle, dx, dy)
            if e.is_polygon:
                best = max(ref.polygon_iou(want, f.xy) for f in eb)
                assert best > 1 - 1e-6
            else:
                best = min(ref.hausdorff(want, f.xy) for f in eb)
                assert best < 1e-6
        assert sorted(e.confidence for e in ea) == pytest.approx(
            sorted(e.confidence for e in eb), abs=1e-9
        )


def test_support_weights_and_raises_confidence(rng):
    geom = ref.stripe((20.0, 0.0), (30.0, 0.0), 0.15)
    p = ref.cells_in(geom, rng=rng, jitter=0.04)
    pts, cls = _scene((p, DIV))
    low = vz.vectorize(pts, cls, support_N=np.full(len(pts), 0.3))
    high = vz.vectorize(pts, cls, support_N=np.full(len(pts), 5.0))
    assert low.elements[0].confidence < high.elements[0].confidence
    assert high.elements[0].attributes["support"] == pytest.approx(5.0 * len(pts))
    # Uniform weights do not move the fit.
    np.testing.assert_allclose(low.elements[0].xy, high.elements[0].xy, atol=1e-9)


def test_given_cluster_labels_equal_host_clustering(rng):
    pts, cls = _full_scene(rng)
    labels = np.full(len(pts), -1, dtype=np.int64)
    offset = 0
    for c in (DIV, STOP, CROSS):
        sel = cls == c
        lab = ref.euclidean_clusters(pts[sel], 0.5)
        labels[sel] = lab + offset
        offset += lab.max() + 1
    a = vz.vectorize(pts, cls)
    b = vz.vectorize(pts, cls, cluster_N=labels)
    assert a.counts() == b.counts()
    for ea, eb in zip(a, b, strict=True):
        np.testing.assert_allclose(ea.xy, eb.xy, atol=1e-9)


def test_background_and_unknown_classes_are_ignored(rng):
    geom = ref.stripe((20.0, 0.0), (30.0, 0.0), 0.15)
    p = ref.cells_in(geom, rng=rng, jitter=0.04)
    extra = rng.uniform(10, 40, (300, 2))
    pts = np.concatenate([p, extra])
    cls = np.r_[np.full(len(p), DIV), rng.choice([-1, 0], len(extra))]
    vm = vz.vectorize(pts, cls)
    assert vm.counts()["lane_divider"] == 1


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="points_xy"):
        vz.vectorize(np.zeros((3, 4)), np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="classes_N"):
        vz.vectorize(np.zeros((3, 2)), np.zeros(2, dtype=np.int64))
    with pytest.raises(ValueError, match="integer"):
        vz.vectorize(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ValueError, match="support_N"):
        vz.vectorize(np.zeros((3, 2)), np.zeros(3, dtype=np.int64), support_N=-np.ones(3))
    with pytest.raises(ValueError, match="source"):
        vz.vectorize(np.zeros((3, 2)), np.zeros(3, dtype=np.int64), source="radar")
    with pytest.raises(ValueError, match="eps"):
        vz.VectorizeParams(eps=0.0)
    with pytest.raises(ValueError, match="min_confidence"):
        vz.VectorizeParams(min_confidence=2.0)
    assert len(vz.vectorize(np.zeros((0, 2)), np.zeros(0, dtype=np.int64))) == 0


def test_params_round_trip_through_config_overrides():
    from irujax import config

    p = config.apply_overrides(vz.VectorizeParams(), ["divider_join_max_gap=10.0", "eps=0.4"])
    assert p.divider_join_max_gap == 10.0 and p.eps == 0.4
    assert config.from_dict(vz.VectorizeParams, config.to_dict(p)) == p
    assert dataclasses.asdict(p)["alpha_radius"] == 1.0


# --------------------------------------------------------------------------------------------
# Double lines, dashed-then-solid, and whole synthetic intersections
# --------------------------------------------------------------------------------------------


def _double_line(gap, rng):
    """Cells of two 0.15 m lines ``gap`` apart from (20, 1) to (50, 4), and the two lines."""
    off = 0.075 + gap / 2.0
    a = ref.stripe((20.0, 1.0 + off), (50.0, 1.0 + off + 3.0), 0.15)
    b = ref.stripe((20.0, 1.0 - off), (50.0, 1.0 - off + 3.0), 0.15)
    truths = [
        shapely.LineString([(20.0, 1.0 + off), (50.0, 4.0 + off)]),
        shapely.LineString([(20.0, 1.0 - off), (50.0, 4.0 - off)]),
    ]
    return ref.cells_in(shapely.union(a, b), rng=rng, jitter=0.04), truths


@pytest.mark.parametrize("gap", [0.15, 0.3])
def test_double_centre_line_gives_two_dividers(gap, rng):
    cells, truths = _double_line(gap, rng)
    pts, cls = _scene((cells, DIV))
    assert len(np.unique(vz.euclidean_clusters(pts, eps=0.5))) == 1  # one cluster
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 2
    for e, t in zip(sorted(vm, key=lambda e: -e.xy[0, 1]), truths, strict=True):
        assert ref.hausdorff(e.xy, t) < TOL_END
        assert e.confidence > 0.8


def test_double_centre_line_with_labels_bled_into_its_gap_gives_two_dividers(rng):
    """Many frames' labels bleed into the 0.3 m between the two lines: a third of the gap's
    cells labelled. The cross-section still dips to about a third of its peaks (below half),
    so the cluster is two lines, each a divider, not one wide band whose residual sinks its
    confidence below the map's threshold."""
    lines_pts, truths = _double_line(0.3, rng)
    gap = ref.cells_in(ref.stripe((20.0, 1.0), (50.0, 4.0), 0.3), rng=rng, jitter=0.04)
    gap = gap[rng.random(len(gap)) < 1.0 / 3.0]
    pts, cls = _scene((np.concatenate([lines_pts, gap]), DIV))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 2
    for e, t in zip(sorted(vm, key=lambda e: -e.xy[0, 1]), truths, strict=True):
        assert ref.hausdorff(e.xy, t) < 2 * TOL_END
        assert e.confidence > 0.4  # each half carries its side of the bled labels
    # at the old valley test (a quarter of the peak) it stayed one band, below the map's
    # confidence threshold as a poor fit of one line
    strict = dataclasses.replace(vz.VectorizeParams(), parallel_valley_ratio=0.25)
    one = vz.vectorize(pts, cls, params=strict)
    assert len(one) == 0


@pytest.mark.parametrize("angle", [0.0, 0.3])
def test_wide_single_band_is_not_split(angle, rng):
    # A smeared 0.35 m band (segmentation bleeding) is one line, grid-aligned or not.
    geom = ref.rigid(ref.stripe((20.0, 0.05), (45.0, 0.05), 0.35), angle, 0.0, 0.0)
    pts, cls = _scene((ref.cells_in(geom, rng=rng, jitter=0.0 if angle == 0.0 else 0.04), DIV))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 1


def test_dashed_then_solid_is_two_elements(rng):
    ends, dashed = ref.dashes((10.0, 0.23), (40.0, 0.23), phase=0.0)  # dashes 10..38
    solid = ref.stripe((44.0, 0.23), (70.0, 0.23), 0.15)  # solid run before the stop line
    pts, cls = _scene((ref.cells_in(shapely.union(dashed, solid), rng=rng, jitter=0.04), DIV))
    vm = vz.vectorize(pts, cls)
    assert len(vm) == 2
    by_style = {e.attributes["style"]: e for e in vm}
    assert set(by_style) == {"dashed", "solid"}
    assert _ends_close(by_style["dashed"].xy, ends[0][0], ends[-1][1], TOL_END)[0]
    assert _ends_close(
        by_style["solid"].xy, np.array([44.0, 0.23]), np.array([70.0, 0.23]), TOL_END
    )[0]


def _rasterize_layout(layout, rng):
    """One point per 0.1 m cell centre (jittered) inside each labelled paint decal."""
    from irujax.sim import layout as L

    P, C = [], []
    for d in layout.decals:
        if d.kind != L.DECAL_PAINT or d.label == 0 or d.shape != L.SHAPE_POLY:
            continue
        p = ref.cells_in(shapely.Polygon(d.verts))
        if d.pattern is not None:
            dx, dy, off, period, on = d.pattern
            p = p[np.mod(p @ np.array([dx, dy]) - off, period) < on]
        P.append(p + rng.uniform(-0.04, 0.04, p.shape))
        C.append(np.full(len(p), int(d.label), dtype=np.int64))
    return np.concatenate(P), np.concatenate(C)


@pytest.mark.parametrize("seed", [1, 3])
def test_synthetic_intersection_with_perfect_labels(seed):
    # Defaults on the simulator's intersections, untuned: labelled paint cells in, metrics out.
    L = pytest.importorskip("irujax.sim.layout")
    metrics = pytest.importorskip("irujax.metrics.evaluation")
    rng = np.random.default_rng(seed)
    layout = L.build_layout(rng, L.LayoutParams())
    gt = L.layout_vector_map(layout, lambda x, y: np.zeros_like(x))
    pts, cls = _rasterize_layout(layout, rng)
    pred = vz.vectorize(pts, cls)
    r = metrics.evaluate([pred], [gt])
    assert r["mean"]["mIoU"] > 0.85 and r["mean"]["mAP"] > 0.9, r["mean"]


def _on_rings(p, spacing):
    """The points a static roadside LiDAR sees: those near rings of radius r0 + k * spacing."""
    d = np.linalg.norm(p, axis=1)
    return p[np.abs((d - 5.0) / spacing - np.round((d - 5.0) / spacing)) * spacing < 0.05]


@pytest.mark.parametrize("spacing", [0.55, 0.85])
def test_markings_seen_only_on_lidar_rings(spacing, rng):
    # A solid divider and a dashed one running away from the sensor, a stop line across them
    # and a zebra, all hit only where the LiDAR's rings cross them (0.55-0.85 m apart).
    solid = ref.stripe((20.0, 2.0), (55.0, 2.0), 0.15)
    ends, dashed = ref.dashes((20.0, -1.5), (55.0, -1.5), phase=0.0)
    stop = ref.stripe((17.0, -6.0), (17.0, 6.0), 0.4)
    bars, envelope = ref.zebra(40.0, 46.0, 10.0, 12)
    parts = [(solid, DIV), (dashed, DIV), (stop, STOP), (bars, CROSS)]
    pts, cls = _scene(
        *[(_on_rings(ref.cells_in(g, rng=rng, jitter=0.02), spacing), c) for g, c in parts]
    )
    assert len(np.unique(vz.euclidean_clusters(pts[cls == DIV], eps=0.5))) > 10  # fragments
    vm = vz.vectorize(pts, cls)
    counts = vm.counts()
    assert counts["stop_line"] == 1 and counts["ped_crossing"] == 1
    # The solid divider is one polyline; a dash hit by a single ring may be lost, so the
    # dashed one may come in two runs, each on the truth line, together covering most of it.
    solid_line = shapely.LineString([(20.0, 2.0), (55.0, 2.0)])
    dashed_line = shapely.LineString([ends[0][0], ends[-1][1]])
    near_solid = [e for e in vm.of_class("lane_divider") if np.all(np.abs(e.xy[:, 1] - 2.0) < 0.5)]
    near_dashed = [e for e in vm.of_class("lane_divider") if np.all(np.abs(e.xy[:, 1] + 1.5) < 0.5)]
    assert len(near_solid) == 1 and len(near_solid) + len(near_dashed) == counts["lane_divider"]
    assert ref.hausdorff(near_solid[0].xy, solid_line) < spacing
    assert 1 <= len(near_dashed) <= 2
    assert max(float(np.max(np.abs(e.xy[:, 1] + 1.5))) for e in near_dashed) < 0.1
    covered = sum(lines_length(e.xy) for e in near_dashed)
    assert covered > 0.55 * dashed_line.length
    assert any(e.attributes["style"] == "dashed" for e in near_dashed)
    stop_el = vm.of_class("stop_line")[0]
    # Its ends are where the outermost rings cross it: within a ring spacing of the paint's.
    assert ref.hausdorff(stop_el.xy, shapely.LineString([(17.0, -6.0), (17.0, 6.0)])) < spacing
    assert stop_el.xy.shape == (2, 2)
    assert ref.polygon_iou(vm.of_class("ped_crossing")[0].xy, envelope) > 0.75
