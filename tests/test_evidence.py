"""What a map saw (``irujax.evidence``) and how ``irujax diff`` weighs differences by it.

A small hand-built map is compared with edited copies under hand-made coverage rasters: a
marking gone where the new map saw the place as well as the old one is ``removed`` and
confident; gone where it saw nothing, or far less than the map that found it, is
``unobserved``; a faint new fragment is ``added`` but not confident; a line split in two is
no change. The LiDAR's paint testifies too (rule 6b): a marking whose paint the other map still
sees is no change, one whose paint is gone is, and one found off the paint where the LiDAR
looked is unconfirmed. The per-point score and the raster sums are checked against plain
float64 loops.
"""

import dataclasses

import numpy as np
import pytest

from irujax.metrics.rasterize import Patch
from irujax import changes, evidence
from irujax.errors import DataFormatError
from irujax.types import GridSpec, MapElement, VectorMap

PATCH = Patch(30.0, 0.0, 18.0, 18.0)
GRID = GridSpec(x_min=20.0, y_min=-10.0, cell=0.5, nx=40, ny=40)


def line(cls, x0, y0, x1, y1, eid, n=6):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return MapElement(cls, np.c_[x0 + (x1 - x0) * t, y0 + (y1 - y0) * t], element_id=eid)


def crossing(x0, y0, x1, y1, eid):
    return MapElement("ped_crossing", [[x0, y0], [x1, y0], [x1, y1], [x0, y1]], element_id=eid)


def old_map() -> VectorMap:
    return VectorMap([line("lane_divider", 22, -4, 38, -4, "d1"),
                      line("stop_line", 24, 2, 24, 8, "s1"),
                      crossing(32, 1, 36, 8, "c1")])  # fmt: skip


def coverage(vmap: VectorMap, samples, support=100.0, paint=None) -> evidence.Coverage:
    """A coverage of ``vmap`` on GRID with ``samples`` ground samples per cell (a number or a
    (nx, ny) array), ``support`` per element (a number or a list) and ``paint``: None (no
    paint raster) or the fraction of each cell's samples that are paint (number or array)."""
    s = np.broadcast_to(np.asarray(samples, np.int64), GRID.shape).copy()
    sup = np.broadcast_to(np.asarray(support, float), (len(vmap),)).copy()
    pp = None
    if paint is not None:
        pp = np.floor(s * np.broadcast_to(np.asarray(paint, float), GRID.shape)).astype(np.int64)
    return evidence.Coverage(grid=GRID, lidar_points=s, camera_points=s // 2, frames=10,
                             modality="fusion",
                             element_ids=tuple(e.element_id for e in vmap.elements),
                             element_support=sup, element_samples=sup * 2,
                             paint_points=pp)  # fmt: skip


def painted(vmap: VectorMap, fraction=0.5, also=()) -> np.ndarray:
    """A paint-fraction raster: ``fraction`` in the cells under ``vmap``'s elements (and under
    the elements ``also``), 0 elsewhere."""
    f = np.zeros(GRID.shape)
    for e in (*vmap.elements, *also):
        pts = evidence.footprint_points(e, GRID.cell / 2)
        i = np.floor((pts[:, 0] - GRID.x_min) / GRID.cell).astype(int)
        j = np.floor((pts[:, 1] - GRID.y_min) / GRID.cell).astype(int)
        f[i, j] = fraction
    return f


def cells_of(x0, y0, x1, y1) -> tuple[slice, slice]:
    return (slice(int((x0 - GRID.x_min) / GRID.cell), int((x1 - GRID.x_min) / GRID.cell)),
            slice(int((y0 - GRID.y_min) / GRID.cell), int((y1 - GRID.y_min) / GRID.cell)))


def diff(old, new, oc, nc):
    return changes.diff_maps(old, new, params=changes.DiffParams(patch=PATCH), old_coverage=oc,
                             new_coverage=nc)  # fmt: skip


def only(d: changes.MapDiff) -> changes.Change:
    assert len(d.changes) == 1, d.changes
    return d.changes[0]


