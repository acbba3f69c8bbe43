"""Element-level changes between two vector maps of one intersection (``irujax diff``).

An operator re-maps an intersection and wants to know what was repainted. ``diff_maps(old,
new)`` matches the elements of the two maps with the instance distance of ``irujax.metrics.evaluation`` and
reports four kinds of change:

- ``moved``: an old and a new element of the same class were matched, but their
  bidirectional-mean Chamfer distance is ``>= threshold_m``: the marking moved, or changed
  its shape (a divider extended or shortened where it lies).
- ``changed_class``: an old element left unmatched by its class overlaps a new element of
  another class that is also unmatched (repainted as another class: a stop line that became
  a crossing).
- ``removed`` / ``added``: old / new elements left without a partner.

Matching, per class (the pair quantities of ``irujax.metrics.evaluation.pairwise_instances``, computed with
the same ``irujax.metrics.rasterize`` / ``irujax.metrics.distance`` functions, skipping pairs too far apart to
matter):

1. Both maps are clipped to the patch and every element is rasterised alone
   (``irujax.metrics.rasterize``), as the metrics do. Elements wholly outside the patch take no part;
   ``MapDiff.outside_patch`` lists them.
2. Distances are the bidirectional mean ``CD = (mean_a d(a, B) + mean_b d(b, A)) / 2`` of the
   instance pixel clouds drawn with ``distance_thickness`` (default 1 px), not 5 px: the
   7-px band's Chamfer reads a 0.57 m offset as 0.23 m, while 1-px lines
   read it as about 0.61 m, so ``threshold_m`` means metres of displacement. The IoU is that
   of the 5-px masks (``overlap_thickness``), as in the paper's TP rule.
3. Same-class candidates are the pairs with ``CD < match_radius_m`` or ``IoU >
   iou_threshold``: near each other, or overlapping (a fragment of a long line has a large
   bidirectional CD, yet it is that line, reshaped). The IoU only widens the candidates: a
   threshold above the band's reach (~0.86 m of lateral offset) still
   means what it says. The assignment takes as
   many candidate pairs as possible and, among those, the smallest total CD
   (``scipy.optimize.linear_sum_assignment``), so a crowd of similar dashes pairs one to one
   with its nearest counterparts rather than greedily.
4. Class changes: an unmatched old element and an unmatched new element of different classes
   whose 5-px masks (crossings filled, so a line painted inside one counts) overlap by more
   than ``class_overlap`` of the smaller of the two (``|A & B| / min(|A|, |B|)``); pairs are
   assigned one to one by the largest overlap.

Distances are in metres; both maps must be in the sensor frame (``virtual_lidar``), as the
metrics require.

Evidence (``irujax.evidence``: the ``coverage.npz`` beside each map). A map that did not look
somewhere cannot testify that a marking is gone, so every difference is weighed by what both
maps saw where it lies:

5. The *difference points* of a change: footprint points (every ``footprint_spacing`` m along
   a line; a crossing's outline and interior) of an element farther than ``threshold_m`` from
   every element of the same class in the other map: for ``removed`` those of the old
   element, for ``added`` those of the new one, for ``moved`` and ``changed_class`` both
   (each checked in the other map). A change with too few of them (below
   ``min_difference`` of its footprint: a fragment lying on a longer line of the other map,
   two pieces of one line) is no change: it goes to ``MapDiff.covered``.
6. At each difference point the map that lacks the marking (the *absent* side) must have
   seen the place about as well as the map that has it (the *present* side): with ``n_a`` and
   ``n_p`` their ground samples there (``Coverage.samples``), the point scores
   ``min(1, n_a / need)`` with ``need = min(saturation_samples, max(min_samples,
   evidence_ratio * n_p))``: at least ``min_samples``, at least ``evidence_ratio`` of what
   found the marking, and never more than ``saturation_samples`` (beyond which looking longer
   finds nothing more). The change's *confidence* is the mean score over its difference
   points, the smaller of the two sides' for ``moved`` / ``changed_class``, and never more
   than the *strength* of the elements involved: ``min(1, support / min_support)`` with
   ``support`` the class evidence the map that has an element gathered under it
   (``Coverage.element_support``): a faint, barely-voted fragment is no proof of a new
   marking, however well the other map looked.
6b. Paint (``Coverage.paint_points``: the LiDAR ground returns in cells brighter than their
   ring's asphalt, whatever a network labelled there). A network that missed a marking in
   one map still leaves its paint in that map's LiDAR, and a marking burnt off or moved
   leaves asphalt. So when both maps have a paint raster, ``added``, ``removed`` and
   ``moved`` also ask whether the paint changed where the maps differ. Over an element's
   difference points, leaving out those within ``paint_explained_m`` of an element of
   another class in the map lacking the marking that the other map holds too (within
   ``threshold_m`` of one of its class): its paint there is that element's own (the divider
   that ends at a stop line, the stop line before a crossing), ``f_p`` and ``f_a``
   are the mean paint fractions (paint returns over ground returns of the coverage cell) of
   the map having the marking and of the map lacking it. The element scores ``1 - min(1,
   f_a / (paint_keep * f_p))`` when ``f_p >= min_paint_fraction``: 0 where the paint is
   still there as bright as in the other map (a network's miss, not a repaint), 1 where it
   is asphalt now. (A mean over the footprint, not a per-point rule: the gaps between a
   zebra's bars or a divider's dashes hold no paint.) A marking lying off the paint (``f_p``
   below that) scores ``UNCONFIRMED`` (0.5) when its map's LiDAR looked there (at least
   ``min_samples`` ground returns in half of those cells: it saw the ground and no paint, a
   marking only a network saw), and 1 when it barely did (the paint says nothing). The
   score, ``Change.paint_changed`` (the smaller of the two elements' for ``moved``), bounds
   the confidence like the strength. A ``changed_class`` keeps paint where it lies, but a
   repaint changes it: the new element's mean paint fraction in the new map ``f_new``
   against the old map's at the same place ``f_old`` scores ``clip((1 - f_old / f_new) / (1 -
   paint_keep), 0, 1)`` (``repaint_score``): 0 where the old map saw the same paint (a
   network calling one marking by another class), 1 once ``f_old <= paint_keep * f_new``
   (a solid stop line where a zebra's bars and gaps were). A class-change pair scoring below
   ``min_confidence`` is not paired in rule 4: its two elements stay a removal and an
   addition, each weighed on its own.
7. A change whose difference points score below ``min_observed`` (before the strength and
   paint caps) is
   ``unobserved`` (its ``candidate`` says what it would be); one with a confidence at or
   above ``min_confidence`` is *confident*: ``MapDiff.changed``
   (the map-many manifest's ``changed``) counts only those.

A map without a coverage file (a surveyed ground truth, an older irujax's output) is taken as
having observed every place of the patch (the report's ``evidence`` says so): its absences
count in full, and a marking it has asks only ``min_samples`` of the other map.
"""

