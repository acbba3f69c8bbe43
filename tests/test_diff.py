"""``irujax diff``: element-level changes between two vector maps of one intersection.

A hand-built intersection (solid and dashed dividers, stop lines, crossings) is edited in
known ways: markings moved, removed, added and repainted as another class. The diff must
find exactly those, with distances that read in metres, and nothing between two mappings of
the unchanged scene (the same map with sub-threshold vertex noise, densified vertices,
shuffled elements and no ids).
"""

import dataclasses
import itertools
import json

import numpy as np
import pytest

from irujax.metrics.rasterize import Patch
from irujax import changes
from irujax.types import MapClass, MapElement, VectorMap


def line(cls, x0, y0, x1, y1, eid, n=4):
    t = np.linspace(0.0, 1.0, n)[:, None]
    return MapElement(cls, np.c_[x0 + (x1 - x0) * t, y0 + (y1 - y0) * t], element_id=eid)


def rect(x0, y0, x1, y1, eid):
    return MapElement("ped_crossing", [[x0, y0], [x1, y0], [x1, y1], [x0, y1]], element_id=eid)


def intersection() -> VectorMap:
    """Four approach dividers, a dashed one, two stop lines, two crossings (sensor frame)."""
    els = [
        line("lane_divider", 16, -5.25, 46, -5.25, "d1"),
        line("lane_divider", 16, 1.75, 46, 1.75, "d2"),
        line("lane_divider", 16, 5.25, 46, 5.25, "d3"),
        line("lane_divider", 16, -8.75, 46, -8.75, "d4"),
    ]
    els += [line("lane_divider", x, -1.75, x + 3.0, -1.75, f"dash{k}", n=2)
            for k, x in enumerate(range(16, 46, 6))]  # fmt: skip
    els += [
        line("stop_line", 14.5, -10.0, 14.5, 0.0, "s1"),
        line("stop_line", 48.0, 12.0, 48.0, 20.0, "s2"),
        rect(50.0, -12.0, 54.0, 8.0, "c1"),
        rect(20.0, 14.0, 36.0, 18.0, "c2"),
    ]
    return VectorMap(els)


def by_id(vmap: VectorMap) -> dict[str, MapElement]:
    return {e.element_id: e for e in vmap.elements}


def edited() -> VectorMap:
    """d2 moved 1 m left, c1 moved 1.5 m forward, s1 removed, a divider added at y = 9,
    s2 repainted as a crossing over it, c2 repainted as a stop line along its near edge."""
    e = by_id(intersection())
    shift = lambda el, dx, dy: dataclasses.replace(el, points=el.points + [dx, dy])  # noqa: E731
    keep = [e[k] for k in ("d1", "d3", "d4", *(f"dash{k}" for k in range(5)))]
    return VectorMap([
        *keep,
        shift(e["d2"], 0.0, 1.0),
        shift(e["c1"], 1.5, 0.0),
        line("lane_divider", 16, 9.5, 46, 9.5, "d5"),
        rect(46.5, 11.5, 49.5, 20.5, "c3"),
        line("stop_line", 20.0, 14.0, 20.0, 18.0, "s3"),
    ])  # fmt: skip


def summary(diff: changes.MapDiff) -> set[tuple]:
    return {(c.kind, c.old_id, c.new_id) for c in diff.changes}


EXPECTED = {
    ("moved", "d2", "d2"),
    ("moved", "c1", "c1"),
    ("removed", "s1", None),
    ("added", None, "d5"),
    ("changed_class", "s2", "c3"),
    ("changed_class", "c2", "s3"),
}


def noisy_copy(vmap: VectorMap, rng, sigma=0.03) -> VectorMap:
    """The same markings mapped again: vertex noise, densified lines, shuffled, no ids."""
    out = []
    for e in vmap.elements:
        p = e.xy
        if not e.is_polygon:  # insert midpoints: a different vertex sampling of the same line
            mid = 0.5 * (p[1:] + p[:-1])
            p = np.insert(p, np.arange(1, len(p)), mid, axis=0)
        out.append(MapElement(e.cls, p + rng.normal(0.0, sigma, p.shape), confidence=0.7,
                              source="fusion"))  # fmt: skip
    order = rng.permutation(len(out))
    return VectorMap([out[i] for i in order])


