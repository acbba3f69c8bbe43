"""Both fusions of the two branches: of their cell labels on the grid, and of their vector maps.

**Cell labels** (``fuse_cells``, inside the pipeline's jitted ``finish``): the camera branch's
class per cell comes from the votes of the projected ground points (``camera_cell_classes``:
the winning map class needs ``min_votes`` votes and ``min_fraction`` of all the cell's votes),
gated by the LiDAR intensity (``intensity_contrast``: a camera-labelled cell whose mean
intensity is below ``min_intensity_contrast`` times that of the occupied cells around it is
dropped), and its crossings are completed along the paint the LiDAR sees
(``irujax.stages.paint.complete`` with ``missed_dividers=False`` and ``CAMERA_FILL_CLASSES``:
a zebra whose bars the camera labelled only in part gets the rest of its bars' bright cells;
nothing the camera did not label is added). The LiDAR branch's class per cell comes from the
BEV network. Their union per class, with each cell's evidence (camera votes, at least 1 on a
completed cell, + 1 for a LiDAR label), is what the pipeline clusters
(``fusion_method="points"``).

**Vector maps** (``merge_maps``, on the host, ``fusion_method="vectors"``): the union of two
maps with duplicates merged.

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
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import shapely
from jaxtyping import Array, Bool, Float, Int
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from irujax import segment
from irujax.stages import bev, paint, ring_contrast
from irujax.vectorize import lines
from irujax.types import (
    CLASS_NAMES,
    MAP_CLASSES,
    NUM_CLASSES,
    GridSpec,
    MapClass,
    MapElement,
    VectorMap,
)


# --------------------------------------------------------------------------------------------
# Cell labels: the union of the two branches on the grid (jitted)
# --------------------------------------------------------------------------------------------


class CellLabels(NamedTuple):
    """Per-cell results of the two branches and their fusion.

    Attributes:
      bev_image: (nx, ny, 2) the BEV net's input (mean intensity, occupancy).
      camera: (nx, ny) int32 class from the camera votes (0 = none).
      lidar: (nx, ny) int32 class from the BEV net on occupied cells (0 = none).
      selected: (3, nx, ny) bool, per map class, the cells the configured modality keeps.
      support: (3, nx, ny) float32 evidence per map class (camera votes, at least 1 on a cell
        completed along the paint, + 1 for a LiDAR label).
      centroid: (nx, ny, 3) float32 mean position of the ground points of each cell.
      counts: (3,) int32 number of selected cells per map class.
      height: (nx, ny) float32 ground height above the fitted plane, metres, 0 where empty
        (``irujax.stages.ring_contrast.ground_residual``; kerbs for ``irujax.vectorize.structure``).
      paint: (nx, ny) bool, the cells the LiDAR sees as paint, whatever either network says:
        ``irujax.stages.paint.paint_cells`` with ``EVIDENCE_MIN_CONTRAST`` on the ring-contrast
        features with the ``"road"`` asphalt level of ``irujax.stages.ring_contrast`` (at
        least twice their ring's asphalt, on the ground); the evidence of what is painted that
        ``irujax diff`` weighs (``irujax.evidence``). All False where no paint rule was given.
    """

    bev_image: Float[Array, "nx ny 2"]
    camera: Int[Array, "nx ny"]
    lidar: Int[Array, "nx ny"]
    selected: Bool[Array, "3 nx ny"]
    support: Float[Array, "3 nx ny"]
    centroid: Float[Array, "nx ny 3"]
    counts: Int[Array, " 3"]
    height: Float[Array, "nx ny"]
    paint: Bool[Array, "nx ny"]


# the classes the camera branch's cells are completed with along the paint: crossings only (a
# stop line's paint region holds the ends of the dividers that meet it; irujax.stages.paint)
CAMERA_FILL_CLASSES = (int(MapClass.PED_CROSSING),)

EVIDENCE_MIN_CONTRAST = 2.0
"""Contrast against the ring's ``"road"`` asphalt level from which a cell is paint in
``CellLabels.paint``. Lower than completion's ``PaintParams.min_contrast`` (3): a LiDAR whose
intensity saturates near the pole returns its paint at the top of its scale, only 2-3 times
the asphalt there, and the evidence must see that paint. Completion adds labels, so it keeps
the stricter rule; the evidence only compares two maps of one sensor with each other."""


def camera_cell_classes(votes: Int[Array | np.ndarray, "nx ny c"], params: segment.CameraParams) -> Int[Array, "nx ny"]:
    """The camera branch's class per cell from accumulated votes (0 = no decision).

    The winning map class (ties -> the lower class id) must have at least ``min_votes``
    votes and at least ``min_fraction`` of all the cell's votes, background votes included.
    """
    votes = jnp.asarray(votes, jnp.int32)
    total = jnp.sum(votes, axis=-1)
    best = jnp.argmax(votes[..., 1:], axis=-1).astype(jnp.int32) + 1
    best_votes = jnp.take_along_axis(votes, best[..., None], axis=-1)[..., 0]
    ok = (best_votes >= params.min_votes) & (
        best_votes.astype(jnp.float32) >= jnp.float32(params.min_fraction) * total.astype(jnp.float32)
    )
    return jnp.where(ok, best, 0)


def intensity_contrast(
    image: Float[Array, "nx ny 2"], window: int
) -> tuple[Float[Array, "nx ny"], Bool[Array, "nx ny"]]:
    """Each occupied cell's mean intensity over the mean of the occupied cells in the
    ``window`` x ``window`` square around it; and where that background is defined."""
    inten, occ = image[..., 0], image[..., 1]

    def box(a: jax.Array) -> jax.Array:
        # separable: a column pass then a row pass, 2 * window adds a cell (XLA's CPU
        # reduce_window does the window x window square literally: ~10x slower at 21)
        a = jax.lax.reduce_window(a, 0.0, jax.lax.add, (window, 1), (1, 1), padding="SAME")
        return jax.lax.reduce_window(a, 0.0, jax.lax.add, (1, window), (1, 1), padding="SAME")

    n = box(occ)
    background = box(inten * occ) / jnp.maximum(n, 1.0)
    ok = (n > 0) & (background > 0)
    return jnp.where(ok, inten / jnp.where(ok, background, 1.0), 0.0), ok


def fuse_cells(
    state: bev.BevState, lidar: Int[Array, "nx ny"] | None, *,
    camera: segment.CameraParams | None, grid: GridSpec,
    paint_params: paint.PaintParams | None = None,
    paint_features: Float[Array, "nx ny 4"] | None = None,
) -> CellLabels:  # fmt: skip
    """The camera branch's cells from the votes, and the union with the LiDAR branch's.

    Args:
      state: the accumulated grid.
      lidar: the LiDAR branch's class per cell (``irujax.pipeline.lidar_stage``), None
        without a LiDAR branch.
      camera: the camera branch's parameters, None without a camera branch.
      grid: the BEV grid of ``state``.
      paint_params: paint completion of the camera branch's cells (``irujax.stages.paint``,
        completion only, after the LiDAR gate) when given, enabled and ``camera`` is set; when
        given, its paint rule also gives ``CellLabels.paint``.
      paint_features: the grid's ring-contrast features (``ring_contrast.INPUT_KIND``) when
        the caller has them (the LiDAR branch's completion read them); computed otherwise.
    """
    image = bev.bev_image(state.sum_intensity, state.count)
    occupied = state.count > 0
    features = paint_features
    if paint_params is not None and features is None:
        stats = bev.cell_stats(state.sum_intensity, state.count, state.sum_z)
        features = bev.network_input(stats, kind=ring_contrast.INPUT_KIND, grid=grid)
    if camera is not None:
        cam = jnp.where(occupied, camera_cell_classes(state.votes, camera), 0)
        if camera.min_intensity_contrast > 0:
            # LiDAR gate: the camera may not call a cell paint that the LiDAR sees as asphalt
            contrast, defined = intensity_contrast(image, camera.contrast_window)
            bright = contrast >= jnp.float32(camera.min_intensity_contrast)
            cam = jnp.where(defined & ~bright, 0, cam)
        if paint_params is not None and paint_params.enabled and paint_params.camera:
            cam = paint.complete(cam, features, grid=grid, params=paint_params,
                                 missed_dividers=False, fill_classes=CAMERA_FILL_CLASSES)
    else:
        cam = jnp.zeros(grid.shape, jnp.int32)
    lid = lidar if lidar is not None else jnp.zeros(grid.shape, jnp.int32)
    classes = jnp.arange(1, NUM_CLASSES, dtype=jnp.int32)[:, None, None]
    cam_c = cam[None] == classes
    lid_c = lid[None] == classes
    # result-level fusion: the union of both branches' labelled cells, per class
    selected = cam_c | lid_c
    votes = jnp.moveaxis(state.votes[..., 1:], -1, 0).astype(jnp.float32)
    # a camera cell completed along the paint has no camera vote of its class: like a LiDAR
    # label, it counts 1 (a cluster of such cells must keep a positive weight)
    support = jnp.where(cam_c, jnp.maximum(votes, 1.0), 0.0) + lid_c.astype(jnp.float32)
    centroid, _ = bev.cell_centroids(state, grid=grid)
    counts = jnp.sum(selected, axis=(1, 2), dtype=jnp.int32)
    height = ring_contrast.ground_residual(centroid[..., 2], occupied, grid=grid)
    if paint_params is not None:
        # the features at the road level: only the contrast channel depends on the level
        road_contrast = ring_contrast.contrast(image[..., 0], occupied, grid=grid, level="road")
        road = features.at[..., 0].set(road_contrast)
        rule = dataclasses.replace(paint_params, min_contrast=EVIDENCE_MIN_CONTRAST)
        painted = paint.paint_cells(road, rule) & occupied
    else:
        painted = jnp.zeros(grid.shape, bool)
    return CellLabels(image, cam, lid, selected, support, centroid, counts, height, painted)


# --------------------------------------------------------------------------------------------
# Vector maps: the union of two maps with duplicates merged (host, float64)
# --------------------------------------------------------------------------------------------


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
