"""Polygon elements (pedestrian crossings): alpha shapes, grouping zebra bars, outlines.

Host-side NumPy/SciPy/shapely, float64.

- ``alpha_shape``: the alpha shape of a planar point set as the union of its Delaunay
  triangles whose circumradius is below ``alpha_radius`` (``alphashape``'s rule with
  ``alpha = 1 / alpha_radius``). Delaunay triangles form an exact coverage, so their union is
  ``shapely.coverage_union_all``: exact and linear-time.
- ``group_clusters``: merges the separate clusters of one zebra crossing's bars (bars 0.45 m
  wide with 0.6 m gaps are separate 0.5 m clusters) into crossings, by proximity of their
  convex hulls and agreement of their orientations.
- ``crossing_outlines``: one polygon per crossing from the alpha shape of a group's points:
  parts closed morphologically, holes dropped, grown by half the point spacing and
  simplified; returned as counter-clockwise exterior rings, not closed.
"""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""


def _as_points(points: ArrayIn) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points: expected shape (N, 2), got {p.shape}")
    return p


def circumradii(triangles: ArrayIn) -> np.ndarray:
    """(T,) circumradius ``abc / (4 area)`` of (T, 3, 2) triangles; ``inf`` for degenerate ones.

    >>> circumradii([[[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]]).round(6).tolist()
    [1.414214]
    """
    tri = np.asarray(triangles, dtype=np.float64).reshape(-1, 3, 2)
    a = np.linalg.norm(tri[:, 1] - tri[:, 2], axis=1)
    b = np.linalg.norm(tri[:, 0] - tri[:, 2], axis=1)
    c = np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1)
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    area2 = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])  # twice the area
    out = np.full(len(tri), np.inf)
    ok = area2 > 1e-12 * np.maximum(a * b * c, 1e-300) ** (2.0 / 3.0)
    out[ok] = a[ok] * b[ok] * c[ok] / (2.0 * area2[ok])
    return out


def alpha_shape(points: ArrayIn, alpha_radius: float) -> shapely.Geometry:
    """The alpha shape of ``points``: Delaunay triangles of circumradius < ``alpha_radius``, united.

    This is the region ``alphashape.alphashape(points, 1 / alpha_radius)`` describes (that
    package also fills holes; this function keeps them). Duplicate points are removed first.

    Args:
      points: (N, 2) metres.
      alpha_radius: circumradius limit, metres; gaps narrower than about twice this are bridged.

    Returns:
      A shapely ``Polygon`` or ``MultiPolygon``; an empty ``Polygon`` when fewer than 3
      distinct points, all points collinear, or no triangle passes.

    >>> sq = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]
    >>> round(alpha_shape(sq, 1.0).area, 6), alpha_shape(sq, 0.5).is_empty
    (1.0, True)
    """
    if not alpha_radius > 0:
        raise ValueError(f"alpha_radius must be > 0, got {alpha_radius}")
    p = np.unique(_as_points(points), axis=0)
    if len(p) < 3:
        return shapely.Polygon()
    q = p - p.mean(axis=0)
    if np.linalg.matrix_rank(q, tol=1e-9 * max(1.0, float(np.abs(q).max()))) < 2:
        return shapely.Polygon()
    try:
        tri = Delaunay(p)
    except QhullError:
        return shapely.Polygon()
    corners = p[tri.simplices]
    keep = circumradii(corners) < alpha_radius
    if not np.any(keep):
        return shapely.Polygon()
    polys = shapely.polygons(corners[keep])
    return shapely.coverage_union_all(polys)