def test_finds_every_edit_and_nothing_else():
    old, new = intersection(), edited()
    d = changes.diff_maps(old, new)
    assert summary(d) == EXPECTED
    assert d.changed
    assert d.counts() == {"added": 1, "removed": 1, "moved": 2, "changed_class": 2,
                          "unobserved": 0, "confident": 6, "unchanged": 8,
                          "covered": 0}  # fmt: skip
    moved = {c.old_id: c for c in d.of_kind("moved")}
    # the distance is the displacement in metres (1-px rasters: within a pixel or so)
    assert moved["d2"].distance_m == pytest.approx(1.0, abs=0.15)
    assert moved["d2"].old_class == moved["d2"].new_class == MapClass.LANE_DIVIDER
    # a crossing moved along x: its long edges move by 1.5 m, its short ones along themselves
    assert 1.0 < moved["c1"].distance_m < 1.6
    (rep,) = [c for c in d.of_kind("changed_class") if c.old_id == "s2"]
    assert (rep.old_class, rep.new_class) == (MapClass.STOP_LINE, MapClass.PED_CROSSING)
    assert rep.overlap == pytest.approx(1.0)  # the stop line lies inside the new crossing
    (removed,) = d.of_kind("removed")
    assert removed.old_class == MapClass.STOP_LINE and removed.new_index is None
    # every unchanged element is matched to itself
    old_ids = [e.element_id for e in old.elements]
    new_ids = [e.element_id for e in new.elements]
    assert all(old_ids[i] == new_ids[j] for i, j, _ in d.unchanged)


def test_unchanged_scene_mapped_twice_reports_nothing(rng):
    old = intersection()
    for trial in range(3):
        again = noisy_copy(old, rng)
        d = changes.diff_maps(old, again)
        assert d.changes == (), changes.format_diff(d)
        assert len(d.unchanged) == len(old)
        assert all(dist < 0.2 for _, _, dist in d.unchanged)
    # two noisy mappings of the edited scene still show exactly the edits
    d = changes.diff_maps(noisy_copy(old, rng), noisy_copy(edited(), rng))
    assert sorted(c.kind for c in d.changes) == sorted(k for k, _, _ in EXPECTED)


@pytest.mark.parametrize("offset", [0.3, 0.6, 1.0, 1.5])
def test_distance_reads_the_lateral_offset(offset):
    """Two parallel 30 m lines offset by delta: the exact bidirectional mean is delta."""
    a = VectorMap([line("lane_divider", 15.0, 0.37, 45.0, 0.37, "x")])
    b = VectorMap([line("lane_divider", 15.0, 0.37 + offset, 45.0, 0.37 + offset, "x")])
    d = changes.diff_maps(a, b, params=changes.DiffParams(threshold_m=0.2))
    (c,) = d.changes
    assert c.kind == "moved"
    assert abs(c.distance_m - offset) <= 0.15  # one pixel
    assert abs(c.cd_old_to_new_m - c.cd_new_to_old_m) <= 0.15
    strict = changes.diff_maps(a, b, params=changes.DiffParams(threshold_m=offset + 0.25))
    assert strict.changes == ()  # below the threshold: the same marking


def test_match_radius_separates_moved_from_removed_and_added():
    a = VectorMap([line("stop_line", 30.0, -3.0, 30.0, 3.0, "s")])
    b = VectorMap([line("stop_line", 32.5, -3.0, 32.5, 3.0, "s")])
    assert summary(changes.diff_maps(a, b)) == {("removed", "s", None), ("added", None, "s")}
    wide = changes.DiffParams(match_radius_m=3.0)
    (c,) = changes.diff_maps(a, b, params=wide).changes
    assert c.kind == "moved" and c.distance_m == pytest.approx(2.5, abs=0.15)
    # the removed and the added element know their nearest same-class counterpart
    for c in changes.diff_maps(a, b).changes:
        assert c.distance_m == pytest.approx(2.5, abs=0.15)


def test_a_shortened_line_is_the_same_line_reshaped():
    """A 10 m piece left of a 30 m divider: its bidirectional CD is far above the match
    radius, but the masks overlap (IoU 1/3), so it is matched, as moved, not removed + added."""
    a = VectorMap([line("lane_divider", 15.0, 0.0, 45.0, 0.0, "long")])
    b = VectorMap([line("lane_divider", 15.0, 0.0, 25.0, 0.0, "short")])
    (c,) = changes.diff_maps(a, b).changes
    assert (c.kind, c.old_id, c.new_id) == ("moved", "long", "short")
    assert c.distance_m > changes.DiffParams().match_radius_m
    assert c.cd_new_to_old_m < 0.1 < 5.0 < c.cd_old_to_new_m
    assert c.iou == pytest.approx(1 / 3, abs=0.03)


