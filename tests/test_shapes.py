"""irujax.vectorize.shapes: alpha shapes vs the alphashape package, bar grouping, crossing outlines."""

import numpy as np
import pytest
import shapely
from scipy.spatial import Delaunay

from irujax.vectorize import shapes
from tests.reference import vector as ref


def _circumradius_by_solve(tri):
    # Circumcentre from the perpendicular-bisector equations, an independent route.
    a, b, c = tri
    A = 2.0 * np.array([b - a, c - a])
    rhs = np.array([b @ b - a @ a, c @ c - a @ a])
    o = np.linalg.solve(A, rhs)
    return float(np.linalg.norm(o - a))


def test_circumradii_vs_solve(rng):
    tris = rng.uniform(-3, 3, (200, 3, 2))
    got = shapes.circumradii(tris)
    want = np.array([_circumradius_by_solve(t) for t in tris])
    np.testing.assert_allclose(got, want, rtol=1e-9)
    assert shapes.circumradii([[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]])[0] == np.inf


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")  # inside alphashape (np.bmat)
@pytest.mark.parametrize("n", [10, 60, 400])
@pytest.mark.parametrize("alpha_radius", [0.4, 1.0, 3.0])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_alpha_shape_matches_alphashape_package(n, alpha_radius, seed):
    rng = np.random.default_rng(seed)
    # Clumpy points so that every radius leaves gaps, holes and separate parts.
    centers = rng.uniform(-4, 4, (4, 2))
    p = centers[rng.integers(0, 4, n)] + rng.normal(0, 0.8, (n, 2))
    ours = shapes.alpha_shape(p, alpha_radius)
    theirs = ref.alpha_shape(p, alpha_radius)
    if theirs.is_empty or theirs.geom_type not in ("Polygon", "MultiPolygon"):
        assert ours.is_empty
        return
    # alphashape fills every region the boundary encloses; compare on that footing.
    a = ref.filled(ours)
    assert a.area == pytest.approx(theirs.area, rel=1e-9, abs=1e-12)
    assert shapely.symmetric_difference(a, theirs).area < 1e-9 * max(1.0, theirs.area)
    # Ours is exactly the union of the Delaunay triangles with circumradius < alpha_radius.
    tri = Delaunay(p)
    corners = p[tri.simplices]
    keep = np.array([_circumradius_by_solve(t) < alpha_radius for t in corners])
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert ours.is_valid and ours.area == pytest.approx(area[keep].sum(), rel=1e-9)


def test_alpha_shape_degenerate_inputs():
    assert shapes.alpha_shape(np.zeros((0, 2)), 1.0).is_empty
    assert shapes.alpha_shape([[0.0, 0.0], [1.0, 0.0]], 1.0).is_empty
    assert shapes.alpha_shape([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]], 1.0).is_empty
    dup = [[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    assert shapes.alpha_shape(dup, 5.0).area == pytest.approx(0.5)
    with pytest.raises(ValueError):
        shapes.alpha_shape(dup, 0.0)


def _bar_labels(bars_geom):
    pts, labels = [], []
    for k, bar in enumerate(shapely.get_parts(bars_geom)):
        q = ref.cells_in(bar)
        pts.append(q)
        labels.append(np.full(len(q), k))
    return np.concatenate(pts), np.concatenate(labels)


def test_group_clusters_bars_of_one_crossing_and_two_legs():
    bars_a, _ = ref.zebra(0.0, 6.0, 0.0, 12)  # bars along x, stacked along y
    bars_b = ref.rigid(ref.zebra(0.0, 6.0, 0.0, 12)[0], np.pi / 2, 17.0, 13.2)  # perpendicular leg
    pa, la = _bar_labels(bars_a)
    pb, lb = _bar_labels(bars_b)
    # The legs' nearest bars are 1.2 m apart: proximity alone would merge them.
    assert bars_a.distance(bars_b) < 1.5
    p = np.concatenate([pa, pb])
    lab = np.concatenate([la, lb + la.max() + 1])
    groups = shapes.group_clusters(p, lab)  # defaults: 2.0 m, 20 degrees
    truth = np.r_[np.zeros(len(pa)), np.ones(len(pb))]
    assert ref.same_partition(groups, truth)


def test_group_clusters_respects_distance_and_noise_label():
    p = np.array([[0.0, 0.0], [0.1, 0.0], [3.0, 0.0], [3.1, 0.0], [9.0, 9.0]])
    lab = np.array([0, 0, 1, 1, -1])
    g = shapes.group_clusters(p, lab, max_distance=1.5)
    assert g.tolist() == [0, 0, 1, 1, -1]
    g = shapes.group_clusters(p, lab, max_distance=3.0)
    assert g.tolist() == [0, 0, 0, 0, -1]


@pytest.mark.parametrize("angle", [0.0, 0.6])
def test_crossing_outline_of_zebra_bars(angle, rng):
    bars, envelope = ref.zebra(0.0, 5.0, 0.0, 14)
    bars, envelope = ref.rigid(bars, angle, 30.0, -4.0), ref.rigid(envelope, angle, 30.0, -4.0)
    p = ref.cells_in(bars, rng=rng, jitter=0.04)
    rings = shapes.crossing_outlines(p, alpha_radius=1.0, closing_radius=0.75, dilation=0.05)
    assert len(rings) == 1
    ring = rings[0]
    assert ring.shape[1] == 2 and len(ring) >= 4
    assert not np.array_equal(ring[0], ring[-1])  # not closed
    assert shapely.Polygon(ring).exterior.is_ccw
    assert ref.polygon_iou(ring, envelope) >= 0.95


def test_crossing_outline_joins_parts_and_drops_holes():
    # Two halves of a crossing with a 1.2 m hole between them (a hidden bar).
    bars, envelope = ref.zebra(0.0, 5.0, 0.0, 9)
    parts = [b for k, b in enumerate(shapely.get_parts(bars)) if k != 4]
    p = ref.cells_in(shapely.union_all(parts))
    assert len(shapely.get_parts(shapes.alpha_shape(p, 0.5))) >= 2
    rings = shapes.crossing_outlines(p, alpha_radius=0.5, closing_radius=1.0, dilation=0.05)
    assert len(rings) == 1
    poly = shapely.Polygon(rings[0])
    assert len(poly.interiors) == 0
    assert ref.polygon_iou(poly, envelope) >= 0.9
    assert shapes.crossing_outlines([[0.0, 0.0], [1.0, 1.0]]) == []
    # Parts farther apart than the closing bridges stay separate crossings, largest first.
    a = ref.cells_in(ref.zebra(0.0, 5.0, 0.0, 9)[0])
    b = ref.cells_in(ref.zebra(0.0, 5.0, 20.0, 5)[0])
    two = shapes.crossing_outlines(np.concatenate([a, b]), min_area=2.0)
    assert len(two) == 2 and shapely.Polygon(two[0]).area > shapely.Polygon(two[1]).area
