"""Seeded random GT / prediction maps for the metric tests (sensor frame, default patch)."""

import dataclasses

import numpy as np

from irujax.types import MapElement, VectorMap


def random_gt(
    rng: np.random.Generator, *, center=(40.0, 0.0), half=30.0, n_div=4, n_stop=2, n_cross=2
) -> VectorMap:
    """Dividers (2-4 vertices, some leave the patch), stop lines, rotated-rectangle crossings."""
    cx, cy = center
    els = []
    for k in range(n_div):
        p0 = rng.uniform(-half * 0.9, half * 0.9, 2)
        ang = rng.uniform(0, np.pi)
        L = rng.uniform(8, 35)
        nv = int(rng.integers(2, 5))
        t = np.linspace(0, L, nv)
        bend = rng.normal(0, 0.8, nv)
        d = np.array([np.cos(ang), np.sin(ang)])
        nrm = np.array([-d[1], d[0]])
        pts = p0 + t[:, None] * d + bend[:, None] * nrm
        els.append(MapElement("lane_divider", pts + [cx, cy], element_id=f"L{k}"))
    for k in range(n_stop):
        p0 = rng.uniform(-half * 0.8, half * 0.8, 2)
        ang = rng.uniform(0, np.pi)
        L = rng.uniform(3, 9)
        pts = np.stack([p0, p0 + L * np.array([np.cos(ang), np.sin(ang)])])
        els.append(MapElement("stop_line", pts + [cx, cy], element_id=f"S{k}"))
    for k in range(n_cross):
        c0 = rng.uniform(-half * 0.8, half * 0.8, 2)
        ang = rng.uniform(0, np.pi)
        w, h = rng.uniform(3, 5), rng.uniform(8, 16)
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        box = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2
        els.append(MapElement("ped_crossing", c0 + box @ R.T + [cx, cy], element_id=f"C{k}"))
    return VectorMap(els)


def perturb(
    gt: VectorMap, rng: np.random.Generator, *, p_drop=0.2, max_shift=1.2, n_false=2
) -> VectorMap:
    """A prediction made from a GT map, with distinct random confidences.

    GT elements shifted by up to ``max_shift`` m, some dropped, some cut to fragments, plus
    false positives.
    """
    els = []
    for e in gt.elements:
        if rng.random() < p_drop:
            continue
        pts = e.xy + rng.uniform(-max_shift, max_shift, 2) / np.sqrt(2)
        if not e.is_polygon and rng.random() < 0.2:  # a fragment
            pts = np.stack([pts[0], pts[0] + 0.45 * (pts[-1] - pts[0])])
        els.append(dataclasses.replace(e, points=pts, source="fusion"))
    fake = random_gt(rng, n_div=n_false, n_stop=1, n_cross=1)
    els.extend(
        dataclasses.replace(e, element_id="F" + e.element_id, source="fusion")
        for e in fake.elements
    )
    conf = rng.uniform(0.05, 0.95, len(els))  # distinct (almost surely), across samples too
    els = [dataclasses.replace(e, confidence=float(c)) for e, c in zip(els, conf, strict=True)]
    return VectorMap(els)


def dataset(seed: int, n: int = 3):
    rng = np.random.default_rng(seed)
    gts = [random_gt(rng) for _ in range(n)]
    preds = [perturb(g, rng) for g in gts]
    return preds, gts
