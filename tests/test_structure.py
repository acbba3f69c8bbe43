"""irujax.vectorize.structure: zebra periodicity, crossing merging, road directions, kerbs, extension to
the stop line; and their effect through irujax.vectorize."""

import math

import numpy as np
import pytest
import shapely

from irujax import vectorize
from irujax.vectorize import lines, structure
from irujax.types import GridSpec, MapClass

P = structure.StructureParams()


def rot(theta):
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def zebra(n_bars=8, period=1.0, bar=0.45, length=4.0, step=0.1, origin=(0.0, 0.0)):
    """Cell centres of a zebra whose bars run along y, repeating along x."""
    t = np.arange(0.0, n_bars * period, step) + step / 2
    t = t[np.mod(t, period) < bar]
    y = np.arange(0.0, length, step) + step / 2
    X, Y = np.meshgrid(t, y, indexing="ij")
    return np.c_[X.ravel(), Y.ravel()] + np.asarray(origin)


@pytest.mark.parametrize("theta", [0.0, 0.4, 1.3, 2.9])
@pytest.mark.parametrize("period", [0.8, 1.0, 1.4])
def test_zebra_is_periodic_along_its_bar_normal_in_any_orientation(theta, period):
    pts = zebra(period=period) @ rot(theta).T
    strength, normal = structure.zebra_strength(pts, P)
    assert strength > 0.3  # uniform blobs stay below 0.06 (next test)
    want = rot(theta) @ np.array([1.0, 0.0])
    # of 36 directions 5 degrees apart, the nearest to the bars' normal
    assert abs(float(normal @ want)) > math.cos(math.radians(2.6))
    ok, _, _ = structure.crossing_is_zebra(pts, P, None)
    assert ok


def test_blobs_are_not_zebras_and_ring_sampling_is_divided_out():
    rng = np.random.default_rng(0)
    blob = rng.uniform(0, 8, (3000, 2))
    assert structure.zebra_strength(blob, P)[0] < 0.05
    assert not structure.crossing_is_zebra(blob, P, None)[0]
    # a sidewalk seen on a LiDAR's rings: every observed cell labelled, the rings 1.2 m apart
    grid = GridSpec(x_min=30.0, y_min=-5.0, cell=0.1, nx=100, ny=100)
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    r = np.hypot(X, Y)
    observed = np.mod(r, 1.2) < 0.25
    obs = structure.Observation(grid, observed, np.zeros(grid.shape))
    ring_blob = np.c_[X[observed], Y[observed]]
    assert structure.zebra_strength(ring_blob, P)[0] > 0.3  # its density alone looks periodic
    assert not structure.crossing_is_zebra(ring_blob, P, obs)[0]  # its labelled fraction is not
    # a zebra on the same rings still passes: the fraction of observed cells alternates
    bars = np.mod(Y, 1.0) < 0.45
    z = np.c_[X[observed & bars], Y[observed & bars]]
    assert structure.crossing_is_zebra(z, P, obs)[0]


def test_small_regions_are_not_tested():
    rng = np.random.default_rng(1)
    small = rng.uniform(0, 2.0, (300, 2))  # narrower than zebra_min_extent
    assert structure.crossing_is_zebra(small, P, None)[0]


def _part(points, normal):
    hull = shapely.convex_hull(shapely.multipoints(points))
    return {"points": points, "normal": np.asarray(normal, float), "polygon": hull}


def test_parts_of_one_zebra_merge_and_other_crossings_do_not():
    a = zebra(n_bars=6)
    b = zebra(n_bars=6, origin=(12.0, 0.0))  # the same band, 6 m gap (a queued vehicle)
    c = zebra(n_bars=6, origin=(12.0, 6.0))  # parallel, but beside the band
    d = zebra(n_bars=6) @ rot(math.pi / 2).T + [3.0, 12.0]  # another leg's crossing
    e = zebra(n_bars=6, origin=(30.0, 0.0))  # the same line, too far
    parts = [_part(a, [1, 0]), _part(b, [1, 0]), _part(c, [1, 0]), _part(d, [0, 1]),
             _part(e, [1, 0])]
    assert structure.merge_crossing_parts(parts, P) == [[0, 1], [2], [3], [4]]
    # equivariant: the same scene rotated and shifted merges the same way
    R = rot(0.7)
    moved = [_part(p["points"] @ R.T + [5.0, -3.0], R @ p["normal"]) for p in parts]
    assert structure.merge_crossing_parts(moved, P) == [[0, 1], [2], [3], [4]]


def test_skewed_zebra_parts_merge_along_their_band():
    # bars along the road (y), the band skewed by 30 degrees: bars repeat along (cos, sin)
    shear = np.array([[1.0, 0.0], [math.tan(math.radians(30)), 1.0]])
    a = zebra(n_bars=7, length=3.0) @ shear.T
    b = (zebra(n_bars=7, length=3.0) + [13.0, 0.0]) @ shear.T
    parts = [_part(a, [1, 0]), _part(b, [1, 0])]
    assert structure.merge_crossing_parts(parts, P) == [[0, 1]]