import dataclasses
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np

from irujax.metrics.rasterize import Patch, canvas_shape
from irujax import atomic
from irujax.types import (
    CLASS_COLORS_RGB,
    CLASS_NAMES,
    FRAME_LIDAR,
    MAP_CLASSES,
    GridSpec,
    MapClass,
    VectorMap,
)

log = logging.getLogger(__name__)

CHANGE_KINDS: tuple[str, ...] = ("added", "removed", "moved", "changed_class")
"""The kinds of marking change."""

KINDS: tuple[str, ...] = (*CHANGE_KINDS, "unobserved")
"""Every kind a ``Change`` may have, in report order (``unobserved``: a difference where one of
the maps did not see the place well enough to tell)."""

_BIG = 1e9  # cost of an infeasible pair in the assignment


def _positive(v: Any, name: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
        raise ValueError(f"DiffParams.{name} must be a number, got {v!r}")
    v = float(v)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"DiffParams.{name} must be a finite number > 0, got {v}")
    return v


@dataclasses.dataclass(frozen=True)
class DiffParams:
    """What decides a change.

    Attributes:
      threshold_m: a matched same-class pair with bidirectional-mean CD ``>= threshold_m``
        has moved (default 0.5 m).
      match_radius_m: same-class elements farther apart than this (CD) are never matched: the
        old one counts as removed and the new one as added (default 2.0 m; must be
        ``> threshold_m``).
      iou_threshold: same-class elements whose 5-px instance masks have an IoU above this are
        match candidates however far apart their CD says they are (default 0.1, the metrics'
        gate).
      class_overlap: an unmatched old and new element of different classes are one element
        repainted when their mask overlap exceeds this fraction of the smaller mask (default
        0.5).
      patch: the compared rectangle of the sensor frame (``irujax.metrics.rasterize.Patch``; default the
        metrics' 60 m x 60 m at (40, 0)).
      resolution: metres per pixel (default 0.15).
      distance_thickness: OpenCV thickness of the rasters the distances are taken on (1 px).
      overlap_thickness: OpenCV thickness of the rasters IoU and overlaps are taken on (5 px,
        a 7-px band, as the metrics).
      min_samples: ground samples per coverage cell below which a place counts as unseen
        (default 8, about two frames of the default rig's median density per 0.5 m cell).
      evidence_ratio: the absent side must have at least this fraction of the present side's
        ground samples at a difference point (default 0.5).
      saturation_samples: ... but never more than this many (default 200).
      min_observed: a change whose absent side scores lower is ``unobserved`` (default 0.5).
      min_confidence: a change with at least this confidence is confident (default 0.8).
      min_difference: a change whose difference points are fewer than this fraction of its
        footprint is covered by the other map, not a change (default 0.2).
      footprint_spacing: metres between footprint points (default 0.25).
      min_support: the class evidence under an element (camera votes for its class + LiDAR
        labels, summed over its cells) at which it counts as fully seen (default 40).
      paint_keep: an ``added`` / ``removed`` / ``moved`` element's paint is still there in
        the map lacking it when that map's mean paint fraction over the difference points is
        at least this fraction of the other map's; a repaint has fully changed the paint
        under the new element once the old map's is at most this fraction of the new map's
        (rule 6b; in (0, 1), default 0.5).
      min_paint_fraction: the mean paint fraction under an element below which it lies off
        the paint (rule 6b; default 0.05).
      paint_explained_m: difference points this close to an element of another class in the
        absent map that both maps hold do not weigh its paint (default 0.5 m, a coverage
        cell).
    """

    threshold_m: float = 0.5
    match_radius_m: float = 2.0
    iou_threshold: float = 0.1
    class_overlap: float = 0.5
    patch: Patch = Patch()
    resolution: float = 0.15
    distance_thickness: int = 1
    overlap_thickness: int = 5
    min_samples: float = 8.0
    evidence_ratio: float = 0.5
    saturation_samples: float = 200.0
    min_observed: float = 0.5
    min_confidence: float = 0.8
    min_difference: float = 0.2
    footprint_spacing: float = 0.25
    min_support: float = 40.0
    paint_keep: float = 0.5
    min_paint_fraction: float = 0.05
    paint_explained_m: float = 0.5

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "threshold_m", _positive(self.threshold_m, "threshold_m"))
        set_(self, "match_radius_m", _positive(self.match_radius_m, "match_radius_m"))
        if self.match_radius_m <= self.threshold_m:
            raise ValueError(f"DiffParams.match_radius_m ({self.match_radius_m}) must be larger "
                             f"than threshold_m ({self.threshold_m})")  # fmt: skip
        for name in ("iou_threshold", "class_overlap"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v < 1.0:
                raise ValueError(f"DiffParams.{name} must be in [0, 1), got {v!r}")
            set_(self, name, float(v))
        if not isinstance(self.patch, Patch):
            raise ValueError(f"DiffParams.patch must be a Patch, got {self.patch!r}")
        set_(self, "resolution", _positive(self.resolution, "resolution"))
        canvas_shape(self.patch, self.resolution)  # whole pixels
        for name in ("distance_thickness", "overlap_thickness"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255:
                raise ValueError(f"DiffParams.{name} must be an integer in [1, 255], got {v!r}")
        for name in ("min_samples", "evidence_ratio", "saturation_samples", "footprint_spacing",
                     "min_support", "paint_keep", "paint_explained_m"):
            set_(self, name, _positive(getattr(self, name), name))
        if self.paint_keep >= 1.0:
            raise ValueError(f"DiffParams.paint_keep must be in (0, 1), got {self.paint_keep}")
        if self.saturation_samples < self.min_samples:
            raise ValueError(f"DiffParams.saturation_samples ({self.saturation_samples}) must be "
                             f">= min_samples ({self.min_samples})")  # fmt: skip
        for name in ("min_observed", "min_confidence", "min_difference", "min_paint_fraction"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= 1.0:
                raise ValueError(f"DiffParams.{name} must be in [0, 1], got {v!r}")
            set_(self, name, float(v))
        if self.min_confidence < self.min_observed:
            raise ValueError(f"DiffParams.min_confidence ({self.min_confidence}) must be >= "
                             f"min_observed ({self.min_observed})")  # fmt: skip

    def metric_params(self, thickness: int):
        """The ``irujax.metrics.evaluation.MetricParams`` of the rasters drawn with ``thickness``."""
        from irujax.metrics.evaluation import MetricParams

        return MetricParams(patch=self.patch, resolution=self.resolution, thickness=thickness,
                            maptr_thresholds=())  # fmt: skip

    def to_dict(self) -> dict:
        return {
            "threshold_m": self.threshold_m,
            "match_radius_m": self.match_radius_m,
            "iou_threshold": self.iou_threshold,
            "class_overlap": self.class_overlap,
            "patch": dataclasses.asdict(self.patch),
            "resolution": self.resolution,
            "distance_thickness": self.distance_thickness,
            "overlap_thickness": self.overlap_thickness,
            "min_samples": self.min_samples,
            "evidence_ratio": self.evidence_ratio,
            "saturation_samples": self.saturation_samples,
            "min_observed": self.min_observed,
            "min_confidence": self.min_confidence,
            "min_difference": self.min_difference,
            "footprint_spacing": self.footprint_spacing,
            "min_support": self.min_support,
            "paint_keep": self.paint_keep,
            "min_paint_fraction": self.min_paint_fraction,
            "paint_explained_m": self.paint_explained_m,
            "distance": "bidirectional mean Chamfer distance of instance pixel clouds (m)",
        }


@dataclasses.dataclass(frozen=True)
class Change:
    """One element-level change.

    Attributes:
      kind: one of ``KINDS``.
      old_index, new_index: positions in the old / new map's elements (None where the kind
        has no such side: ``added`` has no old element, ``removed`` no new one).
      old_class, new_class: the classes of those elements.
      old_id, new_id: their ``element_id`` (or the index as a string when they have none).
      distance_m: ``moved`` / ``changed_class``: the pair's bidirectional-mean CD;
        ``added`` / ``removed``: the CD to the nearest element of the same class in the other
        map (None when it has none).
      cd_old_to_new_m, cd_new_to_old_m: the two one-way mean distances of the pair (or of the
        nearest pair).
      iou: the pair's 5-px instance-mask IoU.
      overlap: ``changed_class``: the overlap fraction of the smaller mask.
      candidate: the marking change it is (``CHANGE_KINDS``); equal to ``kind`` except for an
        ``unobserved`` change.
      confidence: the evidence of both maps for it, in [0, 1] (module docstring, rule 6).
      seen_old, seen_new: the score of each map at the difference points it lacks (None where
        that map has the marking everywhere the other has it).
      difference_points: how many footprint points lie where the maps differ.
      support_old, support_new: the class evidence under the old / new element (None without
        a coverage file or without such a side).
      paint_changed: how far the LiDAR's paint agrees that the marking changed, in [0, 1]
        (rule 6b: 0 where the map lacking the marking still sees its paint as bright as the
        other, ``UNCONFIRMED`` for a marking found off the paint where the LiDAR looked); None
        where the rule does not apply (a map without a paint raster, a ``changed_class``,
        every difference point explained by the other map's markings).
      confident: a marking change with ``confidence >= min_confidence``: what the manifest's
        ``changed`` counts.
    """

    kind: str
    old_index: int | None = None
    new_index: int | None = None
    old_class: MapClass | None = None
    new_class: MapClass | None = None
    old_id: str | None = None
    new_id: str | None = None
    distance_m: float | None = None
    cd_old_to_new_m: float | None = None
    cd_new_to_old_m: float | None = None
    iou: float | None = None
    overlap: float | None = None
    candidate: str | None = None
    confidence: float | None = None
    seen_old: float | None = None
    seen_new: float | None = None
    difference_points: int | None = None
    support_old: float | None = None
    support_new: float | None = None
    paint_changed: float | None = None
    confident: bool = False

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"kind": self.kind}
        if self.candidate is not None and self.candidate != self.kind:
            d["candidate"] = self.candidate
        if (self.candidate or self.kind) == "changed_class":
            d["old_class"] = CLASS_NAMES[self.old_class]
            d["new_class"] = CLASS_NAMES[self.new_class]
        else:
            cls = self.old_class if self.old_class is not None else self.new_class
            d["class"] = CLASS_NAMES[cls]
        for k in ("old_id", "new_id", "old_index", "new_index"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        for k in ("distance_m", "cd_old_to_new_m", "cd_new_to_old_m", "iou", "overlap",
                  "confidence", "seen_old", "seen_new", "support_old", "support_new",
                  "paint_changed"):
            v = getattr(self, k)
            d[k] = None if v is None else round(float(v), 4)
        d["confident"] = self.confident
        d["difference_points"] = self.difference_points
        return d


@dataclasses.dataclass(frozen=True)
class MapDiff:
    """The changes from ``old`` to ``new`` and what stayed.

    Attributes:
      changes: the changes, ordered by kind (``KINDS``), then class, then element index.
      unchanged: ``(old_index, new_index, distance_m)`` of the matched pairs that did not move.
      outside_patch: element indices of each map (``"old"``, ``"new"``) that lie outside the
        patch (or are degenerate) and were not compared.
      params: the parameters used.
      covered: differences with too few difference points (rule 5): ``(kind, old_index,
        new_index)``, an index None where the kind has no such side.
      evidence: per side (``"old"``, ``"new"``) what its evidence was: the coverage's frames
        and modality, or None for a map taken as fully observed.
    """

    changes: tuple[Change, ...]
    unchanged: tuple[tuple[int, int, float], ...]
    outside_patch: dict
    params: DiffParams
    covered: tuple[tuple[str, int | None, int | None], ...] = ()
    evidence: dict = dataclasses.field(default_factory=lambda: {"old": None, "new": None})

    @property
    def changed(self) -> bool:
        """Whether a marking changed: any confident change."""
        return any(c.confident for c in self.changes)

    def counts(self) -> dict[str, int]:
        """Number of changes of each kind (every kind present), plus ``confident`` (of those,
        the confident ones), ``unchanged`` and ``covered``."""
        out = {k: sum(c.kind == k for c in self.changes) for k in KINDS}
        out["confident"] = sum(c.confident for c in self.changes)
        out["unchanged"] = len(self.unchanged)
        out["covered"] = len(self.covered)
        return out

    def confident_changes(self) -> tuple[Change, ...]:
        return tuple(c for c in self.changes if c.confident)

    def of_kind(self, kind: str) -> tuple[Change, ...]:
        return tuple(c for c in self.changes if c.kind == kind)

    def to_dict(self) -> dict:
        return {
            "changed": self.changed,
            "counts": self.counts(),
            "changes": [c.to_dict() for c in self.changes],
            "unchanged": [{"old_index": i, "new_index": j, "distance_m": round(d, 4)}
                          for i, j, d in self.unchanged],  # fmt: skip
            "outside_patch": {k: list(v) for k, v in self.outside_patch.items()},
            "covered": [{"kind": k, "old_index": i, "new_index": j} for k, i, j in self.covered],
            "evidence": self.evidence,
            "params": self.params.to_dict(),
        }


def _eid(vmap: VectorMap, index: int) -> str:
    return vmap.elements[index].element_id or str(index)


def _assign(cost: np.ndarray, feasible: np.ndarray) -> list[tuple[int, int]]:
    """Max-cardinality, then min-cost, one-to-one pairs among the feasible entries."""
    from scipy.optimize import linear_sum_assignment

    if cost.size == 0 or not feasible.any():
        return []
    c = np.where(feasible, cost, _BIG)
    rows, cols = linear_sum_assignment(c)
    return [(int(r), int(k)) for r, k in zip(rows, cols, strict=True) if feasible[r, k]]


@dataclasses.dataclass(frozen=True, eq=False)
class Instances:
    """A map's elements in the patch, rasterised alone as the metrics do.

    Attributes:
      index: each instance's position in the map's elements (clip order = map order).
      cls_index: metric class index (0 lane_divider, 1 stop_line, 2 ped_crossing).
      thin: pixel clouds drawn with ``distance_thickness`` (the distances).
      band: pixel clouds drawn with ``overlap_thickness``, crossings as outlines (the IoU).
      filled: flat pixels drawn with ``overlap_thickness``, crossings filled (class changes).
    """

    index: tuple[int, ...]
    cls_index: tuple[int, ...]
    thin: tuple[Any, ...]
    band: tuple[Any, ...]
    filled: tuple[np.ndarray, ...]


def instances(vmap: VectorMap, params: DiffParams) -> Instances:
    """``vmap`` clipped to the patch and rasterised (``irujax.metrics.rasterize``) three ways."""
    from irujax.metrics.distance import PixelCloud
    from irujax.metrics.rasterize import clip_map, rasterize_instances

    shape = canvas_shape(params.patch, params.resolution)
    clipped = clip_map(vmap, params.patch, with_areas=True)

    def draw(thickness: int, fill: bool = False) -> list[np.ndarray]:
        return rasterize_instances(clipped, params.patch, shape, thickness=thickness, fill=fill)

    return Instances(
        index=tuple(e.element_index for e in clipped),
        cls_index=tuple(e.cls_index for e in clipped),
        thin=tuple(PixelCloud(px, shape[1]) for px in draw(params.distance_thickness)),
        band=tuple(PixelCloud(px, shape[1]) for px in draw(params.overlap_thickness)),
        filled=tuple(draw(params.overlap_thickness, fill=True)),
    )


def pair_matrices(a: Instances, b: Instances, rows: list[int], cols: list[int],
                  params: DiffParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    """``(d_ab, d_ba, iou)`` between instances ``rows`` of ``a`` and ``cols`` of ``b``.

    ``d_ab[r, k]`` is the mean distance from the pixels of ``a``'s instance to ``b``'s
    (``irujax.metrics.distance.instance_chamfer`` on the thin rasters), ``iou`` the IoU of the band
    masks (``irujax.metrics.distance.mask_iou``); equal to ``irujax.metrics.evaluation.pairwise_instances`` at those
    thicknesses. Pairs that cannot matter are skipped (``inf`` distances, IoU 0): their band
    masks are disjoint and the gap between their bounding boxes, a lower bound of every point
    distance and so of both means, is at least ``2 * match_radius_m``.
    """
    from irujax.metrics.distance import instance_chamfer, mask_iou

    res = params.resolution
    d_ab = np.full((len(rows), len(cols)), np.inf)
    d_ba = np.full_like(d_ab, np.inf)
    iou = np.zeros_like(d_ab)
    for r, i in enumerate(rows):
        for k, j in enumerate(cols):
            if a.band[i].box_gap(b.band[j]) == 0.0:
                iou[r, k] = mask_iou(a.band[i].flat, b.band[j].flat)
            far = a.thin[i].box_gap(b.thin[j]) * res >= 2.0 * params.match_radius_m
            if far and not iou[r, k]:
                continue
            d_ab[r, k], d_ba[r, k] = instance_chamfer(a.thin[i], b.thin[j], res)
    return d_ab, d_ba, iou


def diff_maps(old: VectorMap, new: VectorMap, *, params: DiffParams | None = None,
              old_coverage: Any = None, new_coverage: Any = None) -> MapDiff:  # fmt: skip
    """The element-level changes from ``old`` to ``new`` (both in the sensor frame).

    ``old_coverage`` / ``new_coverage`` are the maps' evidence (``irujax.evidence.Coverage``);
    None takes that map as having observed the whole patch. See the module docstring for the
    rules. The result does not depend on the order of the
    elements in either map (up to exact ties between distances). ``added`` / ``removed``
    changes carry the distance to the nearest same-class element of the other map when one
    lies within ``2 * match_radius_m`` (else None).

    Raises:
      ValueError: a map is not in the sensor frame.
    """
    from irujax.metrics.distance import instance_chamfer, mask_iou

    p = params if params is not None else DiffParams()
    for name, vmap in (("old", old), ("new", new)):
        if vmap.frame != FRAME_LIDAR:
            raise ValueError(f"the {name} map is in frame {vmap.frame!r}; compare maps in the "
                             f"sensor frame {FRAME_LIDAR!r}")  # fmt: skip
    A, B = instances(old, p), instances(new, p)
    changes: list[Change] = []
    unchanged: list[tuple[int, int, float]] = []
    left_old: list[int] = []  # instance positions in A / B
    left_new: list[int] = []
    nearest: dict[tuple[str, int], tuple[float, float, float, float]] = {}
    for c in range(len(MAP_CLASSES)):
        rows = [i for i, k in enumerate(A.cls_index) if k == c]
        cols = [j for j, k in enumerate(B.cls_index) if k == c]
        d_on, d_no, iou = pair_matrices(A, B, rows, cols, p)
        cd = 0.5 * (d_on + d_no)
        pairs = _assign(cd, (cd < p.match_radius_m) | (iou > p.iou_threshold))
        for r, k in pairs:
            i, j = A.index[rows[r]], B.index[cols[k]]
            if cd[r, k] < p.threshold_m:
                unchanged.append((i, j, float(cd[r, k])))
                continue
            changes.append(Change(
                "moved", old_index=i, new_index=j, old_class=MAP_CLASSES[c],
                new_class=MAP_CLASSES[c], old_id=_eid(old, i), new_id=_eid(new, j),
                distance_m=float(cd[r, k]), cd_old_to_new_m=float(d_on[r, k]),
                cd_new_to_old_m=float(d_no[r, k]), iou=float(iou[r, k]),
            ))  # fmt: skip
        matched_r = {r for r, _ in pairs}
        matched_k = {k for _, k in pairs}
        sides = (("old", rows, matched_r, cd), ("new", cols, matched_k, cd.T))
        for side, idx, matched, mat in sides:
            for r, pos in enumerate(idx):
                if r in matched:
                    continue
                (left_old if side == "old" else left_new).append(pos)
                if mat.shape[1] and np.isfinite(mat[r]).any():
                    k = int(np.argmin(mat[r]))
                    rk = (r, k) if side == "old" else (k, r)
                    nearest[(side, pos)] = (cd[rk], d_on[rk], d_no[rk], iou[rk])

    # class changes among what the same-class matching left
    if left_old and left_new:
        ov = np.zeros((len(left_old), len(left_new)))
        for a, i in enumerate(left_old):
            for b, j in enumerate(left_new):
                if A.cls_index[i] == B.cls_index[j]:
                    continue
                pa, pb = A.filled[i], B.filled[j]
                inter = np.intersect1d(pa, pb, assume_unique=True).size
                ov[a, b] = inter / max(1, min(pa.size, pb.size))
        taken_old, taken_new = set(), set()
        feasible = ov > p.class_overlap
        repaint: dict[int, float | None] = {}  # by new-element position
        for a, b in zip(*np.nonzero(feasible), strict=True):
            # a repaint changes the paint under the new marking (rule 6b); a class the paint
            # does not confirm is a removal and an addition, each weighed on its own
            if b not in repaint:
                repaint[b] = repaint_score(new.elements[B.index[left_new[b]]], old_coverage,
                                           new_coverage, p)  # fmt: skip
            feasible[a, b] = repaint[b] is None or repaint[b] >= p.min_confidence
        for a, b in _assign(-ov, feasible):
            i, j = left_old[a], left_new[b]
            d_on, d_no = instance_chamfer(A.thin[i], B.thin[j], p.resolution)
            oi, nj = A.index[i], B.index[j]
            changes.append(Change(
                "changed_class", old_index=oi, new_index=nj, old_class=old.elements[oi].cls,
                new_class=new.elements[nj].cls, old_id=_eid(old, oi), new_id=_eid(new, nj),
                distance_m=0.5 * (d_on + d_no), cd_old_to_new_m=d_on, cd_new_to_old_m=d_no,
                iou=mask_iou(A.filled[i], B.filled[j]), overlap=float(ov[a, b]),
                paint_changed=repaint[b],
            ))  # fmt: skip
            taken_old.add(i)
            taken_new.add(j)
        left_old = [i for i in left_old if i not in taken_old]
        left_new = [j for j in left_new if j not in taken_new]
    for side, left, inst, vmap in (("old", left_old, A, old), ("new", left_new, B, new)):
        for pos in left:
            near_pair = nearest.get((side, pos))
            d = dict(zip(("distance_m", "cd_old_to_new_m", "cd_new_to_old_m", "iou"),
                         (None,) * 4 if near_pair is None else map(float, near_pair),
                         strict=True))  # fmt: skip
            i = inst.index[pos]
            cls = vmap.elements[i].cls
            if side == "old":
                changes.append(Change("removed", old_index=i, old_class=cls, old_id=_eid(old, i),
                                      **d))  # fmt: skip
            else:
                changes.append(Change("added", new_index=i, new_class=cls, new_id=_eid(new, i),
                                      **d))  # fmt: skip

    def order(c: Change):
        cls = c.old_class if c.old_class is not None else c.new_class
        idx = c.old_index if c.old_index is not None else c.new_index
        return (KINDS.index(c.kind), int(cls), idx)

    weighed, covered = weigh(changes, old, new, old_coverage, new_coverage, p)
    return MapDiff(
        changes=tuple(sorted(weighed, key=order)),
        unchanged=tuple(sorted(unchanged)),
        outside_patch={
            "old": sorted(set(range(len(old))) - set(A.index)),
            "new": sorted(set(range(len(new))) - set(B.index)),
        },
        params=p,
        covered=tuple(sorted(covered, key=lambda t: (t[0], t[1] if t[1] is not None else -1,
                                                     t[2] if t[2] is not None else -1))),
        evidence={"old": _evidence_summary(old_coverage), "new": _evidence_summary(new_coverage)},
    )


# --------------------------------------------------------------------------------------------
# Evidence
# --------------------------------------------------------------------------------------------


def _evidence_summary(cov: Any) -> dict | None:
    if cov is None:
        return None
    return {"frames": int(cov.frames), "modality": cov.modality, "cell_m": cov.grid.cell,
            "observed_fraction": round(cov.observed_fraction(1.0), 4)}  # fmt: skip


def _geometry(e):
    import shapely

    xy = np.asarray(e.xy, np.float64)
    if e.is_polygon and len(xy) >= 3:
        return shapely.Polygon(xy)
    return shapely.LineString(xy) if len(xy) >= 2 else shapely.Point(xy[0])


def _samples(cov: Any, xy: np.ndarray) -> np.ndarray:
    """Ground samples of ``cov`` at ``xy`` (+inf everywhere for a map without coverage)."""
    return np.full(len(xy), np.inf) if cov is None else cov.samples_at(xy)


def evidence_score(absent: np.ndarray, present: np.ndarray, params: DiffParams) -> np.ndarray:
    """Per-point score ``min(1, n_a / need)`` of rule 6 (module docstring)."""
    need = np.minimum(params.saturation_samples,
                      np.maximum(params.min_samples, params.evidence_ratio * present))
    return np.clip(np.where(np.isinf(absent), np.inf, absent) / need, 0.0, 1.0)


UNCONFIRMED = 0.5
"""Paint score of a marking found off the LiDAR's paint where the LiDAR looked (rule 6b)."""


def repaint_score(new_element: Any, old_cov: Any, new_cov: Any,
                  params: DiffParams) -> float | None:  # fmt: skip
    """Rule 6b for a ``changed_class``: how far the paint under the new element changed.

    With ``f_new`` / ``f_old`` the mean paint fractions of the new / old map over its
    footprint, ``clip((1 - f_old / f_new) / (1 - paint_keep), 0, 1)``: 0 where the old map
    saw the same paint (a network calling the same marking another class), 1 from
    ``f_old <= paint_keep * f_new`` (a solid line painted where a zebra's bars and gaps were,
    bars where a stop line was). ``UNCONFIRMED`` for a new element off the paint where its
    LiDAR looked, 1 where it barely looked; None without both paint rasters.
    """
    from irujax.evidence import footprint_points

    if old_cov is None or new_cov is None:
        return None
    pts = footprint_points(new_element, params.footprint_spacing)
    f_new, f_old = new_cov.paint_fraction_at(pts), old_cov.paint_fraction_at(pts)
    if f_new is None or f_old is None or not len(pts):
        return None
    f_new, f_old = float(np.mean(f_new)), float(np.mean(f_old))
    if f_new < params.min_paint_fraction:
        looked = float(np.mean(new_cov.lidar_points_at(pts) >= params.min_samples)) >= 0.5
        return UNCONFIRMED if looked else 1.0
    return float(np.clip((1.0 - f_old / f_new) / (1.0 - params.paint_keep), 0.0, 1.0))


def paint_change_score(absent: np.ndarray | None, present: np.ndarray | None,
                     present_lidar: np.ndarray, params: DiffParams) -> float | None:  # fmt: skip
    """The paint score of rule 6b from the paint fractions ``absent`` / ``present`` and the
    present side's LiDAR ground returns ``present_lidar`` at the difference points (None
    when either map has no paint raster or no point is left)."""
    if absent is None or present is None or not len(present):
        return None
    f_p, f_a = float(np.mean(present)), float(np.mean(absent))
    if f_p >= params.min_paint_fraction:
        return 1.0 - min(1.0, f_a / (params.paint_keep * f_p))
    # off the paint: unconfirmed where the LiDAR looked, no say where it barely did
    return UNCONFIRMED if float(np.mean(present_lidar >= params.min_samples)) >= 0.5 else 1.0


def weigh(changes: list[Change], old: VectorMap, new: VectorMap, old_cov: Any, new_cov: Any,
          params: DiffParams) -> tuple[list[Change], list[tuple[str, int | None, int | None]]]:  # fmt: skip
    """The changes with their evidence (rules 5-7 of the module docstring), and the covered
    differences taken out of them."""
    import shapely

    maps = {"old": old, "new": new}
    covs = {"old": old_cov, "new": new_cov}
    by_class: dict[tuple[str, int], Any] = {}

    def others(side: str, cls: int):
        """Union of the elements of class ``cls`` in map ``side`` (None when it has none)."""
        key = (side, cls)
        if key not in by_class:
            geoms = [_geometry(e) for e in maps[side].elements if int(e.cls) == cls]
            by_class[key] = shapely.union_all(geoms) if geoms else None
        return by_class[key]

    def explaining(side: str, cls: int):
        """Union of the elements of map ``side`` of another class than ``cls`` that the
        other map has too (a same-class element within ``threshold_m``): the markings whose
        paint both maps share (None when there are none)."""
        key = (side, cls, "explaining")
        if key not in by_class:
            other = "new" if side == "old" else "old"
            geoms = []
            for e in maps[side].elements:
                if int(e.cls) == cls:
                    continue
                g, there = _geometry(e), others(other, int(e.cls))
                if there is not None and shapely.distance(g, there) <= params.threshold_m:
                    geoms.append(g)
            by_class[key] = shapely.union_all(geoms) if geoms else None
        return by_class[key]

    def side_score(side: str, index: int) -> tuple[float | None, float | None, int, int]:
        """(score of the other map at the difference points, the paint score there (rule 6b;
        None where it does not apply), their number, footprint size) of element ``index`` of
        map ``side``."""
        from irujax.evidence import footprint_points

        e = maps[side].elements[index]
        pts = footprint_points(e, params.footprint_spacing)
        other = "new" if side == "old" else "old"
        geom = others(other, int(e.cls))
        if geom is not None:
            far = shapely.distance(shapely.points(pts), geom) > params.threshold_m
            pts = pts[far]
        n_total = len(footprint_points(e, params.footprint_spacing))
        if not len(pts):
            return None, None, 0, n_total
        # a map without coverage sees everything where it lacks a marking, and asks only
        # min_samples of the other map where it has one
        present = np.zeros(len(pts)) if covs[side] is None else covs[side].samples_at(pts)
        score = evidence_score(_samples(covs[other], pts), present, params)
        gone = None
        if covs[side] is not None and covs[other] is not None:
            # the absent map's paint near its markings of other classes that both maps hold
            # is theirs
            explained = explaining(other, int(e.cls))
            weigh_pts = pts
            if explained is not None:
                near = shapely.distance(shapely.points(pts), explained) <= params.paint_explained_m
                weigh_pts = pts[~near]
            gone = paint_change_score(covs[other].paint_fraction_at(weigh_pts),
                                    covs[side].paint_fraction_at(weigh_pts),
                                    covs[side].lidar_points_at(weigh_pts), params)  # fmt: skip
        return float(np.mean(score)), gone, len(pts), n_total

    def support(side: str, index: int) -> float | None:
        """The element's class evidence from its map's coverage (None when unknown)."""
        cov = covs[side]
        vmap = maps[side]
        if cov is None or len(cov.element_support) != len(vmap):
            return None
        eid = vmap.elements[index].element_id
        if eid and cov.element_ids[index] and cov.element_ids[index] != eid:
            return None
        return float(cov.element_support[index])

    out: list[Change] = []
    covered: list[tuple[str, int | None, int | None]] = []
    for c in changes:
        seen = {"old": None, "new": None}
        sup = {"old": None, "new": None}
        gone: list[float] = []
        diff_pts = total = 0
        for side, idx in (("old", c.old_index), ("new", c.new_index)):
            if idx is None:
                continue
            score, g, n, t = side_score(side, idx)
            if g is not None and c.kind != "changed_class":
                gone.append(g)
            sup[side] = support(side, idx)
            diff_pts += n
            total += t
            # the map that lacks the marking is the other one: its score is "seen_<other>"
            seen["new" if side == "old" else "old"] = score
        if total == 0 or diff_pts < params.min_difference * total:
            covered.append((c.kind, c.old_index, c.new_index))
            continue
        observed = min(v for v in seen.values() if v is not None)
        strength = [min(1.0, v / params.min_support) for v in sup.values() if v is not None]
        if c.kind == "changed_class" and c.paint_changed is not None:
            gone.append(c.paint_changed)  # repaint_score, taken when the pair was formed
        paint_changed = min(gone) if gone else None
        conf = min([observed, *strength, *([paint_changed] if gone else [])])
        kind = c.kind if observed >= params.min_observed else "unobserved"
        out.append(dataclasses.replace(
            c, kind=kind, candidate=c.kind, confidence=conf, seen_old=seen["old"],
            seen_new=seen["new"], difference_points=diff_pts, support_old=sup["old"],
            support_new=sup["new"], paint_changed=paint_changed,
            confident=kind != "unobserved" and conf >= params.min_confidence,
        ))  # fmt: skip
    return out, covered


# --------------------------------------------------------------------------------------------
# Report and picture
# --------------------------------------------------------------------------------------------


def report(diff: MapDiff, *, old: str | Path | None = None, new: str | Path | None = None) -> dict:
    """The JSON-able report of ``diff`` (what ``changes.json`` holds)."""
    out: dict[str, Any] = {}
    if old is not None or new is not None:
        out["inputs"] = {"old": None if old is None else str(old),
                         "new": None if new is None else str(new)}  # fmt: skip
    out.update(diff.to_dict())
    return out


_KIND_COLORS = {
    "removed": (0.85, 0.1, 0.1),
    "added": (0.85, 0.1, 0.1),
    "moved": (1.0, 0.45, 0.0),
    "changed_class": (0.75, 0.0, 0.85),
    "unobserved": (0.55, 0.55, 0.55),
}


def _rgb(cls: int) -> tuple[float, float, float]:
    r, g, b = CLASS_COLORS_RGB[cls]
    return (r / 255.0, g / 255.0, b / 255.0)


def _ring_or_line(e) -> np.ndarray:
    return np.vstack([e.xy, e.xy[:1]]) if e.is_polygon else e.xy


def render_diff(path: str | Path, old: VectorMap, new: VectorMap, diff: MapDiff, *,
                title: str | None = None) -> Path:  # fmt: skip
    """Writes a PNG: the old map (left) and the new map (right) over the patch, with changes
    highlighted (removed / added red, moved orange with its old place dashed in the new
    panel, repainted purple; small elements circled) over every element in its class colour.

    The layout is ``irujax.export.pictures.bev_layout`` of the patch's grid: sensor x up,
    y left, as ``render_bev``. The PNG is deterministic (no timestamp metadata).
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    from irujax.export.pictures import bev_layout, finish_bev_panel

    p = diff.params
    x0, y0, x1, y1 = p.patch.bounds
    grid = GridSpec.from_bounds(x0, x1, y0, y1, p.resolution)
    lay = bev_layout(grid, panels=2)
    W, H = lay.width, lay.height
    fig = Figure(figsize=(W / lay.dpi, H / lay.dpi), dpi=lay.dpi)
    FigureCanvasAgg(fig)
    fig.patch.set_facecolor("white")
    lw = 1.5 * 72.0 / lay.dpi
    hl = 7.0 * 72.0 / lay.dpi
    highlight: list[dict[int, str]] = [{}, {}]
    for c in diff.changes:
        if c.old_index is not None:
            highlight[0][c.old_index] = c.kind
        if c.new_index is not None:
            highlight[1][c.new_index] = c.kind
    counts = diff.counts()
    for k, (name, vmap) in enumerate((("old", old), ("new", new))):
        ax = lay.add_panel_axes(fig, k)
        ax.set_facecolor((0.93, 0.93, 0.93))
        if k == 1:  # where the moved elements were
            for c in diff.of_kind("moved"):
                xy = _ring_or_line(old.elements[c.old_index])
                ax.plot(xy[:, 1], xy[:, 0], color=_KIND_COLORS["moved"], linewidth=lw,
                        linestyle=(0, (3, 2)), zorder=2)  # fmt: skip
        for idx, e in enumerate(vmap.elements):
            xy = _ring_or_line(e)
            kind = highlight[k].get(idx)
            if kind is not None:
                ax.plot(xy[:, 1], xy[:, 0], color=_KIND_COLORS[kind], linewidth=hl, zorder=3,
                        solid_capstyle="round", solid_joinstyle="round", alpha=0.6)  # fmt: skip
                extent = float(np.max(np.ptp(e.xy, axis=0)))
                if extent < 4.0:  # small elements also get a ring around them
                    cx, cy = e.xy[:, 0].mean(), e.xy[:, 1].mean()
                    ax.add_patch(Circle((cy, cx), 0.5 * extent + 1.5, fill=False, linewidth=lw,
                                        edgecolor=_KIND_COLORS[kind], zorder=5))  # fmt: skip
            ax.plot(xy[:, 1], xy[:, 0], color=_rgb(int(e.cls)), linewidth=lw, zorder=4)
        finish_bev_panel(ax, grid, name, vmap)
    handles = [Line2D([0], [0], color=_rgb(int(c)), linewidth=2) for c in MAP_CLASSES]
    labels = [CLASS_NAMES[c] for c in MAP_CLASSES]
    for kind in ("removed", "moved", "changed_class", "unobserved"):
        handles.append(Line2D([0], [0], color=_KIND_COLORS[kind], linewidth=4))
        labels.append({"removed": "removed / added"}.get(kind, kind))
    fig.legend(handles, labels, loc="upper right", ncol=3, fontsize=7, frameon=False,
               bbox_to_anchor=(1.0 - lay.right / W, 1.0))  # fmt: skip
    summary = ", ".join(f"{counts[kind]} {kind}" for kind in KINDS)
    text = f"{title}: {summary}" if title else summary
    fig.text(lay.left / W, 1.0 - 8 / H, text, fontsize=8, va="top", ha="left")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=lay.dpi, metadata={"Software": None})
    return atomic.write_bytes(path, buf.getvalue())


def write_diff(out_dir: str | Path, old: VectorMap, new: VectorMap, diff: MapDiff, *,
               old_path: str | Path | None = None, new_path: str | Path | None = None,
               picture: bool = True, title: str | None = None) -> dict:  # fmt: skip
    """Writes ``changes.json`` (and ``changes.png``) into ``out_dir``; returns the report."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rep = report(diff, old=old_path, new=new_path)
    atomic.write_json(out_dir / "changes.json", rep)
    if picture:
        render_diff(out_dir / "changes.png", old, new, diff, title=title)
    return rep


def format_diff(diff: MapDiff) -> str:
    """Human-readable lines: the counts, then one line per change."""
    c = diff.counts()
    lines = [", ".join(f"{c[k]} {k}" for k in KINDS)
             + f" ({c['confident']} confident; {c['unchanged']} unchanged, {c['covered']} "
             "covered by the other map)"]  # fmt: skip
    for side in ("old", "new"):
        if diff.evidence.get(side) is None:
            lines.append(f"  note: the {side} map has no coverage file: taken as having "
                         "observed the whole patch")  # fmt: skip
    for ch in diff.changes:
        kind = ch.candidate or ch.kind
        if kind == "changed_class":
            what = (f"{CLASS_NAMES[ch.old_class]} {ch.old_id} -> {CLASS_NAMES[ch.new_class]} "
                    f"{ch.new_id} (overlap {ch.overlap:.2f})")  # fmt: skip
        elif kind == "moved":
            what = (f"{CLASS_NAMES[ch.old_class]} {ch.old_id} -> {ch.new_id} by "
                    f"{ch.distance_m:.2f} m")
        elif kind == "removed":
            what = f"{CLASS_NAMES[ch.old_class]} {ch.old_id}"
        else:
            what = f"{CLASS_NAMES[ch.new_class]} {ch.new_id}"
        if ch.kind == "unobserved":
            what = f"{kind} {what}"
        if ch.confidence is not None:
            what += f"  confidence {ch.confidence:.2f}{' (confident)' if ch.confident else ''}"
        if ch.paint_changed is not None and ch.paint_changed < 1.0:
            what += ("  (no LiDAR paint under it)" if ch.paint_changed == UNCONFIRMED
                     else f"  (paint changed {ch.paint_changed:.2f})")  # fmt: skip
        lines.append(f"  {ch.kind:<14}{what}")
    return "\n".join(lines)
