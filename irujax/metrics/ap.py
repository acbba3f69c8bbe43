"""Instance matching and average precision: the adopted rule and HDMapNet's code.

Adopted default (``match_by_confidence`` + ``ten_point_ap``):

1. Per sample and class, predictions are visited in descending confidence (stable: ties keep
   input order). A GT ``j`` is eligible for prediction ``i`` when it is unmatched,
   ``CD_ij < cd_threshold`` and ``IoU_ij > iou_threshold`` (both strict). The prediction takes
   the eligible GT of smallest CD (ties: lowest index) and is a TP; otherwise it is an FP.
2. The predictions of the whole dataset form one curve, sorted by descending confidence, ties
   by sample index then prediction index.
3. ``AP = (1/10) sum_{k=1..10} p(k/10)`` with ``p(r)`` the largest precision at a recall
   ``>= r`` (0 if never reached); recall is compared in integers, ``10 TP >= k N_gt``.
   Undefined (None) when the class has no GT.

HDMapNet compatibility (``hdmapnet_sample_ap``) replicates ``evaluation/AP.py`` at commit
7911227: greedy matching on the global minimum of the capped float32 CD matrix (confidence
plays no part), the curve sorted by confidence *ascending* (the bug; docs/metrics.md), float32
precision and recall, precision smoothed to the running maximum on its right, and ten recall
levels from ``torch.linspace(0.1, 1, 10)`` in float32. Its AP is per sample; the caller
averages over the (sample, class) pairs that have any instance.
"""

import numpy as np

_F32 = np.float32


def match_by_confidence(
    confidence: np.ndarray,
    cd: np.ndarray,
    iou: np.ndarray,
    *,
    cd_threshold: float,
    iou_threshold: float | None,
) -> np.ndarray:
    """The adopted matching of one sample and class; returns the matched GT per prediction.

    Args:
      confidence: (n,) prediction confidences.
      cd: (n, m) instance CDs in metres (``inf`` where not computed because the pair cannot
        qualify).
      iou: (n, m) instance-mask IoUs.
      cd_threshold: TP iff ``CD < cd_threshold`` ...
      iou_threshold: ... and ``IoU > iou_threshold`` (None: no IoU gate).

    Returns:
      (n,) int64, the index of the matched GT, or -1 for a false positive.

    >>> match_by_confidence(np.array([0.2, 0.9]), np.array([[0.1], [0.5]]),
    ...                     np.array([[0.9], [0.3]]), cd_threshold=1.0, iou_threshold=0.1)
    array([-1,  0])
    """
    n, m = cd.shape
    matched = np.full(n, -1, np.int64)
    taken = np.zeros(m, bool)
    for i in np.argsort(-np.asarray(confidence, np.float64), kind="stable"):
        ok = ~taken & (cd[i] < cd_threshold)
        if iou_threshold is not None:
            ok &= iou[i] > iou_threshold
        if ok.any():
            cand = np.flatnonzero(ok)
            j = int(cand[np.argmin(cd[i, cand])])  # first minimum: lowest index on ties
            matched[i] = j
            taken[j] = True
    return matched


def ten_point_ap(
    confidence: np.ndarray,
    is_tp: np.ndarray,
    sample_index: np.ndarray,
    pred_index: np.ndarray,
    num_gt: int,
) -> float | None:
    """Dataset-pooled 10-point interpolated AP.

    Args:
      confidence: (K,) confidences of every prediction of the class in the dataset.
      is_tp: (K,) bool, the TP flags from per-sample matching.
      sample_index: (K,) sample of each prediction (tie-break 1).
      pred_index: (K,) index of the prediction in its sample (tie-break 2).
      num_gt: GT instances of the class in the dataset.

    Returns:
      AP in [0, 1], or None when ``num_gt == 0``.

    >>> ten_point_ap(np.array([0.9, 0.8]), np.array([False, True]), np.zeros(2, int),
    ...              np.arange(2), 1)
    0.5
    """
    if num_gt == 0:
        return None
    if len(confidence) == 0:
        return 0.0
    order = np.lexsort(
        (np.asarray(pred_index), np.asarray(sample_index), -np.asarray(confidence, np.float64))
    )
    flags = np.asarray(is_tp, bool)[order]
    tp = np.cumsum(flags).astype(np.int64)
    fp = np.cumsum(~flags).astype(np.int64)
    precision = tp / (tp + fp)
    total = 0.0
    for k in range(1, 11):
        reached = 10 * tp >= k * num_gt
        if reached.any():
            total += float(precision[reached].max())
    return total / 10.0


