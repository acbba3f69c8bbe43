"""Metric invariants and a brute-force reference on seeded random datasets."""

import dataclasses
import json

import numpy as np
import pytest

from irujax.metrics import evaluation as metrics
from irujax.metrics.rasterize import Patch, canvas_shape, clip_map, pixel_coords
from irujax.types import MapElement, VectorMap
from tests.eval.maps import dataset, perturb, random_gt
from tests.eval.reference import CLASSES, reference_evaluate

# A coarse canvas keeps the brute-force reference (full cdist matrices) fast.
COARSE = dict(resolution=0.5, thickness=3)


def _params(**kw):
    return metrics.MetricParams(**{**COARSE, "maptr_thresholds": (), **kw})


def _close(a, b, tol=1e-9):
    if b is None:
        return a is None
    return a is not None and abs(a - b) <= tol


def _assert_same_metrics(r1, r2, tol=1e-9):
    for c in CLASSES:
        for k, v in r1["per_class"][c].items():
            w = r2["per_class"][c][k]
            if isinstance(v, dict):
                for t in v:
                    assert _close(v[t], w[t], tol), (c, k, t, v[t], w[t])
            else:
                assert _close(v, w, tol), (c, k, v, w)
    for k in ("mIoU", "mAP"):
        assert _close(r1["mean"][k], r2["mean"][k], tol)