def test_absence_counts_only_where_the_other_map_looked():
    old = old_map()
    new = VectorMap(old.elements[:2])  # the crossing is gone
    oc = coverage(old, 20)
    # seen as well as before: a confident removal
    c = only(diff(old, new, oc, coverage(new, 20)))
    assert (c.kind, c.old_id, c.confidence, c.confident) == ("removed", "c1", 1.0, True)
    assert c.seen_new == 1.0 and c.seen_old is None and c.support_old == 100.0
    assert diff(old, new, oc, coverage(new, 20)).changed
    # the new map saw nothing there (a parked bus): unobserved, the manifest unchanged
    blind = np.full(GRID.shape, 20)
    blind[cells_of(31, 0, 37, 9)] = 0
    d = diff(old, new, oc, coverage(new, blind))
    c = only(d)
    assert (c.kind, c.candidate, c.confidence, c.confident) == ("unobserved", "removed", 0.0,
                                                                False)  # fmt: skip
    assert not d.changed and d.counts()["unobserved"] == 1
    # 3 frames against 10: a fifth of the samples that found it (need 0.5 x 100 = 50)
    d = diff(old, new, coverage(old, 100), coverage(new, 20))
    assert only(d).kind == "unobserved" and only(d).confidence == pytest.approx(0.4)
    # ... but 50 frames against 10 testify to the absence: more looking, still nothing
    assert only(diff(old, new, coverage(old, 20), coverage(new, 100))).confident
    # without a coverage file a map counts as having seen everything
    d = diff(old, new, None, None)
    assert only(d).confident and d.evidence == {"old": None, "new": None}


def test_faint_additions_and_split_lines():
    old = old_map()
    faint = line("lane_divider", 26, 6, 28.5, 6, "f1", n=3)
    new = VectorMap([*old.elements, faint])
    c = only(diff(old, new, coverage(old, 20), coverage(new, 20, support=[100, 100, 100, 8])))
    assert (c.kind, c.new_id, c.confident) == ("added", "f1", False)
    assert c.confidence == pytest.approx(8 / 40) and c.support_new == 8.0
    # the divider found as two pieces: the matcher pairs one and leaves the other, but every
    # point of both lies on the old line: covered, no change
    d1 = old.elements[0]
    pieces = [dataclasses.replace(d1, points=d1.points[:3], element_id="a"),
              dataclasses.replace(d1, points=d1.points[3:], element_id="b")]
    split = VectorMap([*pieces, *old.elements[1:]])
    d = diff(old, split, coverage(old, 20), coverage(split, 20))
    assert not d.changed and d.covered and all(c.kind != "removed" for c in d.changes)


def test_a_moved_stop_line_is_weighed_on_both_sides():
    old = old_map()
    s1 = old.elements[1]
    moved = dataclasses.replace(s1, points=s1.points + [1.5, 0.0])
    new = VectorMap([old.elements[0], moved, old.elements[2]])
    c = only(diff(old, new, coverage(old, 20), coverage(new, 20)))
    assert (c.kind, c.confident) == ("moved", True)
    assert c.seen_old == c.seen_new == 1.0
    # the old map never saw where the new line lies: it cannot say the line moved there
    blind = np.full(GRID.shape, 20)
    blind[cells_of(25, 1, 26.5, 9)] = 0
    c = only(diff(old, new, coverage(old, blind), coverage(new, 20)))
    assert (c.kind, c.candidate) == ("unobserved", "moved") and c.seen_new == 1.0
    assert c.seen_old < 0.5