def test_symmetric_and_order_free(rng):
    old, new = intersection(), edited()
    fwd = summary(changes.diff_maps(old, new))
    swap = {"added": "removed", "removed": "added"}
    back = {(swap.get(k, k), n, o) for k, o, n in summary(changes.diff_maps(new, old))}
    assert back == fwd
    perm_old = VectorMap([old.elements[i] for i in rng.permutation(len(old))])
    perm_new = VectorMap([new.elements[i] for i in rng.permutation(len(new))])
    assert summary(changes.diff_maps(perm_old, perm_new)) == fwd


def test_elements_outside_the_patch_are_not_compared():
    old = VectorMap([*intersection().elements, line("lane_divider", 80, 0, 95, 0, "far")])
    d = changes.diff_maps(old, intersection())
    assert d.changes == ()
    assert d.outside_patch == {"old": [len(old) - 1], "new": []}
    shifted = changes.DiffParams(patch=Patch(80.0, 0.0, 60.0, 60.0))
    assert ("removed", "far", None) in summary(changes.diff_maps(old, intersection(),
                                                                params=shifted))  # fmt: skip


def test_pair_quantities_are_the_metrics_instance_distance():
    """``pair_matrices`` equals ``irujax.metrics.evaluation.pairwise_instances`` (1-px CD, 5-px IoU) on
    every pair it computes, and the pairs it skips are truly beyond ``2 * match_radius_m``."""
    from irujax.metrics.evaluation import CLASS_KEYS, pairwise_instances

    p = changes.DiffParams()
    old, new = intersection(), edited()
    thin = pairwise_instances(old, new, params=p.metric_params(p.distance_thickness))
    band = pairwise_instances(old, new, params=p.metric_params(p.overlap_thickness))
    A, B = changes.instances(old, p), changes.instances(new, p)
    skipped = 0
    for c, name in enumerate(CLASS_KEYS):
        rows = [i for i, k in enumerate(A.cls_index) if k == c]
        cols = [j for j, k in enumerate(B.cls_index) if k == c]
        assert [old.elements[A.index[i]].element_id for i in rows] == thin[name]["pred_ids"]
        assert [new.elements[B.index[j]].element_id for j in cols] == thin[name]["gt_ids"]
        d_on, d_no, iou = changes.pair_matrices(A, B, rows, cols, p)
        ref_on = np.array(thin[name]["cd_pred_to_gt"]).reshape(d_on.shape)
        ref_no = np.array(thin[name]["cd_gt_to_pred"]).reshape(d_on.shape)
        np.testing.assert_array_equal(iou, np.array(band[name]["mask_iou"]).reshape(iou.shape))
        done = np.isfinite(d_on)
        np.testing.assert_array_equal(d_on[done], ref_on[done])
        np.testing.assert_array_equal(d_no[done], ref_no[done])
        assert np.all(0.5 * (ref_on + ref_no)[~done] >= 2 * p.match_radius_m)
        skipped += int((~done).sum())
    assert skipped > 20  # the pruning is exercised


