"""Vectorization: labelled, denoised ground points -> vector map elements (the paper's last step).

Input: the ground points that the segmentation branches labelled, after result-level fusion and
statistical outlier removal; in practice one point per BEV grid cell (the cell's centroid) with
a class and optionally a support count (votes or frames). Output: a ``VectorMap`` in the same
frame with lane dividers and stop lines as polylines and crossings as polygons.

Per class, as the paper describes and made robust (``VectorizeParams`` holds every threshold):

1. **Clusters**: Euclidean clustering at ``eps`` = 0.5 m (connected components of the
   ``eps``-neighbour graph; SciPy on the host), or the dense stage's labels (``cluster_N``).
   Line points in clusters with fewer than ``min_cluster_size`` points or shorter than
   ``sparse_min_length`` (or unclustered) are clustered again at ``sparse_eps``: a marking that
   runs along the range is hit only on the LiDAR's rings, 0.4-0.9 m apart, and falls apart
   into fragments at 0.5 m. What is still smaller than ``min_cluster_size`` is noise.
   Crossings use every point (far away a zebra is a lattice of short ring fragments).
2. **Lane dividers**: each cluster becomes a piece: an orthogonal least-squares polyline along
   its principal axis (``lines.fit_polyline``: straight clusters give one TLS segment, bent
   ones a polyline). A cluster wider than ``line_max_width`` (e.g. two markings touching) is
   split at its median and re-clustered, a few times at most; pieces that are not elongated
   (``line_min_elongation``) are dropped as blobs. Pieces are joined end to end into chains
   (``lines.join_collinear``: a dashed divider becomes one chain, while parallel neighbours
   3-3.75 m apart never join), and each chain is refitted as one polyline over all its points,
   parametrised by arc length along the chain. A chain is split where a run of two or more
   dashes (strokes up to ``dash_max_length``; pieces closer than ``dash_min_gap`` are one
   stroke) meets a solid run (a divider that turns solid before the stop line is two
   elements, as in HD maps); runs of dashes are
   ``style="dashed"``, the rest ``"solid"``. A cluster whose cross-section shows two parallel
   lines (a double centre line) is split into both first. Runs shorter than
   ``divider_min_length`` are dropped.
3. **Stop lines**: the same, but straight: a piece is the TLS segment of a cluster; clusters
   wider than ``stop_line_max_width``, or not elongated, cannot be a stop line and are dropped
   (counted in ``meta["dropped"]``, not reclassified: a too-wide stop-line blob is usually the
   edge of a crossing or a vehicle's shadow and no other class fits it better). Collinear pieces
   (a stop line partly hidden by a queued car, or cut into fragments by the LiDAR's rings) are
   merged while the merged points still fit one line, and each group becomes one TLS segment
   across the lanes; groups shorter than ``stop_line_min_length`` are dropped.
4. **Crossings**: the bar clusters are grouped into crossings (``shapes.group_clusters``:
   convex hulls within ``crossing_group_distance`` and parallel within
   ``crossing_group_max_angle_deg``), and each group becomes one polygon, the alpha shape of
   its points (``shapes.crossing_outlines``: closed morphologically, exterior ring only, grown
   by half the point spacing, simplified); a group whose shape falls apart gives one crossing
   per part. Parts smaller than ``crossing_min_area`` are dropped. A crossing's points (for
   its confidence) are the group's points its outline covers.
5. **Confidence** per element, in [0, 1], the product of three factors:

   - support: ``1 - exp(-s / support_scale)`` with ``s`` the mean support of the element's
     points (1 when no support is given);
   - count: ``1 - exp(-n / count_scale)`` with ``n`` the element's point count;
   - geometry: lines ``exp(-(e / fit_scale)^2)`` with ``e = sqrt(max(0, rms^2 - w^2 / 12))``
     the residual in excess of what paint of the class's nominal width ``w`` gives (a uniform
     band of width ``w`` has ``rms = w / sqrt(12)``), ``rms`` the root-mean-square distance of
     the points from the fitted polyline; crossings ``min(1, fill / crossing_expected_fill)``,
     ``fill = n * point_spacing^2 / area`` (the sampled fraction of the polygon: ~0.43 for
     0.45 m bars with 0.6 m gaps seen in every cell, far less where the LiDAR is sparse).

   Elements below ``min_confidence`` are dropped.

Lines run from the end nearer the frame origin (the sensor) to the farther one; crossing rings
are counter-clockwise and not closed. Elements are ordered by class, then by decreasing
confidence, and ``element_id`` is ``"<class name>-<k>"``. The whole computation uses only
distances and angles, so it is equivariant under rigid motions of the input.
"""

import dataclasses
import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from irujax.vectorize import lines, shapes
from irujax.vectorize import structure as structure_lib
from irujax.types import CLASS_NAMES, SOURCES, MapClass, MapElement, VectorMap

