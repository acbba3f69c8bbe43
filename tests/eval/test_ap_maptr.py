"""Matching and AP building blocks: the adopted rule, HDMapNet's code path, MapTR's."""

from fractions import Fraction

import numpy as np
import pytest

from irujax.metrics import ap, maptr


def _fraction_ap(confidence, is_tp, sample, index, num_gt):
    order = sorted(range(len(confidence)), key=lambda k: (-confidence[k], sample[k], index[k]))
    tp = fp = 0
    curve = []
    for k in order:
        tp += bool(is_tp[k])
        fp += not is_tp[k]
        curve.append((Fraction(tp, tp + fp), Fraction(tp, num_gt)))
    return float(
        sum(
            max([p for p, r in curve if r >= Fraction(j, 10)], default=Fraction(0))
            for j in range(1, 11)
        )
        / 10
    )


@pytest.mark.parametrize("seed", range(6))
def test_ten_point_ap_vs_fractions(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    conf = rng.choice([0.1, 0.3, 0.5, 0.7, 0.9], n)  # many ties: tie-breaking matters
    tp = rng.random(n) < 0.6
    sample = rng.integers(0, 4, n)
    index = np.array([np.sum(sample[:k] == sample[k]) for k in range(n)])
    for num_gt in (int(tp.sum()), int(tp.sum()) + 3, 10, 7):
        if num_gt < tp.sum() or num_gt == 0:
            continue
        assert ap.ten_point_ap(conf, tp, sample, index, num_gt) == pytest.approx(
            _fraction_ap(conf, tp, sample, index, num_gt), abs=1e-12
        )


def test_ten_point_ap_integer_recall_levels():
    # 10 GT, 7 TP in a row: recall exactly 0.7 reaches level 0.7 (in float, 7/10 < 0.7 can bite)
    assert ap.ten_point_ap(
        np.linspace(1, 0.1, 7), np.ones(7, bool), np.zeros(7, int), np.arange(7), 10
    ) == pytest.approx(0.7)
    assert (
        ap.ten_point_ap(np.zeros(0), np.zeros(0, bool), np.zeros(0, int), np.zeros(0, int), 0)
        is None
    )
    assert (
        ap.ten_point_ap(np.zeros(0), np.zeros(0, bool), np.zeros(0, int), np.zeros(0, int), 3)
        == 0.0
    )


def test_match_by_confidence_rules():
    # pred 0 (low conf) and pred 1 (high conf) both want GT 0; pred 1 goes first and takes it,
    # pred 0 falls back to GT 1 (eligible, unmatched).
    cd = np.array([[0.2, 0.6], [0.3, 0.9]])
    iou = np.array([[0.5, 0.2], [0.5, 0.2]])
    m = ap.match_by_confidence(np.array([0.1, 0.9]), cd, iou, cd_threshold=1.0, iou_threshold=0.1)
    np.testing.assert_array_equal(m, [1, 0])
    # strict inequalities: CD == threshold and IoU == gate are not eligible
    m = ap.match_by_confidence(
        np.array([0.5]), np.array([[1.0]]), np.array([[0.5]]), cd_threshold=1.0, iou_threshold=0.1
    )
    assert m[0] == -1
    m = ap.match_by_confidence(
        np.array([0.5]), np.array([[0.5]]), np.array([[0.1]]), cd_threshold=1.0, iou_threshold=0.1
    )
    assert m[0] == -1
    m = ap.match_by_confidence(
        np.array([0.5]), np.array([[0.5]]), np.array([[0.0]]), cd_threshold=1.0, iou_threshold=None
    )
    assert m[0] == 0
    # equal confidences keep input order; equal CDs go to the lowest GT index
    m = ap.match_by_confidence(
        np.array([0.5, 0.5]),
        np.array([[0.4, 0.4], [0.4, 0.4]]),
        np.ones((2, 2)),
        cd_threshold=1.0,
        iou_threshold=0.1,
    )
    np.testing.assert_array_equal(m, [0, 1])


def test_hdmapnet_sample_ap():
    # greedy global minimum ignores confidence: pred 1 (cd 0.3) takes the GT
    cd = np.array([[0.5], [0.3]])
    assert ap.hdmapnet_sample_ap(cd, np.array([0.9, 0.1]), 1.0) == pytest.approx(1.0)
    # ascending sort: the TP at confidence 0.1 comes first (the correct value would be 0.5)
    cd = np.array([[5.0], [0.3]])
    assert ap.hdmapnet_sample_ap(cd, np.array([0.9, 0.1]), 1.0) == pytest.approx(1.0)
    # a TP ranked after an FP in ascending order
    assert ap.hdmapnet_sample_ap(cd, np.array([0.1, 0.9]), 1.0) == pytest.approx(0.5)
    # CD >= threshold never matches; no GT, or no prediction: 0
    assert ap.hdmapnet_sample_ap(np.array([[1.0]]), np.array([0.5]), 1.0) == 0.0
    assert ap.hdmapnet_sample_ap(np.zeros((2, 0)), np.array([0.5, 0.4]), 1.0) == 0.0
    assert ap.hdmapnet_sample_ap(np.zeros((0, 2)), np.zeros(0), 1.0) == 0.0
    # 10 GT, 7 matched: float32 recall 0.7 misses torch's level 0.70000005
    cd = np.full((7, 10), 9.0)
    cd[np.arange(7), np.arange(7)] = 0.1
    got = ap.hdmapnet_sample_ap(cd, np.linspace(0.9, 0.3, 7), 1.0)
    assert got == pytest.approx(0.6, abs=1e-7)
    assert got.dtype == np.float32


def test_maptr_resample_and_lines():
    import shapely

    corner = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    pts = maptr.resample(corner)
    assert pts.shape == (100, 2)
    along = shapely.line_locate_point(shapely.LineString(corner), shapely.points(pts))
    np.testing.assert_allclose(along, np.linspace(0.0, 20.0, 100), atol=1e-9)
    np.testing.assert_array_equal(pts[[0, -1]], corner[[0, -1]])
    hundred = np.c_[np.arange(100.0), np.zeros(100)] ** [1.5, 1]
    assert maptr.resample(hundred, keep_if_num=True) is not None
    np.testing.assert_array_equal(maptr.resample(hundred, keep_if_num=True), hundred)
    assert not np.allclose(maptr.resample(hundred), hundred)
    # a ring split at its start point by the clip is merged back
    parts = [np.array([[0.0, 0.0], [5.0, 0.0]]), np.array([[0.0, 5.0], [0.0, 0.0]])]
    (merged,) = maptr.instance_lines(parts)
    assert len(merged) == 3


def _line(y, x0=0.0, x1=10.0):
    return maptr.resample(np.array([[x0, y], [x1, y]]))


def test_maptr_inclusive_threshold_gate_and_no_fallback():
    gt = [_line(0.0)]
    # a parallel offset of exactly 0.5 m: CD == 0.5, a TP at 0.5 (inclusive)
    cd = maptr.pairwise_cd([_line(0.5)], gt)
    assert cd[0, 0] == 0.5
    tp, fp = maptr.tpfp(np.array([0.9]), cd, 0.5)
    assert tp[0] == 1 and fp[0] == 0
    # 4.5 m apart: the 2 m buffers do not touch, so the pair is gated out whatever the threshold
    cd = maptr.pairwise_cd([_line(4.5)], gt)
    assert cd[0, 0] == maptr.GATED_OUT
    assert maptr.tpfp(np.array([0.9]), cd, 6.0)[1][0] == 1
    # no fallback: both preds prefer GT 0; the second is an FP although GT 1 is within reach
    gts = [_line(0.0), _line(1.2)]
    preds = [_line(0.1), _line(0.3)]
    cd = maptr.pairwise_cd(preds, gts)
    tp, fp = maptr.tpfp(np.array([0.9, 0.8]), cd, 1.5)
    np.testing.assert_array_equal(tp, [1, 0])
    np.testing.assert_array_equal(fp, [0, 1])


def test_maptr_area_ap():
    # TP, FP, TP with 2 GT: recall (.5, .5, 1), precision (1, .5, 2/3) -> 0.5 * 1 + 0.5 * 2/3
    got = maptr.area_ap(np.array([1, 0, 1]), np.array([0, 1, 0]), np.array([0.9, 0.8, 0.7]), 2)
    assert got == pytest.approx(0.5 + 1 / 3, abs=1e-6)
    # no detection: 0; missing_L2-like: 3 TP of 4 GT -> 0.75 (10-point AP would say 0.7)
    assert maptr.area_ap(np.zeros(0), np.zeros(0), np.zeros(0), 3) == 0.0
    assert maptr.area_ap(np.ones(3), np.zeros(3), np.array([0.9, 0.8, 0.7]), 4) == pytest.approx(
        0.75
    )


def test_maptr_chamfer_ap_no_gt_is_null():
    out = maptr.chamfer_ap(
        [([np.array([[0.0, 0.0], [1.0, 0.0]])], np.array([0.5]), [])], [0.5, 1.0]
    )
    assert out["0.5"] == {"ap": None, "num_gts": 0, "num_dets": 1}
