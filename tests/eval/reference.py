"""Slow, obviously correct references for the metrics (float64, brute force, exact fractions).

Independent of ``eval``'s code paths: its own shift/clip/pixel mapping (shapely + the formula
written out), one fresh OpenCV canvas per instance, full ``cdist`` distance matrices instead of
KD-trees and pruning, boolean-mask IoU, matching by plain loops, and PR curves in
``fractions.Fraction`` so that the recall levels are compared exactly.
"""

import json
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import shapely
from scipy.spatial.distance import cdist

from irujax.types import MapElement, VectorMap

CLASSES = ("lane_divider", "stop_line", "ped_crossing")
FIXTURES = Path(__file__).resolve().parent.parent / "data" / "metric_fixtures.json"


def load_fixtures() -> dict:
    return json.loads(FIXTURES.read_text())


def fixture_map(elems: list[dict], shift: tuple[float, float] = (0.0, 0.0)) -> VectorMap:
    """A VectorMap of fixture elements; polygons stored unclosed (the MapElement convention)."""
    out = []
    for e in elems:
        pts = np.asarray(e["pts"], np.float64)
        if e["cls"] == "ped_crossing" and np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
        out.append(
            MapElement(
                e["cls"],
                pts + np.asarray(shift),
                confidence=e.get("confidence", 1.0),
                element_id=e["id"],
            )
        )
    return VectorMap(out)


def _instances(vmap: VectorMap, center, W, H, res, T):
    """[(class_index, confidence, mask (Ch, Cw) bool)] of the elements in the patch."""
    ch, cw = int(round(H / res)), int(round(W / res))
    clip = shapely.box(-W / 2, -H / 2, W / 2, H / 2)
    out = []
    for e in vmap.elements:
        xy = e.xy - np.asarray(center)
        if e.is_polygon:
            if len({tuple(p) for p in xy}) < 3:
                continue
            if not np.array_equal(xy[0], xy[-1]):
                xy = np.vstack([xy, xy[:1]])
        elif len(xy) < 2:
            continue
        g = shapely.intersection(shapely.LineString(xy), clip)
        parts = (
            [g]
            if g.geom_type == "LineString"
            else [q for q in getattr(g, "geoms", []) if q.geom_type == "LineString"]
        )
        parts = [q for q in parts if not q.is_empty and q.length > 0]
        if not parts:
            continue
        canvas = np.zeros((ch, cw), np.uint8)
        for q in parts:
            c = np.asarray(q.coords)
            col = np.trunc((c[:, 0] + W / 2) * (cw / W)).astype(np.int32)
            row = np.trunc((c[:, 1] + H / 2) * (ch / H)).astype(np.int32)
            cv2.polylines(canvas, [np.stack([col, row], -1)], False, 1, T)
        out.append((CLASSES.index(e.cls.name.lower()), e.confidence, canvas.astype(bool)))
    return out


def _cloud(mask):
    r, c = np.nonzero(mask)
    return np.stack([r, c], -1).astype(np.float64)


def reference_evaluate(
    preds, gts, *, center, W, H, res, T, cd_thr=1.0, iou_thr=0.1, one_way=False, cap=5.0
):
    """Default-mode per-class iou, CD_pred, CD_label, CD, AP, num_tp."""
    acc = {c: dict(I=0, U=0, spg=0.0, npg=0, sgp=0.0, ngp=0, recs=[], ngt=0) for c in range(3)}
    for s, (pm, gm) in enumerate(zip(preds, gts, strict=True)):
        pi = _instances(pm, center, W, H, res, T)
        gi = _instances(gm, center, W, H, res, T)
        for c in range(3):
            P = [x for x in pi if x[0] == c]
            G = [x for x in gi if x[0] == c]
            shape = (int(round(H / res)), int(round(W / res)))
            pm_c = np.zeros(shape, bool)
            gm_c = np.zeros(shape, bool)
            for x in P:
                pm_c |= x[2]
            for x in G:
                gm_c |= x[2]
            a = acc[c]
            a["I"] += int((pm_c & gm_c).sum())
            a["U"] += int((pm_c | gm_c).sum())
            A, B = _cloud(pm_c), _cloud(gm_c)
            if len(A) and len(B):
                D = cdist(A, B) * res
                a["spg"] += D.min(1).sum()
                a["npg"] += len(A)
                a["sgp"] += D.min(0).sum()
                a["ngp"] += len(B)
            elif len(A):
                a["spg"] += cap * len(A)
                a["npg"] += len(A)
            elif len(B):
                a["sgp"] += cap * len(B)
                a["ngp"] += len(B)
            # instance matching
            n, m = len(P), len(G)
            cd = np.zeros((n, m))
            iou = np.zeros((n, m))
            for i in range(n):
                for j in range(m):
                    D = cdist(_cloud(P[i][2]), _cloud(G[j][2])) * res
                    pg, gp = D.min(1).mean(), D.min(0).mean()
                    cd[i, j] = pg if one_way else (pg + gp) / 2
                    iou[i, j] = (P[i][2] & G[j][2]).sum() / (P[i][2] | G[j][2]).sum()
            order = sorted(range(n), key=lambda i: -P[i][1])
            taken = set()
            for i in order:
                elig = [
                    j
                    for j in range(m)
                    if j not in taken
                    and cd[i, j] < cd_thr
                    and (iou_thr is None or iou[i, j] > iou_thr)
                ]
                tp = bool(elig)
                if tp:
                    taken.add(min(elig, key=lambda j: (cd[i, j], j)))
                a["recs"].append((P[i][1], s, i, tp))
            a["ngt"] += m
    out = {}
    for c in range(3):
        a = acc[c]
        recs = sorted(a["recs"], key=lambda r: (-r[0], r[1], r[2]))
        ap = None
        if a["ngt"]:
            tp = fp = 0
            curve = []
            for r in recs:
                tp += r[3]
                fp += not r[3]
                curve.append((Fraction(tp, tp + fp), Fraction(tp, a["ngt"])))
            ap = float(
                sum(
                    max([p for p, rc in curve if rc >= Fraction(k, 10)], default=Fraction(0))
                    for k in range(1, 11)
                )
                / 10
            )
        out[CLASSES[c]] = {
            "iou": a["I"] / a["U"] if a["U"] else None,
            "CD_pred": min(a["spg"] / a["npg"], cap) if a["npg"] else None,
            "CD_label": min(a["sgp"] / a["ngp"], cap) if a["ngp"] else None,
            "CD": min((a["spg"] + a["sgp"]) / (a["npg"] + a["ngp"]), cap)
            if a["npg"] + a["ngp"]
            else None,
            "AP": ap,
            "num_tp": sum(r[3] for r in recs),
            "num_gt": a["ngt"],
            "num_pred": len(recs),
        }
    return out