def _principal(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit principal axis and elongation sqrt(l1 / l2) (inf for a line) of points."""
    q = points - points.mean(axis=0)
    if len(points) < 2:
        return np.array([1.0, 0.0]), 1.0
    _, s, vt = np.linalg.svd(q, full_matrices=False)
    if s[0] <= 1e-12:
        return np.array([1.0, 0.0]), 1.0
    elong = math.inf if len(s) < 2 or s[1] <= 1e-12 else float(s[0] / s[1])
    return vt[0], elong


def group_clusters(
    points: ArrayIn,
    labels: ArrayIn,
    *,
    max_distance: float = 2.0,
    max_angle_deg: float = 20.0,
    min_elongation: float = 2.0,
) -> np.ndarray:
    """Groups clusters (zebra bars) that belong to one crossing.

    Two clusters are linked when their convex hulls are within ``max_distance`` of each other
    and, if both are elongated (principal-axis elongation ``sqrt(l1/l2) >= min_elongation``),
    their axes differ by at most ``max_angle_deg``. Groups are the connected components of the
    links (single linkage). Bars of one crossing are parallel and 0.6 m apart (1.65 m with
    one bar hidden); bars of crossings on perpendicular legs stay apart.

    Args:
      points: (N, 2).
      labels: (N,) int cluster label per point, -1 for points in no cluster.
      max_distance: metres.
      max_angle_deg: degrees.
      min_elongation: elongation from which a cluster's orientation is trusted.

    Returns:
      (N,) int64 group label per point (-1 where ``labels`` is -1), numbered 0.. in order of
      each group's smallest cluster label.
    """
    p = _as_points(points)
    lab = np.asarray(labels).reshape(-1).astype(np.int64)
    if lab.shape != (len(p),):
        raise ValueError(f"labels: expected shape ({len(p)},), got {lab.shape}")
    ids = np.unique(lab[lab >= 0])
    out = -np.ones(len(p), dtype=np.int64)
    if len(ids) == 0:
        return out
    hulls, axes, elong = [], [], []
    for c in ids:
        pc = p[lab == c]
        hulls.append(shapely.convex_hull(shapely.multipoints(pc)))
        a, e = _principal(pc)
        axes.append(a)
        elong.append(e)
    hulls = np.array(hulls, dtype=object)
    tree = shapely.STRtree(hulls)
    ii, jj = tree.query(hulls, predicate="dwithin", distance=max_distance)
    sel = ii < jj
    ii, jj = ii[sel], jj[sel]
    axes_a = np.asarray(axes)
    el = np.asarray(elong)
    cosang = np.abs(np.einsum("ij,ij->i", axes_a[ii], axes_a[jj]))
    both = (el[ii] >= min_elongation) & (el[jj] >= min_elongation)
    ok = ~both | (cosang >= math.cos(math.radians(max_angle_deg)))
    ii, jj = ii[ok], jj[ok]
    k = len(ids)
    graph = coo_matrix((np.ones(len(ii)), (ii, jj)), shape=(k, k))
    _, comp = connected_components(graph, directed=False)
    # Renumber groups in order of their smallest cluster label.
    _, first = np.unique(comp, return_index=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    group_of_cluster = rank[comp]
    idx = np.searchsorted(ids, lab[lab >= 0])
    out[lab >= 0] = group_of_cluster[idx]
    return out


def largest_polygon(geom: shapely.Geometry) -> shapely.Polygon:
    """The largest-area polygon part of ``geom`` (an empty Polygon if it has none)."""
    parts = [
        g for g in shapely.get_parts(geom) if isinstance(g, shapely.Polygon) and not g.is_empty
    ]
    if not parts:
        return shapely.Polygon()
    return max(parts, key=lambda g: g.area)


def crossing_outlines(
    points: ArrayIn,
    *,
    alpha_radius: float = 1.0,
    closing_radius: float = 1.0,
    dilation: float = 0.05,
    simplify_tolerance: float = 0.1,
    min_area: float = 0.0,
) -> list[np.ndarray]:
    """The outlines of the crossings in a group of points (the bars of one crossing, usually).

    1. ``alpha_shape(points, alpha_radius)``.
    2. A morphological closing (buffer out, then in, by ``closing_radius``) joins parts
       closer than twice that and fills notches narrower than that (a sparsely sampled zebra
       has a ragged alpha shape; a crossing is convex, and closing leaves convex corners
       as they are).
    3. Each remaining part with at least ``min_area`` is one crossing: holes are dropped (the
       exterior ring only), the polygon is grown by ``dilation`` with mitred corners (points
       that are grid-cell centroids sit half a cell inside the marking's edge) and simplified
       by Douglas-Peucker with ``simplify_tolerance``.

    Returns:
      (P, 2) float64 counter-clockwise exterior rings, not closed (first vertex not
      repeated), P >= 3, largest first; empty when no polygon can be formed.
    """
    poly = alpha_shape(points, alpha_radius)
    if poly.is_empty:
        return []
    if closing_radius > 0:
        poly = shapely.buffer(shapely.buffer(poly, closing_radius), -closing_radius)
    parts = [
        g for g in shapely.get_parts(poly) if isinstance(g, shapely.Polygon) and not g.is_empty
    ]
    rings = []
    for part in sorted(parts, key=lambda g: -g.area):
        if part.area < min_area:
            continue
        ring = _outline(shapely.Polygon(part.exterior), dilation, simplify_tolerance)
        if ring is not None:
            rings.append(ring)
    return rings


def _outline(
    poly: shapely.Polygon, dilation: float, simplify_tolerance: float
) -> np.ndarray | None:
    if dilation > 0:
        poly = largest_polygon(shapely.buffer(poly, dilation, join_style="mitre", mitre_limit=2.0))
    if simplify_tolerance > 0 and not poly.is_empty:
        # Douglas-Peucker keeps a ring's first vertex; start at an intrinsic vertex (the one
        # farthest from the centroid) so that the result does not depend on how the union
        # happened to order the ring, and stays equivariant under rigid motions.
        poly = largest_polygon(
            shapely.simplify(_canonical_start(poly), simplify_tolerance, preserve_topology=True)
        )
    if poly.is_empty or poly.area <= 0:
        return None
    poly = counter_clockwise(_canonical_start(poly))
    ring = np.asarray(poly.exterior.coords)[:-1]
    if len(ring) < 3:
        return None
    return ring


def _canonical_start(poly: shapely.Polygon) -> shapely.Polygon:
    """``poly`` (no holes) with its ring starting at the vertex farthest from the centroid."""
    ring = np.asarray(poly.exterior.coords)[:-1]
    c = np.asarray(poly.centroid.coords)[0]
    k = int(np.argmax(np.linalg.norm(ring - c, axis=1)))
    return shapely.Polygon(np.roll(ring, -k, axis=0))


def counter_clockwise(poly: shapely.Polygon) -> shapely.Polygon:
    """``poly``'s exterior (holes dropped) oriented counter-clockwise, same first vertex."""
    coords = np.asarray(poly.exterior.coords)
    return shapely.Polygon(coords if poly.exterior.is_ccw else coords[::-1])


def polygon_ring(poly: shapely.Polygon, simplify_tolerance: float = 0.0) -> np.ndarray | None:
    """The open counter-clockwise (P, 2) exterior ring of ``poly`` (holes dropped), simplified
    by Douglas-Peucker with ``simplify_tolerance`` from its vertex farthest from the centroid;
    None when nothing of at least 3 vertices and positive area is left."""
    return _outline(shapely.Polygon(poly.exterior), 0.0, simplify_tolerance)


def ring_polygon(ring: ArrayIn) -> shapely.Polygon:
    """The shapely Polygon of an open (P, 2) ring (first vertex not repeated)."""
    r = _as_points(ring)
    return shapely.Polygon(r)
