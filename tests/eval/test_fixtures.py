"""The metrics against the oracle fixtures (tests/data/metric_fixtures.json).

- default mode vs ``own_reference_spec.adopted_default`` (and ``one_way_cd_variant``): exact to
  1e-6;
- ``hdmapnet_compat`` vs the ``hdmapnet.thickness_{5,1}px`` blocks: pixel counts and IoU exact,
  CDs within 5e-3 m (HDMapNet's float32 cdist noise), AP at every stored threshold to 1e-6;
- MapTR AP vs the ``maptr.ap`` blocks to 1e-6, and its pair distances;
- the dataset aggregate (all fixtures as one dataset): what follows from the per-fixture oracle
  numbers (pooled pixel counts and CD sums, HDMapNet's count-weighted per-sample AP mean), and
  the default-mode pooled AP against the brute-force reference.

Fixture coordinates are in the patch frame (origin at the patch centre), so they are evaluated
with a patch centred at (0, 0); one test shifts them into the default sensor-frame patch.
"""

import json

import numpy as np
import pytest

from irujax.metrics import evaluation as metrics
from irujax.metrics.rasterize import Patch
from tests.eval.reference import CLASSES, fixture_map, load_fixtures, reference_evaluate

FIX = load_fixtures()
NAMES = [f["name"] for f in FIX["fixtures"]]
CENTRED = Patch(0.0, 0.0, 60.0, 60.0)
HD_THRESHOLDS = tuple(float(t) for t in FIX["meta"]["hdmapnet_params"]["AP_thresholds_m"])
MAPTR_THR = tuple(float(t) for t in FIX["meta"]["maptr_params"]["thresholds_m"])


def _fixture(name):
    return next(f for f in FIX["fixtures"] if f["name"] == name)


def _gt():
    return fixture_map(FIX["gt"])


def _close(a, b, tol):
    if b is None:
        return a is None
    return a is not None and abs(a - b) <= tol