def _best_matching(cost, feasible):
    """Brute force: over every one-to-one set of feasible pairs, the most pairs, then the
    smallest total cost."""
    n, m = cost.shape
    best = (0, 0.0)
    for k in range(1, min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                if all(feasible[r, c] for r, c in zip(rows, cols, strict=True)):
                    total = sum(cost[r, c] for r, c in zip(rows, cols, strict=True))
                    if (k, -total) > (best[0], -best[1]):
                        best = (k, total)
    return best


@pytest.mark.parametrize("seed", range(12))
def test_assignment_is_max_cardinality_then_min_cost(seed):
    rng = np.random.default_rng(seed)
    n, m = rng.integers(0, 5, size=2)
    cost = rng.uniform(0.0, 2.0, (n, m))
    feasible = rng.uniform(size=(n, m)) < 0.5
    pairs = changes._assign(cost, feasible)
    assert len({r for r, _ in pairs}) == len({c for _, c in pairs}) == len(pairs)
    assert all(feasible[r, c] for r, c in pairs)
    k, total = _best_matching(cost, feasible)
    assert len(pairs) == k
    assert sum(cost[r, c] for r, c in pairs) == pytest.approx(total)


def test_report_and_picture(tmp_path):
    old, new = intersection(), edited()
    d = changes.diff_maps(old, new)
    rep = changes.write_diff(tmp_path, old, new, d, old_path="old.geojson", new_path="new.geojson")
    assert json.loads((tmp_path / "changes.json").read_text()) == rep
    assert rep["counts"] == d.counts() and rep["changed"] is True
    kinds = {(c["kind"], c.get("class"), c.get("old_class"), c.get("new_class"))
             for c in rep["changes"]}  # fmt: skip
    assert ("changed_class", None, "stop_line", "ped_crossing") in kinds
    assert ("moved", "lane_divider", None, None) in kinds
    assert all("distance_m" in c and ("old_id" in c or "new_id" in c) for c in rep["changes"])
    png = (tmp_path / "changes.png").read_bytes()
    changes.render_diff(tmp_path / "again.png", old, new, d)
    changes.render_diff(tmp_path / "again2.png", old, new, d)
    assert (tmp_path / "again.png").read_bytes() == (tmp_path / "again2.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"

    from PIL import Image

    from irujax.export.pictures import bev_layout
    from irujax.types import GridSpec

    img = np.asarray(Image.open(tmp_path / "again.png").convert("RGB")).astype(float) / 255
    grid = GridSpec.from_bounds(10.0, 70.0, -30.0, 30.0, 0.15)
    lay = bev_layout(grid, panels=2)

    def rgb(panel, x, y, dy_px=2.5):  # beside the drawn line, inside the 7-px halo
        col, row = lay.pixel(panel, x, y)
        return img[int(round(float(row))), int(round(float(col) + dy_px))]

    def orange(c):
        return c[0] > 0.85 and 0.5 < c[1] < 0.8 and c[2] < 0.5

    assert orange(rgb(1, 30.0, 2.75))  # d2 where it is now
    assert orange(rgb(0, 30.0, 1.75))  # d2 where it was
    assert not orange(rgb(1, 30.0, 5.25))  # d3 did not move
    assert not orange(rgb(0, 30.0, 5.25))


def test_params_are_validated():
    with pytest.raises(ValueError, match="match_radius_m"):
        changes.DiffParams(threshold_m=2.0, match_radius_m=1.0)
    with pytest.raises(ValueError, match="threshold_m"):
        changes.DiffParams(threshold_m=-1.0)
    with pytest.raises(ValueError, match="class_overlap"):
        changes.DiffParams(class_overlap=1.5)
    with pytest.raises(ValueError, match="whole number"):
        changes.DiffParams(resolution=0.7)
    with pytest.raises(ValueError, match="sensor frame"):
        changes.diff_maps(VectorMap([], frame="world"), intersection())


# --------------------------------------------------------------------------------------------
# The command line
# --------------------------------------------------------------------------------------------


def test_cli_diff(tmp_path, capsys):
    from irujax import io
    from irujax.cli import main
    from irujax.export import write_geojson, write_maptr_json
    from irujax.io.calib import extrinsic_json

    old, new = tmp_path / "old.geojson", tmp_path / "new_maptr.json"
    write_geojson(old, intersection())
    write_maptr_json(new, edited(), sample_token="0", patch_center=(40.0, 0.0), classes="irujax",
                     num_points=None)
    assert main(["diff", str(old), str(new), "--out", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("1 added, 1 removed, 2 moved, 2 changed_class, 0 unobserved (6 confident; "
                          "8 unchanged, 0 covered by the other map)")
    rep = json.loads((tmp_path / "d" / "changes.json").read_text())
    assert {(c["kind"], c.get("old_id"), c.get("new_id")) for c in rep["changes"]} == EXPECTED
    assert rep["inputs"]["old"] == str(old.absolute())
    assert (tmp_path / "d" / "changes.png").is_file()
    # unchanged: the same map against itself
    assert main(["-q", "diff", str(old), str(old)]) == 0
    # a world-frame V2X-Seq map needs the pose
    T = np.eye(4)
    T[:3, 3] = [3390.0, 2087.0, 20.0]
    T[:2, :2] = [[0.8, -0.6], [0.6, 0.8]]
    world = tmp_path / "old_v2x.json"
    io.write_v2x_map(world, intersection().transformed(T, "world"))
    calib = tmp_path / "lidar_to_world.json"
    calib.write_text(json.dumps(extrinsic_json(T)))
    assert main(["diff", str(world), str(new)]) == 2
    assert main(["diff", str(world), str(new), "--out", str(tmp_path / "d"), "--force",
                 "--T-world-lidar", str(calib)]) == 0  # fmt: skip
    rep2 = json.loads((tmp_path / "d" / "changes.json").read_text())
    assert rep2["counts"] == rep["counts"]
    assert main(["diff", str(old), str(tmp_path / "missing.geojson")]) == 2
    assert main(["diff", str(old), str(new), "--patch", "1,2,3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("irujax: error: ") for line in err)
    assert "--T-world-lidar" in err[0] and "missing.geojson" in err[1] and "--patch" in err[2]
