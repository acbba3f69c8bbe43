"""HD-map metrics of irujax: semantic IoU, Chamfer distance, instance AP, MapTR AP, distance bands.

Implements the evaluation (the adopted default mode and ``hdmapnet_compat``) on
``irujax.types.VectorMap`` s in the sensor frame. One call does everything::

    from irujax.metrics import evaluation as metrics
    result = metrics.evaluate([pred_map], [gt_map], params=metrics.MetricParams())
    result["mean"]["mIoU"], result["per_class"]["stop_line"]["AP"]

Pipeline per sample (host-side NumPy / OpenCV / SciPy; rasterising is not differentiable):

1. Shift both maps so that the patch centre (default (40, 0)) is the origin and clip every
   element to the W x H patch; a clipped element stays one instance (``irujax.metrics.rasterize``).
2. Map vertices to pixels exactly as HDMapNet (float64, ``* Cw/W``, truncate) and rasterise
   with ``cv2.polylines`` at thickness T (default 5, a 7-px band); crossings are closed
   outlines (``fill_polygons`` fills them as well).
3. Semantic IoU per class: intersections and unions summed over the dataset, then divided.
4. Semantic CD per class: exact float64 nearest-pixel distances pooled over the dataset
   (``CD_pred`` pred->GT, the headline; ``CD_label``; ``CD``), with the 5 m cap and the
   empty-set rules (an empty side costs the cap).
5. Instance AP (default): instances rasterised alone; TP iff bidirectional-mean CD < 1.0 m AND
   mask IoU > 0.1; confidence-descending matching to the best eligible unmatched GT; one
   dataset-pooled PR curve per class; 10-point AP (``irujax.metrics.ap``). ``hdmapnet_compat`` replaces
   this with HDMapNet's code path (shared uint8 id raster, greedy global-min matching,
   ascending-confidence curve, per-sample AP averaged).
6. MapTR Chamfer AP on vectors at 0.5 / 1.0 / 1.5 m (``irujax.metrics.maptr``), as a secondary metric.
7. IoU per distance band (planar range from the sensor, paper Table 5; ``irujax.metrics.bands``), and,
   when ground points are given, ground-point density per band.

Every undefined value is ``None`` (JSON null), never NaN.
"""

import dataclasses
import logging
import math
from collections.abc import Sequence
from typing import SupportsFloat

import numpy as np

from irujax.metrics import ap as ap_lib
from irujax.metrics import bands as bands_lib
from irujax.metrics import maptr as maptr_lib
from irujax.metrics.distance import PixelCloud, instance_chamfer, mask_iou
from irujax.metrics.rasterize import (
    METRIC_CLASSES,
    Patch,
    canvas_shape,
    clip_map,
    hdmapnet_id_rasters,
    rasterize_instances,
    semantic_masks,
)
from irujax.types import CLASS_NAMES, FRAME_LIDAR, VectorMap

log = logging.getLogger(__name__)

MODES = ("default", "hdmapnet_compat")
INSTANCE_CD_MODES = ("bidirectional", "one_way")

HDMAPNET_CODE_THRESHOLDS: tuple[float, ...] = (2.0, 4.0, 6.0)
"""AP thresholds of HDMapNet's ``evaluate_json.py``."""
HDMAPNET_PAPER_THRESHOLDS: tuple[float, ...] = (0.2, 0.5, 1.0)
"""AP thresholds stated in the HDMapNet paper (HDMapNet issue #24)."""
MAPTR_THRESHOLDS: tuple[float, ...] = (0.5, 1.0, 1.5)
"""MapTR's Chamfer thresholds."""

CLASS_KEYS: tuple[str, ...] = tuple(CLASS_NAMES[c] for c in METRIC_CLASSES)
"""Result keys of the evaluated classes, in evaluation order."""


