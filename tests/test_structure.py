"""irujax.vectorize.structure: zebra periodicity, crossing merging, road directions, kerbs, extension to
the stop line; and their effect through irujax.vectorize."""

import dataclasses
import math

import numpy as np
import pytest
import shapely

from irujax import mapping, vectorize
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


# --------------------------------------------------------------------------------------------
# Stop lines found in the paint beside a crossing
# --------------------------------------------------------------------------------------------

GRID = GridSpec()  # 0.1 m cells, x 10-70, y -30-30


def _cells(grid, *geoms):
    """Cells whose centres lie in any of ``geoms`` (shapely geometries, sensor frame)."""
    xs, ys = grid.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    m = np.zeros(grid.shape, bool)
    for g in geoms:
        m |= shapely.contains_xy(g, X, Y)
    return m


def _approach(theta=0.0, centre=(35.0, 0.0), stop=True, dashed_far=True, stop_labelled=False,
              bar=0.45, patch=False):  # fmt: skip
    """One approach rotated by ``theta`` about ``centre``: a zebra (bars along the road, x)
    from 2 m to 6 m past the centre across y -6-6, a 0.3 m stop line 1.4 m before it across
    the incoming half of the road (y -5-0) with two dividers ending at it, a dashed line
    (1 m dashes, 1.5 m gaps) across the road 2 m past the zebra, and the same stop line's paint continued beyond the
    zebra's extent (y 8-14). Returns the observation, the crossing's outline and bars' normal
    and the stop line's true end points."""
    R = rot(theta)
    c = np.asarray(centre)

    def place(x0, x1, y0, y1):
        return shapely.Polygon((np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) @ R.T) + c)

    bars = [place(2.0, 6.0, y, y + bar) for y in np.arange(-6.0, 6.0, 1.0)]
    paint = list(bars)
    if stop:
        paint.append(place(0.45, 0.75, -5.0, 0.0))
    paint += [place(-20.0, 0.45, y - 0.075, y + 0.075) for y in (-2.5, 0.0)]  # dividers
    if dashed_far:
        paint += [place(7.85, 8.15, y, y + 1.0) for y in np.arange(-6.0, 6.0, 2.5)]
    paint.append(place(0.45, 0.75, 8.0, 14.0))  # beyond the crossing's extent
    if patch:  # a bright patch (a flush sidewalk slab) 1-3 m past the zebra, 6 m across
        paint.append(place(7.0, 9.0, -3.0, 3.0))
    paint_mask = _cells(GRID, *paint)
    labelled = _cells(GRID, *bars)
    if stop and stop_labelled:
        labelled |= _cells(GRID, place(0.45, 0.75, -5.0, 0.0))
    obs = structure.Observation(GRID, np.ones(GRID.shape, bool), np.zeros(GRID.shape),
                                paint=paint_mask, labelled=labelled)
    outline = np.array([[2.0, -6.0], [6.0, -6.0], [6.0, 6.0], [2.0, 6.0]]) @ R.T + c
    truth = np.array([[0.6, -5.0], [0.6, 0.0]]) @ R.T + c
    return obs, outline, R @ np.array([0.0, 1.0]), truth


def _crossing(outline, normal, confidence=0.9):
    return {"cls": MapClass.PED_CROSSING, "points": outline, "confidence": confidence,
            "attributes": {}, "bar_normal": normal}


def _same_segment(a, b, tol):
    a, b = np.asarray(a), np.asarray(b)
    d = min(np.abs(a - b).max(), np.abs(a[::-1] - b).max())
    return d <= tol


@pytest.mark.parametrize("theta", [0.0, 0.5, 1.9])
def test_the_stop_line_beside_a_crossing_is_found_in_the_paint_in_any_orientation(theta):
    obs, outline, normal, truth = _approach(theta)
    (found,) = structure.stop_lines_from_paint([_crossing(outline, normal)], obs, P)
    assert found["cls"] == MapClass.STOP_LINE and found["attributes"]["from_paint"]
    # cell centres: the ends are within a cell or two of the painted bar's ends
    assert _same_segment(found["points"], truth, 0.25), (found["points"], truth)
    assert np.linalg.norm(found["points"][0]) <= np.linalg.norm(found["points"][1])
    assert found["attributes"]["fill"] >= 0.95
    assert found["confidence"] == pytest.approx(P.stop_confidence * found["attributes"]["fill"])
    assert 1.0 < found["attributes"]["offset_from_crossing"] < 1.8  # 1.25-1.55 m before it
    # the dashed line on the far side (fill about one half) and the paint beyond the
    # crossing's extent are not stop lines; the dividers run the other way