def _check_default(result, ref):
    for c in CLASSES:
        got = result["per_class"][c]
        for k in ("iou", "CD_pred", "CD_label", "AP"):
            assert _close(got[k], ref[c][k], 1e-6), (c, k, got[k], ref[c][k])
        for k in ("num_gt", "num_pred", "num_tp"):
            assert got[k] == ref[c][k], (c, k)
    assert _close(result["mean"]["mIoU"], ref["mean"]["mIoU"], 1e-6)
    assert _close(result["mean"]["mAP"], ref["mean"]["mAP"], 1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_default_mode_matches_adopted_default(name):
    f = _fixture(name)
    r = metrics.evaluate(
        [fixture_map(f["pred"])], [_gt()], params=metrics.MetricParams(patch=CENTRED)
    )
    _check_default(r, f["own_reference_spec"]["adopted_default"])
    json.dumps(r, allow_nan=False)


@pytest.mark.parametrize("name", NAMES)
def test_one_way_variant(name):
    f = _fixture(name)
    params = metrics.MetricParams(patch=CENTRED, instance_cd="one_way")
    r = metrics.evaluate([fixture_map(f["pred"])], [_gt()], params=params)
    _check_default(r, f["own_reference_spec"]["one_way_cd_variant"])


def test_shift_into_sensor_frame_patch_changes_nothing():
    """The default patch (centre (40, 0)) on maps shifted by +40 m gives the centred results."""
    f = _fixture("shift_0.8")
    r = metrics.evaluate(
        [fixture_map(f["pred"], (40.0, 0.0))],
        [fixture_map(FIX["gt"], (40.0, 0.0))],
        params=metrics.MetricParams(),
    )
    _check_default(r, f["own_reference_spec"]["adopted_default"])


@pytest.mark.parametrize("thickness", [5, 1])
@pytest.mark.parametrize("name", NAMES)
def test_hdmapnet_compat(name, thickness):
    f = _fixture(name)
    block = f["hdmapnet"][f"thickness_{thickness}px"]
    params = metrics.MetricParams(
        patch=CENTRED,
        thickness=thickness,
        mode="hdmapnet_compat",
        sweep_thresholds=HD_THRESHOLDS,
        maptr_thresholds=(),
    )
    r = metrics.evaluate([fixture_map(f["pred"])], [_gt()], params=params)
    assert [r["per_class"][c]["pred_pixels"] for c in CLASSES] == block["raster_pixel_counts"][
        "pred"
    ]
    assert [r["per_class"][c]["gt_pixels"] for c in CLASSES] == block["raster_pixel_counts"]["gt"]
    for c in CLASSES:
        got, ref = r["per_class"][c], block["per_class"][c]
        assert got["intersect_pixels"] == ref["intersect_pixels"]
        assert got["union_pixels"] == ref["union_pixels"]
        assert _close(got["iou"], ref["iou"], 1e-6)
        assert got["cd_pred_num_pixels"] == ref["cd_pred_num_pixels"]
        assert got["cd_label_num_pixels"] == ref["cd_label_num_pixels"]
        for k in ("CD_pred", "CD_label", "CD"):
            assert _close(got[k], ref[k], 5e-3), (c, k, got[k], ref[k])
        for t, v in ref["AP"].items():
            assert _close(got["AP_by_threshold"][t], v, 1e-6), (c, t)
        assert got["AP_count"] == ref["AP_count"]
    mean = block["per_class"]["mean"]
    assert _close(r["mean"]["mIoU"], mean["mIoU"], 1e-6)
    assert _close(r["mean"]["mAP_by_threshold"]["1.0"], mean["mAP_at_1.0"], 1e-6)
    code = np.mean([r["mean"]["mAP_by_threshold"][k] for k in ("2.0", "4.0", "6.0")])
    assert _close(float(code), mean["mAP_code_thresholds_2_4_6"], 1e-6)
    paper = np.mean([r["mean"]["mAP_by_threshold"][k] for k in ("0.2", "0.5", "1.0")])
    assert _close(float(paper), mean["mAP_paper_thresholds_0.2_0.5_1.0"], 1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_maptr(name):
    f = _fixture(name)
    params = metrics.MetricParams(patch=CENTRED, maptr_thresholds=MAPTR_THR)
    r = metrics.evaluate([fixture_map(f["pred"])], [_gt()], params=params)["maptr"]
    for t, block in f["maptr"]["ap"].items():
        if t.startswith("mAP"):
            continue
        for c in CLASSES:
            assert _close(r[t][c]["ap"], block[c]["ap"], 1e-6), (t, c)
            assert r[t][c]["num_gts"] == block[c]["num_gts"]
            assert r[t][c]["num_dets"] == block[c]["num_dets"]
        assert _close(r[t]["mAP_over_classes_with_gt"], block["mAP_over_classes_with_gt"], 1e-6)
    params = metrics.MetricParams(patch=CENTRED)  # the default 0.5 / 1.0 / 1.5
    r = metrics.evaluate([fixture_map(f["pred"])], [_gt()], params=params)["maptr"]
    assert _close(r["mAP"], f["maptr"]["ap"]["mAP_0.5_1.0_1.5"], 1e-6)


@pytest.mark.parametrize("name", NAMES)
def test_maptr_pair_distances(name):
    from irujax.metrics import maptr
    from irujax.metrics.rasterize import clip_map

    f = _fixture(name)
    pe = clip_map(fixture_map(f["pred"]), CENTRED)
    ge = clip_map(_gt(), CENTRED)
    for k, c in enumerate(CLASSES):
        p = [maptr.resample(e.parts[0], keep_if_num=True) for e in pe if e.cls_index == k]
        g = [maptr.resample(e.parts[0]) for e in ge if e.cls_index == k]
        ref = np.asarray(f["maptr"]["pairwise_cd_m"][c], np.float64).reshape(len(p), len(g))
        np.testing.assert_allclose(maptr.pairwise_cd(p, g), ref, atol=1e-6)


@pytest.mark.parametrize("thickness", [5, 1])
@pytest.mark.parametrize("name", NAMES)
def test_pairwise_instances(name, thickness):
    """The oracle's instance pairs are the elements rasterised alone.

    HDMapNet's float32 cdist reads identity pairs up to 7.4e-3 m instead of 0, hence the 1e-2
    tolerance on the distances.
    """
    f = _fixture(name)
    params = metrics.MetricParams(patch=CENTRED, thickness=thickness)
    r = metrics.pairwise_instances(fixture_map(f["pred"]), _gt(), params=params)
    ref = f["hdmapnet"][f"thickness_{thickness}px"]["pairwise_instances"]
    for c in CLASSES:
        assert r[c]["pred_ids"] == ref[c]["pred_ids"]
        assert r[c]["gt_ids"] == ref[c]["gt_ids"]
        for k in ("cd_bidirectional_avg", "cd_pred_to_gt", "cd_gt_to_pred"):
            got, want = np.asarray(r[c][k]), np.asarray(ref[c][k])
            if want.size:
                np.testing.assert_allclose(got, want, atol=1e-2)
        if np.asarray(ref[c]["mask_iou"]).size:
            np.testing.assert_allclose(r[c]["mask_iou"], ref[c]["mask_iou"], atol=1e-6)


# ------------------------------------------------------------------------- dataset aggregate


def _all_fixtures():
    return [fixture_map(f["pred"]) for f in FIX["fixtures"]], [_gt() for _ in FIX["fixtures"]]


@pytest.mark.parametrize("thickness", [5, 1])
def test_dataset_aggregate_compat(thickness):
    """Pooled IoU / CD and HDMapNet's per-sample AP mean follow from the per-fixture oracle."""
    preds, gts = _all_fixtures()
    params = metrics.MetricParams(
        patch=CENTRED,
        thickness=thickness,
        mode="hdmapnet_compat",
        sweep_thresholds=HD_THRESHOLDS,
        maptr_thresholds=(),
    )
    r = metrics.evaluate(preds, gts, params=params)
    blocks = [f["hdmapnet"][f"thickness_{thickness}px"]["per_class"] for f in FIX["fixtures"]]
    for c in CLASSES:
        got = r["per_class"][c]
        inter = sum(b[c]["intersect_pixels"] for b in blocks)
        union = sum(b[c]["union_pixels"] for b in blocks)
        assert got["intersect_pixels"] == inter and got["union_pixels"] == union
        assert _close(got["iou"], inter / union, 1e-9)
        spg = sum(b[c]["cd_pred_sum_m"] for b in blocks)
        npg = sum(b[c]["cd_pred_num_pixels"] for b in blocks)
        sgp = sum(b[c]["cd_label_sum_m"] for b in blocks)
        ngp = sum(b[c]["cd_label_num_pixels"] for b in blocks)
        assert got["cd_pred_num_pixels"] == npg and got["cd_label_num_pixels"] == ngp
        assert _close(got["CD_pred"], min(spg / npg, 5.0), 5e-3)
        assert _close(got["CD_label"], min(sgp / ngp, 5.0), 5e-3)
        assert _close(got["CD"], min((spg + sgp) / (npg + ngp), 5.0), 5e-3)
        count = sum(b[c]["AP_count"] for b in blocks)
        assert got["AP_count"] == count
        for t in map(str, HD_THRESHOLDS):
            want = sum(b[c]["AP"][t] * b[c]["AP_count"] for b in blocks) / count
            assert _close(got["AP_by_threshold"][t], want, 2e-6), (c, t)


def test_dataset_aggregate_default_vs_reference():
    preds, gts = _all_fixtures()
    r = metrics.evaluate(
        preds, gts, params=metrics.MetricParams(patch=CENTRED, maptr_thresholds=())
    )
    ref = reference_evaluate(preds, gts, center=(0.0, 0.0), W=60.0, H=60.0, res=0.15, T=5)
    blocks = [f["own_reference_spec"]["adopted_default"] for f in FIX["fixtures"]]
    for c in CLASSES:
        got = r["per_class"][c]
        for k in ("iou", "CD_pred", "CD_label", "CD", "AP"):
            assert _close(got[k], ref[c][k], 1e-9), (c, k, got[k], ref[c][k])
        assert got["num_tp"] == ref[c]["num_tp"] == sum(b[c]["num_tp"] for b in blocks)
        assert got["num_gt"] == sum(b[c]["num_gt"] for b in blocks)
