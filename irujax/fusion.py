"""Result-level fusion of vector maps: the union of two maps with duplicates merged.

The paper fuses "the vector map output from the point cloud and the vector map output from the
image ... by taking the concatenation set". A plain concatenation keeps every marking twice
where both branches saw it, so here the union is taken with duplicates merged:

1. **Matching**, per class, between the elements of ``a`` and those of ``b`` (never within one
   map). Each element's geometry (polyline, or a crossing's closed outline) is sampled every
   ``sample_step`` metres.

   - Lines: with ``S`` the shorter element and ``L`` the longer, they match when the mean
     distance from ``S``'s samples to ``L`` (one-way Chamfer) is at most ``max_distance`` and
     at least ``min_overlap`` of ``S``'s samples lie within ``max_distance`` of ``L``.
   - Crossings: they match when their polygons' IoU is at least ``min_iou``, or the
     intersection covers at least ``min_overlap`` of the smaller polygon (one branch saw only
     part of the crossing).

   Matches link elements into groups (connected components: one element of ``a`` may merge
   two pieces of ``b``).
2. **Merging** a group into one element of ``source="fusion"``:

   - Lines: one orthogonal least-squares polyline (``lines.fit_polyline``; stop lines one
     ``lines.fit_line`` segment) through the samples of all members, each sample weighted by its
     member's weight ``w = confidence * support`` (``support`` from the element's attributes,
     1 when absent), parametrised by arc length along the longest member. The result spans the
     union of the members' extents.
   - Crossings: the union of the members' polygons (what either branch saw painted), exterior
     ring only, simplified by ``simplify_tolerance``.
   - ``confidence = 1 - prod(1 - c_i)`` (independent branches that agree raise it);
     ``frames_used = max``; ``style`` from the heaviest member; ``attributes["merged_from"]``
     lists the members' sources and ids.

Unmatched elements are kept as they are (their source stays ``camera`` / ``lidar``).
"""

import dataclasses
import math

import numpy as np
import shapely
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from irujax.vectorize import lines
from irujax.types import CLASS_NAMES, MAP_CLASSES, MapClass, MapElement, VectorMap