def test_no_stop_line_without_solid_paint_or_where_one_is_known():
    obs, outline, normal, truth = _approach(stop=False)
    assert structure.stop_lines_from_paint([_crossing(outline, normal)], obs, P) == []
    obs, outline, normal, truth = _approach()
    xing = _crossing(outline, normal)
    # the network labelled it and the map made a stop line of those labels: its cells (and
    # 3 around) are not searched, and no second line is added
    labelled, _, _, _ = _approach(stop_labelled=True)
    made = {"cls": MapClass.STOP_LINE, "points": truth, "confidence": 0.6, "attributes": {}}
    assert structure.stop_lines_from_paint([xing, made], labelled, P) == []
    # a stop line element already there (from other cells): not added twice
    known = {"cls": MapClass.STOP_LINE, "points": truth + [0.5, 0.0], "confidence": 0.6,
             "attributes": {}}
    assert structure.stop_lines_from_paint([xing, known], obs, P) == []
    # a crossing below the map's confidence, no paint raster, or the rule off: nothing
    assert structure.stop_lines_from_paint([_crossing(outline, normal, 0.1)], obs, P, 0.2) == []
    bare = structure.Observation(GRID, obs.observed, obs.height)
    assert structure.stop_lines_from_paint([xing], bare, P) == []
    off = dataclasses.replace(P, stop_from_paint=False)
    assert structure.stop_lines_from_paint([xing], obs, off) == []
    # the dashed line's dashes are too short alone and, joined across its gaps, too empty:
    # with any fill allowed it is a stop line, of the fill its dashes give (1 of 2.5 m)
    obs_d, outline_d, normal_d, _ = _approach(stop=False)
    joined = dataclasses.replace(P, stop_max_gap=2.0)
    assert structure.stop_lines_from_paint([_crossing(outline_d, normal_d)], obs_d, joined) == []
    anyfill = dataclasses.replace(joined, stop_min_fill=0.0)
    (dashed,) = structure.stop_lines_from_paint([_crossing(outline_d, normal_d)], obs_d, anyfill)
    assert 0.35 < dashed["attributes"]["fill"] < 0.55
    assert np.allclose(dashed["points"][:, 0], 35.0 + 8.0, atol=0.15)


def test_the_fill_counts_only_what_the_lidar_observed():
    """A solid stop line seen on a LiDAR's rings (0.4 m of every 0.8 m along it observed)
    is solid: the stretches that were not observed do not count against it."""
    obs, outline, normal, truth = _approach(dashed_far=False)
    ys = GRID.cell_centers()[1]
    seen = np.broadcast_to((np.mod(ys, 0.8) < 0.4)[None, :], GRID.shape)
    sparse = structure.Observation(GRID, seen, obs.height, paint=obs.paint & seen,
                                   labelled=obs.labelled)
    (found,) = structure.stop_lines_from_paint([_crossing(outline, normal)], sparse, P)
    assert found["attributes"]["fill"] >= 0.95
    assert _same_segment(found["points"], truth, 0.45)


def test_observation_rasters_must_match():
    obs, _, _, _ = _approach()
    with pytest.raises(ValueError, match="paint"):
        structure.Observation(GRID, obs.observed, obs.height, paint=obs.paint[:-1],
                              labelled=obs.labelled[:-1])
    with pytest.raises(ValueError, match="together"):
        structure.Observation(GRID, obs.observed, obs.height, paint=obs.paint)
    with pytest.raises(ValueError, match="stop_min_offset"):
        structure.StructureParams(stop_min_offset=5.0)
    with pytest.raises(ValueError, match="label_reach"):
        structure.StructureParams(label_reach=0.0)


def test_vectorize_adds_the_stop_line_and_extends_the_dividers_to_it():
    """Through vectorize: the crossing's labelled bars give the crossing; the paint raster
    gives the stop line the network missed, and the labelled dividers that stop 1.5 m short of
    it are extended to it."""
    obs, outline, normal, truth = _approach(dashed_far=False)
    xs, ys = GRID.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    bars = obs.labelled
    dividers = np.zeros(GRID.shape, bool)
    for y in (-2.5, 0.0):
        dividers |= (np.abs(Y - y) < 0.08) & (X > 20.0) & (X < 34.0)
    pts = np.concatenate([np.c_[X[bars], Y[bars]], np.c_[X[dividers], Y[dividers]]])
    cls = np.r_[np.full(int(bars.sum()), int(MapClass.PED_CROSSING)),
                np.full(int(dividers.sum()), int(MapClass.LANE_DIVIDER))]
    obs = dataclasses.replace(obs, labelled=bars | dividers)
    vm = vectorize.vectorize(pts, cls, structure=P, observation=obs)
    (stop,) = vm.of_class("stop_line")
    assert stop.attributes["from_paint"] and _same_segment(stop.points, truth, 0.25)
    assert mapping.elements_from_paint(vm) == {"lane_divider": 0, "stop_line": 1}  # dividers labelled
    divs = vm.of_class("lane_divider")
    assert len(divs) == 2
    for d in divs:
        assert d.attributes.get("extended_to_stop_line", 0) > 1.0
        assert abs(np.max(d.points[:, 0]) - 35.6) < 0.2
    # without the paint raster the map is the network's alone
    plain = vectorize.vectorize(pts, cls, structure=P,
                                observation=structure.Observation(GRID, obs.observed, obs.height))
    assert plain.of_class("stop_line") == ()
    assert mapping.elements_from_paint(plain) == {"lane_divider": 0, "stop_line": 0}


