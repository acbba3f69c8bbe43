"""Slow, obviously correct float64 references and synthetic markings for the vectorization tests.

References (each an independent route to the same answer as the code under test):

- ``tls_line``: orthogonal least squares from the eigen-decomposition of the scatter matrix
  (the code uses an SVD of the centred points).
- ``alpha_shape``: the ``alphashape`` package (``alpha = 1 / alpha_radius``).
- ``euclidean_clusters``: ``sklearn.cluster.DBSCAN(eps, min_samples=1)`` (every point core).
- ``hausdorff`` / ``polygon_iou`` / ``point_line_distance``: shapely.

Synthetic markings are rasterised like the pipeline's input: one point per 0.1 m grid cell
whose centre lies inside the painted shape, optionally jittered inside the cell (a centroid of
LiDAR returns is anywhere in its cell).
"""

import math

import numpy as np
import shapely
import shapely.affinity

# --------------------------------------------------------------------------------------------
# References
# --------------------------------------------------------------------------------------------


def tls_line(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(centroid, unit direction, t_min, t_max) by eigh of the 2x2 scatter matrix, float64."""
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    q = p - c
    S = q.T @ q
    evals, evecs = np.linalg.eigh(S)
    d = evecs[:, np.argmax(evals)]
    t = q @ d
    return c, d, float(t.min()), float(t.max())


def alpha_shape(points: np.ndarray, alpha_radius: float):
    """The ``alphashape`` package's alpha shape (a shapely geometry)."""
    import alphashape

    return alphashape.alphashape(
        [tuple(p) for p in np.asarray(points, dtype=np.float64)], 1.0 / alpha_radius
    )


def euclidean_clusters(points: np.ndarray, eps: float) -> np.ndarray:
    """DBSCAN with min_samples=1 labels (every point is a core point)."""
    from sklearn.cluster import DBSCAN

    return DBSCAN(eps=eps, min_samples=1).fit(np.asarray(points, dtype=np.float64)).labels_


def same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two labelings define the same partition (labels compared up to a permutation)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape:
        return False
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def hausdorff(a: np.ndarray, b) -> float:
    """Hausdorff distance of a polyline (V, 2) and a shapely geometry or polyline, densified."""
    ga = shapely.LineString(a)
    gb = b if isinstance(b, shapely.Geometry) else shapely.LineString(b)
    return float(shapely.hausdorff_distance(ga, gb, densify=0.01))


def polygon_iou(a, b) -> float:
    """IoU of two polygons (rings or shapely geometries)."""
    pa = a if isinstance(a, shapely.Geometry) else shapely.Polygon(a)
    pb = b if isinstance(b, shapely.Geometry) else shapely.Polygon(b)
    inter = pa.intersection(pb).area
    union = pa.union(pb).area
    return float(inter / union) if union > 0 else 0.0


def filled(geom):
    """``geom`` with every region its boundary encloses filled.

    That is what ``alphashape`` returns: it polygonizes the boundary edges, which fills holes
    and pockets closed off by parts that touch at a vertex.
    """
    if geom.is_empty:
        return shapely.Polygon()
    lines = shapely.get_parts(shapely.node(shapely.boundary(geom)))
    return shapely.union_all(shapely.get_parts(shapely.polygonize(lines)))


def exterior_polygons(geom) -> list:
    """Each polygon part of ``geom`` with its holes filled."""
    return [
        shapely.Polygon(g.exterior)
        for g in shapely.get_parts(geom)
        if isinstance(g, shapely.Polygon) and not g.is_empty
    ]


# --------------------------------------------------------------------------------------------
# Synthetic markings (the pipeline's input: one point per painted BEV cell)
# --------------------------------------------------------------------------------------------


def cells_in(
    geom, *, cell: float = 0.1, rng: np.random.Generator | None = None, jitter: float = 0.0
) -> np.ndarray:
    """(N, 2) centres of the ``cell`` grid cells whose centre lies in ``geom``, optionally jittered.

    The grid is anchored at the origin (cell centres at ``(k + 0.5) * cell``), like a BEV grid.
    """
    minx, miny, maxx, maxy = geom.bounds
    i0, i1 = math.floor(minx / cell) - 1, math.ceil(maxx / cell) + 1
    j0, j1 = math.floor(miny / cell) - 1, math.ceil(maxy / cell) + 1
    xs = (np.arange(i0, i1) + 0.5) * cell
    ys = (np.arange(j0, j1) + 0.5) * cell
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    inside = shapely.contains_xy(geom, X, Y)
    p = np.stack([X[inside], Y[inside]], axis=1)
    if rng is not None and jitter > 0:
        p = p + rng.uniform(-jitter, jitter, p.shape)
    return p


def stripe(p0, p1, width: float):
    """The painted rectangle of a straight stroke from p0 to p1 (flat caps)."""
    return shapely.LineString([p0, p1]).buffer(width / 2.0, cap_style="flat")


def dashes(p0, p1, *, dash: float = 2.0, gap: float = 4.0, width: float = 0.15, phase: float = 0.0):
    """The dashes of a dashed line from p0 to p1 (a dash starts at ``phase`` metres).

    Returns the list of (start, end) dash endpoints and the painted geometry.
    """
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    length = float(np.linalg.norm(p1 - p0))
    d = (p1 - p0) / length
    ends, geoms = [], []
    s = phase
    while s < length - 1e-9:
        e = min(s + dash, length)
        a, b = p0 + s * d, p0 + e * d
        ends.append((a, b))
        geoms.append(stripe(a, b, width))
        s += dash + gap
    return ends, shapely.union_all(geoms)


def arc_line(center, radius: float, a0: float, a1: float, n: int = 400) -> shapely.LineString:
    """The centre line of a circular arc from angle a0 to a1 (radians)."""
    a = np.linspace(a0, a1, n)
    return shapely.LineString(np.c_[center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)])


def zebra(x0: float, x1: float, y0: float, n_bars: int, *, bar: float = 0.45, gap: float = 0.6):
    """Zebra bars parallel to x (x0..x1), stacked along y from y0; returns (bars, envelope)."""
    bars = [
        shapely.box(x0, y0 + k * (bar + gap), x1, y0 + k * (bar + gap) + bar) for k in range(n_bars)
    ]
    envelope = shapely.box(x0, y0, x1, y0 + n_bars * bar + (n_bars - 1) * gap)
    return shapely.union_all(bars), envelope


def rigid(geom, angle: float, dx: float, dy: float):
    """``geom`` rotated by ``angle`` radians about the origin, then shifted by (dx, dy)."""
    g = shapely.affinity.rotate(geom, angle, origin=(0.0, 0.0), use_radians=True)
    return shapely.affinity.translate(g, dx, dy)


def rigid_points(p: np.ndarray, angle: float, dx: float, dy: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    R = np.array([[c, -s], [s, c]])
    return np.asarray(p, dtype=np.float64) @ R.T + np.array([dx, dy])