def test_paint_testifies_to_removals_and_additions():
    old = old_map()
    new = VectorMap(old.elements[:2])  # the crossing gone from the new map
    old_paint = painted(old)
    oc = coverage(old, 20, paint=old_paint)
    # the new map's LiDAR still sees the crossing's paint: a network missed it, nothing changed
    c = only(diff(old, new, oc, coverage(new, 20, paint=old_paint)))
    assert (c.candidate, c.paint_changed, c.confident) == ("removed", 0.0, False)
    assert not diff(old, new, oc, coverage(new, 20, paint=old_paint)).changed
    # its paint is gone (asphalt there now): a confident removal
    c = only(diff(old, new, oc, coverage(new, 20, paint=painted(new))))
    assert (c.kind, c.paint_changed, c.confident) == ("removed", 1.0, True)
    # some of its paint left (worn, partly occluded): 2 of 20 returns against 10 of 20 scores
    # 1 - 0.1 / (0.5 * 0.5) = 0.6, below min_confidence
    some = np.where(painted(old) > 0, 0.125, 0.0)
    some[painted(new) > 0] = 0.5
    c = only(diff(old, new, oc, coverage(new, 20, paint=some)))
    assert c.paint_changed == pytest.approx(0.6) and not c.confident
    # no paint raster on one side: the rule says nothing (a file of an older irujax)
    c = only(diff(old, new, oc, coverage(new, 20)))
    assert c.paint_changed is None and c.confident
    # a divider found off the paint where the LiDAR looked: unconfirmed, not confident
    ghost = line("lane_divider", 26, 6, 36, 6, "g1")
    new = VectorMap([*old.elements, ghost])
    c = only(diff(old, new, oc, coverage(new, 20, paint=old_paint)))
    assert (c.kind, c.paint_changed, c.confident) == ("added", changes.UNCONFIRMED, False)
    # ... where the LiDAR barely looked (below min_samples), the paint has no say
    sparse = np.full(GRID.shape, 20)
    sparse[cells_of(25, 5, 37, 7)] = 4
    c = only(diff(old, new, coverage(old, 20, paint=old_paint),
                  coverage(new, sparse, paint=old_paint)))  # fmt: skip
    assert c.paint_changed == 1.0
    # new paint under it where the old map's LiDAR saw asphalt: a confident addition
    c = only(diff(old, new, oc, coverage(new, 20, paint=painted(new))))
    assert (c.kind, c.paint_changed, c.confident) == ("added", 1.0, True)


def test_paint_of_the_other_maps_markings_does_not_testify():
    """A stop line moved back to where the divider it meets ends: the old map's paint there is
    the divider's, not the stop line's."""
    d1 = line("lane_divider", 22, -4, 30, -4, "d1")
    s_old = line("stop_line", 31.8, -7, 31.8, -1, "s1")
    s_new = line("stop_line", 30.3, -7, 30.3, -1, "s1")
    old, new = VectorMap([d1, s_old]), VectorMap([d1, s_new])
    c = only(diff(old, new, coverage(old, 20, paint=painted(old)),
                  coverage(new, 20, paint=painted(new))))  # fmt: skip
    assert (c.kind, c.confident) == ("moved", True)
    assert c.paint_changed == pytest.approx(1.0)
    # without that rule the divider's paint under the new line's middle would count as kept
    p = dataclasses.replace(changes.DiffParams(patch=PATCH), paint_explained_m=1e-6)
    c2 = only(changes.diff_maps(old, new, params=p,
                                old_coverage=coverage(old, 20, paint=painted(old)),
                                new_coverage=coverage(new, 20, paint=painted(new))))  # fmt: skip
    assert c2.paint_changed < c.paint_changed


def test_a_repaint_changes_the_paint_under_the_new_marking():
    """A crossing repainted as a stop line: a confident changed_class only where the new map's
    paint under the stop line differs from the old map's there; with the same paint it is a
    network's relabelling, and the pair falls apart into a removal and an addition that the
    paint does not confirm either."""
    old = old_map()
    as_stop = line("stop_line", 34, 1.5, 34, 7.5, "s2")
    new = VectorMap([*old.elements[:2], as_stop])
    bars = painted(old, 0.3)  # the zebra's bars and gaps
    solid = bars.copy()
    solid[painted(VectorMap([as_stop])) > 0] = 0.9  # a solid stop line over them
    c = only(diff(old, new, coverage(old, 20, paint=bars), coverage(new, 20, paint=solid)))
    assert (c.kind, c.paint_changed, c.confident) == ("changed_class", 1.0, True)
    want = (1 - (np.floor(20 * 0.3) / 20) / (np.floor(20 * 0.9) / 20)) / 0.5
    assert changes.repaint_score(as_stop, coverage(old, 20, paint=bars),
                                 coverage(new, 20, paint=solid),
                                 changes.DiffParams()) == pytest.approx(min(1.0, want))
    d = diff(old, new, coverage(old, 20, paint=bars), coverage(new, 20, paint=bars))
    assert sorted(c.kind for c in d.changes) == ["added", "removed"] and not d.changed
    assert all(c.paint_changed == 0.0 for c in d.changes)
    # without paint rasters the class change stands on the samples alone
    c = only(diff(old, new, coverage(old, 20), coverage(new, 20)))
    assert (c.kind, c.paint_changed, c.confident) == ("changed_class", None, True)