@dataclasses.dataclass(frozen=True, slots=True)
class MergeParams:
    """Thresholds for ``merge_maps``.

    Attributes:
      max_distance: lines match when the shorter's mean distance to the longer is at most
        this, metres (and samples within it count as overlapping).
      min_overlap: fraction of the shorter line's samples (or of the smaller polygon's area)
        that must overlap the other element.
      min_iou: crossings match from this polygon IoU on.
      sample_step: geometry sampling step, metres.
      bin_length: cross-section length for the merged polyline fit, metres.
      tolerance: Douglas-Peucker tolerance of the merged polyline, metres.
      simplify_tolerance: simplification of merged crossing outlines, metres.
    """

    max_distance: float = 0.75
    min_overlap: float = 0.5
    min_iou: float = 0.3
    sample_step: float = 0.25
    bin_length: float = 0.5
    tolerance: float = 0.08
    simplify_tolerance: float = 0.1

    def __post_init__(self):
        for name in ("max_distance", "sample_step", "bin_length"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"MergeParams.{name} must be a finite number > 0, got {v!r}")
        for name in ("min_overlap", "min_iou"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0.0 <= v <= 1.0):
                raise ValueError(f"MergeParams.{name} must be in [0, 1], got {v!r}")
        for name in ("tolerance", "simplify_tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"MergeParams.{name} must be a finite number >= 0, got {v!r}")


def _geometry(e: MapElement) -> shapely.Geometry:
    if e.is_polygon:
        return shapely.Polygon(e.xy)
    if len(e.xy) == 1:
        return shapely.Point(e.xy[0])
    return shapely.LineString(e.xy)


def _outline(e: MapElement) -> shapely.LineString:
    """The element's line (open polyline, or a crossing's closed ring)."""
    xy = e.xy
    if e.is_polygon:
        xy = np.vstack([xy, xy[:1]])
    if len(xy) == 1:
        xy = np.vstack([xy, xy])
    return shapely.LineString(xy)


def sample_element(e: MapElement, step: float) -> np.ndarray:
    """(S, 2) points every ``step`` metres along the element's outline, both ends included."""
    line = _outline(e)
    length = line.length
    if length == 0:
        return np.asarray(line.coords)[:1, :2].copy()
    k = max(1, int(math.ceil(length / step)))
    d = np.linspace(0.0, length, k + 1)
    return shapely.get_coordinates(shapely.line_interpolate_point(line, d))


def _weight(e: MapElement) -> float:
    support = e.attributes.get("support", 1.0)
    try:
        support = float(support)
    except (TypeError, ValueError):
        support = 1.0
    return max(e.confidence, 1e-6) * max(support, 1e-6)


def _lines_match(ea: MapElement, eb: MapElement, params: MergeParams) -> bool:
    la, lb = _outline(ea), _outline(eb)
    short, long_ = (ea, lb) if la.length <= lb.length else (eb, la)
    s = sample_element(short, params.sample_step)
    d = shapely.distance(long_, shapely.points(s))
    return bool(
        d.mean() <= params.max_distance and (d <= params.max_distance).mean() >= params.min_overlap
    )


def _polygons_match(ea: MapElement, eb: MapElement, params: MergeParams) -> bool:
    pa, pb = shapely.make_valid(_geometry(ea)), shapely.make_valid(_geometry(eb))
    inter = shapely.intersection(pa, pb).area
    if inter <= 0:
        return False
    union = shapely.union(pa, pb).area
    smaller = min(pa.area, pb.area)
    return bool(
        inter / union >= params.min_iou or (smaller > 0 and inter / smaller >= params.min_overlap)
    )


def _merge_lines(members: list[MapElement], params: MergeParams) -> np.ndarray:
    samples, weights = [], []
    for e in members:
        s = sample_element(e, params.sample_step)
        samples.append(s)
        weights.append(
            np.full(len(s), _weight(e) / len(s) * max(_outline(e).length, params.sample_step))
        )
    pts = np.concatenate(samples)
    w = np.concatenate(weights)
    longest = max(members, key=lambda e: _outline(e).length)
    if members[0].cls == MapClass.STOP_LINE:
        ref = longest.xy[-1] - longest.xy[0]
        f = lines.fit_line(pts, w, reference=ref)
        return np.stack([f.start, f.end])
    t = lines.chain_parameter(pts, longest.xy)
    # Samples beyond the longest member's ends get t continued linearly along its end tangents.
    ta, tb = lines.end_tangents(longest.xy)
    length = lines.polyline_length(longest.xy)
    before = (pts - longest.xy[0]) @ ta
    after = (pts - longest.xy[-1]) @ tb
    t = np.where((t <= 0) & (before > 0), -before, t)
    t = np.where((t >= length) & (after > 0), length + after, t)
    return lines.fit_polyline(
        pts, t, bin_length=params.bin_length, tolerance=params.tolerance, weights=w
    )


def _merge_polygons(members: list[MapElement], params: MergeParams) -> np.ndarray:
    from irujax.vectorize import shapes

    poly = shapely.union_all([shapely.make_valid(_geometry(e)) for e in members])
    poly = shapes.largest_polygon(poly)
    poly = shapely.Polygon(poly.exterior)
    if params.simplify_tolerance > 0:
        simple = shapely.simplify(poly, params.simplify_tolerance, preserve_topology=True)
        poly = shapes.largest_polygon(simple) if not simple.is_empty else poly
    poly = shapes.counter_clockwise(poly)
    return np.asarray(poly.exterior.coords)[:-1]


def merge_maps(a: VectorMap, b: VectorMap, *, params: MergeParams = MergeParams()) -> VectorMap:
    """The union of two vector maps (camera branch, LiDAR branch) with duplicates merged.

    See the module docstring for the matching and merging rules.

    Args:
      a: a vector map.
      b: a vector map in the same frame.
      params: thresholds.

    Returns:
      A map in the same frame: per class, the merged groups (``source="fusion"``, ids
      ``"fusion-<class name>-<k>"``) followed by the unmatched elements of ``a`` then ``b``
      (ids kept; made unique with a ``"a:"``/``"b:"`` prefix where they collide), each of these
      runs by decreasing confidence. ``meta["merge"]`` counts merged and kept elements.

    Raises:
      ValueError: the maps are in different frames.
    """
    if a.frame != b.frame:
        raise ValueError(f"merge_maps: maps are in different frames ({a.frame!r} vs {b.frame!r})")
    out: list[MapElement] = []
    stats = {"merged_groups": 0, "kept_a": 0, "kept_b": 0}
    used_ids: set[str] = set()
    for cls in MAP_CLASSES:
        ea, eb = a.of_class(cls), b.of_class(cls)
        na, nb = len(ea), len(eb)
        match = _polygons_match if cls == MapClass.PED_CROSSING else _lines_match
        ii, jj = [], []
        if na and nb:
            ga = shapely.buffer(
                np.array([_geometry(e) for e in ea], dtype=object), params.max_distance
            )
            tree = shapely.STRtree(np.array([_geometry(e) for e in eb], dtype=object))
            qa, qb = tree.query(ga, predicate="intersects")
            for i, j in zip(qa.tolist(), qb.tolist(), strict=True):
                if match(ea[i], eb[j], params):
                    ii.append(i)
                    jj.append(na + j)
        n = na + nb
        graph = coo_matrix((np.ones(len(ii)), (ii, jj)), shape=(n, n))
        _, comp = connected_components(graph, directed=False)
        everything = list(ea) + list(eb)
        sizes = np.bincount(comp, minlength=n)
        merged, kept = [], []
        for g in np.unique(comp):
            idx = np.flatnonzero(comp == g)
            if sizes[g] == 1:
                e = everything[idx[0]]
                kept.append((0 if idx[0] < na else 1, e))
                continue
            members = [everything[k] for k in idx]
            if cls == MapClass.PED_CROSSING:
                pts = _merge_polygons(members, params)
            else:
                pts = _merge_lines(members, params)
            heaviest = max(members, key=_weight)
            conf = 1.0 - float(np.prod([1.0 - m.confidence for m in members]))
            attrs = {k: v for k, v in heaviest.attributes.items() if k in ("style", "color")}
            attrs["support"] = float(sum(float(m.attributes.get("support", 1.0)) for m in members))
            attrs["merged_from"] = [[m.source, m.element_id] for m in members]
            merged.append(
                MapElement(
                    cls=cls,
                    points=pts,
                    confidence=min(1.0, max(0.0, conf)),
                    source="fusion",
                    frames_used=max(m.frames_used for m in members),
                    attributes=attrs,
                )
            )
        merged.sort(key=lambda e: -e.confidence)
        for k, e in enumerate(merged):
            eid = f"fusion-{CLASS_NAMES[cls]}-{k}"
            used_ids.add(eid)
            out.append(dataclasses.replace(e, element_id=eid))
        stats["merged_groups"] += len(merged)
        kept.sort(key=lambda se: (se[0], -se[1].confidence))
        for side, e in kept:
            stats["kept_b" if side else "kept_a"] += 1
            eid = e.element_id
            if eid in used_ids or not eid:
                eid = ("b:" if side else "a:") + (eid or f"{CLASS_NAMES[cls]}-{len(used_ids)}")
            used_ids.add(eid)
            out.append(dataclasses.replace(e, element_id=eid))
    meta = {"merge": stats, "inputs": [dict(a.meta), dict(b.meta)]}
    return VectorMap(tuple(out), frame=a.frame, meta=meta)