@pytest.mark.parametrize("one_way", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_dataset_vs_reference(seed, one_way):
    preds, gts = dataset(seed)
    p = _params(instance_cd="one_way" if one_way else "bidirectional")
    r = metrics.evaluate(preds, gts, params=p)
    ref = reference_evaluate(
        preds, gts, center=(40.0, 0.0), W=60.0, H=60.0, res=0.5, T=3, one_way=one_way
    )
    for c in CLASSES:
        for k in ("iou", "CD_pred", "CD_label", "CD", "AP", "num_tp", "num_gt", "num_pred"):
            assert _close(r["per_class"][c][k], ref[c][k]), (c, k, r["per_class"][c][k], ref[c][k])


def test_random_dataset_vs_reference_without_iou_gate_and_other_threshold():
    preds, gts = dataset(7)
    p = _params(iou_threshold=None, cd_threshold=1.5)
    r = metrics.evaluate(preds, gts, params=p)
    ref = reference_evaluate(
        preds, gts, center=(40.0, 0.0), W=60.0, H=60.0, res=0.5, T=3, cd_thr=1.5, iou_thr=None
    )
    for c in CLASSES:
        for k in ("AP", "num_tp"):
            assert _close(r["per_class"][c][k], ref[c][k]), (c, k)


def test_default_resolution_vs_reference():
    preds, gts = dataset(11, n=1)
    r = metrics.evaluate(preds, gts, params=metrics.MetricParams(maptr_thresholds=()))
    ref = reference_evaluate(preds, gts, center=(40.0, 0.0), W=60.0, H=60.0, res=0.15, T=5)
    for c in CLASSES:
        for k in ("iou", "CD_pred", "CD_label", "CD", "AP", "num_tp"):
            assert _close(r["per_class"][c][k], ref[c][k]), (c, k)


def test_sweep_equals_separate_runs():
    preds, gts = dataset(3)
    sweep = (0.5, 1.0, 1.5)
    r = metrics.evaluate(preds, gts, params=_params(sweep_thresholds=sweep))
    for t in sweep:
        single = metrics.evaluate(preds, gts, params=_params(cd_threshold=t))
        for c in CLASSES:
            assert r["per_class"][c]["AP_by_threshold"][str(t)] == single["per_class"][c]["AP"]
    for c in CLASSES:
        vals = [r["per_class"][c]["AP_by_threshold"][str(t)] for t in sweep]
        assert _close(r["per_class"][c]["AP_sweep_mean"], float(np.mean(vals)), 1e-12)


@pytest.mark.parametrize("mode", ["default", "hdmapnet_compat"])
def test_identity(mode):
    _, gts = dataset(4, n=2)
    p = metrics.MetricParams(mode=mode, sweep_thresholds=(0.2, 0.5, 2.0))
    r = metrics.evaluate(gts, gts, params=p)
    for c in CLASSES:
        row = r["per_class"][c]
        assert row["iou"] == 1.0
        assert row["CD_pred"] == row["CD_label"] == row["CD"] == 0.0
        assert all(v == pytest.approx(1.0, abs=1e-6) for v in row["AP_by_threshold"].values())
        for t in (0.5, 1.0, 1.5):
            assert r["maptr"][str(t)][c]["ap"] == pytest.approx(1.0, abs=1e-6)
    assert r["mean"]["mIoU"] == 1.0
    assert r["mean"]["mAP"] == pytest.approx(1.0, abs=1e-6)
    for band in r["distance_bands"].values():
        assert band["mIoU"] in (1.0, None)


def test_invariant_to_sample_order_and_element_order():
    preds, gts = dataset(5, n=4)
    p = _params(maptr_thresholds=(0.5, 1.0))
    base = metrics.evaluate(preds, gts, params=p)
    perm = [2, 0, 3, 1]
    r = metrics.evaluate([preds[i] for i in perm], [gts[i] for i in perm], params=p)
    _assert_same_metrics(base, r)
    rng = np.random.default_rng(0)
    shuffled_p = [VectorMap([m.elements[i] for i in rng.permutation(len(m))]) for m in preds]
    shuffled_g = [VectorMap([m.elements[i] for i in rng.permutation(len(m))]) for m in gts]
    r = metrics.evaluate(shuffled_p, shuffled_g, params=p)
    _assert_same_metrics(base, r)
    for t in ("0.5", "1.0"):
        for c in CLASSES:
            assert base["maptr"][t][c]["ap"] == r["maptr"][t][c]["ap"]


def _reverse(vm: VectorMap, *, rotate_rings: int = 0, close_rings: bool = False) -> VectorMap:
    out = []
    for e in vm.elements:
        pts = e.xy[::-1]
        if e.is_polygon:
            pts = np.roll(pts, rotate_rings, axis=0)
            if close_rings:
                pts = np.vstack([pts, pts[:1]])
        out.append(dataclasses.replace(e, points=pts))
    return VectorMap(out)


@pytest.mark.parametrize("mode", ["default", "hdmapnet_compat"])
def test_invariant_to_direction_and_ring_start(mode):
    preds, gts = dataset(6)
    p = _params(mode=mode, sweep_thresholds=(0.5, 2.0), maptr_thresholds=(0.5, 1.0, 1.5))
    base = metrics.evaluate(preds, gts, params=p)
    for rot, closed in ((0, False), (1, True), (2, False), (3, True)):
        r = metrics.evaluate(
            [_reverse(m, rotate_rings=rot, close_rings=closed) for m in preds],
            [_reverse(m, rotate_rings=-rot, close_rings=not closed) for m in gts],
            params=p,
        )
        _assert_same_metrics(base, r)
    # MapTR: direction does not matter (same 100-point sets); a ring's start point does.
    r = metrics.evaluate([_reverse(m) for m in preds], [_reverse(m) for m in gts], params=p)
    for t in ("0.5", "1.0", "1.5"):
        for c in CLASSES:
            assert _close(base["maptr"][t][c]["ap"], r["maptr"][t][c]["ap"], 1e-6)


def _with_extra(vm: VectorMap, element: MapElement) -> VectorMap:
    return VectorMap([*vm.elements, element])


def test_low_confidence_false_positive_never_lowers_ap():
    preds, gts = dataset(8)
    p = _params(sweep_thresholds=(0.5, 1.5))
    base = metrics.evaluate(preds, gts, params=p)
    for c in CLASSES:
        far = (
            np.array([[12.0, 28.0], [12.5, 28.5], [13.0, 28.0]])
            if c == "ped_crossing"
            else np.array([[12.0, 28.0], [14.0, 28.0]])
        )
        fp = MapElement(c, far, confidence=0.0, source="fusion", element_id="FP")
        for s in range(len(preds)):
            extra = list(preds)
            extra[s] = _with_extra(preds[s], fp)
            r = metrics.evaluate(extra, gts, params=p)
            assert r["per_class"][c]["num_pred"] == base["per_class"][c]["num_pred"] + 1
            for t, v in base["per_class"][c]["AP_by_threshold"].items():
                assert r["per_class"][c]["AP_by_threshold"][t] == v


@pytest.mark.parametrize(
    "fn", [lambda c: c * c, lambda c: 0.2 + 0.5 * c, lambda c: np.sqrt(c) * 0.9]
)
def test_monotone_confidence_map_leaves_ap_unchanged(fn):
    preds, gts = dataset(9)
    p = _params(sweep_thresholds=(0.5, 1.5), maptr_thresholds=(0.5, 1.0, 1.5))
    base = metrics.evaluate(preds, gts, params=p)
    mapped = [
        VectorMap([dataclasses.replace(e, confidence=float(fn(e.confidence))) for e in m.elements])
        for m in preds
    ]
    r = metrics.evaluate(mapped, gts, params=p)
    _assert_same_metrics(base, r, tol=0.0)
    for t in ("0.5", "1.0", "1.5"):
        for c in CLASSES:
            assert base["maptr"][t][c]["ap"] == r["maptr"][t][c]["ap"]


@pytest.mark.parametrize("mode", ["default", "hdmapnet_compat"])
def test_empty_cases_are_null_not_nan(mode):
    p = metrics.MetricParams(mode=mode)
    empty = VectorMap([])
    r = metrics.evaluate([empty], [empty], params=p)
    for c in CLASSES:
        row = r["per_class"][c]
        for k in ("iou", "CD_pred", "CD_label", "CD", "AP"):
            assert row[k] is None, (c, k)
    assert r["mean"]["mIoU"] is None and r["mean"]["mAP"] is None
    assert r["maptr"]["mAP"] is None
    json.dumps(r, allow_nan=False)
    # nothing at all
    r = metrics.evaluate([], [], params=p)
    assert r["num_samples"] == 0 and r["mean"]["mIoU"] is None
    json.dumps(r, allow_nan=False)
    # predictions without GT, and GT without predictions
    gt = random_gt(np.random.default_rng(1))
    r = metrics.evaluate([gt], [empty], params=p)
    for c in CLASSES:
        row = r["per_class"][c]
        assert row["iou"] == 0.0 and row["CD_pred"] == 5.0 and row["CD_label"] is None
        # no GT: undefined in the default mode; HDMapNet counts the sample with AP 0 (NaN recall)
        assert row["AP"] is None if mode == "default" else row["AP"] == 0.0
    r = metrics.evaluate([empty], [gt], params=p)
    for c in CLASSES:
        row = r["per_class"][c]
        assert (
            row["iou"] == 0.0
            and row["CD_pred"] is None
            and row["CD_label"] == 5.0
            and row["AP"] == 0.0
        )
        assert r["maptr"]["1.0"][c]["ap"] == 0.0
    json.dumps(r, allow_nan=False)


def test_clipped_element_stays_one_instance():
    """A U-shaped divider that leaves the patch and comes back is one instance.

    HDMapNet's shared raster would make it two, with misaligned confidences.
    """
    u = np.array([[20.0, 25.0], [20.0, 35.0], [30.0, 35.0], [30.0, 25.0]])  # y > 30 is outside
    gt = VectorMap([MapElement("lane_divider", u)])
    pred = VectorMap([MapElement("lane_divider", u + [0.1, 0.0], confidence=0.7, source="fusion")])
    r = metrics.evaluate([pred], [gt], params=metrics.MetricParams())
    row = r["per_class"]["lane_divider"]
    assert row["num_pred"] == row["num_gt"] == row["num_tp"] == 1 and row["AP"] == 1.0
    (e,) = clip_map(pred, Patch())
    assert len(e.parts) == 2
    assert r["maptr"]["1.0"]["lane_divider"]["num_gts"] == 2  # MapTR: one instance per piece


def test_elements_outside_or_degenerate_are_dropped():
    vm = VectorMap(
        [
            MapElement("lane_divider", [[0.0, 0.0], [5.0, 0.0]]),  # x < 10: outside the patch
            MapElement("lane_divider", [[20.0, 0.0]]),  # one vertex
            MapElement("ped_crossing", [[20.0, 0.0], [21.0, 0.0], [20.0, 0.0]]),  # 2 distinct
            MapElement("stop_line", [[20.0, 1.0], [20.0, 1.0]]),  # zero length
            MapElement("stop_line", [[20.0, 2.0], [25.0, 2.0]]),
        ]
    )
    assert [e.element_index for e in clip_map(vm, Patch())] == [4]


def test_pixels_stay_on_the_canvas_edge_after_clipping():
    """Clipped vertices map into [0, Cw] x [0, Ch].

    OpenCV 4.10 and 5.1 draw such polylines alike; they differ for vertices further off the
    canvas.
    """
    rng = np.random.default_rng(3)
    patch = Patch()
    shape = canvas_shape(patch, 0.15)
    for _ in range(20):
        vm = VectorMap(
            [
                MapElement("lane_divider", rng.uniform([-10, -50], [90, 50], (4, 2)))
                for _ in range(10)
            ]
        )
        for e in clip_map(vm, patch):
            for part in e.parts:
                px = pixel_coords(part, patch, shape)
                assert px.min() >= 0 and px[:, 0].max() <= shape[1] and px[:, 1].max() <= shape[0]


def test_pixel_mapping_is_float64_multiply_and_truncate():
    patch = Patch(0.0, 0.0, 60.0, 60.0)
    # x = -12.0 sits on a pixel edge: (18.0 * (400 / 60)) = 120.00000000000001 -> 120 in float64
    px = pixel_coords(np.array([[-12.0, -12.0], [29.99999, 0.0], [30.0, -30.0]]), patch, (400, 400))
    np.testing.assert_array_equal(px, [[120, 120], [399, 200], [400, 0]])
    rng = np.random.default_rng(0)
    xy = rng.uniform(-30, 30, (1000, 2))
    want = np.floor((xy + 30.0) / 0.15)
    near_edge = np.abs((xy + 30.0) / 0.15 - np.round((xy + 30.0) / 0.15)) < 1e-6
    got = pixel_coords(xy, patch, (400, 400))
    np.testing.assert_array_equal(got[~near_edge.any(1)], want[~near_edge.any(1)])


def test_fill_option_fills_crossings():
    gt = VectorMap(
        [MapElement("ped_crossing", [[30.0, -5.0], [36.0, -5.0], [36.0, 5.0], [30.0, 5.0]])]
    )
    outline = metrics.evaluate([gt], [gt], params=metrics.MetricParams())
    filled = metrics.evaluate([gt], [gt], params=metrics.MetricParams(fill_polygons=True))
    n_out = outline["per_class"]["ped_crossing"]["gt_pixels"]
    n_fill = filled["per_class"]["ped_crossing"]["gt_pixels"]
    # 6 m x 10 m = 40 x 66.7 px: the filled raster covers the interior as well
    assert n_fill > 2500 > n_out
    assert filled["per_class"]["ped_crossing"]["AP"] == 1.0


def test_hdmapnet_compat_quirks():
    from irujax.metrics.rasterize import hdmapnet_id_rasters

    patch = Patch()
    # a split element takes two ids but one confidence entry (pitfall P8)
    u = np.array([[20.0, 25.0], [20.0, 35.0], [30.0, 35.0], [30.0, 25.0]])
    vm = VectorMap(
        [
            MapElement("lane_divider", u, confidence=0.3),
            MapElement("lane_divider", [[40.0, 0.0], [50.0, 0.0]], confidence=0.9),
        ]
    )
    masks, conf, owners = hdmapnet_id_rasters(clip_map(vm, patch), patch, (400, 400), thickness=5)
    assert sorted(np.unique(masks[0]).tolist()) == [0, 1, 2, 3]
    assert conf == [-1.0, 0.3, 0.9] and owners == [-1, 0, 0, 1]
    # ids above 255 saturate (uint8, pitfall P9)
    many = VectorMap(
        [
            MapElement("stop_line", [[12.0 + 0.2 * k, -29.0], [12.0 + 0.2 * k, -28.0]])
            for k in range(260)
        ]
    )
    masks, conf, _ = hdmapnet_id_rasters(clip_map(many, patch), patch, (400, 400), thickness=1)
    assert masks[1].max() == 255 and len(conf) == 261


def test_compat_ascending_sort_bug_and_per_sample_mean():
    """A far FP with the top confidence: default AP 0.5, HDMapNet's ascending sort 1.0."""
    gt = VectorMap([MapElement("stop_line", [[30.0, 0.0], [30.0, 6.0]])])
    pred = VectorMap(
        [
            MapElement(
                "stop_line", [[60.0, -20.0], [60.0, -14.0]], confidence=0.9, source="fusion"
            ),
            MapElement("stop_line", [[30.0, 0.0], [30.0, 6.0]], confidence=0.1, source="fusion"),
        ]
    )
    d = metrics.evaluate([pred], [gt], params=metrics.MetricParams())
    c = metrics.evaluate([pred], [gt], params=metrics.MetricParams(mode="hdmapnet_compat"))
    assert d["per_class"]["stop_line"]["AP"] == 0.5
    assert c["per_class"]["stop_line"]["AP"] == pytest.approx(1.0)
    # per-sample mean: a perfect sample and an all-miss sample average to 0.5 in compat mode
    empty = VectorMap([])
    c2 = metrics.evaluate(
        [gt, empty], [gt, gt], params=metrics.MetricParams(mode="hdmapnet_compat")
    )
    assert (
        c2["per_class"]["stop_line"]["AP"] == pytest.approx(0.5)
        and c2["per_class"]["stop_line"]["AP_count"] == 2
    )
    d2 = metrics.evaluate([gt, empty], [gt, gt], params=metrics.MetricParams())
    assert d2["per_class"]["stop_line"]["AP"] == 0.5  # pooled: recall 1/2 at precision 1


@pytest.mark.parametrize(
    "kw",
    [
        dict(resolution=0.13),
        dict(thickness=0),
        dict(thickness=2.5),
        dict(cd_cap=0.0),
        dict(cd_threshold=-1.0),
        dict(iou_threshold=1.0),
        dict(instance_cd="both"),
        dict(mode="hdmapnet"),
        dict(sweep_thresholds=(0.5, float("nan"))),
        dict(distance_bands=((15.0, 25.0), (20.0, 30.0))),
    ],
)
def test_params_validation(kw):
    # ValueError from the checks; a wrong type (thickness=2.5) is refused by the suite's
    # runtime type checking of irujax (a TypeError) before the checks see it
    with pytest.raises((ValueError, TypeError)):
        metrics.MetricParams(**kw)


def test_result_records_params_and_is_json():
    preds, gts = dataset(2, n=1)
    r = metrics.evaluate(preds, gts, params=metrics.MetricParams(sweep_thresholds=(0.5, 1.5)))
    text = json.dumps(r, allow_nan=False)
    back = json.loads(text)
    assert back["params"]["thickness"] == 5 and back["params"]["patch"]["center_x"] == 40.0
    assert back["params"]["canvas_px"] == {"rows": 400, "cols": 400}
    assert set(back["per_class"]["lane_divider"]["AP_by_threshold"]) == {"1.0", "0.5", "1.5"}


def test_maps_must_be_in_the_sensor_frame():
    gt = random_gt(np.random.default_rng(0))
    world = VectorMap(gt.elements, frame="world")
    with pytest.raises(ValueError, match="sensor frame"):
        metrics.evaluate([gt], [world])
    with pytest.raises(ValueError, match="predictions"):
        metrics.evaluate([gt, gt], [gt])


def test_perturbed_prediction_scores_between_zero_and_one():
    rng = np.random.default_rng(12)
    gt = random_gt(rng)
    pred = perturb(gt, rng)
    r = metrics.evaluate([pred], [gt], params=_params())
    for c in CLASSES:
        assert 0.0 <= r["per_class"][c]["iou"] <= 1.0
        assert r["per_class"][c]["AP"] is None or 0.0 <= r["per_class"][c]["AP"] <= 1.0