ArrayIn = ArrayLike | Sequence[Any] | float | int
"""Array-like input (what ``np.asarray`` takes; tuples and scalars included)."""

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, slots=True)
class VectorizeParams:
    """Thresholds of the vectorization step. Defaults work on the synthetic intersection.

    Clustering:
      eps: Euclidean clustering distance, metres (the paper's 0.5 m; Open3D's name).
      min_cluster_size: line clusters with fewer points are pooled and clustered again at
        ``sparse_eps``; what is still smaller is noise.
      sparse_eps: the second, wider clustering pass for lines, metres: a roadside LiDAR hits
        a marking that runs along the range only on its rings, 0.4-0.9 m apart.
      sparse_min_length: line clusters shorter than this (fragments of one or two rings) go to
        the second pass too, metres; a whole 2 m dash does not.
      point_spacing: nominal spacing of the input points, metres: the BEV cell when points are
        cell centroids. Ends and outlines are pushed out by half of it; crossing fill uses it.

    Lines (dividers and stop lines):
      bin_length: cross-section length along a line for the skeleton, metres.
      polyline_tolerance: Douglas-Peucker tolerance of a divider's centre line, metres; bends
        deviating less than this from straight are straight.
      line_max_width: a divider cluster wider than this (2 x the 90th percentile of point
        distances to its polyline) is split, metres.
      line_min_elongation: pieces with length / max(width, point_spacing) below this are blobs.
      divider_min_length: shorter divider chains are dropped, metres.
      divider_join_max_gap: longest end-to-end gap bridged between dashes, metres (2 m dashes
        with 4 m gaps; about 2 m of slack for dash ends lost at range).
      divider_join_max_lateral: largest lateral offset of a joined dash, metres.
      divider_join_max_angle_deg: largest angle between dash tangents and the gap, degrees.
      divider_join_long_gap: longest gap bridged between dashes that are strictly in line
        (``lines.JoinLimits.long_gap``: dashes missed over a queued vehicle or at range),
        metres; 0 turns it off.
      divider_join_long_max_angle_deg: angle limit of such a link, degrees.
      divider_join_long_max_lateral: lateral-offset limit of such a link, metres.
      dash_min_gap: pieces of a chain closer than this are one stroke, metres.
      dash_max_length: strokes up to this long are dashes (2, 4 or 6 m), longer ones solid
        runs; a chain is split where two or more consecutive dashes meet a solid run (the
        dashed-then-solid divider before a stop line is two elements), metres.
      parallel_valley_ratio: a divider cluster whose cross-section spans twice the nominal
        width and whose point density across it falls to this fraction of the peaks on both
        sides is two parallel lines (double centre lines 10-30 cm apart).
      stop_line_max_width: wider stop-line clusters are dropped, metres (0.2-0.4 m paint).
      stop_line_min_length: shorter stop lines are dropped, metres.
      stop_line_join_max_gap: longest gap bridged in a stop line (a queued car), metres.
      stop_line_join_max_lateral: two stop-line pieces are one stop line when the line fitted
        to both is at most this much wider than the wider piece, metres.

    Crossings:
      crossing_group_distance: bars whose convex hulls are this close belong to one crossing,
        metres (0.6 m gaps; 1.65 m with one bar hidden, 1.75 m between cell centres).
      crossing_group_max_angle_deg: bars of one crossing are parallel within this, degrees.
      alpha_radius: alpha-shape circumradius limit, metres (``alphashape``'s alpha = 1 / this).
      crossing_simplify_tolerance: Douglas-Peucker tolerance of the outline, metres.
      crossing_min_area: smaller crossings are dropped, square metres.
      crossing_expected_fill: fill (points x point_spacing^2 / area) that counts as full
        evidence (confidence factor 1). A zebra sampled in every cell fills ~0.43; one seen by
        a roadside LiDAR at 50-65 m, only on its rings, ~0.05-0.1; uniform false positives at
        1 point/m^2 fill 0.01.

    Confidence:
      support_scale: support (votes) at which the support factor reaches 1 - 1/e.
      count_scale: point count at which the count factor reaches 1 - 1/e.
      fit_scale: excess RMS line residual at which the fit factor falls to 1/e, metres.
      divider_nominal_width: paint width of a divider for the excess residual, metres.
      stop_line_nominal_width: paint width of a stop line for the excess residual, metres.
      min_confidence: elements below this are dropped.
    """

    eps: float = 0.5
    min_cluster_size: int = 4
    sparse_eps: float = 1.0
    sparse_min_length: float = 1.5
    point_spacing: float = 0.1
    bin_length: float = 0.5
    polyline_tolerance: float = 0.08
    line_max_width: float = 0.75
    line_min_elongation: float = 2.5
    divider_min_length: float = 1.0
    divider_join_max_gap: float = 8.0
    divider_join_max_lateral: float = 1.0
    divider_join_max_angle_deg: float = 15.0
    divider_join_long_gap: float = 20.0
    divider_join_long_max_angle_deg: float = 3.0
    divider_join_long_max_lateral: float = 0.3
    dash_min_gap: float = 1.0
    dash_max_length: float = 6.5
    parallel_valley_ratio: float = 0.25
    stop_line_max_width: float = 1.0
    stop_line_min_length: float = 1.0
    stop_line_join_max_gap: float = 4.0
    stop_line_join_max_lateral: float = 0.5
    crossing_group_distance: float = 2.0
    crossing_group_max_angle_deg: float = 20.0
    alpha_radius: float = 1.0
    crossing_simplify_tolerance: float = 0.1
    crossing_min_area: float = 2.0
    crossing_expected_fill: float = 0.1
    support_scale: float = 1.0
    count_scale: float = 20.0
    fit_scale: float = 0.1
    divider_nominal_width: float = 0.15
    stop_line_nominal_width: float = 0.4
    min_confidence: float = 0.2

    def __post_init__(self):
        positive = (
            "eps", "sparse_eps", "sparse_min_length", "point_spacing", "bin_length",
            "line_max_width", "divider_join_max_gap", "divider_join_max_lateral",
            "divider_join_max_angle_deg", "stop_line_max_width", "stop_line_join_max_gap",
            "stop_line_join_max_lateral", "crossing_group_distance",
            "crossing_group_max_angle_deg", "alpha_radius", "crossing_expected_fill",
            "support_scale", "count_scale", "fit_scale",
        )  # fmt: skip
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise ValueError(f"VectorizeParams.{name} must be a finite number > 0, got {v!r}")
        nonneg = (
            "polyline_tolerance", "line_min_elongation", "divider_min_length", "dash_min_gap",
            "divider_join_long_gap", "divider_join_long_max_angle_deg",
            "divider_join_long_max_lateral",
            "dash_max_length",
            "parallel_valley_ratio",
            "stop_line_min_length", "crossing_simplify_tolerance", "crossing_min_area",
            "divider_nominal_width", "stop_line_nominal_width",
        )  # fmt: skip
        for name in nonneg:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0 and math.isfinite(v)):
                raise ValueError(f"VectorizeParams.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.min_cluster_size, int) and self.min_cluster_size >= 1):
            raise ValueError(
                "VectorizeParams.min_cluster_size must be an int >= 1, "
                f"got {self.min_cluster_size!r}"
            )
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(
                f"VectorizeParams.min_confidence must be in [0, 1], got {self.min_confidence!r}"
            )

    def divider_limits(self) -> lines.JoinLimits:
        """The dash-joining limits for lane dividers."""
        return lines.JoinLimits(
            max_gap=self.divider_join_max_gap,
            max_lateral=self.divider_join_max_lateral,
            max_angle_deg=self.divider_join_max_angle_deg,
            touch_distance=self.eps,
            long_gap=self.divider_join_long_gap,
            long_max_angle_deg=self.divider_join_long_max_angle_deg,
            long_max_lateral=self.divider_join_long_max_lateral,
        )


# --------------------------------------------------------------------------------------------
# Host clustering
# --------------------------------------------------------------------------------------------


def euclidean_clusters(points: ArrayIn, *, eps: float, min_cluster_size: int = 1) -> np.ndarray:
    """Euclidean clusters: connected components of the graph linking points within ``eps``.

    Equals DBSCAN with ``min_samples=1`` (every point is a core point). Clusters with fewer
    than ``min_cluster_size`` points get label -1.

    Args:
      points: (N, D) coordinates.
      eps: link distance (inclusive), metres.
      min_cluster_size: smallest cluster kept.

    Returns:
      (N,) int64 labels 0..K-1, numbered in order of each cluster's first point; -1 = noise.

    >>> euclidean_clusters([[0.0, 0.0], [0.4, 0.0], [5.0, 0.0]], eps=0.5).tolist()
    [0, 0, 1]
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"points: expected shape (N, D), got {p.shape}")
    n = len(p)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pairs = cKDTree(p).query_pairs(eps, output_type="ndarray")
    graph = coo_matrix(
        (np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n)
    )
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    big = sizes[comp] >= min_cluster_size
    # Renumber the kept components in order of first appearance.
    _, first = np.unique(comp, return_index=True)
    kept = np.sort(first[sizes[comp[first]] >= min_cluster_size])
    rank = -np.ones(len(sizes), dtype=np.int64)
    rank[comp[kept]] = np.arange(len(kept))
    labels = np.where(big, rank[comp], -1)
    return labels.astype(np.int64)


# --------------------------------------------------------------------------------------------
# Per-class vectorization
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Piece:
    index: np.ndarray  # indices into the class's point arrays
    vertices: np.ndarray  # (V, 2)


def _confidence_line(
    n: int, support_mean: float | None, rms: float, nominal_width: float, params: VectorizeParams
) -> float:
    f_support = (
        1.0 if support_mean is None else 1.0 - math.exp(-support_mean / params.support_scale)
    )
    f_count = 1.0 - math.exp(-n / params.count_scale)
    excess = math.sqrt(max(0.0, rms * rms - nominal_width**2 / 12.0))
    f_fit = math.exp(-((excess / params.fit_scale) ** 2))
    return float(min(1.0, max(0.0, f_support * f_count * f_fit)))


def _confidence_polygon(
    n: int, support_mean: float | None, area: float, params: VectorizeParams
) -> float:
    f_support = (
        1.0 if support_mean is None else 1.0 - math.exp(-support_mean / params.support_scale)
    )
    f_count = 1.0 - math.exp(-n / params.count_scale)
    fill = n * params.point_spacing**2 / max(area, 1e-12)
    f_fill = min(1.0, fill / params.crossing_expected_fill)
    return float(min(1.0, max(0.0, f_support * f_count * f_fill)))


def _cluster_pieces(
    pts: np.ndarray,
    index: np.ndarray,
    params: VectorizeParams,
    *,
    straight: bool,
    max_width: float,
    dropped: dict[str, int],
    depth: int = 0,
) -> list[_Piece]:
    """A cluster -> line pieces (split while too wide; blobs dropped)."""
    f = lines.fit_line(pts)
    if straight:
        verts = np.stack([f.start, f.end])
    else:
        t = (pts - f.center) @ f.direction
        verts = lines.fit_polyline(
            pts, t, bin_length=params.bin_length, tolerance=params.polyline_tolerance
        )
    d = lines.distances_to_polyline(pts, verts)
    width = 2.0 * float(np.quantile(d, 0.9))
    if width > max_width:
        if straight or depth >= 4 or len(pts) < 2 * params.min_cluster_size:
            dropped["too_wide"] = dropped.get("too_wide", 0) + 1
            return []
        t = (pts - f.center) @ f.direction
        half = t <= np.median(t)
        out = []
        for side in (half, ~half):
            sub = pts[side]
            lab = euclidean_clusters(sub, eps=params.eps, min_cluster_size=params.min_cluster_size)
            for c in range(int(lab.max()) + 1 if len(lab) else 0):
                m = lab == c
                out += _cluster_pieces(
                    sub[m], index[side][m], params, straight=straight, max_width=max_width,
                    dropped=dropped, depth=depth + 1,
                )  # fmt: skip
        return out
    if not straight and depth < 4:
        sides = _parallel_split(pts, verts, params)
        if sides is not None:
            out = []
            for side in sides:
                sub = pts[side]
                lab = euclidean_clusters(
                    sub, eps=params.eps, min_cluster_size=params.min_cluster_size
                )
                for c in range(int(lab.max()) + 1 if len(lab) else 0):
                    m = lab == c
                    out += _cluster_pieces(
                        sub[m], index[side][m], params, straight=straight, max_width=max_width,
                        dropped=dropped, depth=depth + 1,
                    )  # fmt: skip
            return out
    length = lines.polyline_length(verts)
    if length / max(width, params.point_spacing) < params.line_min_elongation:
        dropped["not_elongated"] = dropped.get("not_elongated", 0) + 1
        return []
    return [_Piece(index, verts)]


def _parallel_split(
    pts: np.ndarray, verts: np.ndarray, params: VectorizeParams
) -> "tuple[np.ndarray, np.ndarray] | None":
    """Masks of the two lines of a double line (parallel markings in one cluster), or None.

    The cross-section is the set of signed offsets ``r`` of the points from the cluster's
    centre line. Its density is counted in a window one point spacing wide (a grid-aligned
    band then has one row of cells in every window: flat), slid between the 20th and 80th
    percentiles of ``r``. The cluster is two lines when the cross-section spans at least
    twice the nominal divider width and the density there falls to at most
    ``parallel_valley_ratio`` of its peak on either side; the cut is at the valley.
    """
    r = lines.signed_offsets(pts, verts)
    lo, hi = np.quantile(r, [0.02, 0.98])
    if hi - lo < 2.0 * params.divider_nominal_width:
        return None
    a, b = np.quantile(r, [0.2, 0.8])
    h = 0.5 * params.point_spacing
    rs = np.sort(r)
    cs = np.arange(lo + h, hi - h + 1e-9, 0.1 * params.point_spacing)
    if len(cs) < 3:
        return None
    dens = np.searchsorted(rs, cs + h) - np.searchsorted(rs, cs - h)
    inner = np.flatnonzero((cs >= a) & (cs <= b))
    if len(inner) == 0:
        return None
    i = int(inner[np.argmin(dens[inner])])
    left_peak, right_peak = dens[: i + 1].max(), dens[i:].max()
    if dens[i] > params.parallel_valley_ratio * min(left_peak, right_peak):
        return None
    left = r > cs[i]
    return left, ~left


def _style_runs(
    pieces: list[_Piece], chain: list[tuple[int, bool]], params: VectorizeParams
) -> list[tuple[list[tuple[int, bool]], str]]:
    """Splits a divider chain into dashed and solid runs.

    Consecutive pieces less than ``dash_min_gap`` apart form one stroke (a line broken into
    fragments by sparse sampling is still one stroke). Strokes up to ``dash_max_length`` are
    dashes; two or more consecutive dashes form a dashed run; everything else (solid strokes,
    and a lone short stroke beside them, such as a partly hidden solid line) a solid run.
    """
    n = len(chain)
    ends = []
    for k, rev in chain:
        v = pieces[k].vertices
        ends.append((v[-1], v[0]) if rev else (v[0], v[-1]))
    stroke = [0] * n
    for i in range(1, n):
        gap = float(np.linalg.norm(ends[i][0] - ends[i - 1][1]))
        stroke[i] = stroke[i - 1] + (1 if gap >= params.dash_min_gap else 0)
    num = stroke[-1] + 1
    length = np.zeros(num)
    first = [None] * num
    last = [None] * num
    for i in range(n):
        s_ = stroke[i]
        first[s_] = ends[i][0] if first[s_] is None else first[s_]
        last[s_] = ends[i][1]
    for s_ in range(num):
        length[s_] = float(np.linalg.norm(last[s_] - first[s_]))
    short = length <= params.dash_max_length
    dashed_stroke = np.zeros(num, dtype=bool)
    i = 0
    while i < num:
        j = i
        while j < num and short[j]:
            j += 1
        if j - i >= 2:
            dashed_stroke[i:j] = True
        i = max(j, i + 1)
    dashed = [bool(dashed_stroke[stroke[i]]) for i in range(n)]
    runs, start = [], 0
    for k in range(1, n + 1):
        if k == n or dashed[k] != dashed[start]:
            runs.append((chain[start:k], "dashed" if dashed[start] else "solid"))
            start = k
    return runs


def _join_straight(
    pieces: list[_Piece], pts: np.ndarray, params: VectorizeParams
) -> list[list[tuple[int, bool]]]:
    """Groups stop-line pieces that lie on one line.

    Pieces whose nearest ends are at most ``stop_line_join_max_gap`` apart are merged greedily
    (nearest first) when the orthogonal least-squares line of the merged points is no wider
    than the wider group plus ``stop_line_join_max_lateral`` (width = 2 x the 90th percentile
    of the residuals). Unlike tangent tests this does not trust a short fragment's own
    direction, which at a LiDAR ring's crossing runs along the ring, not along the marking.
    """
    m = len(pieces)
    if m == 0:
        return []

    def width(idx: np.ndarray) -> float:
        q = pts[idx]
        f = lines.fit_line(q)
        return 2.0 * float(np.quantile(np.abs((q - f.center) @ f.normal), 0.9))

    cands = []
    for i in range(m):
        for j in range(i + 1, m):
            vi, vj = pieces[i].vertices, pieces[j].vertices
            g = min(float(np.linalg.norm(a - b)) for a in (vi[0], vi[-1]) for b in (vj[0], vj[-1]))
            if g <= params.stop_line_join_max_gap:
                cands.append((g, i, j))
    cands.sort()
    group = list(range(m))
    members = {i: [i] for i in range(m)}
    widths = {i: width(pieces[i].index) for i in range(m)}
    for _, i, j in cands:
        gi, gj = group[i], group[j]
        if gi == gj:
            continue
        idx = np.concatenate([pieces[k].index for k in members[gi] + members[gj]])
        w = width(idx)
        if w > max(widths[gi], widths[gj]) + params.stop_line_join_max_lateral:
            continue
        members[gi] += members.pop(gj)
        for k in members[gi]:
            group[k] = gi
        widths[gi] = w
        widths.pop(gj)
    return [[(k, False) for k in sorted(ks)] for _, ks in sorted(members.items())]


def _line_elements(
    pts: np.ndarray,
    labels: np.ndarray,
    support: np.ndarray | None,
    cls: MapClass,
    params: VectorizeParams,
    dropped: dict[str, int],
) -> list[dict]:
    straight = cls == MapClass.STOP_LINE
    max_width = params.stop_line_max_width if straight else params.line_max_width
    limits = params.divider_limits()
    min_length = params.stop_line_min_length if straight else params.divider_min_length
    extend = 0.5 * params.point_spacing

    # Clusters big and long enough are pieces; the rest (and unclustered points) are pooled
    # and clustered again at sparse_eps: a marking running along the range is hit only on the
    # LiDAR's rings, 0.4-0.9 m apart, and falls apart into fragments of a ring or two at eps.
    pieces: list[_Piece] = []
    pool = [np.flatnonzero(labels < 0)]
    for c in np.unique(labels[labels >= 0]):
        idx = np.flatnonzero(labels == c)
        if len(idx) < params.min_cluster_size or (
            lines.principal_extent(pts[idx])[0] < params.sparse_min_length
        ):
            pool.append(idx)
            continue
        pieces += _cluster_pieces(
            pts[idx], idx, params, straight=straight, max_width=max_width, dropped=dropped
        )
    pool_idx = np.sort(np.concatenate(pool))
    if len(pool_idx):
        lab2 = euclidean_clusters(pts[pool_idx], eps=params.sparse_eps, min_cluster_size=1)
        for c in range(int(lab2.max()) + 1):
            idx = pool_idx[lab2 == c]
            if len(idx) < params.min_cluster_size:
                dropped["small"] = dropped.get("small", 0) + 1
                continue
            pieces += _cluster_pieces(
                pts[idx], idx, params, straight=straight, max_width=max_width, dropped=dropped
            )
    if straight:
        chains = _join_straight(pieces, pts, params)
    else:
        chains = lines.join_collinear([pc.vertices for pc in pieces], limits)
    runs: list[tuple[list[tuple[int, bool]], str]] = []
    for chain in chains:
        runs += [(chain, "solid")] if straight else _style_runs(pieces, chain, params)

    out = []
    for chain, style in runs:
        idx = np.concatenate([pieces[k].index for k, _ in chain])
        cp = pts[idx]
        w = None if support is None else support[idx]
        if straight:
            f = lines.fit_line(cp, w)
            verts = np.stack([f.start - extend * f.direction, f.end + extend * f.direction])
        else:
            skel = lines.chain_vertices([pc.vertices for pc in pieces], chain)
            t = lines.chain_parameter(cp, skel)
            verts = lines.fit_polyline(
                cp, t, bin_length=params.bin_length, tolerance=params.polyline_tolerance,
                weights=w, extend=extend,
            )  # fmt: skip
        length = lines.polyline_length(verts)
        if length < min_length:
            dropped["short"] = dropped.get("short", 0) + 1
            continue
        d = lines.distances_to_polyline(cp, verts)
        if w is None:
            rms = float(np.sqrt(np.mean(d * d)))
        else:
            rms = float(np.sqrt(np.sum(w * d * d) / max(float(w.sum()), 1e-12)))
        s_mean = None if support is None else float(np.mean(support[idx]))
        nominal = params.stop_line_nominal_width if straight else params.divider_nominal_width
        conf = _confidence_line(len(idx), s_mean, rms, nominal, params)
        if np.linalg.norm(verts[-1]) < np.linalg.norm(verts[0]):
            verts = verts[::-1]
        attrs = {
            "num_points": int(len(idx)),
            "support": float(len(idx) if support is None else support[idx].sum()),
            "rms": rms,
            "width": 2.0 * float(np.quantile(d, 0.9)),
            "length": float(length),
            "pieces": len(chain),
        }
        if not straight:
            attrs["style"] = style
        out.append({"cls": cls, "points": verts, "confidence": conf, "attributes": attrs})
    return out


def _crossing_elements(
    pts: np.ndarray,
    labels: np.ndarray,
    support: np.ndarray | None,
    params: VectorizeParams,
    dropped: dict[str, int],
    structure: "structure_lib.StructureParams | None" = None,
    obs: "structure_lib.Observation | None" = None,
) -> list[dict]:
    # Every point takes part, small clusters too (far away a zebra is a lattice of short ring
    # fragments); unclustered points become clusters of their own.
    lab = labels.copy()
    free = lab < 0
    lab[free] = int(lab.max(initial=-1)) + 1 + np.arange(int(free.sum()))
    groups = shapes.group_clusters(
        pts, lab, max_distance=params.crossing_group_distance,
        max_angle_deg=params.crossing_group_max_angle_deg,
    )  # fmt: skip
    check = structure is not None and structure.enabled
    parts = []  # one per outline: its points (indices), polygon, zebra strength, bar normal
    for g in range(int(groups.max()) + 1 if len(groups) else 0):
        idx = np.flatnonzero(groups == g)
        strength, normal = None, None
        if check:
            ok, strength, normal = structure_lib.crossing_is_zebra(pts[idx], structure, obs)
            if not ok:
                dropped["no_zebra_period"] = dropped.get("no_zebra_period", 0) + 1
                continue
        rings = shapes.crossing_outlines(
            pts[idx],
            alpha_radius=params.alpha_radius,
            closing_radius=0.5 * params.crossing_group_distance,
            dilation=0.5 * params.point_spacing,
            simplify_tolerance=params.crossing_simplify_tolerance,
            min_area=params.crossing_min_area,
        )
        if not rings:
            dropped["no_polygon"] = dropped.get("no_polygon", 0) + 1
            continue
        for ring in rings:
            poly = shapes.ring_polygon(ring)
            if poly.area < params.crossing_min_area:
                dropped["small_area"] = dropped.get("small_area", 0) + 1
                continue
            # The crossing's own points: those of the group that its outline covers.
            inside = idx[shapely.covers(poly, shapely.points(pts[idx]))]
            if len(inside) == 0:
                dropped["no_polygon"] = dropped.get("no_polygon", 0) + 1
                continue
            parts.append({"ring": ring, "polygon": poly, "index": inside, "points": pts[inside],
                          "strength": strength, "normal": normal})
    merged = ([[k] for k in range(len(parts))] if not check or len(parts) < 2
              else structure_lib.merge_crossing_parts(parts, structure))
    out = []
    for members in merged:
        if len(members) == 1:
            part = parts[members[0]]
            ring, poly, inside = part["ring"], part["polygon"], part["index"]
        else:
            # one zebra cut apart (a queued vehicle): the hull of its parts' outlines
            poly = shapely.convex_hull(shapely.union_all([parts[k]["polygon"] for k in members]))
            ring = shapes.polygon_ring(poly, params.crossing_simplify_tolerance)
            poly = shapes.ring_polygon(ring)
            inside = np.concatenate([parts[k]["index"] for k in members])
        area = float(poly.area)
        s_mean = None if support is None else float(np.mean(support[inside]))
        conf = _confidence_polygon(len(inside), s_mean, area, params)
        attrs = {
            "num_points": int(len(inside)),
            "support": float(len(inside) if support is None else support[inside].sum()),
            "area": area,
            "fill": float(len(inside) * params.point_spacing**2 / area),
            "bars": int(len(np.unique(lab[inside]))),
        }
        raw = {"cls": MapClass.PED_CROSSING, "points": ring, "confidence": conf,
               "attributes": attrs}
        if check:
            best = max(members, key=lambda k: parts[k]["strength"])
            attrs["zebra_strength"] = round(float(parts[best]["strength"]), 4)
            attrs["parts"] = len(members)
            raw["bar_normal"] = parts[best]["normal"]
        out.append(raw)
    return out


def _structure_pass(raw: list[dict], structure: "structure_lib.StructureParams",
                    obs: "structure_lib.Observation | None",
                    dropped_all: dict[str, dict[str, int]]) -> list[dict]:
    """The divider checks of ``irujax.vectorize.structure`` on the built elements (road directions,
    kerbs, extension to the stop line)."""
    directions = structure_lib.road_directions(raw, structure)
    stop_lines = [np.asarray(r["points"]) for r in raw if r["cls"] == MapClass.STOP_LINE]
    dropped = dropped_all[CLASS_NAMES[MapClass.LANE_DIVIDER]]
    out = []
    for r in raw:
        if r["cls"] != MapClass.LANE_DIVIDER:
            out.append(r)
            continue
        v = np.asarray(r["points"])
        length = lines.polyline_length(v)
        if length < structure.off_direction_max_length and not structure_lib.runs_along(
                v, directions, structure):
            dropped["off_road_direction"] = dropped.get("off_road_direction", 0) + 1
            continue
        if obs is not None:
            step = structure_lib.kerb_step(v, obs, structure)
            if step is not None and step > structure.kerb_step:
                dropped["kerb"] = dropped.get("kerb", 0) + 1
                continue
        v2, ext = structure_lib.extend_to_stop_lines(v, stop_lines, structure)
        if ext > 0:
            if np.linalg.norm(v2[-1]) < np.linalg.norm(v2[0]):
                v2 = v2[::-1]
            attrs = dict(r["attributes"])
            attrs["extended_to_stop_line"] = round(ext, 3)
            attrs["length"] = float(lines.polyline_length(v2))
            r = {**r, "points": v2, "attributes": attrs}
        out.append(r)
    return out


def vectorize(
    points_xy: ArrayIn,
    classes_N: ArrayIn,
    *,
    params: VectorizeParams = VectorizeParams(),
    support_N: ArrayIn | None = None,
    cluster_N: ArrayIn | None = None,
    source: str = "fusion",
    frames_used: int = 0,
    frame: str = "virtual_lidar",
    structure: "structure_lib.StructureParams | None" = None,
    observation: "structure_lib.Observation | None" = None,
) -> VectorMap:
    """Turns labelled ground points into a vector map (see the module docstring for the steps).

    Args:
      points_xy: (N, 2) planar coordinates, metres (an (N, 3) array is accepted; z is ignored).
      classes_N: (N,) int class per point (``MapClass``); background and unknown values
        (e.g. -1) are ignored.
      params: thresholds.
      support_N: (N,) optional non-negative support per point (votes, frames). It weights the
        line fits and enters the confidence.
      cluster_N: (N,) optional int cluster labels from the dense clustering stage (-1 =
        noise). Clusters are taken per (class, label) pair, so labels may be global or per
        class. Without it, points are clustered here at ``params.eps``.
      source: the elements' ``source`` (one of ``irujax.types.SOURCES``).
      frames_used: frames that went into the points; copied to every element.
      frame: the frame the coordinates are in (``VectorMap.frame``).
      structure: the road-structure checks (``irujax.vectorize.structure``); None skips them.
      observation: what the sensors observed on the grid (zebra fractions, kerb steps);
        without it the zebra test uses the labelled points alone and kerbs are not tested.

    Returns:
      The vector map. ``meta`` holds the input point count and the clusters dropped per reason.
    """
    p = np.asarray(points_xy, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points_xy: expected shape (N, 2) or (N, 3), got {p.shape}")
    p = p[:, :2]
    n = len(p)
    cls_n = np.asarray(classes_N).reshape(-1)
    if cls_n.shape != (n,):
        raise ValueError(f"classes_N: expected shape ({n},), got {cls_n.shape}")
    if not np.issubdtype(cls_n.dtype, np.integer):
        raise ValueError(f"classes_N: expected an integer array, got {cls_n.dtype}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points_xy: non-finite coordinates")
    support = None
    if support_N is not None:
        support = np.asarray(support_N, dtype=np.float64).reshape(-1)
        if support.shape != (n,):
            raise ValueError(f"support_N: expected shape ({n},), got {support.shape}")
        if not np.all(np.isfinite(support)) or np.any(support < 0):
            raise ValueError("support_N: must be finite and >= 0")
    clusters = None
    if cluster_N is not None:
        clusters = np.asarray(cluster_N).reshape(-1)
        if clusters.shape != (n,) or not np.issubdtype(clusters.dtype, np.integer):
            raise ValueError(
                f"cluster_N: expected ({n},) integers, got {clusters.shape} {clusters.dtype}"
            )
        clusters = clusters.astype(np.int64)
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if frames_used < 0:
        raise ValueError(f"frames_used must be >= 0, got {frames_used}")

    raw: list[dict] = []
    dropped_all: dict[str, dict[str, int]] = {}
    for cls in (MapClass.LANE_DIVIDER, MapClass.STOP_LINE, MapClass.PED_CROSSING):
        sel = np.flatnonzero(cls_n == int(cls))
        dropped: dict[str, int] = {}
        dropped_all[CLASS_NAMES[cls]] = dropped
        if len(sel) == 0:
            continue
        pts = p[sel]
        sup = None if support is None else support[sel]
        if clusters is None:
            labels = euclidean_clusters(pts, eps=params.eps, min_cluster_size=1)
        else:
            labels = clusters[sel]
        if cls == MapClass.PED_CROSSING:
            raw += _crossing_elements(pts, labels, sup, params, dropped, structure, observation)
        else:
            raw += _line_elements(pts, labels, sup, cls, params, dropped)
    if structure is not None and structure.enabled:
        raw = _structure_pass(raw, structure, observation, dropped_all)

    kept = []
    for r in raw:
        if r["confidence"] < params.min_confidence:
            d = dropped_all[CLASS_NAMES[r["cls"]]]
            d["low_confidence"] = d.get("low_confidence", 0) + 1
            continue
        kept.append(r)
    kept.sort(key=lambda r: (int(r["cls"]), -r["confidence"]))
    elements, counters = [], {}
    for r in kept:
        k = counters.get(r["cls"], 0)
        counters[r["cls"]] = k + 1
        elements.append(
            MapElement(
                cls=r["cls"],
                points=r["points"],
                confidence=r["confidence"],
                source=source,
                frames_used=int(frames_used),
                element_id=f"{CLASS_NAMES[r['cls']]}-{k}",
                attributes=r["attributes"],
            )
        )
    log.debug("vectorize: %d points -> %d elements; dropped %s", n, len(elements), dropped_all)
    return VectorMap(
        tuple(elements),
        frame=frame,
        meta={
            "num_points": int(n),
            "source": source,
            "frames_used": int(frames_used),
            "dropped": dropped_all,
        },
    )
