"""MapTR-style Chamfer AP on vectors, as hustvl/MapTR @ a6872d8 computes it.

Per class:

- Every instance is resampled to 100 points equally spaced in arc length, both ends included
  (``LineString.interpolate`` at ``linspace(0, length, 100)``); a polygon is its closed ring. As
  in MapTR's ``get_cls_results``, a prediction that already has exactly 100 vertices is taken as
  it is, while GT is always resampled.
- A (prediction, GT) pair is scored only if the two resampled lines, buffered by 2 m with flat
  caps and mitre joins, intersect; its distance is then the bidirectional mean of nearest
  point-to-point distances between the two 100-point sets (float64). Other pairs never match.
- Per sample, predictions in descending score take their single best-CD GT; TP iff
  ``CD <= threshold`` (inclusive) and that GT is still free; otherwise FP, with no fallback to
  the second-best GT.
- The curve is pooled over the dataset (descending score) and AP is the area under its
  monotone precision envelope (VOC "area": recall padded with 0 and 1, precision with 0 and 0),
  in float32 as MapTR's ``average_precision``.

Deviations, on purpose: sorts are stable (MapTR's ``np.argsort`` is not, so MapTR's order of
equal scores is arbitrary); a class without GT gets AP None (MapTR reports 0).

Instances are the patch-clipped elements; a clip that splits an element gives one MapTR
instance per piece (after ``shapely.line_merge``), the way MapTR builds its own GT from a map.
"""

from collections.abc import Sequence

import numpy as np
import shapely
from scipy.spatial.distance import cdist

NUM_SAMPLE_POINTS = 100
"""MapTR's ``num_fixed_sample_pts``."""
BUFFER_M = 2.0
"""MapTR's ``linewidth`` buffer gate, metres."""
GATED_OUT = 100.0
"""Distance reported for pairs the buffer gate rejects (MapTR stores a score of -100)."""


def resample(
    xy: np.ndarray, num: int = NUM_SAMPLE_POINTS, *, keep_if_num: bool = False
) -> np.ndarray:
    """``num`` points equally spaced in arc length along the polyline ``xy``, ends included.

    >>> resample(np.array([[0.0, 0.0], [3.0, 0.0]]), 4)
    array([[0., 0.],
           [1., 0.],
           [2., 0.],
           [3., 0.]])
    """
    xy = np.asarray(xy, np.float64)
    if keep_if_num and len(xy) == num:
        return xy
    line = shapely.LineString(xy)
    d = np.linspace(0.0, line.length, num)
    return shapely.get_coordinates(shapely.line_interpolate_point(line, d))


def instance_lines(parts: Sequence[np.ndarray]) -> list[np.ndarray]:
    """The MapTR instances of one clipped element: its pieces, merged where they join."""
    if len(parts) == 1:
        return [np.asarray(parts[0], np.float64)]
    merged = shapely.line_merge(shapely.MultiLineString([np.asarray(p) for p in parts]))
    geoms = [merged] if merged.geom_type == "LineString" else list(merged.geoms)
    return [np.asarray(g.coords, np.float64)[:, :2] for g in geoms if g.length > 0]


def pairwise_cd(pred: Sequence[np.ndarray], gt: Sequence[np.ndarray]) -> np.ndarray:
    """(n, m) MapTR distances between resampled predictions and GT; ``GATED_OUT`` if gated out.

    Mirrors ``custom_polyline_score``: the score is ``-(mean_b d(b,P) + mean_a d(a,G)) / 2``
    for gated pairs and -100 otherwise; this returns its negation.
    """
    n, m = len(pred), len(gt)
    out = np.full((n, m), GATED_OUT)
    if n == 0 or m == 0:
        return out
    buf = dict(cap_style="flat", join_style="mitre")
    pb = shapely.buffer([shapely.LineString(p) for p in pred], BUFFER_M, **buf)
    gb = shapely.buffer([shapely.LineString(g) for g in gt], BUFFER_M, **buf)
    gate = shapely.intersects(pb[:, None], gb[None, :])
    for i, j in zip(*np.nonzero(gate), strict=True):
        d = cdist(pred[i], gt[j], "euclidean")
        valid_ab = d.min(-1).mean()
        valid_ba = d.min(-2).mean()
        out[i, j] = (valid_ba + valid_ab) / 2
    return out