def test_paint_keep_must_be_a_fraction():
    for bad in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="paint_keep"):
            changes.DiffParams(paint_keep=bad)


def test_paint_change_score_matches_its_formula(rng):
    p = changes.DiffParams()
    for _ in range(200):
        n = int(rng.integers(1, 30))
        absent, present = rng.random(n) * 0.6, rng.random(n) * rng.choice([0.06, 1.0])
        lidar = rng.integers(0, 20, n).astype(float)
        got = changes.paint_change_score(absent, present, lidar, p)
        f_p, f_a = sum(present.tolist()) / n, sum(absent.tolist()) / n
        if f_p >= p.min_paint_fraction:
            want = 1.0 - min(1.0, f_a / (p.paint_keep * f_p))
        else:
            want = changes.UNCONFIRMED if sum(x >= p.min_samples for x in lidar) >= n / 2 else 1.0
        assert got == pytest.approx(want, abs=1e-12)
    assert changes.paint_change_score(None, np.ones(3), np.ones(3), p) is None


def test_evidence_score_matches_its_formula(rng):
    p = changes.DiffParams()
    absent = rng.integers(0, 400, 500).astype(float)
    present = rng.integers(0, 600, 500).astype(float)
    got = changes.evidence_score(absent, present, p)
    want = [min(1.0, a / min(p.saturation_samples, max(p.min_samples, p.evidence_ratio * q)))
            for a, q in zip(absent.tolist(), present.tolist(), strict=True)]  # fmt: skip
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("shape,k", [((40, 40), 5), ((43, 17), 5), ((7, 9), 1)])
def test_block_sum_and_lookup(rng, shape, k):
    a = rng.integers(0, 50, shape)
    got = evidence.block_sum(a, k)
    want = np.zeros((-(-shape[0] // k), -(-shape[1] // k)), np.int64)
    for i in range(shape[0]):
        for j in range(shape[1]):
            want[i // k, j // k] += a[i, j]
    np.testing.assert_array_equal(got, want)
    g = evidence.coarse_grid(GridSpec(x_min=1.0, y_min=-2.0, cell=0.1, nx=shape[0],
                                      ny=shape[1]), k)  # fmt: skip
    cov = evidence.Coverage(grid=g, lidar_points=got, camera_points=np.zeros_like(got))
    i, j = rng.integers(0, g.nx), rng.integers(0, g.ny)
    xy = [[g.x_min + (i + 0.5) * g.cell, g.y_min + (j + 0.5) * g.cell], [g.x_min - 1.0, 0.0]]
    np.testing.assert_array_equal(cov.samples_at(np.array(xy)), [got[i, j], 0])


def test_coverage_file_round_trip_and_bad_files(tmp_path):
    vmap = old_map()
    cov = coverage(vmap, np.arange(GRID.nx * GRID.ny).reshape(GRID.shape), support=[1, 2, 3])
    a = evidence.to_bytes(cov)
    assert a == evidence.to_bytes(cov)  # deterministic bytes
    path = evidence.write_coverage(tmp_path / "m" / evidence.COVERAGE_NAME, cov)
    back = evidence.read_beside(tmp_path / "m" / "map.geojson")
    assert back.grid == GRID and back.frames == 10 and back.modality == "fusion"
    np.testing.assert_array_equal(back.samples, cov.samples)
    assert back.element_ids == ("d1", "s1", "c1")
    np.testing.assert_array_equal(back.element_support, [1, 2, 3])
    assert evidence.read_beside(tmp_path / "map.geojson") is None
    path.write_bytes(a[:50])
    with pytest.raises(DataFormatError, match="unreadable coverage"):
        evidence.read_coverage(path)
    bad = dataclasses.replace(cov, lidar_points=cov.lidar_points[:-1])
    path.write_bytes(evidence.to_bytes(bad))
    with pytest.raises(DataFormatError) as e:
        evidence.read_coverage(path)
    assert e.value.field == "lidar_points" and "shape (40, 40)" in str(e.value)
    bad = dataclasses.replace(cov, element_support=np.zeros(2))
    path.write_bytes(evidence.to_bytes(bad))
    with pytest.raises(DataFormatError) as e:
        evidence.read_coverage(path)
    assert e.value.field == "element_support"
    # the paint raster: round trip, absent (an older file) reads as unknown, more paint
    # returns than ground returns is refused
    assert back.paint_points is None
    with_paint = dataclasses.replace(cov, paint_points=cov.lidar_points // 3)
    path.write_bytes(evidence.to_bytes(with_paint))
    np.testing.assert_array_equal(evidence.read_coverage(path).paint_points,
                                  cov.lidar_points // 3)  # fmt: skip
    got = evidence.read_coverage(path).paint_fraction_at(np.array([[20.2, -9.8], [0.0, 0.0]]))
    assert got[1] == 0.0 and got[0] == 0.0  # cell (0, 0) holds 0 samples
    xy = np.array([[25.3, -3.1]])  # cell (10, 13)
    want = (cov.lidar_points[10, 13] // 3) / cov.lidar_points[10, 13]
    assert evidence.read_coverage(path).paint_fraction_at(xy)[0] == pytest.approx(want)
    bad = dataclasses.replace(cov, paint_points=cov.lidar_points + 1)
    path.write_bytes(evidence.to_bytes(bad))
    with pytest.raises(DataFormatError) as e:
        evidence.read_coverage(path)
    assert e.value.field == "paint_points"


def test_element_evidence_sums_the_cells_under_each_element(rng):
    g = GridSpec(x_min=0.0, y_min=0.0, cell=0.5, nx=20, ny=20)
    support = rng.random((3, 20, 20))
    samples = rng.integers(0, 9, (20, 20))
    vmap = VectorMap([line("stop_line", 1.1, 1.1, 1.1, 4.9, "s"),
                      crossing(5.2, 5.2, 6.8, 6.8, "c")])  # fmt: skip
    sup, smp = evidence.element_evidence(vmap, g, support, samples)
    # the stop line: x = 1.1 (column 2), y from 1.1 to 4.9 (rows 2 .. 9); class 2 -> channel 1
    np.testing.assert_allclose(sup[0], support[1, 2, 2:10].sum())
    np.testing.assert_allclose(smp[0], samples[2, 2:10].sum())
    # the crossing fills cells 10 .. 13 both ways; class 3 -> channel 2
    np.testing.assert_allclose(sup[1], support[2, 10:14, 10:14].sum())


def test_from_map_result_sums_the_paint_returns_per_block(rng):
    """``paint_points`` of a map's coverage: the LiDAR ground returns of the cells its
    ``CellLabels.paint`` marks, summed over the coverage blocks like ``lidar_points``."""
    from types import SimpleNamespace

    g = GridSpec(x_min=0.0, y_min=0.0, cell=0.1, nx=23, ny=31)  # 5 x 5 blocks, partial edges
    count = rng.integers(0, 6, g.shape)
    paint = rng.random(g.shape) < 0.3
    vmap = VectorMap([line("stop_line", 0.5, 0.5, 0.5, 2.5, "s")])
    result = SimpleNamespace(
        state=SimpleNamespace(count=count, votes=rng.integers(0, 3, g.shape + (4,))),
        labels=SimpleNamespace(support=rng.random((3,) + g.shape), paint=paint),
        vector_map=vmap, frames_used=3)  # fmt: skip
    cov = evidence.from_map_result(result, g, "fusion")
    k = evidence.block_factor(g)
    assert k == 5 and cov.paint_points.shape == cov.lidar_points.shape == (5, 7)
    for bi in range(5):
        for bj in range(7):
            blk = np.s_[bi * k:(bi + 1) * k, bj * k:(bj + 1) * k]
            assert cov.paint_points[bi, bj] == int(np.sum(np.where(paint[blk], count[blk], 0)))
            assert cov.lidar_points[bi, bj] == int(np.sum(count[blk]))