def test_road_directions_and_dividers_running_across_them():
    elements = [
        {"cls": MapClass.PED_CROSSING, "points": np.zeros((3, 2)), "bar_normal": np.array([1.0, 0.0])},
        {"cls": MapClass.STOP_LINE, "points": np.array([[0.0, 0.0], [0.0, 7.0]])},
        {"cls": MapClass.LANE_DIVIDER, "points": np.array([[0.0, 0.0], [3.0, 30.0]])},
        {"cls": MapClass.LANE_DIVIDER, "points": np.array([[0.0, 0.0], [2.0, 2.0]])},  # short
    ]
    dirs = structure.road_directions(elements, P)
    # bars along y (90 deg), the stop line's normal along x (0 deg), the long divider (84 deg)
    assert sorted(round(math.degrees(d)) for d in dirs) == [0, 84, 90]
    assert structure.runs_along(np.array([[0.0, 0.0], [10.0, 1.0]]), dirs, P)  # 6 deg off x
    assert not structure.runs_along(np.array([[0.0, 0.0], [5.0, 5.0]]), dirs, P)  # a corner arc
    assert structure.runs_along(np.array([[0.0, 0.0], [5.0, 5.0]]), [], P)  # nothing known


def test_kerb_step_is_the_ground_step_across_the_line():
    grid = GridSpec(x_min=0.0, y_min=-5.0, cell=0.1, nx=100, ny=100)
    xs, ys = grid.cell_centers()
    Y = np.broadcast_to(ys[None, :], grid.shape)
    height = np.where(Y > 0.0, 0.08, 0.0)  # a kerb along y = 0
    obs = structure.Observation(grid, np.ones(grid.shape, bool), height)
    on_kerb = np.array([[1.0, 0.0], [9.0, 0.0]])
    beside = np.array([[1.0, -1.0], [9.0, -1.0]])  # an edge line a metre from the kerb
    assert structure.kerb_step(on_kerb, obs, P) == pytest.approx(0.08)
    assert structure.kerb_step(beside, obs, P) == pytest.approx(0.0)
    unseen = structure.Observation(grid, np.zeros(grid.shape, bool), height)
    assert structure.kerb_step(on_kerb, unseen, P) is None


def test_divider_extended_to_the_stop_line_it_heads_for():
    stop = np.array([[20.0, -5.0], [20.0, 5.0]])
    div = np.array([[5.0, 1.0], [16.0, 1.0]])
    out, ext = structure.extend_to_stop_lines(div, [stop], P)
    assert ext == pytest.approx(4.0)
    np.testing.assert_allclose(out[-1], [20.0, 1.0])
    np.testing.assert_allclose(out[:-1], div)
    far = np.array([[5.0, 1.0], [12.0, 1.0]])  # 8 m short: farther than stop_extend_distance
    assert structure.extend_to_stop_lines(far, [stop], P)[1] == 0.0
    aside = np.array([[5.0, 7.0], [16.0, 7.0]])  # heads past the stop line's end
    assert structure.extend_to_stop_lines(aside, [stop], P)[1] == 0.0
    across = np.array([[18.0, -3.0], [18.0, 3.0]])  # parallel to the stop line
    assert structure.extend_to_stop_lines(across, [stop], P)[1] == 0.0


def test_long_gaps_join_only_strictly_collinear_pieces():
    a = np.array([[0.0, 0.0], [3.0, 0.0]])
    b = np.array([[18.0, 0.1], [21.0, 0.1]])  # 15 m gap, 0.1 m off: in line
    c = np.array([[18.0, 0.8], [21.0, 0.8]])  # 15 m gap, 0.8 m off: a neighbour's dash
    limits = lines.JoinLimits(long_gap=20.0)
    assert lines.join_collinear([a, b], limits) == [[(0, False), (1, False)]]
    assert len(lines.join_collinear([a, c], limits)) == 2
    assert len(lines.join_collinear([a, b], lines.JoinLimits())) == 2  # off by default


def test_vectorize_rejects_a_sidewalk_blob_and_merges_a_cut_zebra():
    rng = np.random.default_rng(2)
    left = zebra(n_bars=6, length=4.0, origin=(20.0, 0.0))
    right = zebra(n_bars=6, length=4.0, origin=(32.0, 0.0))
    blob = rng.uniform(0, 6, (2500, 2)) + [20.0, 15.0]
    pts = np.concatenate([left, right, blob])
    cls = np.full(len(pts), int(MapClass.PED_CROSSING))
    plain = vectorize.vectorize(pts, cls)
    checked = vectorize.vectorize(pts, cls, structure=P)
    assert len(plain.of_class("ped_crossing")) == 3
    (crossing,) = checked.of_class("ped_crossing")
    assert crossing.attributes["parts"] == 2
    assert shapely.Polygon(crossing.points).contains(shapely.Point(29.0, 2.0))  # the gap
    assert checked.meta["dropped"]["ped_crossing"]["no_zebra_period"] == 1