def tpfp(scores: np.ndarray, cd: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """MapTR's ``custom_tpfp_gen`` for one sample: float32 (tp, fp) flags per prediction."""
    n, m = cd.shape
    tp = np.zeros(n, np.float32)
    fp = np.zeros(n, np.float32)
    if m == 0:
        fp[...] = 1
        return tp, fp
    if n == 0:
        return tp, fp
    score = -cd  # MapTR's matrix; gated-out pairs are -100
    best = score.max(axis=1)
    best_gt = score.argmax(axis=1)
    covered = np.zeros(m, bool)
    for i in np.argsort(-np.asarray(scores, np.float64), kind="stable"):
        if best[i] >= -threshold:
            if not covered[best_gt[i]]:
                covered[best_gt[i]] = True
                tp[i] = 1
            else:
                fp[i] = 1
        else:
            fp[i] = 1
    return tp, fp


def area_ap(tp: np.ndarray, fp: np.ndarray, scores: np.ndarray, num_gts: int) -> float:
    """MapTR's pooled curve and VOC-area AP (``eval_map`` + ``average_precision``), float32."""
    order = np.argsort(-np.asarray(scores, np.float64), kind="stable")
    tp = np.cumsum(np.asarray(tp, np.float32)[order], dtype=np.float32)
    fp = np.cumsum(np.asarray(fp, np.float32)[order], dtype=np.float32)
    eps = np.finfo(np.float32).eps
    recalls = tp / np.float32(max(num_gts, eps))
    precisions = tp / np.maximum(tp + fp, eps)
    mrec = np.concatenate([[0.0], recalls, [1.0]]).astype(np.float32)
    mpre = np.concatenate([[0.0], precisions, [0.0]]).astype(np.float32)
    for i in range(len(mpre) - 1, 0, -1):
        mpre[i - 1] = max(mpre[i - 1], mpre[i])
    ind = np.flatnonzero(mrec[1:] != mrec[:-1])
    return float(np.sum((mrec[ind + 1] - mrec[ind]) * mpre[ind + 1], dtype=np.float32))


def chamfer_ap(
    samples: Sequence[tuple[Sequence[np.ndarray], np.ndarray, Sequence[np.ndarray]]],
    thresholds: Sequence[float],
) -> dict[str, dict]:
    """MapTR AP of one class over a dataset, at each threshold.

    Args:
      samples: per sample ``(pred_lines, pred_scores, gt_lines)``: raw (P, 2) vertex arrays of
        the class's instances (resampled here), and the (n,) scores.
      thresholds: CD thresholds in metres (TP iff CD <= threshold).

    Returns:
      ``{str(threshold): {"ap": float | None, "num_gts": int, "num_dets": int}}``.
    """
    pairs = []
    num_gts = num_dets = 0
    for pred_lines, scores, gt_lines in samples:
        p = [resample(x, keep_if_num=True) for x in pred_lines]
        g = [resample(x) for x in gt_lines]
        pairs.append((np.asarray(scores, np.float64), pairwise_cd(p, g)))
        num_gts += len(g)
        num_dets += len(p)
    out = {}
    for thr in thresholds:
        tps, fps, scs = [], [], []
        for scores, cd in pairs:
            tp, fp = tpfp(scores, cd, float(thr))
            tps.append(tp)
            fps.append(fp)
            scs.append(scores)
        ap = None
        if num_gts > 0:
            ap = area_ap(np.concatenate(tps), np.concatenate(fps), np.concatenate(scs), num_gts)
        out[threshold_key(thr)] = {"ap": ap, "num_gts": num_gts, "num_dets": num_dets}
    return out


def threshold_key(thr: float) -> str:
    """The JSON key of a threshold: ``str(float(thr))`` ("0.5", "1.0", "2.0")."""
    return str(float(thr))