@pytest.mark.parametrize("theta", [0.0, 0.5])
def test_the_dividers_behind_a_stop_line_are_found_in_the_paint(theta):
    """The approach's two dividers end at its stop line and were not labelled: found behind
    it, away from the crossing, from the stop line back to the search length."""
    obs, outline, normal, truth = _approach(theta, dashed_far=False)
    R, c = rot(theta), np.array([35.0, 0.0])
    xing = _crossing(outline, normal)
    (stop,) = structure.stop_lines_from_paint([xing], obs, P)
    found = structure.dividers_from_paint([xing, stop], obs, P)
    assert len(found) == 2
    local = sorted(((d["points"] - c) @ R for d in found), key=lambda v: v[:, 1].mean())
    for v, y in zip(local, (-2.5, 0.0)):
        assert np.allclose(v[:, 1], y, atol=0.12), v
        near, far = sorted(v[:, 0], reverse=True)
        assert 0.2 < near < 0.8  # starts at the stop line (0.45-0.75 across)
        assert far == pytest.approx(0.6 - P.divider_search_length, abs=0.3)
    for d in found:
        assert d["cls"] == MapClass.LANE_DIVIDER and d["attributes"]["from_paint"]
        assert np.linalg.norm(d["points"][0]) <= np.linalg.norm(d["points"][1])


def test_dividers_need_a_stop_line_with_a_crossing_and_paint_that_starts_at_it():
    obs, outline, normal, truth = _approach(dashed_far=False)
    xing = _crossing(outline, normal)
    stop = {"cls": MapClass.STOP_LINE, "points": truth, "confidence": 0.6, "attributes": {}}
    assert len(structure.dividers_from_paint([xing, stop], obs, P)) == 2
    # no crossing beside the stop line: which side its lanes come from is not known
    assert structure.dividers_from_paint([stop], obs, P) == []
    # a divider the map has already is not added again
    known = {"cls": MapClass.LANE_DIVIDER, "points": np.array([[20.0, -2.5], [35.0, -2.5]]),
             "confidence": 0.8, "attributes": {}}
    (other,) = structure.dividers_from_paint([xing, stop, known], obs, P)
    assert np.allclose(other["points"][:, 1], 0.0, atol=0.12)
    assert structure.dividers_from_paint(
        [xing, stop], obs, dataclasses.replace(P, divider_from_paint=False)) == []
    # paint that starts 3 m behind the stop line (an arrow, a dash) is not a divider
    xs, ys = GRID.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    gap = (X > 32.6) & (X < 35.45) & (np.abs(Y + 2.5) < 0.1)
    cut = dataclasses.replace(obs, paint=obs.paint & ~gap)
    (left,) = structure.dividers_from_paint([xing, stop], cut, P)
    assert np.allclose(left["points"][:, 1], 0.0, atol=0.12)


def test_a_line_needs_asphalt_beside_it():
    """Any band through a bright patch is dense and solid; its flanks are paint too, so it is
    no stop line (and no divider behind one)."""
    obs, outline, normal, truth = _approach(stop=False, dashed_far=False, patch=True)
    xing = _crossing(outline, normal)
    assert structure.stop_lines_from_paint([xing], obs, P) == []
    loose = dataclasses.replace(P, stop_max_flank=1.0)
    (inside,) = structure.stop_lines_from_paint([xing], obs, loose)
    assert 42.0 < inside["points"][:, 0].mean() < 44.0
    assert structure.flank_paint(inside["points"], obs, P) > 0.5  # (it runs aslant in it)
    obs, outline, normal, truth = _approach(dashed_far=False)
    assert structure.flank_paint(truth, obs, P) < 0.05  # the real stop line: asphalt beside
    bare = structure.Observation(GRID, np.zeros(GRID.shape, bool), obs.height,
                                 paint=obs.paint, labelled=obs.labelled)
    assert structure.flank_paint(truth, bare, P) == 0.0  # nothing observed beside it