def _num(v, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"MetricParams.{name} must be a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"MetricParams.{name} must be finite, got {v}")
    return v


def _thresholds(values, name: str) -> tuple[float, ...]:
    out = tuple(_num(v, name) for v in values)
    if any(v <= 0 for v in out):
        raise ValueError(f"MetricParams.{name} must be > 0, got {out}")
    return out


@dataclasses.dataclass(frozen=True)
class MetricParams:
    """Everything that defines the metrics; written next to every result.

    Attributes:
      patch: the evaluated rectangle of the sensor frame (default 60 x 60 m centred at (40, 0)).
      resolution: metres per pixel (default 0.15); the patch must be whole pixels.
      thickness: ``cv2.polylines`` thickness in pixels (default 5, which draws a 7-px band).
        IoU and CD depend strongly on it; always report it.
      fill_polygons: also fill crossing interiors (default False: closed outlines).
      cd_cap: tau, the cap in metres of the semantic CDs and the per-point cost of an empty
        side (default 5).
      cd_threshold: instance-CD threshold of the headline AP, metres (TP iff CD < it).
      iou_threshold: instance-mask IoU gate (TP iff IoU > it); None disables the gate. Not
        used by ``hdmapnet_compat``, whose code has none.
      instance_cd: ``"bidirectional"`` (mean of both directions, the default) or ``"one_way"``
        (pred -> GT only) instance CD for the TP rule. ``hdmapnet_compat`` is bidirectional.
      sweep_thresholds: extra AP thresholds, e.g. ``MAPTR_THRESHOLDS`` or
        ``HDMAPNET_PAPER_THRESHOLDS``; AP is reported at each and their mean is given.
      mode: ``"default"`` (the adopted spec) or ``"hdmapnet_compat"`` (HDMapNet's code).
      maptr_thresholds: MapTR Chamfer-AP thresholds (inclusive); () switches MapTR AP off.
      distance_bands: (lo, hi) bands of planar range from the sensor origin, metres.
    """

    patch: Patch = Patch()
    resolution: float = 0.15
    thickness: int = 5
    fill_polygons: bool = False
    cd_cap: float = 5.0
    cd_threshold: float = 1.0
    iou_threshold: float | None = 0.1
    instance_cd: str = "bidirectional"
    sweep_thresholds: tuple[float, ...] = ()
    mode: str = "default"
    maptr_thresholds: tuple[float, ...] = MAPTR_THRESHOLDS
    distance_bands: tuple[tuple[float, float], ...] = bands_lib.DISTANCE_BANDS

    def __post_init__(self):
        set_ = object.__setattr__
        if not isinstance(self.patch, Patch):
            raise ValueError(f"MetricParams.patch must be a Patch, got {self.patch!r}")
        set_(self, "resolution", _num(self.resolution, "resolution"))
        canvas_shape(self.patch, self.resolution)  # validates whole pixels
        if (
            isinstance(self.thickness, bool)
            or int(self.thickness) != self.thickness
            or not 1 <= self.thickness <= 255
        ):
            raise ValueError(
                f"MetricParams.thickness must be an integer in [1, 255], got {self.thickness!r}"
            )
        set_(self, "thickness", int(self.thickness))
        set_(self, "fill_polygons", bool(self.fill_polygons))
        set_(self, "cd_cap", _thresholds([self.cd_cap], "cd_cap")[0])
        set_(self, "cd_threshold", _thresholds([self.cd_threshold], "cd_threshold")[0])
        if self.iou_threshold is not None:
            v = _num(self.iou_threshold, "iou_threshold")
            if not 0.0 <= v < 1.0:
                raise ValueError(f"MetricParams.iou_threshold must be in [0, 1) or None, got {v}")
            set_(self, "iou_threshold", v)
        if self.instance_cd not in INSTANCE_CD_MODES:
            raise ValueError(
                f"MetricParams.instance_cd must be one of {INSTANCE_CD_MODES}, "
                f"got {self.instance_cd!r}"
            )
        if self.mode not in MODES:
            raise ValueError(f"MetricParams.mode must be one of {MODES}, got {self.mode!r}")
        set_(self, "sweep_thresholds", _thresholds(self.sweep_thresholds, "sweep_thresholds"))
        set_(self, "maptr_thresholds", _thresholds(self.maptr_thresholds, "maptr_thresholds"))
        set_(self, "distance_bands", bands_lib.validate_bands(self.distance_bands))

    @property
    def ap_thresholds(self) -> tuple[float, ...]:
        """``cd_threshold`` followed by the sweep thresholds, without repeats."""
        return tuple(dict.fromkeys((self.cd_threshold, *self.sweep_thresholds)))

    @property
    def canvas(self) -> tuple[int, int]:
        """(rows, columns) of the canvas."""
        return canvas_shape(self.patch, self.resolution)

    def to_dict(self) -> dict:
        """JSON-able parameters (tuples as lists)."""
        from irujax.config import to_dict

        d = to_dict(self)
        d["canvas_px"] = {"rows": self.canvas[0], "cols": self.canvas[1]}
        return d


def _mean_defined(values) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def _ratio(num: SupportsFloat, den: SupportsFloat) -> float | None:
    return float(num) / float(den) if den else None


def _capped(num: SupportsFloat, den: SupportsFloat, cap: float) -> float | None:
    r = _ratio(num, den)
    return None if r is None else min(r, cap)


key = maptr_lib.threshold_key


# --------------------------------------------------------------------------------------------
# Instance pair matrices
# --------------------------------------------------------------------------------------------


def _pair_matrices(
    preds: Sequence[PixelCloud],
    gts: Sequence[PixelCloud],
    *,
    resolution: float,
    prune_at: float | None,
    iou_gate: float | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(d_pg, d_gp, iou) matrices between instance pixel clouds.

    With ``prune_at`` set, pairs whose bounding boxes are ``>= prune_at`` metres apart, and
    (with ``iou_gate``) pairs whose IoU is ``<= iou_gate``, cannot be TPs and get ``inf``
    distances without computing them (the box gap is a lower bound of every CD).
    """
    n, m = len(preds), len(gts)
    d_pg = np.full((n, m), np.inf)
    d_gp = np.full((n, m), np.inf)
    iou = np.zeros((n, m))
    for i, p in enumerate(preds):
        for j, g in enumerate(gts):
            gap = p.box_gap(g) * resolution
            if prune_at is not None and gap >= prune_at:
                continue
            if gap == 0.0:
                iou[i, j] = mask_iou(p.flat, g.flat)
            if prune_at is not None and iou_gate is not None and iou[i, j] <= iou_gate:
                continue
            d_pg[i, j], d_gp[i, j] = instance_chamfer(p, g, resolution)
    return d_pg, d_gp, iou


def _compat_instances(
    id_masks: np.ndarray, confidences: list[float], cls_index: int, width: int
) -> tuple[list[int], list[PixelCloud], np.ndarray]:
    """The instances HDMapNet's ``get_line_instances_from_mask`` finds in one class raster."""
    raster = id_masks[cls_index].reshape(-1)
    ids = [int(v) for v in np.unique(raster) if v != 0]
    padded = list(confidences) + [-1.0] * max(0, 300 - len(confidences))  # max_line_count
    clouds = [PixelCloud(np.flatnonzero(raster == v), width) for v in ids]
    conf = np.array([padded[v] for v in ids], np.float64)
    return ids, clouds, conf


# --------------------------------------------------------------------------------------------
# Argument checks
# --------------------------------------------------------------------------------------------


def _check_maps(maps: Sequence[VectorMap], what: str) -> None:
    for k, vm in enumerate(maps):
        if not isinstance(vm, VectorMap):
            raise TypeError(f"{what}[{k}]: expected a VectorMap, got {type(vm).__name__}")
        if vm.frame != FRAME_LIDAR:
            raise ValueError(
                f"{what}[{k}]: the map is in frame {vm.frame!r}; metrics need the sensor frame "
                f"{FRAME_LIDAR!r} (transform it with VectorMap.transformed first)"
            )


def _checked_samples(
    preds: Sequence[VectorMap], gts: Sequence[VectorMap]
) -> tuple[list[VectorMap], list[VectorMap]]:
    """``preds`` and ``gts`` as lists, checked to pair up and to be sensor-frame maps."""
    preds, gts = list(preds), list(gts)
    if len(preds) != len(gts):
        raise ValueError(f"got {len(preds)} predictions but {len(gts)} ground truths")
    _check_maps(preds, "preds")
    _check_maps(gts, "gts")
    return preds, gts


# --------------------------------------------------------------------------------------------
# One sample: clipped elements and their rasters
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _SampleRasters:
    """One (prediction, GT) sample clipped to the patch and rasterised.

    ``pred_pixels`` / ``gt_pixels`` hold the flat pixel indices of each element drawn alone,
    ``pred_masks`` / ``gt_masks`` the (classes, rows * cols) semantic masks, and, in
    ``hdmapnet_compat`` only, ``*_ids`` / ``*_id_conf`` HDMapNet's shared id rasters and the
    confidence of each id.
    """

    pred: list
    gt: list
    pred_pixels: list
    gt_pixels: list
    pred_masks: np.ndarray
    gt_masks: np.ndarray
    pred_ids: np.ndarray | None
    pred_id_conf: list[float] | None
    gt_ids: np.ndarray | None
    gt_id_conf: list[float] | None

    def members(self, c: int) -> tuple[list[int], list[int]]:
        """Indices of the class-``c`` elements of the prediction and of the GT."""
        return (
            [k for k, e in enumerate(self.pred) if e.cls_index == c],
            [k for k, e in enumerate(self.gt) if e.cls_index == c],
        )


def _rasterize_sample(pred: VectorMap, gt: VectorMap, p: MetricParams) -> _SampleRasters:
    shape = p.canvas
    num_cls = len(METRIC_CLASSES)
    pe = clip_map(pred, p.patch, with_areas=p.fill_polygons)
    ge = clip_map(gt, p.patch, with_areas=p.fill_polygons)
    ppx = rasterize_instances(pe, p.patch, shape, thickness=p.thickness, fill=p.fill_polygons)
    gpx = rasterize_instances(ge, p.patch, shape, thickness=p.thickness, fill=p.fill_polygons)
    pmask = semantic_masks(ppx, [e.cls_index for e in pe], shape).reshape(num_cls, -1)
    gmask = semantic_masks(gpx, [e.cls_index for e in ge], shape).reshape(num_cls, -1)
    pid = pconf = gid = gconf = None
    if p.mode == "hdmapnet_compat":
        pid, pconf, _ = hdmapnet_id_rasters(pe, p.patch, shape, thickness=p.thickness)
        gid, gconf, _ = hdmapnet_id_rasters(ge, p.patch, shape, thickness=p.thickness)
    return _SampleRasters(pe, ge, ppx, gpx, pmask, gmask, pid, pconf, gid, gconf)


# --------------------------------------------------------------------------------------------
# Dataset accumulators, one per metric; each is fed one (sample, class) at a time
# --------------------------------------------------------------------------------------------


class _PixelTotals:
    """Semantic-mask pixel counts per class, over the whole patch and per distance band."""

    def __init__(self, band_raster: np.ndarray, num_bands: int):
        num_cls = len(METRIC_CLASSES)
        self.band_raster = band_raster
        self.num_bands = num_bands
        self.inter = np.zeros(num_cls, np.int64)
        self.union = np.zeros(num_cls, np.int64)
        self.pred_px = np.zeros(num_cls, np.int64)
        self.gt_px = np.zeros(num_cls, np.int64)
        self.band_inter = np.zeros((num_bands, num_cls), np.int64)
        self.band_union = np.zeros((num_bands, num_cls), np.int64)

    def add(self, c: int, a: np.ndarray, b: np.ndarray) -> None:
        both, either = a & b, a | b
        self.inter[c] += int(np.count_nonzero(both))
        self.union[c] += int(np.count_nonzero(either))
        self.pred_px[c] += int(np.count_nonzero(a))
        self.gt_px[c] += int(np.count_nonzero(b))
        ok = self.band_raster >= 0
        self.band_inter[:, c] += np.bincount(self.band_raster[both & ok], minlength=self.num_bands)
        self.band_union[:, c] += np.bincount(
            self.band_raster[either & ok], minlength=self.num_bands
        )

    def row(self, c: int) -> dict:
        return {
            "intersect_pixels": int(self.inter[c]),
            "union_pixels": int(self.union[c]),
            "pred_pixels": int(self.pred_px[c]),
            "gt_pixels": int(self.gt_px[c]),
            "iou": _ratio(self.inter[c], self.union[c]),
        }

    def bands_block(self, distance_bands: Sequence[tuple[float, float]]) -> dict:
        """IoU per class and mIoU in each distance band."""
        bands = {}
        for k, band in enumerate(distance_bands):
            cls_rows = {
                name: {
                    "intersect_pixels": int(self.band_inter[k, c]),
                    "union_pixels": int(self.band_union[k, c]),
                    "iou": _ratio(self.band_inter[k, c], self.band_union[k, c]),
                }
                for c, name in enumerate(CLASS_KEYS)
            }
            bands[bands_lib.band_key(band)] = {
                "range_m": list(band),
                "per_class": cls_rows,
                "mIoU": _mean_defined(r["iou"] for r in cls_rows.values()),
                "pixels_in_band": int(np.count_nonzero(self.band_raster == k)),
            }
        return bands


class _ChamferTotals:
    """Semantic Chamfer sums (metres) and pixel counts per class, both directions."""

    def __init__(self, width: int, resolution: float, cap: float):
        num_cls = len(METRIC_CLASSES)
        self.width, self.resolution, self.cap = width, resolution, cap
        self.s_pg = np.zeros(num_cls)
        self.n_pg = np.zeros(num_cls, np.int64)
        self.s_gp = np.zeros(num_cls)
        self.n_gp = np.zeros(num_cls, np.int64)

    def add(self, c: int, a: np.ndarray, b: np.ndarray) -> None:
        """Adds one sample's class-``c`` masks; a side facing nothing costs the cap per pixel."""
        ca = PixelCloud(np.flatnonzero(a), self.width)
        cb = PixelCloud(np.flatnonzero(b), self.width)
        if len(ca) and not len(cb):
            self.s_pg[c] += len(ca) * self.cap
            self.n_pg[c] += len(ca)
        elif len(cb) and not len(ca):
            self.s_gp[c] += len(cb) * self.cap
            self.n_gp[c] += len(cb)
        elif len(ca) and len(cb):
            self.s_pg[c] += float(np.sum(cb.distances_from(ca))) * self.resolution
            self.n_pg[c] += len(ca)
            self.s_gp[c] += float(np.sum(ca.distances_from(cb))) * self.resolution
            self.n_gp[c] += len(cb)

    def row(self, c: int) -> dict:
        s_pg, n_pg, s_gp, n_gp = self.s_pg[c], self.n_pg[c], self.s_gp[c], self.n_gp[c]
        return {
            "cd_pred_sum_m": float(s_pg),
            "cd_pred_num_pixels": int(n_pg),
            "cd_label_sum_m": float(s_gp),
            "cd_label_num_pixels": int(n_gp),
            "CD_pred": _capped(s_pg, n_pg, self.cap),
            "CD_label": _capped(s_gp, n_gp, self.cap),
            "CD": _capped(s_pg + s_gp, n_pg + n_gp, self.cap),
        }


class _InstanceCounts:
    """Element counts per class (after clipping)."""

    def __init__(self):
        num_cls = len(METRIC_CLASSES)
        self.num_gt = np.zeros(num_cls, np.int64)
        self.num_pred = np.zeros(num_cls, np.int64)

    def add(self, c: int, pred_members: list[int], gt_members: list[int]) -> None:
        self.num_pred[c] += len(pred_members)
        self.num_gt[c] += len(gt_members)

    def row(self, c: int) -> dict:
        return {"num_gt": int(self.num_gt[c]), "num_pred": int(self.num_pred[c])}


class _APAccumulator:
    """What both instance-AP accumulators keep: the parameters, the CD thresholds, the pruning
    distance of the pair matrices and the canvas width of the pixel clouds."""

    def __init__(self, p: MetricParams):
        self.p = p
        self.thresholds = p.ap_thresholds
        self.prune_at = max(self.thresholds)
        self.width = p.canvas[1]


class _PooledAP(_APAccumulator):
    """Default-mode instance AP: matches per sample, one dataset-pooled curve per class."""

    def __init__(self, p: MetricParams):
        super().__init__(p)
        num_cls = len(METRIC_CLASSES)
        self.conf: list[list[np.ndarray]] = [[] for _ in range(num_cls)]
        self.sample: list[list[np.ndarray]] = [[] for _ in range(num_cls)]
        self.index: list[list[np.ndarray]] = [[] for _ in range(num_cls)]
        self.tp: list[dict[float, list[np.ndarray]]] = [
            {t: [] for t in self.thresholds} for _ in range(num_cls)
        ]

    def add(self, c: int, s: int, sample: _SampleRasters, pi: list[int], gi: list[int]) -> None:
        p = self.p
        pc = [PixelCloud(sample.pred_pixels[k], self.width) for k in pi]
        gc = [PixelCloud(sample.gt_pixels[k], self.width) for k in gi]
        d_pg, d_gp, iou = _pair_matrices(
            pc, gc, resolution=p.resolution, prune_at=self.prune_at, iou_gate=p.iou_threshold
        )
        cd = d_pg if p.instance_cd == "one_way" else 0.5 * (d_pg + d_gp)
        conf = np.array([sample.pred[k].confidence for k in pi], np.float64)
        self.conf[c].append(conf)
        self.sample[c].append(np.full(len(pi), s, np.int64))
        self.index[c].append(np.arange(len(pi), dtype=np.int64))
        for t in self.thresholds:
            matched = ap_lib.match_by_confidence(
                conf, cd, iou, cd_threshold=t, iou_threshold=p.iou_threshold
            )
            self.tp[c][t].append(matched >= 0)

    def row(self, c: int, num_gt: int) -> dict:
        conf = np.concatenate(self.conf[c]) if self.conf[c] else np.zeros(0)
        smp = np.concatenate(self.sample[c]) if self.sample[c] else np.zeros(0, np.int64)
        idx = np.concatenate(self.index[c]) if self.index[c] else np.zeros(0, np.int64)
        aps, tps = {}, {}
        for t in self.thresholds:
            flags = np.concatenate(self.tp[c][t]) if self.tp[c][t] else np.zeros(0, bool)
            aps[key(t)] = ap_lib.ten_point_ap(conf, flags, smp, idx, num_gt)
            tps[key(t)] = int(np.count_nonzero(flags))
        head = key(self.p.cd_threshold)
        return {
            "num_tp": tps[head],
            "AP": aps[head],
            "AP_by_threshold": aps,
            "num_tp_by_threshold": tps,
        }


class _CompatAP(_APAccumulator):
    """``hdmapnet_compat`` instance AP: float32 sum of per-sample APs and their count."""

    def __init__(self, p: MetricParams):
        super().__init__(p)
        num_cls = len(METRIC_CLASSES)
        self.sum = np.zeros((num_cls, len(self.thresholds)), np.float32)
        self.count = np.zeros(num_cls, np.int64)

    def add(self, c: int, s: int, sample: _SampleRasters, pi: list[int], gi: list[int]) -> None:
        """Adds one sample's class-``c`` AP; instances are the ids of the shared raster, so the
        sample number and the element members (kept for ``_PooledAP.add``'s signature) are unused.
        """
        _, pcl, pconf = _compat_instances(sample.pred_ids, sample.pred_id_conf, c, self.width)
        _, gcl, _ = _compat_instances(sample.gt_ids, sample.gt_id_conf, c, self.width)
        if not (pcl or gcl):
            return
        d_pg, d_gp, _ = _pair_matrices(
            pcl, gcl, resolution=self.p.resolution, prune_at=self.prune_at, iou_gate=None
        )
        cd = 0.5 * (d_pg + d_gp)
        for t_i, t in enumerate(self.thresholds):
            sample_ap = ap_lib.hdmapnet_sample_ap(cd, pconf, t)
            self.sum[c, t_i] = np.float32(self.sum[c, t_i] + sample_ap)
        self.count[c] += 1

    def row(self, c: int, num_gt: int) -> dict:
        aps = {
            key(t): (
                float(np.float32(self.sum[c, t_i] / np.float32(self.count[c])))
                if self.count[c]
                else None
            )
            for t_i, t in enumerate(self.thresholds)
        }
        return {
            "AP": aps[key(self.p.cd_threshold)],
            "AP_by_threshold": aps,
            "AP_count": int(self.count[c]),
        }


def _maptr_sample(sample: _SampleRasters, pi: list[int], gi: list[int]) -> tuple:
    """(prediction lines, their scores, GT lines) of one sample's class for MapTR's AP."""
    plines, pscores = [], []
    for k in pi:
        for line in maptr_lib.instance_lines(sample.pred[k].parts):
            plines.append(line)
            pscores.append(sample.pred[k].confidence)
    glines = [line for k in gi for line in maptr_lib.instance_lines(sample.gt[k].parts)]
    return plines, np.array(pscores, np.float64), glines


# --------------------------------------------------------------------------------------------
# Result blocks
# --------------------------------------------------------------------------------------------


def _sweep_mean(by_threshold: dict, sweep_thresholds: Sequence[float]) -> float | None:
    sweep = [by_threshold[key(t)] for t in sweep_thresholds]
    return None if any(v is None for v in sweep) else float(np.mean(sweep))


def _per_class_block(
    p: MetricParams,
    pixels: _PixelTotals,
    chamfer: _ChamferTotals,
    counts: _InstanceCounts,
    instances: "_PooledAP | _CompatAP",
) -> dict[str, dict]:
    per_class: dict[str, dict] = {}
    for c, name in enumerate(CLASS_KEYS):
        row = {
            **pixels.row(c),
            **chamfer.row(c),
            **counts.row(c),
            **instances.row(c, int(counts.num_gt[c])),
        }
        if p.sweep_thresholds:
            row["AP_sweep_mean"] = _sweep_mean(row["AP_by_threshold"], p.sweep_thresholds)
        per_class[name] = row
    return per_class


def _mean_block(p: MetricParams, per_class: dict[str, dict]) -> dict:
    mean = {
        "mIoU": _mean_defined(r["iou"] for r in per_class.values()),
        "mAP": _mean_defined(r["AP"] for r in per_class.values()),
        "mAP_by_threshold": {
            key(t): _mean_defined(r["AP_by_threshold"][key(t)] for r in per_class.values())
            for t in p.ap_thresholds
        },
    }
    if p.sweep_thresholds:
        mean["mAP_sweep_mean"] = _sweep_mean(mean["mAP_by_threshold"], p.sweep_thresholds)
    return mean


def _ground_density_block(
    p: MetricParams,
    ground_points: Sequence[np.ndarray],
    density_area: "bands_lib.SectorArea | bands_lib.CellArea | None",
    num_frames: int,
) -> dict:
    area = density_area if density_area is not None else bands_lib.SectorArea(patch=p.patch)
    return {
        "area": _describe_area(area),
        "num_frames": int(num_frames),
        "per_band": bands_lib.ground_point_density(
            list(ground_points), area=area, bands=p.distance_bands, num_frames=num_frames
        ),
    }


# --------------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------------


def evaluate(
    preds: Sequence[VectorMap],
    gts: Sequence[VectorMap],
    *,
    params: MetricParams = MetricParams(),
    ground_points: Sequence[np.ndarray] | None = None,
    density_area: "bands_lib.SectorArea | bands_lib.CellArea | None" = None,
    num_frames: int = 1,
) -> dict:
    """Every metric of a dataset of (prediction, GT) samples, with its parameters.

    Args:
      preds: predicted maps, sensor frame, one per sample.
      gts: ground-truth maps, sensor frame, aligned with ``preds``.
      params: the metric definition.
      ground_points: optional (N, 2|3) ground points per sample (sensor frame) for the
        density-per-band table; pooled over samples.
      density_area: what visible ground means for the density (default: the band rings
        restricted to ``params.patch``).
      num_frames: frames the ground points come from in total (density is per frame).

    Returns:
      A JSON-able dict: ``params``, ``num_samples``, ``per_class`` (IoU, pixel counts, CD sums
      and values, AP and counts per class name), ``mean`` (mIoU, mAP), ``distance_bands``,
      ``maptr`` (unless switched off) and ``ground_density`` (when points are given).
      Undefined values are None.
    """
    preds, gts = _checked_samples(preds, gts)
    p = params
    band_raster = bands_lib.band_index_raster(p.patch, p.resolution, p.canvas, p.distance_bands)
    band_raster = band_raster.reshape(-1)
    pixels = _PixelTotals(band_raster, len(p.distance_bands))
    chamfer = _ChamferTotals(p.canvas[1], p.resolution, p.cd_cap)
    counts = _InstanceCounts()
    instances = _PooledAP(p) if p.mode == "default" else _CompatAP(p)
    maptr_samples: list[list] = [[] for _ in METRIC_CLASSES]

    for s, (pm, gm) in enumerate(zip(preds, gts, strict=True)):
        sample = _rasterize_sample(pm, gm, p)
        for c in range(len(METRIC_CLASSES)):
            pi, gi = sample.members(c)
            pixels.add(c, sample.pred_masks[c], sample.gt_masks[c])
            chamfer.add(c, sample.pred_masks[c], sample.gt_masks[c])
            counts.add(c, pi, gi)
            instances.add(c, s, sample, pi, gi)
            if p.maptr_thresholds:
                maptr_samples[c].append(_maptr_sample(sample, pi, gi))

    per_class = _per_class_block(p, pixels, chamfer, counts, instances)
    result = {
        "mode": p.mode,
        "params": p.to_dict(),
        "tp_rule": _tp_rule(p),
        "num_samples": len(preds),
        "per_class": per_class,
        "mean": _mean_block(p, per_class),
        "distance_bands": pixels.bands_block(p.distance_bands),
    }
    if p.maptr_thresholds:
        result["maptr"] = _maptr_block(maptr_samples, p.maptr_thresholds)
    if ground_points is not None:
        result["ground_density"] = _ground_density_block(p, ground_points, density_area, num_frames)
    return result


def _tp_rule(p: MetricParams) -> str:
    if p.mode == "hdmapnet_compat":
        return (
            "HDMapNet evaluate_json.py: bidirectional-mean CD < threshold, no IoU gate; greedy "
            "global-min matching; curve by ascending confidence; AP per sample, averaged"
        )
    cd = "bidirectional-mean" if p.instance_cd == "bidirectional" else "one-way (pred->GT)"
    gate = "" if p.iou_threshold is None else f" AND instance-mask IoU > {p.iou_threshold:g}"
    return (
        f"{cd} instance CD < threshold{gate}; confidence-descending matching to the best "
        "eligible unmatched GT; dataset-pooled curve; 10-point AP"
    )


def _describe_area(area) -> dict:
    if isinstance(area, bands_lib.SectorArea):
        return {
            "kind": "sector",
            "definition": "band ring ∩ patch ∩ horizontal FOV (azimuth from +x)",
            "patch": None if area.patch is None else dataclasses.asdict(area.patch),
            "azimuth_deg": None if area.azimuth_deg is None else list(area.azimuth_deg),
        }
    return {
        "kind": "cells",
        "definition": "masked BEV cells whose centre lies in the band",
        "grid": dataclasses.asdict(area.grid),
        "num_cells": int(np.count_nonzero(area.mask)),
    }


def _maptr_block(samples_per_class: list[list], thresholds: Sequence[float]) -> dict:
    per_thr: dict[str, dict] = {key(t): {} for t in thresholds}
    for c, name in enumerate(CLASS_KEYS):
        res = maptr_lib.chamfer_ap(samples_per_class[c], thresholds)
        for t in thresholds:
            per_thr[key(t)][name] = res[key(t)]
    out: dict = {"thresholds_m": [float(t) for t in thresholds]}
    maps = []
    for t in thresholds:
        block = per_thr[key(t)]
        with_gt = [block[n]["ap"] for n in CLASS_KEYS if block[n]["num_gts"] > 0]
        block["mAP_over_classes_with_gt"] = float(np.mean(with_gt)) if with_gt else None
        block["mAP_all_classes"] = float(np.mean([block[n]["ap"] or 0.0 for n in CLASS_KEYS]))
        out[key(t)] = block
        maps.append(block["mAP_over_classes_with_gt"])
    out["mAP"] = None if any(v is None for v in maps) else float(np.mean(maps))
    return out


# --------------------------------------------------------------------------------------------
# Debugging: full pair matrices of one sample
# --------------------------------------------------------------------------------------------


def pairwise_instances(
    pred: VectorMap, gt: VectorMap, *, params: MetricParams = MetricParams()
) -> dict:
    """Full, uncapped instance pair matrices of one sample, per class, for debugging.

    Instances are those of ``params.mode``: elements rasterised alone (default), or the ids of
    HDMapNet's shared raster (``hdmapnet_compat``; an id whose element was split by the clip
    appears once per piece).

    Returns:
      ``{class_name: {"pred_ids", "gt_ids", "cd_bidirectional_avg", "cd_pred_to_gt",
      "cd_gt_to_pred", "mask_iou"}}`` with (n, m) nested lists in metres.
    """
    _check_maps([pred, gt], "maps")
    p = params
    shape = p.canvas
    width = shape[1]
    pe = clip_map(pred, p.patch, with_areas=p.fill_polygons)
    ge = clip_map(gt, p.patch, with_areas=p.fill_polygons)
    out = {}
    if p.mode == "default":
        ppx = rasterize_instances(pe, p.patch, shape, thickness=p.thickness, fill=p.fill_polygons)
        gpx = rasterize_instances(ge, p.patch, shape, thickness=p.thickness, fill=p.fill_polygons)
    else:
        pid, pconf, pown = hdmapnet_id_rasters(pe, p.patch, shape, thickness=p.thickness)
        gid, gconf, gown = hdmapnet_id_rasters(ge, p.patch, shape, thickness=p.thickness)
    for c, name in enumerate(CLASS_KEYS):
        if p.mode == "default":
            pi = [k for k, e in enumerate(pe) if e.cls_index == c]
            gi = [k for k, e in enumerate(ge) if e.cls_index == c]
            pc = [PixelCloud(ppx[k], width) for k in pi]
            gc = [PixelCloud(gpx[k], width) for k in gi]
            pids = [pe[k].element_id for k in pi]
            gids = [ge[k].element_id for k in gi]
        else:
            pnum, pc, _ = _compat_instances(pid, pconf, c, width)
            gnum, gc, _ = _compat_instances(gid, gconf, c, width)
            pids = [pe[pown[v]].element_id if v < len(pown) else str(v) for v in pnum]
            gids = [ge[gown[v]].element_id if v < len(gown) else str(v) for v in gnum]
        d_pg, d_gp, iou = _pair_matrices(
            pc, gc, resolution=p.resolution, prune_at=None, iou_gate=None
        )
        out[name] = {
            "pred_ids": pids,
            "gt_ids": gids,
            "cd_bidirectional_avg": (0.5 * (d_pg + d_gp)).tolist(),
            "cd_pred_to_gt": d_pg.tolist(),
            "cd_gt_to_pred": d_gp.tolist(),
            "mask_iou": iou.tolist(),
        }
    return out