def torch_linspace_recalls() -> np.ndarray:
    """``torch.linspace(0.1, 1, 10)`` (float32, CPU) as HDMapNet's ``SAMPLED_RECALLS``.

    PyTorch's CPU kernel computes ``start + step * i`` for the first half and
    ``end - step * (steps - i - 1)`` for the second, with ``step = (end - start) / 9`` in
    float32, so level 0.7 comes out as 0.70000005 and a float32 recall of exactly 7/10 does not
    reach it.

    >>> [round(float(r), 8) for r in torch_linspace_recalls()][5:8]
    [0.60000002, 0.70000005, 0.80000001]
    """
    start, end, steps = _F32(0.1), _F32(1.0), 10
    step = (end - start) / _F32(steps - 1)
    half = steps // 2
    vals = [
        start + step * _F32(i) if i < half else end - step * _F32(steps - i - 1)
        for i in range(steps)
    ]
    return np.array(vals, dtype=_F32)


HDMAPNET_SAMPLED_RECALLS = torch_linspace_recalls()


def hdmapnet_sample_ap(
    cd: np.ndarray,
    confidence: np.ndarray,
    threshold: float,
    sampled_recalls: np.ndarray = HDMAPNET_SAMPLED_RECALLS,
) -> np.float32:
    """AP of one sample and class exactly as HDMapNet's ``single_instance_line_AP`` (one threshold).

    Args:
      cd: (n, m) bidirectional-mean instance CDs in metres (uncapped; capped at ``threshold``
        and rounded to float32 here, as HDMapNet's CD matrix is).
      confidence: (n,) prediction confidences (rounded to float32, as ``torch.tensor`` does).
      threshold: the CD threshold.
      sampled_recalls: float32 recall levels.

    Returns:
      float32 AP of this sample (0 when there is no prediction, or no GT).
    """
    n, m = cd.shape
    thr = _F32(threshold)
    conf = np.asarray(confidence, np.float64).astype(_F32)
    mat = np.minimum(np.asarray(cd, np.float64), float(threshold)).astype(_F32)
    entries: list[tuple[np.float32, bool]] = []  # (confidence, matched) in HDMapNet's list order
    pred_taken = np.zeros(n, bool)
    if n > 0 and m > 0:
        while True:
            flat = int(np.argmin(mat))  # first minimum, row-major (torch.argmin)
            i, j = divmod(flat, m)
            if mat[i, j] >= thr:
                break
            entries.append((conf[i], True))
            pred_taken[i] = True
            mat[i, :] = thr
            mat[:, j] = thr
    for i in range(n):
        if not pred_taken[i]:
            entries.append((conf[i], False))
    if not entries:
        return _F32(0.0)
    entries.sort(key=lambda e: e[0])  # ascending and stable, as Python's sorted() in AP.py
    flags = np.array([e[1] for e in entries], bool)
    tp = np.cumsum(flags).astype(_F32)
    fp = np.cumsum(~flags).astype(_F32)
    precision = tp / (tp + fp)
    if m == 0:
        return _F32(0.0)  # recall = TP / 0 is NaN, which never reaches a level
    recall = tp / _F32(m)
    acc = _F32(0.0)
    for r in sampled_recalls:
        reached = recall >= r
        if reached.any():
            acc = _F32(acc + precision[reached].max())  # smoothed precision at the first index
    return _F32(acc / _F32(len(sampled_recalls)))