def test_a_stretch_the_network_labelled_is_no_gap_in_the_stop_line():
    """The network labelled 1.5 m in the middle of the stop line (as anything): the line is
    still found end to end, solid, from the unlabelled paint either side of it."""
    obs, outline, normal, truth = _approach(dashed_far=False)
    xs, ys = GRID.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    middle = obs.paint & (X > 35.3) & (X < 35.9) & (Y > -3.25) & (Y < -1.75)
    part = dataclasses.replace(obs, labelled=obs.labelled | middle)
    (found,) = structure.stop_lines_from_paint([_crossing(outline, normal)], part, P)
    assert _same_segment(found["points"], truth, 0.25)
    assert found["attributes"]["fill"] >= 0.95
    # with only the labelled stretch's paint there, nothing is unlabelled: no stop line
    only = dataclasses.replace(part, paint=(obs.paint & ~_cells(GRID, shapely.box(35.3, -5.1, 35.9, 0.1)))
                               | middle)
    assert structure.stop_lines_from_paint([_crossing(outline, normal)], only, P) == []


def test_the_summary_counts_what_a_merged_map_holds():
    """Vector-level fusion merges a camera map (no paint searched) with the LiDAR branch's:
    the count of elements found in the paint comes from the merged map's elements (its meta
    holds only the merge's own)."""
    from irujax import fusion

    obs, outline, normal, truth = _approach(dashed_far=False)
    xs, ys = GRID.cell_centers()
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    bars = obs.labelled
    pts = np.c_[X[bars], Y[bars]]
    cls = np.full(len(pts), int(MapClass.PED_CROSSING))
    lidar = vectorize.vectorize(pts, cls, structure=P, observation=obs, source="lidar")
    camera = vectorize.vectorize(pts, cls, structure=P, source="camera",
                                 observation=structure.Observation(GRID, obs.observed, obs.height))
    merged = fusion.merge_maps(camera, lidar)
    assert mapping.elements_from_paint(lidar)["stop_line"] == 1
    assert mapping.elements_from_paint(camera)["stop_line"] == 0
    assert mapping.elements_from_paint(merged)["stop_line"] == 1


def test_labels_no_element_was_made_of_do_not_hide_the_paint():
    """The network labelled the whole stop line (as any class) but the map made no element
    of those cells (too few, or a class whose element was dropped): they explain nothing,
    so the line is found in their paint. Labels below the map's confidence threshold count
    the same; the crossing's own bars stay out of every search."""
    obs, outline, normal, truth = _approach(stop_labelled=True, dashed_far=False)
    xing = _crossing(outline, normal)
    (found,) = structure.stop_lines_from_paint([xing], obs, P)
    assert _same_segment(found["points"], truth, 0.25)
    weak = {"cls": MapClass.STOP_LINE, "points": truth + [0.0, 3.0], "confidence": 0.1,
            "attributes": {}}  # a weak element over part of it, below the threshold
    (found2,) = structure.stop_lines_from_paint([xing, weak], obs, P, 0.2)
    assert _same_segment(found2["points"], truth, 0.25)
    explained = structure._explained(obs, [xing], P, 0.0)
    assert explained.sum() == (obs.labelled & _cells(GRID, shapely.Polygon(outline).buffer(
        P.label_reach))).sum() > 0
    assert not (explained & _cells(GRID, shapely.LineString(truth).buffer(0.3))).any()


@pytest.mark.parametrize("theta", [0.0, 1.2])
def test_a_lobe_of_the_crossing_reaching_towards_the_stop_line_does_not_push_the_search_past_it(
        theta):  # fmt: skip
    """The crossing's outline grew a lobe at one end (labels bled beyond its bars towards the
    stop line, to 0.1 m short of its paint, beside its end): the band is measured from the outline's nearest point,
    so the stop line 1.4 m before the rest of the crossing is still found, its offset the
    distance from the outline's main edge."""
    obs, outline, normal, truth = _approach(theta, dashed_far=False)
    R = rot(theta)
    c = np.array([35.0, 0.0])
    lobe = np.array([[2.0, -6.0], [6.0, -6.0], [6.0, 6.0], [2.0, 6.0], [2.0, 5.0], [0.85, 5.0],
                     [0.85, 4.0], [2.0, 4.0]]) @ R.T + c  # fmt: skip
    (found,) = structure.stop_lines_from_paint([_crossing(lobe, normal)], obs, P)
    assert _same_segment(found["points"], truth, 0.25)
    assert 1.0 < found["attributes"]["offset_from_crossing"] < 1.8
